"""The closed loop: a digital controller at a fixed rate, zero-order hold over several plant steps.

:func:`simulate` is the one loop that steps a plant under a controller: the study, single runs, the
benchmarks, the regression references, open-loop command runs (:class:`~hydroarc_mj.controller.OpenLoop`)
and the scipy cross-check all go through it. The plant is anything with the small interface of
:class:`Plant`: the MuJoCo arm (:class:`~hydroarc_mj.plant.HydraulicArm`) or the scipy reference arm
(:class:`~hydroarc_mj.reference_ode.ReferencePlant`).

Each sample the loop reads the plant (joint angles and velocities from the MuJoCo sensors, chamber
pressures from the actuator activations), adds the seeded measurement noise to what the controller
reads only, evaluates the reference once, hands both to the controller as a
:class:`~hydroarc_mj.controller.Measurement`, and holds the command it returns. Everything is logged
at the controller rate into arrays (time, joint) and returned as a :class:`RunResult`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Protocol

import numpy as np

from . import callbacks, loop, registry
from .controller import Controller, Kernel, Measurement, NominalModel
from .loop import LOG_ROWS, SPOOL_ROW, U_ROW, V_CAV_ROW, LoopLog, LoopRun, record
from .model import DEFAULT_TIMESTEP
from .native import timers_off
from .params import JOINT_NAMES, ArmParams, default_params
from .plant import HydraulicArm, SimulationDiverged
from .trajectory import ReferenceMotion, reference_eval

CONTROL_DT = 1e-3            # controller period [s] (1 kHz)
PLANT_DT = DEFAULT_TIMESTEP  # plant step [s] of mjcf/arm.xml: 8 plant steps per controller sample
SETTLE_TIME = 0.5            # [s] the "after settling" metrics leave out the first SETTLE_TIME
ERROR_KEY = f"max_abs_e_after_{SETTLE_TIME:g}s"   # the tracking-error metric the findings use
TV_KEY = "u_total_variation_per_s"
SATURATION_KEY = "saturation_share"   # per joint: the fraction of samples with the valve command at +-u_max
PAYLOAD_KEY = "payload_estimate"      # the controller's final m_L estimate [kg] (None if it has none)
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
        """A fresh (12,) array of the true [q, qd, P1, P2] now."""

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


@dataclasses.dataclass
class RunResult:
    """One closed-loop run, arrays sampled at the controller rate (N samples, 3 joints)."""

    case: str
    controller: str
    t: np.ndarray
    q: np.ndarray
    q_des: np.ndarray
    qd: np.ndarray
    qd_des: np.ndarray
    u: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    F: np.ndarray           # rod forces [N] applied over the last plant step before each sample
    q_meas: np.ndarray
    theta_hat: np.ndarray
    theta_names: tuple
    payload: float
    wall_time: float = 0.0
    diverged: str | None = None
    cavitation_samples: int = 0
    theta_true: dict = dataclasses.field(default_factory=dict)
    u_max: float | None = None   # [V] the valve saturation of the run's plant (None: not known, no saturation share)
    #: (k, 2) lower/upper bounds of the estimates (the controller's theta_bounds; NaN where it gives none)
    theta_bounds: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    #: volume the cavitation floor has discarded since the start, per cylinder [m^3] (N, 3)
    V_cav: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    #: spool positions [V] (N, 3); NaN for an ideal valve (no spool)
    spool: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    error: str | None = None  # the run raised (:func:`run_batch`): no samples, the error's type and message
    gain_set: str | None = None   # the controller's gain set ("paper", "tuned"; None: options given directly)
    gains: dict = dataclasses.field(default_factory=dict)   # the options the controller was built with
    #: the controller's payload excitation at the end [N m/kg] (controllers.payload_estimator.excitation;
    #: None where the controller has no payload estimator)
    payload_excitation: float | None = None

    @classmethod
    def failed(cls, case: str, controller: str, error: str) -> RunResult:
        """A run that raised before it produced anything: empty arrays and the error."""
        e3 = np.zeros((0, 3))
        return cls(case=case, controller=controller, t=np.zeros(0), q=e3, q_des=e3, qd=e3, qd_des=e3, u=e3, P1=e3,
                   P2=e3, F=e3, q_meas=e3, theta_hat=np.zeros((0, 0)), theta_names=(), payload=float("nan"),
                   diverged=f"run failed: {error}", error=error)

    @property
    def e(self) -> np.ndarray:
        return self.q - self.q_des

    def metrics(self) -> dict:
        e = self.e
        late = self.t >= SETTLE_TIME
        nan3 = np.full(3, np.nan)
        out = {
            "case": self.case,
            "controller": self.controller,
            "joints": list(JOINT_NAMES),
            "max_abs_e": (np.max(np.abs(e), axis=0) if e.size else nan3).tolist(),
            "rms_e": (np.sqrt(np.mean(e ** 2, axis=0)) if e.size else nan3).tolist(),
            ERROR_KEY: (np.max(np.abs(e[late]), axis=0) if late.any() else np.full(3, np.nan)).tolist(),
            "duration": float(self.t[-1]) if self.t.size else 0.0,
            "samples": int(self.t.size),
            "wall_time_s": self.wall_time,
            "diverged": self.diverged,
            "gain_set": self.gain_set,
            "payload_excitation": self.payload_excitation,
            "cavitation_samples": self.cavitation_samples,
            # volume the cavitation floor discarded over the run, per cylinder [m^3]
            "cavitation_volume": (self.V_cav[-1] if len(self.V_cav) else np.zeros(3)).tolist(),
            TV_KEY: (np.sum(np.abs(np.diff(self.u, axis=0)), axis=0)
                     / max(self.t[-1] - self.t[0], 1e-12)).tolist() if self.t.size > 1 else [0.0] * 3,
        }
        out[SATURATION_KEY] = saturation_share(self.u, self.u_max)
        if self.theta_names and self.theta_hat.shape[0]:
            out["theta_final"] = dict(zip(self.theta_names, self.theta_hat[-1].tolist()))
        out[PAYLOAD_KEY] = out["theta_final"]["m_L"] if "m_L" in self.theta_names and self.t.size else None
        if self.error is not None:
            out["error"] = self.error
            out["failed"] = True
        return out

    def arrays(self) -> dict:
        return dict(t=self.t, q=self.q, q_des=self.q_des, qd=self.qd, qd_des=self.qd_des, u=self.u,
                    P1=self.P1, P2=self.P2, F=self.F, q_meas=self.q_meas, theta_hat=self.theta_hat,
                    theta_names=np.array(self.theta_names, dtype=str), theta_bounds=self.theta_bounds,
                    V_cav=self.V_cav, spool=self.spool)

    def save(self, out_dir, stem: str | None = None) -> tuple[Path, Path]:
        """Write ``<stem>.npz`` and ``.json`` into out_dir (default stem: ``<case>-<controller>``)."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        stem = f"{self.case}-{self.controller}" if stem is None else stem
        npz, js = out_dir / f"{stem}.npz", out_dir / f"{stem}.json"
        np.savez_compressed(npz, **self.arrays())
        js.write_text(json.dumps(self.metrics(), indent=2))
        return npz, js


def saturation_share(u: np.ndarray, u_max: float | None) -> list | None:
    """Per joint, the fraction of samples whose logged command is at the saturation +-u_max (the loop logs
    the command saturated, so a saturated sample equals +-u_max exactly); None if u_max is not known."""
    if u_max is None:
        return None
    if not len(u):
        return [0.0] * 3
    return np.mean(np.abs(u) >= u_max, axis=0).tolist()


def nominal_model(params: ArmParams | None = None) -> NominalModel:
    """The controllers' model: same MJCF and parameter file, payload left unknown, and the paper's
    hydraulics (the optional plant effects of ``params`` are not told to the controllers)."""
    return NominalModel.from_params((default_params() if params is None else params).without_plant_effects())


def _substeps(control_dt: float, timestep: float) -> int:
    n_sub = control_dt / timestep
    if not (control_dt > 0 and abs(n_sub - round(n_sub)) < 1e-9 and round(n_sub) >= 1):
        raise ValueError(f"control_dt ({control_dt} s) must be a positive multiple of the plant step ({timestep} s)")
    return int(round(n_sub))


def simulate(plant: Plant, controller: Controller, reference, duration: float | None = None,
             control_dt: float = CONTROL_DT, noise=None, seed: int = 0, case_name: str = "custom",
             disturbance=(0.0, 0.0, 0.0), compiled: bool | None = None) -> RunResult:
    """Run ``controller`` on ``plant`` along ``reference`` (the plant is reset at rest at its start pose).

    ``reference`` is a :class:`~hydroarc_mj.trajectory.ReferenceMotion` (or anything with ``q_start``,
    ``duration`` and ``args()`` for :func:`~hydroarc_mj.trajectory.reference_eval`, such as
    :class:`~hydroarc_mj.trajectory.Hold`). ``noise`` (a :class:`~hydroarc_mj.cases.NoiseModel`) is added to
    what the controller reads, never to the plant.

    The run is one compiled call (:mod:`hydroarc_mj.loop`) when the plant is a MuJoCo arm (it has
    ``native()``) and the controller offers a compiled law (:meth:`Controller.kernel`); otherwise the
    loop below calls the controller from Python each sample. Both give the same numbers bit for bit.
    ``compiled``: None picks the compiled loop where it can; False always runs the Python loop; True
    requires the compiled one (a ValueError if the plant or the controller cannot).
    """
    duration = reference.duration if duration is None else float(duration)
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be > 0 s; got {duration}")
    n_sub = _substeps(control_dt, plant.timestep)
    plant.reset(reference.q_start)
    plant.set_disturbance(disturbance)
    rng = np.random.default_rng(seed)
    n = int(np.floor(duration / control_dt + 1e-9)) + 1
    # one block for the per-sample logs (rows LOG_ROWS), filled by one compiled call per sample
    block = np.full((n, len(LOG_ROWS), 3), np.nan)
    t_log = np.full(n, np.nan)
    k_theta = len(controller.theta_names)
    theta_log = np.full((n, k_theta), np.nan)
    ref_args = reference.args()
    if noise is not None:
        # one draw of 12 per sample: the same stream as four draws of 3 in the order q, qd, P1, P2
        noise_scale = np.repeat([noise.q, noise.qd, noise.P, noise.P], 3)
    draw = (lambda: None) if noise is None else (lambda: noise_scale * rng.standard_normal(12))
    pmin = plant.params.P_vapour + CAVITATION_MARGIN
    u_max = plant.params.u_max
    cav = 0
    diverged = None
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
        # the noise of every sample drawn at once: the same numbers as one draw of 12 per sample
        noise_rows = np.zeros((0, 12))
        if noise is not None:
            noise_rows = np.empty((n, 12))
            noise_rows[0] = noise0
            noise_rows[1:] = noise_scale * rng.standard_normal((n - 1, 12))
        status, k, cav, u = _run_kernel(kernel, controller, native, LoopRun(n, n_sub, control_dt, ref_args,
                                        noise_rows, pmin, u_max), LoopLog(block, t_log, theta_log))
        if status == loop.INVALID_COMMAND:
            diverged = (f"controller {controller.name} returned an invalid command {u!r} at "
                        f"t = {k * control_dt:.4f} s")
        elif status == loop.DIVERGED:
            diverged = str(plant.divergence())
    else:
        k = 0
        for k in range(n):
            t = k * control_dt
            if k:
                x, ref, meas = _measure(plant, ref_args, t, draw())
            u = np.asarray(controller.update(t, meas), dtype=float)
            flag = -1 if u.shape != (3,) else record(k, t, x, plant.cylinder_force, meas.q, u, ref, block, t_log,
                                                    pmin, u_max)
            if flag >= 0:
                block[k, V_CAV_ROW] = plant.cavitation_volume
                spool = plant.spool
                if spool is not None:
                    block[k, SPOOL_ROW] = spool
            if flag < 0:
                diverged = f"controller {controller.name} returned an invalid command {u!r} at t = {t:.4f} s"
                break
            cav += flag
            if k_theta:
                theta_log[k] = controller.theta_hat
            if k == n - 1:
                break
            try:
                plant.step(block[k, U_ROW], n_sub)
            except SimulationDiverged as exc:
                diverged = str(exc)
                break
    m = k + 1 if diverged is None or np.isfinite(t_log[k]) else k
    wall = time.perf_counter() - t_start
    log = {name: np.ascontiguousarray(block[:m, i]) for i, name in enumerate(LOG_ROWS)}
    return RunResult(case=case_name, controller=controller.name, t=t_log[:m], q=log["q"],
                     q_des=log["q_des"], qd=log["qd"], qd_des=log["qd_des"], u=log["u"],
                     P1=log["P1"], P2=log["P2"], F=log["F"], q_meas=log["q_meas"], theta_hat=theta_log[:m],
                     theta_names=tuple(controller.theta_names), theta_bounds=_theta_bounds(controller),
                     payload=plant.payload, wall_time=wall, diverged=diverged, cavitation_samples=cav,
                     V_cav=log["V_cav"], spool=log["spool"])


def _theta_bounds(controller) -> np.ndarray:
    """(k, 2) bounds of the controller's k estimates; NaN rows where it gives none (the base class gives none)."""
    k = len(controller.theta_names)
    bounds = np.asarray(controller.theta_bounds, dtype=float)
    return bounds.copy() if bounds.shape == (k, 2) else np.full((k, 2), np.nan)


def _measure(plant: Plant, ref_args: tuple, t: float, noise_row):
    """(true state x (12,), reference (4, 3), what the controller reads) at sample time t."""
    ref = np.empty((4, 3))
    reference_eval(t, *ref_args, ref)
    x = plant.sample()
    y = x if noise_row is None else x + noise_row
    return x, ref, Measurement(y[0:3], y[3:6], y[6:9], y[9:12], ref)


def _native(plant: Plant):
    """The plant as the compiled loop sees it (:class:`~hydroarc_mj.loop.NativePlant`), or None."""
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


def run_case(case, controller: str, duration: float | None = None, control_dt: float | None = None,
             plant_dt: float | None = None, seed: int | None = None, params: ArmParams | None = None,
             reference=None, controller_options: dict | None = None,
             nominal_params: ArmParams | None = None, compiled: bool | None = None,
             gains: str | None = None) -> RunResult:
    """One run of a paper case (``scenarios/paper/<case>.toml``) or of any
    :class:`~hydroarc_mj.scenario.Scenario`, with a controller: ``run_case("no_load", "observer")``.

    The arguments given replace the scenario's own settings: ``params`` is the whole true arm (an
    ArmParams), ``nominal_params`` what the controller believes (default: the true arm; the payload is
    always left unknown to it), ``reference`` a ReferenceMotion, ``gains`` the gain set ("tuned", the
    default where the controller has one, or "paper"), ``controller_options`` single options over it.
    It runs through :func:`~hydroarc_mj.scenario.run_scenario`, the one path of every scenario;
    ``compiled`` as for :func:`simulate` (default: the compiled loop where the controller offers one).
    """
    from .cases import get_case
    from .scenario import Scenario, params_changes, run_scenario

    scenario = get_case(case) if isinstance(case, str) else case
    if not isinstance(scenario, Scenario):
        raise ValueError(f"case must be a paper case name or a Scenario; got {type(case).__name__}")
    changes: dict = {"controller.name": controller}
    if duration is not None:
        changes["duration"] = duration
    if control_dt is not None:
        changes["controller.rate"] = 1.0 / control_dt
    if plant_dt is not None:
        changes["plant.timestep"] = plant_dt
    if seed is not None:
        changes["seed"] = seed
    true = scenario.plant_params() if params is None else params
    if params is not None:
        changes["plant.params"] = params_changes(params, default_params())
    if nominal_params is not None:
        changes["controller.nominal"] = params_changes(nominal_params, true)
    if reference is not None:
        if not dataclasses.is_dataclass(reference) or not hasattr(reference, "q_goal"):
            raise ValueError(f"reference must be a ReferenceMotion; got {type(reference).__name__}")
        changes["motion"] = dataclasses.asdict(reference)
    if controller_options:
        changes["controller.gains"] = dict(controller_options)
    if gains is not None:
        changes["controller.gain_set"] = gains
    return run_scenario(scenario.override(changes), compiled=compiled)


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run for :func:`run_batch`: the arguments of :func:`run_case` (``case`` a paper case name or a
    :class:`~hydroarc_mj.scenario.Scenario`)."""

    case: object
    controller: str
    duration: float | None = None
    seed: int | None = None
    params: ArmParams | None = None
    reference: ReferenceMotion | None = None
    controller_options: dict | None = None
    nominal_params: ArmParams | None = None
    control_dt: float | None = None
    plant_dt: float | None = None
    gains: str | None = None

    def run(self) -> RunResult:
        """This run (run_case), or, if it raises, a :meth:`RunResult.failed` carrying the error."""
        kwargs = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        try:
            return run_case(**kwargs)
        except Exception as exc:  # one broken run must not take the batch down
            case = self.case if isinstance(self.case, str) else self.case.name
            return RunResult.failed(case, self.controller, f"{type(exc).__name__}: {exc}")


def available_cores() -> int:
    """The cores this process may run on (its affinity mask, else os.cpu_count())."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def run_batch(specs, threads: int | None = None) -> list[RunResult]:
    """Independent runs in this process on ``threads`` threads (default: :func:`available_cores`).

    ``specs``: :class:`RunSpec` objects (or dicts of :func:`run_case`'s arguments). Returns one
    :class:`RunResult` per spec, in the order given: a run that diverges is a result with ``diverged``
    set (and what it logged), a run that raises is :meth:`RunResult.failed` with ``error`` set; the batch
    itself does not raise for either.

    Each run builds its own MjModel/MjData and controller; the compiled loop (:mod:`hydroarc_mj.loop`)
    runs without the GIL, so runs of controllers with a compiled law proceed in parallel, while model
    building and Python controllers take turns on the GIL. Results are bit-identical to the same runs
    one after another: the hydraulic callbacks are process-global but keep no state (they read
    everything from the model they are called with), and nothing else is shared between runs.
    """
    specs = [s if isinstance(s, RunSpec) else RunSpec(**s) for s in specs]
    threads = available_cores() if threads is None else int(threads)
    if threads < 1:
        raise ValueError(f"threads must be >= 1; got {threads}")
    if threads == 1 or len(specs) <= 1:
        return [s.run() for s in specs]
    from concurrent.futures import ThreadPoolExecutor

    callbacks.install()  # once here rather than racing in the first runs
    with ThreadPoolExecutor(max_workers=min(threads, len(specs))) as pool:
        return list(pool.map(RunSpec.run, specs))


def _warm_up_one(name: str) -> None:
    run_case("no_load", name, duration=3 * CONTROL_DT)


_PLANT = "<plant>"  # the warm-up task that compiles the plant side alone (an open-loop run)


def _warm_up_plant() -> None:
    from .controller import OpenLoop
    from .trajectory import Hold

    arm = HydraulicArm()
    simulate(arm, OpenLoop(lambda t: np.zeros(3), CONTROL_DT), Hold(arm.q, 3 * CONTROL_DT))


def _warm_up_law(name: str) -> None:
    """Compile a controller's law and the compiled loop around it without running the plant (what the
    plant itself needs is compiled by another task); a controller without a kernel gets a short run."""
    params = default_params()
    ctrl = registry.make_controller(name, nominal_model(params), CONTROL_DT)
    reference = ReferenceMotion()
    pressure = np.full(3, params.Ps / 2)
    ctrl.reset(0.0, Measurement(np.array(reference.q_start, float), np.zeros(3), pressure, pressure.copy(),
                                reference.evaluate(0.0)))
    kernel = ctrl.kernel()
    if kernel is None:
        return _warm_up_one(name)
    n = 3
    run = LoopRun(n, _substeps(CONTROL_DT, PLANT_DT), CONTROL_DT, reference.args(), np.zeros((0, 12)), 0.0,
                  params.u_max)
    log = LoopLog(np.zeros((n, len(LOG_ROWS), 3)), np.zeros(n), np.zeros((n, len(ctrl.theta_names))))
    loop.compiled_loop(kernel, loop.placeholder_plant(), run, log)


def _warm_up_chain(tasks) -> None:
    for task in tasks:
        if task == _PLANT:
            _warm_up_plant()
        elif task.startswith("law:"):
            _warm_up_law(task[4:])
        else:
            _warm_up_one(task)


# The coordinated ARCs share their heaviest kernels (the rigid-body terms in float and complex
# arithmetic, the complex-step virtual control): one process compiles both laws, one after the other,
# so that the second loads what the first compiled instead of both compiling it side by side; the
# plant's own kernels are compiled by the other chain.
SHARED_KERNELS_FIRST = ("observer", "overparam")


def warm_up_chains(names, jobs: int) -> list[list[str]]:
    """The warm-up tasks in at most ``jobs`` chains, each run in order by one process: ``law:<name>``
    compiles a controller's law and loop alone, ``<plant>`` the plant, a bare name a short run.

    >>> warm_up_chains(["independent", "observer", "overparam", "pid"], 2)
    [['law:observer', 'law:overparam'], ['<plant>', 'independent', 'pid']]
    """
    first = [f"law:{n}" for n in SHARED_KERNELS_FIRST if n in names]
    rest = [n for n in names if n not in SHARED_KERNELS_FIRST]
    k = max(1, jobs - (1 if first else 0))
    others = [c for c in (rest[i::k] for i in range(k)) if c]
    if not first:
        return others
    if others:
        others[0].insert(0, _PLANT)
    elif jobs > 1:
        others = [[_PLANT]]
    else:
        first.append(_PLANT)
    return [first] + others


def warm_up(controllers=None, jobs: int = 1) -> float:
    """Compile (or load from numba's disk cache) every kernel the given controllers' runs use.

    Worker processes that start after this load the cache instead of compiling side by side (on a
    fresh checkout: about a minute once, instead of each worker compiling for minutes). With jobs > 1
    the controllers are compiled in that many fresh processes at once, in chains that keep
    controllers sharing kernels in one process (:func:`warm_up_chains`; their caches land on disk; this
    process gets nothing compiled). Returns the wall time it took [s].
    """
    names = list(registry.names() if controllers is None else controllers)
    t0 = time.perf_counter()
    if jobs > 1 and len(names) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        chains = warm_up_chains(names, jobs)
        with ProcessPoolExecutor(max_workers=len(chains), mp_context=multiprocessing.get_context("spawn")) as pool:
            list(pool.map(_warm_up_chain, chains))
    else:
        _warm_up_chain(names)
    return time.perf_counter() - t0
