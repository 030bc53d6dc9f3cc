"""The closed loop: a digital controller at a fixed rate, zero-order hold over several plant steps.

:func:`simulate` is the one loop that steps a plant under a controller: the study, single runs, the
benchmarks, the regression references, open-loop command runs (:class:`~hydroarc_mj.control.controller.OpenLoop`)
and the scipy cross-check all go through it. The plant is anything with the small interface of
:class:`Plant`: the MuJoCo arm (:class:`~hydroarc_mj.arm.plant.HydraulicArm`) or the scipy reference arm
(:class:`~hydroarc_mj.verify.scipy_peer.ScipyPlant`).

Each sample the loop reads the plant (joint angles and velocities from the MuJoCo sensors, chamber
pressures from the actuator activations), adds the seeded measurement noise to what the controller
reads only, evaluates the reference once, hands both to the controller as a
:class:`~hydroarc_mj.control.controller.Measurement`, and holds the command it returns. Everything is logged
at the controller rate into arrays (time, joint) and returned as a :class:`RunResult`.
"""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np

from hydroarc_mj.arm.params import ArmParams
from hydroarc_mj.arm.plant import SimulationDiverged
from hydroarc_mj.control.controller import Controller
from hydroarc_mj.run.episode import (  # noqa: F401  (CONTROL_DT, PLANT_DT, substeps: the loop's constants, read here)
    CONTROL_DT,
    PLANT_DT,
    Episode,
    invalid_command,
    measure,
    run_result,
    start,
    substeps,
)
from hydroarc_mj.run.loop import SPOOL_ROW, U_ROW, V_CAV_ROW, record
from hydroarc_mj.run.result import Failure, RunResult


class Plant(Protocol):
    """What :func:`simulate` needs of a plant."""

    params: ArmParams
    payload: float
    timestep: float   # [s] the plant step; the controller period must be a whole number of them

    def reset(self, q) -> None:
        """At rest at joint angles q, with chamber pressures that hold it there."""

    def set_disturbance(self, torque) -> None:
        """A constant external joint torque [N m] from now on."""

    def sample(self) -> np.ndarray:
        """A fresh (4n,) array of the true [q, qd, P1, P2] now (n joints)."""

    @property
    def cylinder_force(self) -> np.ndarray:
        """The rod forces [N] applied over the last plant step."""

    @property
    def cavitation_volume(self) -> np.ndarray:
        """The volume the cavitation floor has discarded since the reset, per cylinder [m^3]."""

    @property
    def spool(self) -> np.ndarray | None:
        """The spool positions [V], or None for an ideal valve."""

    def step(self, u: np.ndarray, n: int) -> None:
        """Hold valve command u [V] for n plant steps; SimulationDiverged if the state turns non-finite."""


def simulate(plant: Plant, controller: Controller, motion, duration: float | None = None,
             control_dt: float = CONTROL_DT, noise=None, seed: int = 0, case_name: str = "custom",
             disturbance=None, compiled: bool | None = None, gain_set: str | None = None,
             gains: dict | None = None) -> RunResult:
    """Run ``controller`` on ``plant`` along ``motion`` (the plant is reset at rest at its start pose).

    ``motion`` is a :class:`~hydroarc_mj.run.motion.ReferenceMotion` (or anything with ``q_start``,
    ``duration`` and ``args()`` for :func:`~hydroarc_mj.run.motion.reference_eval`, such as
    :class:`~hydroarc_mj.run.motion.Hold`). ``noise`` (a :class:`~hydroarc_mj.run.scenario.SensorNoise`,
    or anything with its fields q, qd, P) is added to what the controller reads, never to the plant.
    ``case_name``, ``gain_set`` and ``gains`` label the result (the run's name, the controller's gain
    set and the options it was built with).

    The run is one compiled call (:mod:`hydroarc_mj.run.loop`) when the plant is a MuJoCo arm (it has
    ``native()``) and the controller offers a compiled law (:meth:`Controller.kernel`); otherwise the
    loop below calls the controller from Python each sample. Both give the same numbers bit for bit.
    ``compiled``: None picks the compiled loop where it can; False always runs the Python loop; True
    requires the compiled one (a ValueError if the plant or the controller cannot).
    """
    s = start(plant, controller, motion, duration, control_dt, noise, seed, disturbance)
    native = compiled is not False and hasattr(plant, "native")
    kernel = controller.kernel() if native else None
    if compiled and kernel is None:
        why = "the plant has no native()" if not native else f"controller {controller.name} offers no kernel()"
        raise ValueError(f"compiled loop asked for, but {why}")
    if kernel is not None:
        ep = Episode(plant, controller, motion, control_dt=control_dt, begun=s, kernel=kernel)
        ep.advance(ep.n)
        return ep.result(case_name, gain_set, gains)
    n, n_sub, u_max, pmin = s.run.n, s.run.n_sub, s.run.u_max, s.run.pmin
    block, t_log, theta_log = s.log
    x, ref, meas = s.x0, s.ref0, s.meas0
    k_theta = theta_log.shape[1]
    nj = block.shape[2]
    cav = 0
    failure = None
    t_start = time.perf_counter()
    k = 0
    for k in range(n):
        t = k * control_dt
        if k:
            x, ref, meas = measure(plant, s.run.ref_args, t, s.draw())
        u = np.asarray(controller.update(t, meas), dtype=float)
        flag = -1 if u.shape != (nj,) else record(k, t, x, plant.cylinder_force, meas.q, meas.qd, meas.P1, meas.P2,
                                                u, ref, block, t_log, pmin, u_max)
        if flag >= 0:
            block[k, V_CAV_ROW] = plant.cavitation_volume
            spool = plant.spool
            if spool is not None:
                block[k, SPOOL_ROW] = spool
        if flag < 0:
            failure = invalid_command(controller, u, t, block, k)
            break
        cav += flag
        if k_theta:
            theta_log[k] = controller.theta_hat
        if k == n - 1:
            break
        try:
            plant.step(block[k, U_ROW], n_sub)
        except SimulationDiverged as exc:
            failure = Failure.from_exception(exc, with_traceback=False)
            break
    m = k + 1 if failure is None or np.isfinite(t_log[k]) else k
    return run_result(plant, controller, s.log, m, failure, cav, time.perf_counter() - t_start, case_name,
                      gain_set, gains)

