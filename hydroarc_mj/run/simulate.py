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

from hydroarc_mj.arm.model import DEFAULT_TIMESTEP
from hydroarc_mj.arm.native import timers_off
from hydroarc_mj.arm.params import JOINT_NAMES, ArmParams
from hydroarc_mj.arm.plant import SimulationDiverged
from hydroarc_mj.control.controller import Controller, Kernel, Measurement
from hydroarc_mj.run import loop
from hydroarc_mj.run.loop import LOG_ROWS, SPOOL_ROW, U_ROW, V_CAV_ROW, LoopLog, LoopRun, record
from hydroarc_mj.run.motion import reference_eval
from hydroarc_mj.run.result import Failure, RunResult

CONTROL_DT = 1e-3            # controller period [s] (1 kHz)
PLANT_DT = DEFAULT_TIMESTEP  # plant step [s] of mjcf/arm.xml: 8 plant steps per controller sample
CAVITATION_MARGIN = 1.0      # [Pa] a chamber within this of the vapour pressure counts as cavitating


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


def substeps(control_dt: float, timestep: float) -> int:
    n_sub = control_dt / timestep
    if not (control_dt > 0 and abs(n_sub - round(n_sub)) < 1e-9 and round(n_sub) >= 1):
        raise ValueError(f"control_dt ({control_dt} s) must be a positive multiple of the plant step ({timestep} s)")
    return int(round(n_sub))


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
    duration = motion.duration if duration is None else float(duration)
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be > 0 s; got {duration}")
    n_sub = substeps(control_dt, plant.timestep)
    nj = len(np.atleast_1d(motion.q_start))
    plant.reset(motion.q_start)
    plant.set_disturbance(np.zeros(nj) if disturbance is None else disturbance)
    rng = np.random.default_rng(seed)
    n = int(np.floor(duration / control_dt + 1e-9)) + 1
    # one block for the per-sample logs (rows LOG_ROWS), filled by one compiled call per sample
    block = np.full((n, len(LOG_ROWS), nj), np.nan)
    t_log = np.full(n, np.nan)
    k_theta = len(controller.theta_names)
    theta_log = np.full((n, k_theta), np.nan)
    ref_args = motion.args()
    if noise is not None:
        # one draw of 4n per sample: the same stream as four draws of n in the order q, qd, P1, P2
        noise_scale = np.repeat([noise.q, noise.qd, noise.P, noise.P], nj)
    draw = (lambda: None) if noise is None else (lambda: noise_scale * rng.standard_normal(4 * nj))
    pmin = plant.params.P_vapour + CAVITATION_MARGIN
    u_max = plant.params.u_max
    cav = 0
    failure = None
    t_start = time.perf_counter()
    # sample 0: the controller starts from the first measurement
    noise0 = draw()
    x, ref, meas = _measure(plant, ref_args, 0.0, noise0)
    controller.reset(0.0, meas)
    native = None if compiled is False else _native(plant)
    kernel = None if native is None else controller.kernel()
    if compiled and kernel is None:
        why = "the plant has no native()" if native is None else f"controller {controller.name} offers no kernel()"
        raise ValueError(f"compiled loop asked for, but {why}")
    if kernel is not None:
        # the noise of every sample drawn at once: the same numbers as one draw of 4n per sample
        noise_rows = np.zeros((0, 4 * nj))
        if noise is not None:
            noise_rows = np.empty((n, 4 * nj))
            noise_rows[0] = noise0
            noise_rows[1:] = noise_scale * rng.standard_normal((n - 1, 4 * nj))
        status, k, cav, u = _run_kernel(kernel, controller, native, LoopRun(n, n_sub, control_dt, ref_args,
                                        noise_rows, pmin, u_max), LoopLog(block, t_log, theta_log))
        if status == loop.INVALID_COMMAND:
            failure = _invalid_command(controller, u, k * control_dt, block, k)
        elif status == loop.DIVERGED:
            failure = Failure.from_exception(plant.divergence(), with_traceback=False)
    else:
        k = 0
        for k in range(n):
            t = k * control_dt
            if k:
                x, ref, meas = _measure(plant, ref_args, t, draw())
            u = np.asarray(controller.update(t, meas), dtype=float)
            flag = -1 if u.shape != (nj,) else record(k, t, x, plant.cylinder_force, meas.q, u, ref, block, t_log,
                                                    pmin, u_max)
            if flag >= 0:
                block[k, V_CAV_ROW] = plant.cavitation_volume
                spool = plant.spool
                if spool is not None:
                    block[k, SPOOL_ROW] = spool
            if flag < 0:
                failure = _invalid_command(controller, u, t, block, k)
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
    wall = time.perf_counter() - t_start
    log = {name: np.ascontiguousarray(block[:m, i]) for i, name in enumerate(LOG_ROWS)}
    return RunResult(case=case_name, controller=controller.name, t=t_log[:m], q=log["q"],
                     q_des=log["q_des"], qd=log["qd"], qd_des=log["qd_des"], u=log["u"],
                     P1=log["P1"], P2=log["P2"], F=log["F"], q_meas=log["q_meas"], theta_hat=theta_log[:m],
                     theta_names=tuple(controller.theta_names), theta_bounds=_theta_bounds(controller),
                     payload=plant.payload, wall_time=wall, diverged=None if failure is None else failure.message,
                     failure=failure, cavitation_samples=cav,
                     V_cav=log["V_cav"], spool=log["spool"], u_max=u_max,
                     theta_true={n: plant.payload for n in controller.theta_names if n == "m_L"},
                     gain_set=gain_set, gains=dict(gains or {}), payload_excitation=_excitation(controller, m),
                     joints=tuple(getattr(plant, "joint_names", ())) or JOINT_NAMES[:nj],
                     machine=plant.machine.label() if hasattr(plant, "machine") else "arm")


def _invalid_command(controller, u, t: float, block: np.ndarray, k: int) -> Failure:
    """The record of a law that returned a non-finite command, or not one per joint, at sample k (the
    state is the last one logged, sample k - 1)."""
    state = None
    if k > 0:
        state = {name: block[k - 1, LOG_ROWS.index(name)].tolist() for name in ("q", "qd", "P1", "P2")}
    return Failure("invalid_command", "InvalidCommand",
                   f"controller {controller.name} returned an invalid command {u!r} at t = {t:.4f} s", t, state)


def _excitation(controller, samples: int) -> float | None:
    """The controller's payload excitation at the end (a property of controllers with a payload
    estimator), None where it has none or nothing ran."""
    excitation = getattr(controller, "payload_excitation", None) if samples else None
    return None if excitation is None else float(excitation)


def _theta_bounds(controller) -> np.ndarray:
    """(k, 2) bounds of the controller's k estimates; NaN rows where it gives none (the base class gives none)."""
    k = len(controller.theta_names)
    bounds = np.asarray(controller.theta_bounds, dtype=float)
    return bounds.copy() if bounds.shape == (k, 2) else np.full((k, 2), np.nan)


def _measure(plant: Plant, ref_args: tuple, t: float, noise_row):
    """(true state x (4n,), reference (4, n), what the controller reads) at sample time t."""
    x = plant.sample()
    nj = x.shape[0] // 4
    ref = np.empty((4, nj))
    reference_eval(t, *ref_args, ref)
    y = x if noise_row is None else x + noise_row
    return x, ref, Measurement(y[0:nj], y[nj:2 * nj], y[2 * nj:3 * nj], y[3 * nj:4 * nj], ref)


def _native(plant: Plant):
    """The plant as the compiled loop sees it (:class:`~hydroarc_mj.run.loop.NativePlant`), or None."""
    get = getattr(plant, "native", None)
    return None if get is None else get()


def _run_kernel(kernel: Kernel, controller: Controller, native, run: LoopRun, log: LoopLog):
    """The compiled loop for this controller's law."""
    k_theta = log.theta.shape[1]
    if k_theta:
        # the theta writer must write what theta_hat reports: checked once, before the loop trusts it
        row = np.full(k_theta, np.nan)
        kernel.theta(kernel.state, row)
        if not np.array_equal(row, np.asarray(controller.theta_hat, float), equal_nan=True):
            raise ValueError(f"controller {controller.name}: its kernel's theta writer does not write theta_hat")
    compiled = loop.compiled_loop(kernel, native, run, log)
    with timers_off():
        return compiled(kernel.step, kernel.theta, native, run, kernel.args, kernel.state, log)
