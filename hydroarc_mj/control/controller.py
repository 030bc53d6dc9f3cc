"""The controller contract: what a controller is given, what it reads each sample, what it returns.

A controller is built once per run from the arm's nominal model and its sample period, then called at
that rate with what the sensors read and the reference sample. It never sees the plant's payload,
friction or noise, and never evaluates the reference motion itself: the closed loop
(:func:`hydroarc_mj.run.simulate.simulate`) hands it q_d and its first three derivatives in every
:class:`Measurement`.

A new controller subclasses :class:`Controller` and is found by name through the entry-point group
``hydroarc.controllers`` (:mod:`hydroarc_mj.control.registry`). A controller written in plain Python is
called once per sample from the Python loop. One whose law is compiled with numba may also offer it
as a :class:`Kernel` (:meth:`Controller.kernel`): then a run on the MuJoCo arm is one compiled call
(:mod:`hydroarc_mj.run.loop`), with no Python per sample, and can run on a thread beside others.

Gains come in named sets (:data:`hydroarc_mj.control.registry.GAIN_SETS`): "paper" is the constructor's
defaults (the paper's gains for its controllers, hand-set ones for the baselines), "tuned" what ``hydroarc
tune`` found under the one budget and constraints shared by every controller
(:mod:`hydroarc_mj.experiments.tuning`). A controller declares the sets it has (:meth:`Controller.gain_sets`)
and the ranges the tuner may search (:attr:`Controller.search_space`, one :class:`Gain` per option).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numba import njit

from hydroarc_mj.arm.dynamics import ArmDynamics
from hydroarc_mj.arm.machine import Machine, load_machine
from hydroarc_mj.arm.model import ModelIds
from hydroarc_mj.arm.params import ArmParams


class Measurement(NamedTuple):
    """What the controller reads at one sample (SI units; q, qd, P1, P2 possibly noisy).

    ``reference`` is (4, 3): the desired joint angles q_d and their first three time derivatives at
    the sample time (exact: the reference is a signal, not a sensor).
    """

    q: np.ndarray          # joint angles [rad]
    qd: np.ndarray         # joint velocities [rad/s]
    P1: np.ndarray         # bore-side chamber pressures [Pa]
    P2: np.ndarray         # rod-side chamber pressures [Pa]
    reference: np.ndarray  # (4, 3): q_d [rad], qd_d [rad/s], qdd_d [rad/s^2], qddd_d [rad/s^3]


class NominalHydraulics(NamedTuple):
    """The controllers' hydraulic numbers, as arrays and floats that compiled laws take in one argument."""

    A1: np.ndarray
    A2: np.ndarray
    Vh1: np.ndarray
    Vh2: np.ndarray
    kq1: np.ndarray
    kq2: np.ndarray
    beta_e: float
    Ps: float
    Pr: float
    dP_laminar: float
    u_max: float
    swept: np.ndarray   # (n,) 1.0 for a cylinder (V1 = Vh1 + A1 x), 0.0 for a motor (fixed volumes)

    @classmethod
    def from_params(cls, params: ArmParams) -> NominalHydraulics:
        arrays = {name: np.array(getattr(params, name), float) for name in ("A1", "A2", "Vh1", "Vh2", "kq1", "kq2")}
        scalars = {name: float(getattr(params, name)) for name in ("beta_e", "Ps", "Pr", "dP_laminar", "u_max")}
        return cls(**arrays, **scalars, swept=np.array(params.swept, float))


class ControlBounds(NamedTuple):
    """What an adaptive law may assume of the machine (the hydraulics file's ``[bounds]``, docs/machines.md):
    its estimates are projected into these. Defaults: the paper arm's (docs/reference-arm.md section 6)."""

    payload_max: float = 60.0        # [kg]
    disturbance_max: float = 200.0   # [N m] |T_n| per joint
    coulomb_max: float = 1000.0      # [N] seal friction level per actuator (N m at a motor's shaft)
    viscous_max: float = 1.0e4       # [N s/m] viscous friction per actuator


@dataclass(frozen=True)
class NominalModel:
    """The controller's model of the arm: analytic dynamics (payload as an argument), nominal hydraulic
    parameters and the joint ranges, all from the same MJCF and parameter file as the plant."""

    dynamics: ArmDynamics
    params: ArmParams
    hydraulics: NominalHydraulics
    joint_range: np.ndarray  # (n, 2) [rad]
    joint_names: tuple[str, ...] = ()
    closed_chain: bool = False   # the machine has loops the analytic model cannot take (hydroarc_mj.arm.loops)
    bounds: ControlBounds = ControlBounds()
    machine: str = "arm"         # the machine (Machine.label(): a shipped machine's name or its MJCF's path)

    @property
    def n_joints(self) -> int:
        return len(self.joint_range)

    def require_serial_chain(self, controller: str) -> None:
        """ValueError naming the controller if the machine has no analytic model (a closed chain of a kind
        hydroarc_mj.arm.loops does not take)."""
        if self.closed_chain:
            raise ValueError(f"controller {controller!r} needs the machine's analytic model; this machine has a "
                             f"closed chain the model cannot take (it takes a serial chain and four-bar-like loops: "
                             f"docs/machines.md, 'Closed chains')")

    @classmethod
    def from_params(cls, params: ArmParams | None = None, machine: str | Machine | None = None) -> NominalModel:
        """The nominal model of a machine (default: the paper arm) for a parameter set (default: its
        hydraulics file), payload left unknown. A machine whose loops the analytic model cannot take gets
        none (``dynamics`` None, ``closed_chain`` True)."""
        machine = load_machine(machine)
        params = machine.params() if params is None else params
        m = machine.build(params, payload=0.0)
        ids = ModelIds(m)
        try:
            dynamics, closed = ArmDynamics(m, params), False
        except ValueError:
            if m.neq == 0:
                raise
            dynamics, closed = None, True
        return cls(dynamics, params, NominalHydraulics.from_params(params), m.jnt_range[ids.joints].copy(),
                   ids.joint_names, closed, ControlBounds(**machine.bounds()), machine.label())


#: the plant-effect fields a controller may be told of (``controller.nominal`` in a scenario): its valve's spool
NOMINAL_VALVE_FIELDS = ("valve_bandwidth_hz", "valve_damping", "valve_model", "valve_deadband", "valve_delay")


def told_valve(fields: dict) -> dict:
    """The fields of ``fields`` (what a controller believes, ``controller.nominal``) that tell it of its valve."""
    return {k: v for k, v in fields.items() if k in NOMINAL_VALVE_FIELDS}


def nominal_model(params: ArmParams | None = None, machine: str | Machine | None = None,
                  valve: dict | None = None) -> NominalModel:
    """The controllers' model: same MJCF and parameter file, payload left unknown, and the paper's
    hydraulics (the optional plant effects of ``params`` are not told to the controllers), but for
    ``valve``: the spool the controller is told of (fields of :data:`NOMINAL_VALVE_FIELDS`; none: the ideal
    valve), which a valve-aware law designs for (:mod:`controllers.valve_step`)."""
    machine = load_machine(machine)
    valve = dict(valve or {})
    unknown = sorted(set(valve) - set(NOMINAL_VALVE_FIELDS))
    if unknown:
        raise ValueError(f"nominal valve: unknown field(s) {unknown}; a controller may be told of "
                         f"{list(NOMINAL_VALVE_FIELDS)}")
    params = (machine.params() if params is None else params).without_plant_effects()
    return NominalModel.from_params(params.replace(**valve) if valve else params, machine)


@njit(cache=True)
def no_theta(state, out):
    """The theta writer (:attr:`Kernel.theta`) of a law without estimates."""


class Gain(NamedTuple):
    """The range a tuner searches for one controller option: ``size`` numbers (1: a scalar; 3: swing,
    boom, stick, each searched on its own) in [low, high], on a log scale when ``log``. ``low`` and
    ``high`` are one number for every entry or one per entry; an entry with low == high is held there."""

    low: float | tuple
    high: float | tuple
    log: bool = True
    size: int = 1


class Kernel(NamedTuple):
    """A controller's law as compiled code, for the compiled closed loop (:mod:`hydroarc_mj.run.loop`).

    * ``step``: a numba function ``step(*args, state, q, qd, P1, P2, ref) -> u`` (a float64 array of 3
      [V]) computing one sample of the law and advancing ``state`` in place (q, qd, P1, P2 (3,) and
      ref (4, 3) as in :class:`Measurement`; the loop reuses these arrays between samples, so copy
      what the law keeps). It must be the very function :meth:`Controller.update` calls, on the same
      objects, so that both paths give the same numbers.
    * ``theta``: a numba function ``theta(state, out)`` that writes :attr:`Controller.theta_hat` into
      out (k,) (:func:`no_theta` for a law without estimates).
    * ``args``: the law's constant arguments (a tuple of NamedTuples of arrays and floats).
    * ``state``: the law's state (a NamedTuple of arrays), the controller's own object, so that its
      ``theta_hat`` stays current.

    ``step`` and ``theta`` are ``numba.njit`` functions (``cache=True`` makes a fresh process load them
    instead of compiling); the loop compiled around them is cached too (:func:`hydroarc_mj.run.loop.compiled_loop`).
    """

    step: Any
    theta: Any
    args: tuple
    state: tuple


class Controller(abc.ABC):
    """Base class. Subclasses set ``name`` (the registry name), ``label`` (for tables and figures) and
    ``theta_names``, and implement :meth:`reset` and :meth:`update`."""

    name: str = "controller"
    label: str = ""
    #: names of the entries of :attr:`theta_hat` (empty for a non-adaptive controller)
    theta_names: tuple[str, ...] = ()
    #: the options ``hydroarc tune`` searches, each with its range (empty: not tunable)
    search_space: ClassVar[dict[str, Gain]] = {}
    #: True for a law that designs for the spool it is told of (``nominal.params.valve_bandwidth_hz`` > 0,
    #: from :func:`nominal_model`'s ``valve``); False: it takes the valve as ideal whatever it is told
    valve_aware: ClassVar[bool] = False

    @classmethod
    def search_space_for(cls, nominal: NominalModel) -> dict[str, Gain]:
        """The ranges the tuner searches on a machine (default :attr:`search_space`; a controller with
        per-joint options sizes them by ``nominal.n_joints``)."""
        return dict(cls.search_space)

    @classmethod
    def gain_sets(cls) -> dict[str, dict]:
        """The controller's named gain sets: set name -> constructor options. "paper" (the defaults) always."""
        return {"paper": {}}

    def __init__(self, nominal: NominalModel, dt: float):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"controller period dt must be > 0 s; got {dt}")
        self.nominal = nominal
        self.dt = float(dt)

    @abc.abstractmethod
    def reset(self, t: float, meas: Measurement) -> None:
        """Initialise internal states (observers, estimates) at the first sample."""

    @abc.abstractmethod
    def update(self, t: float, meas: Measurement) -> np.ndarray:
        """Valve command u (3,) [V] to hold until the next sample."""

    def kernel(self) -> Kernel | None:
        """The law as compiled code for the compiled loop (:class:`Kernel`), or None (the default: the
        loop calls :meth:`update` from Python). Called after :meth:`reset`, once per run."""
        return None

    @property
    def theta_hat(self) -> np.ndarray:
        """Current parameter estimates (same order as theta_names)."""
        return np.zeros(0)

    @property
    def theta_bounds(self) -> np.ndarray:
        """(k, 2) lower/upper bounds of the estimates (for checks and plots)."""
        return np.zeros((0, 2))


class OpenLoop(Controller):
    """Plays a valve command u(t) [V] regardless of what it reads: open-loop runs through the same loop."""

    name = "open_loop"
    label = "open loop"

    def __init__(self, command, dt: float, nominal: NominalModel | None = None):
        super().__init__(nominal, dt)
        self.command = command

    def reset(self, t, meas):
        pass

    def update(self, t, meas):
        return np.asarray(self.command(t), dtype=float)


class NoCommandState(NamedTuple):
    u: np.ndarray   # (n,) the command it holds: zeros


@njit(cache=True)
def no_command(state, q, qd, P1, P2, ref):
    """The law of :class:`NoCommand`: a fresh copy of the held zeros (the loop adds its own command)."""
    return state.u.copy()


class NoCommand(Controller):
    """Commands 0 V on every valve, as compiled code: a run whose whole command is the one added to it
    (an environment's action, :mod:`hydroarc_mj.envs`)."""

    name = "none"
    label = "no controller"

    def __init__(self, nominal: NominalModel, dt: float):
        super().__init__(nominal, dt)
        self.state = NoCommandState(np.zeros(nominal.n_joints))

    def reset(self, t, meas):
        pass

    def update(self, t, meas):
        return no_command(self.state, meas.q, meas.qd, meas.P1, meas.P2, meas.reference)

    def kernel(self) -> Kernel:
        return Kernel(no_command, no_theta, (), self.state)

