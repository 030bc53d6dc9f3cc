"""One closed-loop run from its start to its result, set up once and advanced in segments.

:func:`start` does what every run does before its first sample: the plant reset at rest at the motion's
start, the disturbance applied, the seeded noise drawn, the first measurement and the controller's
reset on it, and the log arrays. :class:`Episode` is a started run on the compiled loop
(:mod:`hydroarc_mj.run.loop`) advanced by :meth:`Episode.advance` over consecutive samples, each command
the controller's plus an added one: :func:`~hydroarc_mj.run.simulate.simulate` advances it over the whole
run in one call, an environment (:mod:`hydroarc_mj.envs`) one action at a time. Both give the same numbers:
an episode advanced in segments with nothing added is the controller's own run, bit for bit.
:func:`run_result` turns the logs into the :class:`~hydroarc_mj.run.result.RunResult` both loops return.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from hydroarc_mj.arm.model import DEFAULT_TIMESTEP
from hydroarc_mj.arm.native import timers_off
from hydroarc_mj.arm.params import JOINT_NAMES
from hydroarc_mj.control.controller import Controller, Kernel, Measurement
from hydroarc_mj.run import loop
from hydroarc_mj.run.loop import LOG_ROWS, LoopLog, LoopRun
from hydroarc_mj.run.motion import reference_eval
from hydroarc_mj.run.result import Failure, RunResult

CONTROL_DT = 1e-3            # controller period [s] (1 kHz)
PLANT_DT = DEFAULT_TIMESTEP  # plant step [s] of mjcf/arm.xml: 8 plant steps per controller sample
CAVITATION_MARGIN = 1.0      # [Pa] a chamber within this of the vapour pressure counts as cavitating


def substeps(control_dt: float, timestep: float) -> int:
    """The plant steps per controller sample, or a ValueError if the period is not a whole number of them."""
    n_sub = control_dt / timestep
    if not (control_dt > 0 and abs(n_sub - round(n_sub)) < 1e-9 and round(n_sub) >= 1):
        raise ValueError(f"control_dt ({control_dt} s) must be a positive multiple of the plant step ({timestep} s)")
    return int(round(n_sub))


class Start(NamedTuple):
    """A run set up to its first sample (:func:`start`)."""

    run: LoopRun         # the constants of the compiled loop (noise rows empty: see ``draw``)
    log: LoopLog         # the log arrays (NaN where nothing is logged yet)
    x0: np.ndarray       # the true state [q, qd, P1, P2] at sample 0
    ref0: np.ndarray     # the reference at sample 0 (4, n)
    meas0: Measurement   # what the controller read at sample 0
    noise0: np.ndarray | None   # the noise added at sample 0 (None: exact sensors)
    draw: object         # () -> the noise of the next sample (None: exact sensors), the seeded stream
    draw_rest: object    # () -> the noise rows of samples 1 .. n - 1 at once: the same numbers as n - 1 draws


def start(plant, controller: Controller, motion, duration: float | None = None, control_dt: float = CONTROL_DT,
          noise=None, seed: int = 0, disturbance=None) -> Start:
    """Reset the plant at rest at ``motion.q_start`` and the controller on its first measurement; the
    arguments are :func:`~hydroarc_mj.run.simulate.simulate`'s."""
    duration = motion.duration if duration is None else float(duration)
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be > 0 s; got {duration}")
    n_sub = substeps(control_dt, plant.timestep)
    nj = len(np.atleast_1d(motion.q_start))
    plant.reset(motion.q_start)
    plant.set_disturbance(np.zeros(nj) if disturbance is None else disturbance)
    rng = np.random.default_rng(seed)
    n = int(np.floor(duration / control_dt + 1e-9)) + 1
    log = LoopLog(np.full((n, len(LOG_ROWS), nj), np.nan), np.full(n, np.nan),
                  np.full((n, len(controller.theta_names)), np.nan))
    if noise is None:
        draw, draw_rest = (lambda: None), (lambda: np.zeros((0, 4 * nj)))
    else:
        # one draw of 4n per sample: the same stream as four draws of n in the order q, qd, P1, P2
        scale = np.repeat([noise.q, noise.qd, noise.P, noise.P], nj)
        draw = lambda: scale * rng.standard_normal(4 * nj)
        draw_rest = lambda: scale * rng.standard_normal((n - 1, 4 * nj))
    ref_args = motion.args()
    noise0 = draw()
    x0, ref0, meas0 = measure(plant, ref_args, 0.0, noise0)
    controller.reset(0.0, meas0)
    run = LoopRun(n, n_sub, control_dt, ref_args, np.zeros((0, 4 * nj)), plant.params.P_vapour + CAVITATION_MARGIN,
                  plant.params.u_max)
    return Start(run, log, x0, ref0, meas0, noise0, draw, draw_rest)


def measure(plant, ref_args: tuple, t: float, noise_row):
    """(true state x (4n,), reference (4, n), what the controller reads) at sample time t."""
    x = plant.sample()
    nj = x.shape[0] // 4
    ref = np.empty((4, nj))
    reference_eval(t, *ref_args, ref)
    y = x if noise_row is None else x + noise_row
    return x, ref, Measurement(y[0:nj], y[nj:2 * nj], y[2 * nj:3 * nj], y[3 * nj:4 * nj], ref)


class Episode:
    """A run on the compiled loop, advanced over consecutive samples (module docstring).

    ``plant`` must offer ``native()`` (a MuJoCo arm) and ``controller`` a compiled law
    (:meth:`~hydroarc_mj.control.controller.Controller.kernel`); the other arguments are
    :func:`~hydroarc_mj.run.simulate.simulate`'s; ``begun`` a run :func:`start` has set up (then the others
    but ``plant`` and ``controller`` are not read), ``kernel`` the controller's, where it was asked for
    already. ``k`` is the next sample to run. Each :meth:`advance` passes the law's function pointers to
    the loop, about 0.2 ms a call: code that advances by many short segments binds the run once instead
    (:func:`~hydroarc_mj.run.loop.bind`, as the environments do).
    """

    def __init__(self, plant, controller: Controller, motion, duration: float | None = None,
                 control_dt: float = CONTROL_DT, noise=None, seed: int = 0, disturbance=None,
                 begun: Start | None = None, kernel: Kernel | None = None):
        self.plant, self.controller = plant, controller
        s = start(plant, controller, motion, duration, control_dt, noise, seed, disturbance) if begun is None else begun
        get = getattr(plant, "native", None)
        self.native = None if get is None else get()
        if kernel is None and self.native is not None:
            kernel = controller.kernel()
        self.kernel = kernel
        if self.kernel is None:
            why = ("the plant has no native()" if self.native is None
                   else f"controller {controller.name} offers no kernel()")
            raise ValueError(f"compiled loop asked for, but {why}")
        noise_rows = s.run.noise
        if s.noise0 is not None:
            noise_rows = np.empty((s.run.n, s.noise0.shape[0]))
            noise_rows[0] = s.noise0
            noise_rows[1:] = s.draw_rest()
        self.run = s.run._replace(noise=noise_rows)
        self.log = s.log
        self.n, self.n_joints = self.run.n, s.log.block.shape[2]
        self.k = 0
        self.cavitation_samples = 0
        self.failure: Failure | None = None
        self.wall_time = 0.0
        self._zero = np.zeros(self.n_joints)
        self._check_theta_writer()
        self._loop = loop.compiled_loop(self.kernel, self.native, self.run, self.log)

    def _check_theta_writer(self) -> None:
        k_theta = self.log.theta.shape[1]
        if k_theta:
            # the theta writer must write what theta_hat reports: checked once, before the loop trusts it
            row = np.full(k_theta, np.nan)
            self.kernel.theta(self.kernel.state, row)
            if not np.array_equal(row, np.asarray(self.controller.theta_hat, float), equal_nan=True):
                raise ValueError(f"controller {self.controller.name}: its kernel's theta writer does not write "
                                 "theta_hat")

    @property
    def done(self) -> bool:
        """The last sample has run, or the run stopped early."""
        return self.failure is not None or self.k >= self.n

    def advance(self, k1: int, du: np.ndarray | None = None) -> int:
        """Run samples k .. k1 - 1 (at most to the last), each command the law's plus ``du`` (n,) [V];
        returns the loop's status (:data:`~hydroarc_mj.run.loop.OK`, ``INVALID_COMMAND``, ``DIVERGED``).
        After it, ``k`` is the number of samples logged: k1 (at most the run's length), and the plant is at
        sample k's time; or, for a run that stopped, the samples before the invalid command or up to the
        one after which the plant diverged."""
        if self.done:
            raise RuntimeError("the episode has ended: start a new one")
        kern, du = self.kernel, self._zero if du is None else du
        t0 = time.perf_counter()
        with timers_off():
            status, k, cav, u = self._loop(kern.step, kern.theta, self.native, self.run, kern.args, kern.state,
                                           self.log, self.k, k1, du)
        self.wall_time += time.perf_counter() - t0
        self.settle(status, k, cav, u, k1)
        return status

    def settle(self, status: int, k: int, cav: int, u, k1: int) -> None:
        """Take in what the loop returned for a segment that was to end at k1 (:meth:`advance`; a batch of
        episodes advanced in one call settles each)."""
        self.cavitation_samples += cav
        self.k = loop.samples_logged(status, k, k1, self.n)
        if status == loop.INVALID_COMMAND:
            self.failure = invalid_command(self.controller, u, k * self.run.control_dt, self.log.block, k)
        elif status == loop.DIVERGED:
            self.failure = Failure.from_exception(self.plant.divergence(), with_traceback=False)

    def result(self, case_name: str = "custom", gain_set: str | None = None, gains: dict | None = None) -> RunResult:
        """What has run so far as a RunResult (the whole run once :attr:`done`)."""
        return run_result(self.plant, self.controller, self.log, self.k, self.failure, self.cavitation_samples,
                          self.wall_time, case_name, gain_set, gains)


def invalid_command(controller, u, t: float, block: np.ndarray, k: int) -> Failure:
    """The record of a law that returned a non-finite command, or not one per joint, at sample k (the
    state is the last one logged, sample k - 1)."""
    state = None
    if k > 0:
        state = {name: block[k - 1, LOG_ROWS.index(name)].tolist() for name in ("q", "qd", "P1", "P2")}
    return Failure("invalid_command", "InvalidCommand",
                   f"controller {controller.name} returned an invalid command {u!r} at t = {t:.4f} s", t, state)


def run_result(plant, controller: Controller, log: LoopLog, m: int, failure: Failure | None, cav: int, wall: float,
               case_name: str, gain_set: str | None, gains: dict | None) -> RunResult:
    """The RunResult of the first m logged samples."""
    rows = {name: np.ascontiguousarray(log.block[:m, i]) for i, name in enumerate(LOG_ROWS)}
    return RunResult(case=case_name, controller=controller.name, t=log.t[:m], q=rows["q"],
                     q_des=rows["q_des"], qd=rows["qd"], qd_des=rows["qd_des"], u=rows["u"],
                     P1=rows["P1"], P2=rows["P2"], F=rows["F"], q_meas=rows["q_meas"], theta_hat=log.theta[:m],
                     theta_names=tuple(controller.theta_names), theta_bounds=_theta_bounds(controller),
                     qd_meas=rows["qd_meas"], P1_meas=rows["P1_meas"], P2_meas=rows["P2_meas"],
                     payload=plant.payload, wall_time=wall, diverged=None if failure is None else failure.message,
                     failure=failure, cavitation_samples=cav,
                     V_cav=rows["V_cav"], spool=rows["spool"], u_max=plant.params.u_max,
                     theta_true={n: plant.payload for n in controller.theta_names if n == "m_L"},
                     gain_set=gain_set, gains=dict(gains or {}), payload_excitation=_excitation(controller, m),
                     joints=tuple(getattr(plant, "joint_names", ())) or JOINT_NAMES[:log.block.shape[2]],
                     machine=plant.machine.label() if hasattr(plant, "machine") else "arm")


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
