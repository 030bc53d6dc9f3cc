"""Compiling (or loading from numba's disk cache) every kernel a set of controllers' runs use, before
worker processes start, so that they load the cache instead of compiling side by side."""

from __future__ import annotations

import time

import numpy as np

from hydroarc_mj.arm.params import default_params
from hydroarc_mj.arm.plant import HydraulicArm
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import Measurement, nominal_model
from hydroarc_mj.run import loop
from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.loop import LOG_ROWS, LoopLog, LoopRun
from hydroarc_mj.run.motion import ReferenceMotion
from hydroarc_mj.run.simulate import CONTROL_DT, PLANT_DT, simulate, substeps


def _warm_up_one(name: str) -> None:
    run_case("no_load", name, duration=3 * CONTROL_DT)


_PLANT = "<plant>"  # the warm-up task that compiles the plant side alone (an open-loop run)


def _warm_up_plant() -> None:
    from hydroarc_mj.control.controller import OpenLoop
    from hydroarc_mj.run.motion import Hold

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
    run = LoopRun(n, substeps(CONTROL_DT, PLANT_DT), CONTROL_DT, reference.args(), np.zeros((0, 12)), 0.0,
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
