"""Speed of the plant and the closed loops, all measured in one run on this machine.

    hydroarc bench            # everything (~5-10 min on 2 cores, most of it compiling with an empty cache)
    hydroarc bench --quick    # fewer repeats, shorter peer runs

Every figure is the median of ``--repeats`` measurements; where two things are compared (compiled
against Python loop, one thread against two) their repeats are interleaved in the same process. The
machine's load average is printed at the start and the end (a shared machine makes wall times noisy:
read the ratios).

What is timed:

* the plant step: the bare ``mj_step`` of the arm (no callbacks, gravity off so that it rests), and with
  the hydraulic callbacks (valve closed: the arm holds), each with the MuJoCo Python bindings' stage
  timer (``mjcb_time``, on by default) and without it (what the compiled loop runs with);
* the plant's own limit: the compiled closed loop with a law that only replays a recorded command
  sequence (the observer's on case 1), i.e. 8 ``mj_step`` + ``mj_step1`` + the loop's own work per sample;
* each controller on case 1 (``no_load``, the full reference motion): real-time factor = simulated s /
  wall s of the loop (``RunResult.wall_time``), warm, through the compiled loop and through the Python
  loop (``compiled=False``: the fallback, and the loop before the compiled one);
* the plant's integrators: the plant-only limit and every controller's compiled loop at Euler 0.125 ms and at
  RK4 1 ms (``plant.integrator``), interleaved, the fastest and the median of the repeats (``--schemes`` alone);
* each controller's law alone: its compiled step function called on the measurements of its own run,
  in a compiled loop (what the law costs per sample inside the closed loop), the laws interleaved round by
  round, the fastest of the rounds (``--laws`` alone: at least 15 rounds, the fastest and the median);
* the Gymnasium environments (:mod:`hydroarc_mj.verify.env_bench`): a single env's overhead over the
  compiled closed loop, the vector env on one thread and on two;
* batches: independent full runs (every controller on two cases) through
  :func:`~hydroarc_mj.experiments.executor.run_scenarios` on one thread and on two;
* the peers, closed loop, same controller at 1 kHz, same plant step where they have one: the scipy ODE
  (:class:`hydroarc_mj.verify.scipy_peer.ScipyPlant`, ``solve_ivp`` from sample to sample, RK45 and LSODA,
  rtol 1e-6) and EXUDYN (:mod:`hydroarc_mj.verify.exudyn_peer`, its ``HydraulicActuatorSimple`` on the same arm;
  skipped, saying so, where exudyn is not installed);
* the plant and its peers open loop, each at its own best setting (``--peers`` alone,
  :mod:`hydroarc_mj.verify.peer_settings`): the fastest run within 0.05 % of the motion of a ladder of step
  sizes and tolerances, scored against a converged solution;
* cold start: a fresh subprocess from interpreter launch to its run's result with numba's on-disk cache
  as it is; the same with an empty cache (``NUMBA_CACHE_DIR`` a new folder: everything compiles), per
  controller, and the study's compile step (``simulation.warm_up`` with 2 processes, as ``hydroarc study``
  runs it) into an empty cache;
* peak memory, and a cProfile of one warm observer run (what is left in Python around the compiled call).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np
from numba import cfunc, njit, types

from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import Controller, Kernel, no_theta
from hydroarc_mj.reports.docs_tables import check_block
from hydroarc_mj.verify import env_bench

COORDINATED = ("observer", "overparam")
CASE = "no_load"
BATCH = 2000        # plant steps per timed batch
PEER_RTOL = 1e-6
PEER_METHODS = ("RK45", "LSODA")
BATCH_CASES = ("no_load", "load")

TARGETS = dict(
    rtf_warm=45.0,              # every controller, warm, full motion, >= 45x real time
    plant_fraction=0.8,         # ... and within 80 % of the plant-only limit measured in the same run
    coordinated_law_us=3.0,     # coordinated ARCs' law <= 3 us per sample
    batch_speedup=1.8,          # 2 threads >= 1.8x one thread's throughput
    vs_scipy=15.0,              # closed loop >= 15x the scipy peer
    vs_exudyn=10.0,             # closed loop >= 10x EXUDYN
    study_compile_s=25.0,       # a fresh clone's first study: compilation <= 25 s
    warm_first_run_s=1.5,       # a fresh process with the cache on disk: launch to result <= 1.5 s
)


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def load_average() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


# ----------------------------------------------------------------------------- the replay law
class ReplayState(NamedTuple):
    k: np.ndarray   # (1,) int64: the next sample


@njit(cache=True)
def replay_step(u_seq, state, q, qd, P1, P2, ref):
    """The law of the plant-only limit: the recorded command of this sample, nothing else."""
    k = state.k[0]
    state.k[0] = k + 1
    row = min(k, u_seq.shape[0] - 1)
    u = np.empty(3)
    for i in range(3):
        u[i] = u_seq[row, i]
    return u


class Replay(Controller):
    """Plays a recorded command sequence (one row per sample): the closed loop with no control law."""

    name = "replay"

    def __init__(self, u_seq, dt: float):
        super().__init__(None, dt)
        self.u_seq = np.ascontiguousarray(u_seq, dtype=float)

    def reset(self, t, meas):
        self.state = ReplayState(np.zeros(1, dtype=np.int64))

    def update(self, t, meas):
        return replay_step(self.u_seq, self.state, meas.q, meas.qd, meas.P1, meas.P2, meas.reference)

    def kernel(self):
        return Kernel(replay_step, no_theta, (self.u_seq,), self.state)


@njit
def _time_law(step, args, state, Q, QD, PP1, PP2, REF, reps):
    """Call a law on recorded measurements reps times over (compiled for the law in this process)."""
    q, qd, P1, P2 = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    ref = np.empty((4, 3))
    acc = 0.0
    for _ in range(reps):
        for k in range(Q.shape[0]):
            for i in range(3):
                q[i], qd[i], P1[i], P2[i] = Q[k, i], QD[k, i], PP1[k, i], PP2[k, i]
                for r in range(4):
                    ref[r, i] = REF[k, r, i]
            u = step(*args, state, q, qd, P1, P2, ref)
            acc += u[0]
    return acc


# ----------------------------------------------------------------------------- plant step
@cfunc(types.float64(types.voidptr, types.voidptr, types.intc), nopython=True, cache=True)
def empty_callback(m, d, i):
    """An act_dyn / act_bias that does nothing: what calling a native callback costs MuJoCo."""
    return 0.0


def step_rates(repeats: int) -> dict:
    """Per plant step [s], the fastest of ``repeats`` interleaved batches (the least disturbed on a shared
    machine): the arm held by its hydraulics (callbacks installed, valves closed), with the bindings' stage
    timer and without; the bare step (no callbacks, gravity off so that it rests: no constraint active either);
    the bare step with callbacks that return at once (the cost of the calls alone)."""
    from hydroarc_mj.arm import callbacks
    from hydroarc_mj.arm.model import build_model
    from hydroarc_mj.arm.native import timers_off
    from hydroarc_mj.arm.plant import HydraulicArm

    out = {}
    arm = HydraulicArm(payload=0.0)
    m, d = arm.model, arm.data
    bare = build_model(payload=0.0)
    bare.opt.gravity[:] = 0.0
    bd = mujoco.MjData(bare)
    q0 = arm.data.qpos.copy()

    def batch():
        arm.reset()
        mujoco.mj_step(m, d, BATCH)

    def bare_batch():
        mujoco.mj_resetData(bare, bd)
        bd.qpos[:] = q0
        mujoco.mj_step(bare, bd, BATCH)

    def timed(fn, timers):
        if timers:
            return median_time(fn, 1) / BATCH
        with timers_off():
            return median_time(fn, 1) / BATCH

    callbacks.install()
    batch()  # warm-up
    rows = {}
    for _ in range(repeats):
        callbacks.install()
        for timers in (True, False):
            rows.setdefault(("hydraulic", timers), []).append(timed(batch, timers))
        with callbacks.suspended():
            for timers in (True, False):
                rows.setdefault(("bare", timers), []).append(timed(bare_batch, timers))
            mujoco.set_mjcb_act_dyn(empty_callback.ctypes)
            mujoco.set_mjcb_act_bias(empty_callback.ctypes)
            try:
                rows.setdefault(("empty", False), []).append(timed(bare_batch, False))
            finally:
                mujoco.set_mjcb_act_dyn(None)
                mujoco.set_mjcb_act_bias(None)
    out["held_arm_max_qd"] = float(np.max(np.abs(arm.qd)))
    out.update({f"{k}_{'timers' if t else 'no_timers'}": min(v) for (k, t), v in rows.items()})
    out["timestep"] = float(m.opt.timestep)
    return out


# ----------------------------------------------------------------------------- closed loops
def _ctrl(name):
    from hydroarc_mj.control.controller import nominal_model
    from hydroarc_mj.run.simulate import CONTROL_DT

    return registry.make_controller(name, nominal_model(), CONTROL_DT)


def replay_rtf(arm, u) -> float:
    """The plant-only limit: real-time factor of the compiled loop on ``arm`` with a law that replays the commands
    ``u`` (one per sample) along the reference motion."""
    from hydroarc_mj.run.motion import ReferenceMotion
    from hydroarc_mj.run.simulate import CONTROL_DT, simulate

    r = simulate(arm, Replay(u, CONTROL_DT), ReferenceMotion(), compiled=True)
    return r.t[-1] / r.wall_time


def closed_loops(controllers, repeats: int) -> dict:
    """Warm RTF of every controller, compiled and Python loop (interleaved), and the plant-only limit."""
    from hydroarc_mj.arm.plant import HydraulicArm
    from hydroarc_mj.run.build import run_case

    ref_run = run_case(CASE, "observer")
    arm = HydraulicArm(payload=0.0)
    replay_rtf(arm, ref_run.u)
    for c in controllers:
        run_case(CASE, c)  # warm-up: numba dispatch, caches
        run_case(CASE, c, compiled=False, duration=0.05)
    rtf = {c: {"compiled": [], "python": []} for c in controllers}
    plant = []
    runs = {}
    for _ in range(repeats):
        plant.append(replay_rtf(arm, ref_run.u))
        for c in controllers:
            for mode in ("compiled", "python"):
                res = run_case(CASE, c, compiled=None if mode == "compiled" else False)
                if res.diverged:
                    raise RuntimeError(f"{c}: {res.diverged}")
                rtf[c][mode].append(res.t[-1] / res.wall_time)
                runs[c] = res
    return dict(plant_rtf=statistics.median(plant),
                rtf={c: {m: statistics.median(v) for m, v in d.items()} for c, d in rtf.items()},
                runs=runs, duration=float(ref_run.t[-1]))


#: the plant settings the scheme section compares: today's default and RK4 at the controller's own rate
SCHEME_SETTINGS = (("euler", 1.25e-4), ("rk4", 1e-3))


def scheme_loops(controllers, repeats: int) -> dict:
    """Warm RTF of the plant-only limit (the observer's case-1 commands replayed) and of every controller's compiled
    closed loop, at each of SCHEME_SETTINGS, all interleaved repeat by repeat; the fastest of the repeats (the
    least disturbed by other work on a shared machine) and the median."""
    from hydroarc_mj.arm.plant import HydraulicArm
    from hydroarc_mj.run.build import case_scenario, run_case, run_scenario

    replay_u = run_case(CASE, "observer").u
    arms = {s: HydraulicArm(payload=0.0, timestep=s[1], integrator=s[0]) for s in SCHEME_SETTINGS}
    scen = {(s, c): case_scenario(CASE, c).override({"plant.timestep": s[1], "plant.integrator": s[0]})
            for s in SCHEME_SETTINGS for c in controllers}
    for s in SCHEME_SETTINGS:                     # warm-up: compile and dispatch
        replay_rtf(arms[s], replay_u)
        for c in controllers:
            run_scenario(scen[s, c])
    rows = {}
    for _ in range(repeats):
        for s in SCHEME_SETTINGS:
            rows.setdefault((s, "plant"), []).append(replay_rtf(arms[s], replay_u))
            for c in controllers:
                res = run_scenario(scen[s, c])
                if res.diverged:
                    raise RuntimeError(f"{c} at {s}: {res.diverged}")
                rows.setdefault((s, c), []).append(res.t[-1] / res.wall_time)
    return {k: dict(best=max(v), median=statistics.median(v)) for k, v in rows.items()}


def scheme_report(controllers, repeats: int) -> list[str]:
    """The scheme section's lines: per controller and the plant-only limit, the RTF at each setting, its share of
    that setting's limit, and the speed-up of the large step."""
    t = scheme_loops(controllers, repeats)
    (a, b) = SCHEME_SETTINGS
    name = lambda s: f"{s[0]} {s[1] * 1e3:g} ms"
    lines = [f"plant integrators, case {CASE}, warm compiled loops interleaved over {repeats} repeats: fastest "
             f"(median) RTF; {load_average()}",
             f"  {'':14s} {name(a):>22s} {'% limit':>8s} {name(b):>22s} {'% limit':>8s} {'speed-up':>9s}"]
    for c in ("plant", *controllers):
        ra, rb = t[a, c], t[b, c]
        la, lb = t[a, "plant"]["best"], t[b, "plant"]["best"]
        label = "plant-only" if c == "plant" else c
        lines.append(f"  {label:14s} {ra['best']:10.1f}x ({ra['median']:6.1f}x) {ra['best'] / la:7.0%} "
                     f"{rb['best']:10.1f}x ({rb['median']:6.1f}x) {rb['best'] / lb:7.0%} "
                     f"{rb['best'] / ra['best']:8.2f}x")
    lines.append(f"  RK4 takes 4 force evaluations per step, Euler 1: at 1 ms against 8 Euler steps of 0.125 ms, the "
                 f"plant does half the evaluations; {load_average()}")
    return lines


SCHEME_BLOCK = "scheme-bench"


def write_scheme_docs(root, lines: list[str], repeats: int) -> None:
    """The integrators' section, with the machine, into the scheme-bench block under ``root``."""
    import numba

    from hydroarc_mj.reports.docs_tables import write_block

    head = f"MuJoCo {mujoco.__version__}, numba {numba.__version__}, {os.cpu_count()} cores, {repeats} repeats"
    write_block(root, SCHEME_BLOCK, "```\n" + "\n".join([head, *lines]) + "\n```\n")


def law_times(runs: dict, repeats: int) -> dict:
    """Per-sample cost [s] of each controller's compiled law on the measurements of its own run: {controller:
    dict(best=, median=)} over ``repeats`` interleaved rounds (each round times every law once over its whole run,
    the laws in turn, so that a busy moment of the machine falls on all of them alike). A law state advances
    from round to round on the same measurements: what it costs, not what it computes, is timed."""
    from hydroarc_mj.control.controller import Measurement
    from hydroarc_mj.run.motion import ReferenceMotion

    data = {}
    for c, res in runs.items():
        ctrl = _ctrl(c)
        if type(ctrl).kernel is Controller.kernel:
            continue
        ref = np.ascontiguousarray(np.moveaxis(ReferenceMotion().evaluate(res.t), 0, 1))
        Q, QD, PP1, PP2 = (np.ascontiguousarray(a) for a in (res.q_meas, res.qd, res.P1, res.P2))
        ctrl.reset(0.0, Measurement(Q[0], QD[0], PP1[0], PP2[0], ref[0]))
        k = ctrl.kernel()
        _time_law(k.step, k.args, k.state, Q[:2], QD[:2], PP1[:2], PP2[:2], ref[:2], 1)  # compile
        data[c] = (k.step, k.args, k.state, Q, QD, PP1, PP2, ref, 1)
    times = {c: [] for c in data}
    for _ in range(repeats):
        for c, d in data.items():
            t0 = time.perf_counter()
            _time_law(*d)
            times[c].append((time.perf_counter() - t0) / d[3].shape[0])
    return {c: dict(best=min(v), median=statistics.median(v)) for c, v in times.items()}


LAW_BLOCK = "law-bench"


def law_report(controllers, repeats: int) -> list[str]:
    """The laws' section: every compiled law's cost per sample on its own case-1 run, interleaved."""
    from hydroarc_mj.run.build import run_case

    t = law_times({c: run_case(CASE, c) for c in controllers}, repeats)
    lines = [f"control laws alone, compiled, on the measurements of their own run of case {CASE}, interleaved over "
             f"{repeats} rounds: fastest (median) us per sample; {load_average()}"]
    for c, v in t.items():
        lines.append(f"  {c:14s} {v['best'] * 1e6:7.2f} ({v['median'] * 1e6:6.2f})")
    for c in COORDINATED:
        if c in t:
            ok = t[c]["best"] * 1e6 <= TARGETS["coordinated_law_us"]
            lines.append(f"  {c}: {t[c]['best'] * 1e6:.2f} us (<= {TARGETS['coordinated_law_us']:g} us: {verdict(ok)})")
    lines.append(f"  {load_average()}")
    return lines


PEER_BLOCK = "peer-bench"


def write_section(root, block: str, lines: list[str]) -> None:
    """A section's lines, under a line naming the machine, into ``block`` under ``root``."""
    import numba

    from hydroarc_mj.reports.docs_tables import write_block

    head = f"MuJoCo {mujoco.__version__}, numba {numba.__version__}, {os.cpu_count()} cores"
    write_block(root, block, "```\n" + "\n".join([head, *lines]) + "\n```\n")


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def batch_scaling(controllers, repeats: int) -> dict:
    """Batches of full runs on 1 and on 2 threads, interleaved: wall and CPU time of each (the CPU time
    tells how many cores the batch got on a shared machine, and how much work the threads added)."""
    from hydroarc_mj.experiments.executor import Executor, available_cores, run_scenarios
    from hydroarc_mj.run.build import case_scenario

    specs = [case_scenario(case, c) for case in BATCH_CASES for c in controllers]
    with Executor("threads", workers=2) as two:
        run_scenarios(specs[:2], two)  # warm
    rows = {1: [], 2: []}
    for _ in range(repeats):
        for threads in (1, 2):
            with Executor("serial" if threads == 1 else "threads", workers=threads) as executor:
                c0, t0 = _cpu(), time.perf_counter()
                res = run_scenarios(specs, executor)
                rows[threads].append((time.perf_counter() - t0, _cpu() - c0))
    bad = [f"{r.case}-{r.controller}: {r.diverged}" for r in res if r.diverged]
    if bad:
        raise RuntimeError(f"batch runs failed: {bad}")
    med = lambda v: statistics.median(v)
    ratios = [a[0] / b[0] for a, b in zip(rows[1], rows[2])]
    return dict(runs=len(specs), simulated_s=sum(float(r.t[-1]) for r in res), cores=available_cores(),
                one=med([w for w, _ in rows[1]]), two=med([w for w, _ in rows[2]]),
                cpu_one=med([c for _, c in rows[1]]), cpu_two=med([c for _, c in rows[2]]),
                speedup=med(ratios), best=max(ratios))


def child(controller: str, t_launch: float) -> None:
    """Body of a cold subprocess: import, one run, report (JSON on the last line)."""
    t_import = time.perf_counter()
    from hydroarc_mj.run.build import run_case

    t_run = time.perf_counter()
    res = run_case(CASE, controller)
    t_done = time.perf_counter()
    r = resource.getrusage(resource.RUSAGE_SELF)
    print(json.dumps(dict(import_s=t_run - t_launch, run_case_s=t_done - t_run, loop_s=res.wall_time,
                          duration=float(res.t[-1]), to_result_s=t_done - t_launch,
                          pre_main_s=t_import - t_launch, diverged=res.diverged, cpu_s=r.ru_utime + r.ru_stime,
                          maxrss_mb=r.ru_maxrss / 1024)))


# a fresh interpreter whose clock starts before any heavy import
_CHILD = "import time; t0 = time.perf_counter(); from hydroarc_mj.verify.bench import child; child({name!r}, t0)"
_STUDY = ("import time, resource; t0 = time.perf_counter(); from hydroarc_mj.run.warmup import warm_up; "
          "warm_up(jobs=2); r = resource.getrusage(resource.RUSAGE_CHILDREN); "
          "print(time.perf_counter() - t0, r.ru_utime + r.ru_stime)")


def _env(empty_cache: bool):
    env = dict(os.environ)
    tmp = None
    if empty_cache:
        tmp = tempfile.TemporaryDirectory(prefix="hydroarc-numba-")
        env["NUMBA_CACHE_DIR"] = tmp.name
    return env, tmp


def cold_run(controller: str, empty_cache: bool = False) -> dict:
    env, tmp = _env(empty_cache)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _CHILD.format(name=controller)], env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if tmp is not None:
        tmp.cleanup()
    if proc.returncode != 0:
        raise RuntimeError(f"cold run of {controller} failed:\n{proc.stderr[-2000:]}")
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    info["launch_to_exit_s"] = wall
    return info


def study_compile() -> dict:
    """The study's compile step (warm_up with 2 processes) from an empty numba cache, in a subprocess."""
    env, tmp = _env(True)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _STUDY], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    tmp.cleanup()
    if proc.returncode != 0:
        raise RuntimeError(f"study compile failed:\n{proc.stderr[-2000:]}")
    inner, cpu = map(float, proc.stdout.strip().splitlines()[-1].split())
    return dict(wall_s=wall, warm_up_s=inner, cpu_s=cpu)


def peer_closed_loop(controller: str, method: str, duration: float | None) -> dict:
    """The closed loop of ``simulate`` with the scipy ODE as the plant (no end stops, no noise)."""
    from hydroarc_mj.control.controller import nominal_model
    from hydroarc_mj.run.cases import get_case
    from hydroarc_mj.run.simulate import CONTROL_DT, simulate
    from hydroarc_mj.verify.scipy_peer import ScipyPlant

    case = get_case(CASE)
    reference = case.reference_motion()
    duration = reference.duration if duration is None else duration
    plant = ScipyPlant(case.plant_params(), case.plant.payload, method=method, rtol=PEER_RTOL)
    make = lambda: registry.make_controller(controller, nominal_model(case.nominal_params()), CONTROL_DT)
    simulate(plant, make(), reference, duration=2 * CONTROL_DT)  # compile outside the timing
    plant.nfev = 0
    res = simulate(plant, make(), reference, duration=duration, disturbance=case.disturbance_torque())
    if res.diverged:
        raise RuntimeError(f"peer {method}: {res.diverged}")
    n = res.t.size
    return dict(rtf=(n - 1) * CONTROL_DT / res.wall_time, duration=(n - 1) * CONTROL_DT,
                nfev_per_sample=plant.nfev / (n - 1), q=res.q)


def profile_observer(top: int) -> str:
    from hydroarc_mj.run.build import run_case

    run_case(CASE, "observer", duration=0.2)  # warm
    prof = cProfile.Profile()
    prof.enable()
    run_case(CASE, "observer")
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(top)
    lines = buf.getvalue().splitlines()
    start = next(i for i, line in enumerate(lines) if "ncalls" in line)
    head = [line for line in lines[:start] if "function calls" in line]
    return "\n".join(head + lines[start:])


# ----------------------------------------------------------------------------- report
def verdict(ok: bool) -> str:
    return "met" if ok else "MISSED"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="hydroarc bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=None, help="repeats per median (default 7, --quick 3)")
    ap.add_argument("--quick", action="store_true", help="fewer repeats, 1.5 s peer runs")
    ap.add_argument("--no-empty-cache", action="store_true", help="skip the compiles into an empty numba cache")
    ap.add_argument("--envs", action="store_true", help="only the Gymnasium environments' section")
    ap.add_argument("--schemes", action="store_true", help="only the plant integrators' section (Euler 0.125 ms "
                                                           "against RK4 1 ms)")
    ap.add_argument("--peers", action="store_true", help="only the plant and its peers open loop, each at its own "
                                                         "best setting (hydroarc_mj.verify.peer_settings)")
    ap.add_argument("--laws", action="store_true", help="only the control laws' cost per sample (at least 15 "
                                                        "interleaved rounds)")
    ap.add_argument("--docs", type=Path, nargs="?", const=Path("."), default=None, metavar="ROOT",
                    help="also write the environments', the integrators', the laws' and the peers' sections into "
                         "README.md and docs/*.md under ROOT (default: here), between their env-bench, scheme-bench, "
                         "law-bench and peer-bench markers")
    args = ap.parse_args(argv)
    if args.docs is not None:      # the blocks this run writes: its section's, or the full run's two
        blocks = ([PEER_BLOCK] if args.peers else [LAW_BLOCK] if args.laws else [SCHEME_BLOCK] if args.schemes
                  else [env_bench.DOCS_BLOCK] if args.envs else [SCHEME_BLOCK, env_bench.DOCS_BLOCK])
        for block in blocks:
            check_block(args.docs, block)
    import numba

    controllers = registry.names()
    repeats = args.repeats or (3 if args.quick else 7)
    peer_duration = 1.5 if args.quick else None
    print(f"hydroarc bench: MuJoCo {mujoco.__version__}, numba {numba.__version__}, {os.cpu_count()} cores, "
          f"medians of {repeats} repeats; {load_average()}")
    if args.envs:
        env_lines, env_targets = env_bench.report(repeats)
        print("\n" + "\n".join(env_lines) + "\n\ntargets\n" + "\n".join(env_targets) + f"\n\n{load_average()}")
        if args.docs is not None:
            env_bench.write_docs(args.docs, env_lines, env_targets, repeats)
        return 0

    if args.peers:
        from hydroarc_mj.verify import peer_settings

        lines = [*peer_settings.report(peer_settings.measure()), f"  {load_average()}"]
        print("\n" + "\n".join(lines))
        if args.docs is not None:
            write_section(args.docs, PEER_BLOCK, lines)
        return 0

    if args.laws:
        lines = law_report(controllers, max(repeats, 15))
        print("\n" + "\n".join(lines))
        if args.docs is not None:
            write_section(args.docs, LAW_BLOCK, lines)
        return 0

    if args.schemes:
        lines = scheme_report(controllers, repeats)
        print("\n" + "\n".join(lines))
        if args.docs is not None:
            write_scheme_docs(args.docs, lines, repeats)
        return 0

    s = step_rates(repeats)
    us = lambda x: f"{x * 1e6:6.2f} us"
    h = s["timestep"]
    print(f"\nplant step (h = {h * 1e3:g} ms, mj_step(m, d, {BATCH})), fastest of {repeats} interleaved batches: "
          "with the bindings' stage timer / without")
    print(f"  bare mj_step, no callbacks        {us(s['bare_timers'])} / {us(s['bare_no_timers'])}")
    print(f"  bare mj_step + callbacks that return at once       {us(s['empty_no_timers'])} (without the timer)")
    print(f"  mj_step + hydraulic callbacks     {us(s['hydraulic_timers'])} / {us(s['hydraulic_no_timers'])}"
          f"   (callbacks x{s['hydraulic_no_timers'] / s['bare_no_timers']:.2f} the bare step: "
          f"{1e6 * (s['empty_no_timers'] - s['bare_no_timers']):.2f} us the calls, "
          f"{1e6 * (s['hydraulic_no_timers'] - s['empty_no_timers']):.2f} us the hydraulics they compute)")
    n_sub = int(round(1e-3 / h))
    print(f"  {n_sub} steps per 1 ms sample: {n_sub * s['hydraulic_timers'] * 1e6:.1f} us with the timer, "
          f"{n_sub * s['hydraulic_no_timers'] * 1e6:.1f} us without: a plant-only ceiling of "
          f"{1e-3 / (n_sub * s['hydraulic_no_timers']):.0f}x real time")

    cl = closed_loops(controllers, repeats)
    plant_rtf = cl["plant_rtf"]
    laws = {c: v["best"] for c, v in law_times(cl["runs"], repeats).items()}
    print(f"\nclosed loop, case {CASE}, full reference motion ({cl['duration']:g} s), warm; RTF = simulated s / wall s")
    print(f"  plant-only limit (compiled loop replaying the observer's commands): {plant_rtf:.1f}x real time, "
          f"{1e6 * 1e-3 / plant_rtf:.1f} us per sample")
    print(f"  {'controller':12s} {'compiled':>9s} {'% limit':>8s} {'Python':>8s} {'speed-up':>9s} "
          f"{'us/sample':>10s} {'law us':>7s} {'plant us':>9s} {'rest us':>8s}")
    per_sample = {}
    for c in controllers:
        r = cl["rtf"][c]
        per = 1e-3 / r["compiled"]
        per_sample[c] = per
        plant_us = 1e-3 / plant_rtf
        law = laws.get(c, float("nan"))
        print(f"  {c:12s} {r['compiled']:8.1f}x {r['compiled'] / plant_rtf:7.0%} {r['python']:7.1f}x "
              f"{r['compiled'] / r['python']:8.1f}x {per * 1e6:10.1f} {law * 1e6:7.2f} {plant_us * 1e6:9.1f} "
              f"{(per - plant_us - law) * 1e6:8.1f}")
    print("  'plant us' is the replay loop's per-sample time (8 mj_step + mj_step1, sensors, logging), 'law us' the "
          "compiled law alone on its run's measurements, 'rest' what is left (noise in it: the machine is shared)")

    b = batch_scaling(controllers, repeats)
    speedup = b["speedup"]
    print(f"\nbatch: {b['runs']} independent full runs ({', '.join(BATCH_CASES)} x every controller, "
          f"{b['simulated_s']:.1f} simulated s) through the executor's threads, {b['cores']} cores available; "
          f"{load_average()}")
    print(f"  1 thread  {b['one']:.2f} s wall, {b['cpu_one']:.2f} s CPU ({b['cpu_one'] / b['one']:.2f} cores busy): "
          f"{b['simulated_s'] / b['one']:.0f}x real time")
    print(f"  2 threads {b['two']:.2f} s wall, {b['cpu_two']:.2f} s CPU ({b['cpu_two'] / b['two']:.2f} cores busy): "
          f"{b['simulated_s'] / b['two']:.0f}x real time")
    print(f"  throughput x{speedup:.2f} (median of the interleaved pairs; best pair x{b['best']:.2f}); the threads' "
          f"CPU time is x{b['cpu_two'] / b['cpu_one']:.2f} the one thread's: on two free cores that is x"
          f"{2 * b['cpu_one'] / b['cpu_two']:.2f}")

    scheme_lines = scheme_report(controllers, repeats)
    print("\n" + "\n".join(scheme_lines))
    if args.docs is not None:
        write_scheme_docs(args.docs, scheme_lines, repeats)

    env_lines, env_targets = env_bench.report(repeats)
    print("\n" + "\n".join(env_lines))
    if args.docs is not None:
        env_bench.write_docs(args.docs, env_lines, env_targets, repeats)

    print(f"\npeers, closed loop, case {CASE}, the same controller at 1 kHz")
    peers = {}
    for c in controllers:
        runs = {mth: peer_closed_loop(c, mth, peer_duration) for mth in PEER_METHODS}
        best = max(runs, key=lambda mth: runs[mth]["rtf"])
        peers[c] = (runs, best)
    try:
        from hydroarc_mj.verify import exudyn_peer
    except ImportError as exc:
        exudyn_peer = None
        print(f"  EXUDYN: skipped ({exc}; pip install exudyn, or the extra: pip install -e '.[bench]')")
    exu = {}
    if exudyn_peer is not None:
        for c in controllers:
            exu[c] = exudyn_peer.closed_loop(c, duration=peer_duration)
        n_replay = int(round((peer_duration or cl["duration"]) / 1e-3))
        exu_plant = exudyn_peer.open_loop(cl["runs"]["observer"].u[:n_replay])
    hdr = (f"  {'controller':12s} " + "".join(f"{m + ' RTF':>10s}" for m in PEER_METHODS) + f" {'x scipy':>8s}"
           + (f" {'EXUDYN RTF':>11s} {'x EXUDYN':>9s} {'|q - q_exu|':>12s}" if exu else ""))
    print(hdr)
    for c in controllers:
        runs, best = peers[c]
        row = (f"  {c:12s} " + "".join(f"{runs[m]['rtf']:10.2f}" for m in PEER_METHODS)
               + f" {cl['rtf'][c]['compiled'] / runs[best]['rtf']:7.0f}x")
        if exu:
            e = exu[c]
            row += f" {e['rtf']:11.2f} {cl['rtf'][c]['compiled'] / e['rtf']:8.0f}x {e['q_diff']:12.1e}"
        print(row)
    nfev = ", ".join(f"{m} {statistics.mean(peers[c][0][m]['nfev_per_sample'] for c in controllers):.0f}"
                     for m in PEER_METHODS)
    print(f"  scipy: {peers[controllers[0]][0][PEER_METHODS[0]]['duration']:g} s runs, rtol {PEER_RTOL:g}, {nfev} RHS "
          f"evaluations per sample; the ratio is against the faster method"
          + ("" if not exu else f"; EXUDYN: {exudyn_peer.DESCRIPTION}"))
    if exu:
        print(f"  EXUDYN plant alone (the observer's commands replayed, set from Python each sample): "
              f"{exu_plant['rtf']:.2f}x real time; MuJoCo's compiled replay {plant_rtf:.1f}x: "
              f"x{plant_rtf / exu_plant['rtf']:.0f}")

    print("\ncold start (fresh interpreter, launch to the run's result; compile = with an empty numba cache)")
    cold = {c: cold_run(c) for c in controllers}
    empty = {} if args.no_empty_cache else {c: cold_run(c, empty_cache=True) for c in controllers}
    study = None if args.no_empty_cache else study_compile()
    print(f"  {'controller':12s} {'cache on disk':>14s} {'(imports)':>10s}" + ("" if not empty else
                                                                          f" {'empty cache':>12s} {'(CPU)':>8s}"))
    for c in controllers:
        k = cold[c]
        row = f"  {c:12s} {k['launch_to_exit_s']:12.2f} s {k['import_s']:8.2f} s"
        if empty:
            row += f" {empty[c]['launch_to_exit_s']:10.1f} s {empty[c]['cpu_s']:6.1f} s"
        print(row)
    if study:
        print(f"  the study's compile step (warm_up, 2 processes) into an empty cache: {study['warm_up_s']:.1f} s "
              f"({study['cpu_s']:.0f} s CPU in its processes)")

    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"\npeak memory (max RSS): this process {me:.0f} MiB, largest cold subprocess {kids:.0f} MiB")

    print("\ntargets")
    for c in controllers:
        r = cl["rtf"][c]["compiled"]
        ok = r >= TARGETS["rtf_warm"] and r >= TARGETS["plant_fraction"] * plant_rtf
        print(f"  {c}: warm {r:.1f}x real time (>= {TARGETS['rtf_warm']:g}x and >= "
              f"{TARGETS['plant_fraction']:.0%} of the plant limit {plant_rtf:.1f}x: {verdict(ok)})")
    for c in COORDINATED:
        if c in laws:
            print(f"  {c}: law {laws[c] * 1e6:.2f} us per sample (<= {TARGETS['coordinated_law_us']:g} us: "
                  f"{verdict(laws[c] * 1e6 <= TARGETS['coordinated_law_us'])})")
    print(f"  batch: x{speedup:.2f} with 2 threads (>= {TARGETS['batch_speedup']:g}: "
          f"{verdict(speedup >= TARGETS['batch_speedup'])})")
    for c in controllers:
        runs, best = peers[c]
        sp = cl["rtf"][c]["compiled"] / runs[best]["rtf"]
        line = f"  {c}: {sp:.0f}x the scipy peer (>= {TARGETS['vs_scipy']:g}: {verdict(sp >= TARGETS['vs_scipy'])})"
        if exu:
            se = cl["rtf"][c]["compiled"] / exu[c]["rtf"]
            line += f", {se:.0f}x EXUDYN (>= {TARGETS['vs_exudyn']:g}: {verdict(se >= TARGETS['vs_exudyn'])})"
        print(line)
    print("\n".join(env_targets))
    if study:
        print(f"  first study's compilation {study['warm_up_s']:.1f} s (<= {TARGETS['study_compile_s']:g} s: "
              f"{verdict(study['warm_up_s'] <= TARGETS['study_compile_s'])})")
    worst = max(k["launch_to_exit_s"] for k in cold.values())
    print(f"  warm process's first run: launch to result <= {worst:.2f} s (<= {TARGETS['warm_first_run_s']:g} s: "
          f"{verdict(worst <= TARGETS['warm_first_run_s'])})")

    print("\nprofile of one warm observer run (cProfile, by own time): the whole loop is the one compiled call")
    print(profile_observer(12))
    print(f"\n{load_average()}")
    return 0
