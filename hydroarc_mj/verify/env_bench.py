"""Speed of the Gymnasium environments (:mod:`hydroarc_mj.envs`), measured in one run on this machine; a
section of ``hydroarc bench`` (``hydroarc bench --envs`` runs it alone).

* a single env's overhead over the compiled closed loop: one whole episode of case 1 at action_rate
  100 Hz with zero actions (so that both do the same plant work) against the same scenario's compiled
  run (the residual controller's own run; for an env without one, the compiled loop under a law that
  commands 0 V), interleaved, ``repeats`` pairs; the ratio of the fastest of each (a shared machine only
  adds time), with the median of the pairs' ratios beside it;
* the native vector env's scaling: N envs (residual PID) on one of numba's threads and on two, a whole
  episode each in turn, a pause before each (numba's OpenMP threads spin a while after a parallel call,
  which would slow the one-thread episode beside them); the ratio of the fastest of each.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

ENV_CASE = "no_load"
ACTION_RATE = 100.0
ENV_CONTROLLERS = (None, "pid", "observer")   # None: the env without a controller inside
VECTOR_ENVS = 8
PAUSE = 0.05                 # [s] before each timed vector episode: numba's OpenMP threads stop spinning
TARGETS = dict(env_overhead=0.20,    # a single env at most 20 % slower than the compiled loop
               vector_speedup=1.8)   # N = 8 on 2 threads at least 1.8x one thread


def closed_loop_time(residual: str | None) -> float:
    """Wall time [s] of the compiled closed loop of case 1 (the residual controller's, or under 0 V)."""
    from hydroarc_mj.control.controller import NoCommand, nominal_model
    from hydroarc_mj.run.build import run_case, scenario_plant
    from hydroarc_mj.run.cases import get_case
    from hydroarc_mj.run.simulate import simulate

    if residual is not None:
        return run_case(ENV_CASE, residual).wall_time
    sc = get_case(ENV_CASE)
    arm = scenario_plant(sc)
    return simulate(arm, NoCommand(nominal_model(), sc.control_dt), sc.reference_motion(), compiled=True).wall_time


def episode_time(env) -> float:
    """Wall time [s] of one whole episode with zero actions (reset excluded)."""
    env.reset()
    zero = np.zeros(env.action_space.shape)
    t0 = time.perf_counter()
    while True:
        _, _, terminated, truncated, _ = env.step(zero)
        if terminated or truncated:
            return time.perf_counter() - t0


def single_env_overhead(repeats: int) -> dict:
    """Per controller: the medians of the closed loop's and the episode's wall time, and of their pairs' ratio."""
    from hydroarc_mj.envs.track import TrackEnv

    out = {}
    for residual in ENV_CONTROLLERS:
        env = TrackEnv(residual=residual, action_rate=ACTION_RATE)
        episode_time(env)              # warm: compile or load every kernel once
        closed_loop_time(residual)
        loops, episodes = [], []
        for _ in range(repeats):
            loops.append(closed_loop_time(residual))
            episodes.append(episode_time(env))
        ratios = [e / c for e, c in zip(episodes, loops)]
        out[residual or "none"] = dict(loop=min(loops), episode=min(episodes), ratio=min(episodes) / min(loops),
                                       median_ratio=statistics.median(ratios), steps=env.episode_actions,
                                       simulated=(env.n_samples - 1) * env.control_dt)
    return out


def vector_scaling(repeats: int, num_envs: int = VECTOR_ENVS) -> dict:
    """N envs on 1 and on 2 threads, a whole episode each in turn (``repeats`` pairs after a warm-up pair)."""
    from hydroarc_mj.envs.vector import TrackVectorEnv

    envs = {t: TrackVectorEnv(num_envs=num_envs, threads=t, residual="pid", action_rate=ACTION_RATE) for t in (1, 2)}
    zero = np.zeros((num_envs, envs[1].n_joints))
    steps = envs[1].envs[0].episode_actions
    totals = {1: [], 2: []}
    for rep in range(repeats + 1):    # the first pair warms up
        for t, venv in envs.items():
            venv.reset(seed=rep)
            time.sleep(PAUSE)
            t0 = time.perf_counter()
            for _ in range(steps):
                venv.step(zero)
            if rep:
                totals[t].append(time.perf_counter() - t0)
    for venv in envs.values():
        venv.close()
    ratios = [a / b for a, b in zip(totals[1], totals[2])]
    one, two = min(totals[1]), min(totals[2])
    return dict(num_envs=num_envs, steps=steps, one=one, two=two, speedup=one / two,
                median_ratio=statistics.median(ratios), env_steps_per_s=num_envs * steps / two)


def report(repeats: int) -> tuple[list[str], list[str]]:
    """(the section's lines, its target lines)."""
    single = single_env_overhead(repeats)
    vec = vector_scaling(repeats)
    lines = [f"Gymnasium envs, case {ENV_CASE}, action_rate {ACTION_RATE:g} Hz, zero actions "
             f"({next(iter(single.values()))['steps']} steps, {next(iter(single.values()))['simulated']:g} s)",
             f"  {'inside':10s} {'closed loop':>12s} {'env episode':>12s} {'overhead':>9s} {'(median pair)':>14s}"]
    for name, r in single.items():
        lines.append(f"  {name:10s} {r['loop']:11.3f}s {r['episode']:11.3f}s {r['ratio'] - 1:+8.1%} "
                     f"{r['median_ratio'] - 1:+13.1%}")
    lines.append("  (closed loop: the same scenario's compiled run, the controller's own or under 0 V; times: the "
                 "fastest of the interleaved repeats, overhead their ratio)")
    lines.append(f"  vector env, N = {vec['num_envs']} (residual PID): 1 thread {vec['one']:.2f} s, 2 threads "
                 f"{vec['two']:.2f} s per episode (fastest of each); x{vec['speedup']:.2f} (median pair "
                 f"x{vec['median_ratio']:.2f}), {vec['env_steps_per_s']:.0f} env steps/s")
    worst = max(r["ratio"] - 1 for r in single.values())
    targets = [f"  env: overhead over the compiled loop <= {worst:+.1%} (<= {TARGETS['env_overhead']:.0%}: "
               f"{'met' if worst <= TARGETS['env_overhead'] else 'NOT met'})",
               f"  vector env: x{vec['speedup']:.2f} on 2 threads (>= {TARGETS['vector_speedup']:g}: "
               f"{'met' if vec['speedup'] >= TARGETS['vector_speedup'] else 'NOT met'})"]
    return lines, targets


DOCS_BLOCK = "env-bench"


def write_docs(root, lines: list[str], targets: list[str], repeats: int) -> None:
    """The section's lines and targets, with the machine and its load, into the env-bench block under ``root``."""
    import os

    import mujoco
    import numba

    from hydroarc_mj.reports.docs_tables import write_block

    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    head = (f"MuJoCo {mujoco.__version__}, numba {numba.__version__}, {os.cpu_count()} cores, {repeats} repeats, "
            f"load average {load} at the end")
    write_block(root, DOCS_BLOCK, "```\n" + "\n".join([head, *lines, "targets", *targets]) + "\n```\n")

