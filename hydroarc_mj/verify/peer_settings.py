"""The plant and its peers, each at its own best setting: the cheapest that keeps the motion within 0.05 %.

A peer's speed at hydroarc's settings says little about what a user of the peer would run: an ODE solver is
run at the loosest tolerance, an implicit integrator at the largest step, that still give the answer. Here
each plant replays one recorded command sequence (the observer's on case 1, the first ``duration`` s, each
1 ms sample's command held), open loop, at a ladder of its own settings, and each run is scored by its joint
angles against a converged solution of the same equations: the largest error over the run and the joints,
relative to the motion's amplitude (the largest joint's). A plant's best setting is its fastest run within
ACCURACY (the plant's bar against the scipy ODE).

* hydroarc (:class:`~hydroarc_mj.arm.plant.HydraulicArm`, the compiled loop): Euler and RK4 at their steps,
  against the scipy ODE of the same equations (DOP853, rtol 1e-10).
* scipy (:class:`~hydroarc_mj.verify.scipy_peer.ScipyPlant`: ``solve_ivp`` from sample to sample, the way a
  user writes a plant without MuJoCo): RK45, DOP853 and LSODA at rtol 1e-3 to 1e-6, against the same ODE.
* EXUDYN (:mod:`~hydroarc_mj.verify.exudyn_peer`, where exudyn is installed): its implicit generalized-alpha
  at 1 ms down to 0.125 ms and its explicit RK44, against its own generalized-alpha at 1/32 ms (its actuator
  has no Coulomb seal friction, so the ODE is not its converged answer).

The wall time is the fastest of a few runs of each setting (the MuJoCo runs warm: a first run per setting
compiles); the ratios of the summary are of runs in this one process.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from hydroarc_mj.arm.model import DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP
from hydroarc_mj.run.simulate import CONTROL_DT

ACCURACY = 5e-4          # of the motion amplitude: the plant's bar against the scipy ODE
DURATION = 2.0           # [s] replayed
REFERENCE_RTOL = 1e-10
# the shipped plant setting first (the default of a scenario's plant), then Euler at half its step, RK4 at 1 and 0.5 ms
MUJOCO_SETTINGS = ((DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP), ("euler", DEFAULT_TIMESTEP / 2), ("rk4", 1e-3),
                   ("rk4", 5e-4))
SCIPY_SETTINGS = tuple((m, r) for m in ("RK45", "DOP853", "LSODA") for r in (1e-3, 1e-4, 1e-5, 1e-6))
EXUDYN_SETTINGS = (("GeneralizedAlpha", 1e-3), ("GeneralizedAlpha", 5e-4), ("GeneralizedAlpha", 2.5e-4),
                   ("GeneralizedAlpha", 1.25e-4), ("RK44", 2.5e-4), ("RK44", 1.25e-4))
EXUDYN_REFERENCE = ("GeneralizedAlpha", 3.125e-5)


class PeerRun(NamedTuple):
    """One plant at one setting: its joint angles per sample and what the run cost."""

    plant: str          # "hydroarc", "scipy", "EXUDYN"
    setting: str        # e.g. "rk4 1 ms", "LSODA rtol 1e-06"
    q: np.ndarray       # (samples, 3) joint angles at the samples, nan after a failure
    wall_s: float
    failed: str         # why the run stopped early, "" if it did not


def q_error(q, q_ref) -> float:
    """Largest |q - q_ref| over the run and the joints, relative to the motion's amplitude (the largest
    max |q_ref - q_ref[0]| of the joints: a joint that hardly moves in the replayed stretch is not divided by
    its own small swing); inf where a run has no value at a sample the reference has."""
    q, q_ref = np.asarray(q, float), np.asarray(q_ref, float)
    m = min(q.shape[0], q_ref.shape[0])
    if q.shape[0] < q_ref.shape[0] or not np.all(np.isfinite(q[:m])):
        return float("inf")
    amp = np.max(np.abs(q_ref[:m] - q_ref[0]))
    return float(np.max(np.abs(q[:m] - q_ref[:m])) / amp)


def best(rows) -> dict | None:
    """The fastest of ``rows`` (dicts with 'error' and 'rtf') within ACCURACY, None if none is."""
    ok = [r for r in rows if r["error"] <= ACCURACY]
    return max(ok, key=lambda r: r["rtf"]) if ok else None


def replay_commands(duration: float = DURATION) -> np.ndarray:
    """The observer's commands on case 1, one row per controller sample, the first ``duration`` s."""
    from hydroarc_mj.run.build import run_case

    return run_case("no_load", "observer", duration=duration).u


def _label(name: str, h: float) -> str:
    return f"{name} {h * 1e3:g} ms"


def mujoco_run(u, integrator: str, timestep: float) -> PeerRun:
    from hydroarc_mj.arm.plant import HydraulicArm
    from hydroarc_mj.run.motion import ReferenceMotion
    from hydroarc_mj.run.simulate import simulate
    from hydroarc_mj.verify.bench import Replay

    arm = HydraulicArm(payload=0.0, timestep=timestep, integrator=integrator)
    duration = u.shape[0] * CONTROL_DT
    simulate(arm, Replay(u, CONTROL_DT), ReferenceMotion(), duration=2 * CONTROL_DT, compiled=True)  # compile
    r = simulate(arm, Replay(u, CONTROL_DT), ReferenceMotion(), duration=duration, compiled=True)
    return PeerRun("hydroarc", _label(integrator, timestep), r.q, r.wall_time, r.diverged or "")


def scipy_run(u, method: str, rtol: float) -> PeerRun:
    from hydroarc_mj.run.motion import ReferenceMotion
    from hydroarc_mj.run.simulate import simulate
    from hydroarc_mj.verify.bench import Replay
    from hydroarc_mj.verify.scipy_peer import ScipyPlant

    plant = ScipyPlant(method=method, rtol=rtol)
    r = simulate(plant, Replay(u, CONTROL_DT), ReferenceMotion(), duration=u.shape[0] * CONTROL_DT, compiled=False)
    return PeerRun("scipy", f"{method} rtol {rtol:g}", r.q, r.wall_time, r.diverged or "")


def exudyn_run(u, solver: str, timestep: float) -> PeerRun:
    from hydroarc_mj.run.motion import ReferenceMotion
    from hydroarc_mj.verify.exudyn_peer import ExudynArm

    arm = ExudynArm(q=ReferenceMotion().q_start, timestep=timestep, solver=solver)
    n = u.shape[0]
    q = np.full((n, 3), np.nan)     # at the samples 0 .. n - 1, where the commands are set

    def on_sample(k, t):
        q[k] = arm.state()[0]
        arm.set_command(u[min(k, n - 1)])

    failed = ""
    t0 = time.perf_counter()
    try:
        arm.run(n * CONTROL_DT, on_sample, CONTROL_DT)
    except Exception as e:   # EXUDYN raises its own errors when its Newton iterations fail to converge
        failed = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
    wall = time.perf_counter() - t0
    return PeerRun("EXUDYN", _label(solver, timestep), q, wall, failed)


def measure(duration: float = DURATION, mujoco_settings=MUJOCO_SETTINGS, scipy_settings=SCIPY_SETTINGS,
            exudyn_settings=EXUDYN_SETTINGS, repeats: int = 3) -> dict:
    """Every plant at every setting, each run ``repeats`` times (the fastest counts: the machine's speed moves by
    tens of percent): {"rows": [dict(plant, setting, error, rtf, failed)], "exudyn": installed, "duration",
    "repeats"}."""
    u = replay_commands(duration)
    ode = scipy_run(u, "DOP853", REFERENCE_RTOL)
    rows = []
    sim = u.shape[0] * CONTROL_DT

    def add(run_one, setting, ref: np.ndarray) -> None:
        run = min((run_one(u, *setting) for _ in range(repeats)), key=lambda r: r.wall_s)
        rows.append(dict(plant=run.plant, setting=run.setting, error=q_error(run.q, ref), rtf=sim / run.wall_s,
                         failed=run.failed))

    for setting in mujoco_settings:
        add(mujoco_run, setting, ode.q)
    for setting in scipy_settings:
        add(scipy_run, setting, ode.q)
    try:
        import exudyn  # noqa: F401
        installed = True
    except ImportError:
        installed = False
    if installed and exudyn_settings:
        own = exudyn_run(u, *EXUDYN_REFERENCE)
        for setting in exudyn_settings:
            add(exudyn_run, setting, own.q)
    return dict(rows=rows, exudyn=installed, duration=duration, repeats=repeats)


def report(result: dict) -> list[str]:
    """The section's lines: every run, then each plant's best setting and hydroarc's best against the peers'."""
    rows = result["rows"]
    lines = [f"plants open loop, the observer's case-1 commands replayed for {result['duration']:g} s, each at its own "
             f"settings, the fastest of {result['repeats']} runs; q error: largest over the run and the joints, of the "
             f"motion's amplitude, against a converged "
             f"solution (hydroarc and scipy: the scipy ODE, DOP853 rtol {REFERENCE_RTOL:g}; EXUDYN: its own "
             f"{_label(*EXUDYN_REFERENCE)})",
             f"  {'plant':9s} {'setting':24s} {'q error':>10s} {'RTF':>8s}"]
    for r in rows:
        mark = "" if r["error"] <= ACCURACY else "   (above the bar)"
        err = "failed" if r["failed"] else f"{100 * r['error']:.2g} %"
        lines.append(f"  {r['plant']:9s} {r['setting']:24s} {err:>10s} {r['rtf']:7.2f}x{mark}")
    if not result["exudyn"]:
        lines.append("  EXUDYN: not installed (the optional extra 'bench'); its rows are left out")
    lines.append(f"best setting of each plant: its fastest run within {100 * ACCURACY:g} % of the motion")
    picks = {p: best([r for r in rows if r["plant"] == p]) for p in dict.fromkeys(r["plant"] for r in rows)}
    ours = picks.get("hydroarc")
    shipped = _label(DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP)
    default = next((r for r in rows if r["plant"] == "hydroarc" and r["setting"] == shipped), None)
    for p, b in picks.items():
        if b is None:
            lines.append(f"  {p:9s} no run within the bar")
            continue
        ratio = "" if p == "hydroarc" or ours is None else f"   hydroarc's best x{ours['rtf'] / b['rtf']:.0f}"
        if p != "hydroarc" and default is not None:
            ratio += f", its default x{default['rtf'] / b['rtf']:.0f}"
        lines.append(f"  {p:9s} {b['setting']:24s} {100 * b['error']:8.2g} % {b['rtf']:7.2f}x{ratio}")
    if default is not None:
        lines.append(f"  hydroarc's default, {shipped}: {100 * default['error']:.2g} %, {default['rtf']:.2f}x")
    return lines
