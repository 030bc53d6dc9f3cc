"""The one builder from a scenario to a result: :func:`run_scenario`, and :func:`run_case`, which builds
the scenario of a paper case (or any scenario) with the arguments given in place and runs it.

A run flows one way: data (a validated :class:`~hydroarc_mj.run.scenario.Scenario`) -> the true arm,
the controller on its nominal model, the motion, noise and disturbance -> :func:`~hydroarc_mj.run.simulate.simulate`
-> a :class:`~hydroarc_mj.run.result.RunResult`. Everything the scenario says is checked once, when the
Scenario is built.
"""

from __future__ import annotations

import dataclasses

from hydroarc_mj.arm.params import ArmParams
from hydroarc_mj.arm.plant import HydraulicArm
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import nominal_model
from hydroarc_mj.run.cases import get_case
from hydroarc_mj.run.result import RunResult
from hydroarc_mj.run.scenario import (
    Scenario,
    ScenarioError,
    controller_options,
    params_changes,
    scenario_from_dict,
    to_toml_data,
)
from hydroarc_mj.run.simulate import simulate


def run_case(case, controller: str, duration: float | None = None, control_dt: float | None = None,
             plant_dt: float | None = None, seed: int | None = None, params: ArmParams | None = None,
             motion=None, controller_options: dict | None = None,
             nominal_params: ArmParams | None = None, compiled: bool | None = None,
             gains: str | None = None) -> RunResult:
    """One run of a paper case (``scenarios/paper/<case>.toml``) or of any
    :class:`~hydroarc_mj.run.scenario.Scenario`, with a controller: ``run_case("no_load", "observer")``.

    The arguments are those of :func:`case_scenario`; the scenario it builds is run by
    :func:`run_scenario` (``compiled`` as for :func:`~hydroarc_mj.run.simulate.simulate`: default the
    compiled loop where the controller offers one).
    """
    return run_scenario(case_scenario(case, controller, duration, control_dt, plant_dt, seed, params, motion,
                                      controller_options, nominal_params, gains), compiled=compiled)


def case_scenario(case, controller: str, duration: float | None = None, control_dt: float | None = None,
                  plant_dt: float | None = None, seed: int | None = None, params: ArmParams | None = None,
                  motion=None, controller_options: dict | None = None, nominal_params: ArmParams | None = None,
                  gains: str | None = None) -> Scenario:
    """The scenario of a paper case (a name) or of ``case`` (a Scenario) with ``controller`` and the
    arguments given in place of its own settings, built and validated once.

    ``params`` is the whole true arm (an ArmParams), ``nominal_params`` what the controller believes
    (default: the true arm; the payload is always left unknown to it), ``motion`` a ReferenceMotion,
    ``gains`` the gain set ("tuned", the default where the controller has one, or "paper"),
    ``controller_options`` single options over it.
    """
    base = get_case(case) if isinstance(case, str) else case
    if not isinstance(base, Scenario):
        raise ValueError(f"case must be a paper case name or a Scenario; got {type(case).__name__}")
    if motion is not None and not (dataclasses.is_dataclass(motion) and hasattr(motion, "q_goal")):
        raise ValueError(f"motion must be a ReferenceMotion; got {type(motion).__name__}")
    data = base.to_dict()
    ctrl = data["controller"]
    ctrl["name"] = controller
    if duration is not None:
        data["duration"] = duration
    if control_dt is not None:
        ctrl["rate"] = 1.0 / control_dt
    if plant_dt is not None:
        data["plant"]["timestep"] = plant_dt
    if seed is not None:
        data["seed"] = seed
    if params is not None:
        data["plant"]["params"] = params_changes(params, base.machine().params())
    if nominal_params is not None:
        true = base.plant_params() if params is None else params
        ctrl["nominal"] = params_changes(nominal_params, true)
    if motion is not None:
        data["motion"] = dataclasses.asdict(motion)
    if controller_options:
        ctrl["gains"] = {**ctrl["gains"], **controller_options}
    if gains is not None:
        ctrl["gain_set"] = gains
    return scenario_from_dict(data)


def run_scenario(scenario: Scenario, compiled: bool | None = None) -> RunResult:
    """The closed loop a scenario describes: the true arm, the controller on its nominal model, the
    reference motion, the sensor noise and the disturbance, through :func:`~hydroarc_mj.run.simulate.simulate`
    (``compiled`` as there: None runs the compiled loop where the controller offers one). The scenario
    was checked when it was built (the motion within the joint ranges, the controller's options)."""
    arm = scenario_plant(scenario)
    ctrl, gain_set, options = scenario_controller(scenario)
    return simulate(arm, ctrl, scenario.reference_motion(), duration=scenario.duration, control_dt=scenario.control_dt,
                    noise=scenario.noise_model(), seed=scenario.seed, case_name=scenario.name,
                    disturbance=scenario.disturbance_torque(), compiled=compiled, gain_set=gain_set,
                    gains=to_toml_data(options))


def scenario_plant(scenario: Scenario) -> HydraulicArm:
    """The true machine a scenario describes (payload, parameters, plant step and integrator)."""
    plant = scenario.plant
    return HydraulicArm(payload=plant.payload, params=scenario.plant_params(), timestep=plant.timestep,
                        machine=scenario.machine(), integrator=plant.integrator)


def scenario_controller(scenario: Scenario, name: str | None = None):
    """(the controller, its gain set, its options): ``name`` (default: the scenario's controller) on the
    scenario's nominal model at its rate, with the scenario's gain set, and its gains where it names
    that controller."""
    spec = scenario.controller
    gains = spec.gains if name in (None, spec.name) else {}
    name = spec.name if name is None else name
    if name is None:
        raise ScenarioError(("controller", "name"), f"required: the controller to run (registered: {registry.names()})")
    machine = scenario.machine()
    gain_set, options = controller_options(name, spec.gain_set, gains, machine.label())
    nominal = nominal_model(scenario.nominal_params(), machine, scenario.nominal_valve())
    ctrl = registry.make_controller(name, nominal, scenario.control_dt, **options)
    return ctrl, gain_set, options
