"""Shared fixtures: the parameter set and an arm factory (python-control habit: small, explicit)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from hydroarc_mj import ArmParams, HydraulicArm, default_params  # noqa: E402
from hydroarc_mj.control import registry  # noqa: E402
from hydroarc_mj.run.cases import CASES  # noqa: E402


@pytest.fixture(scope="session")
def params() -> ArmParams:
    return default_params()


@pytest.fixture(scope="session")
def frictionless(params) -> ArmParams:
    """No Coulomb and no viscous cylinder friction (what a smooth model or an energy balance needs)."""
    return params.replace(coulomb_friction=(0.0, 0.0, 0.0), viscous_friction=(0.0, 0.0, 0.0))


@pytest.fixture
def make_arm(params):
    """``make_arm(payload=0.0, params=None, timestep=None)`` -> a fresh HydraulicArm."""

    def make(payload: float = 0.0, params_: ArmParams | None = None, timestep: float | None = None,
             **changes) -> HydraulicArm:
        p = params if params_ is None else params_
        if changes:
            p = p.replace(**changes)
        return HydraulicArm(payload=payload, params=p, timestep=timestep)

    return make


STUDY_CASES = tuple(CASES)
STUDY_CONTROLLERS = tuple(registry.builtin_names())


def _study_run(job):
    from hydroarc_mj.run.build import run_case

    case, controller, *gains = job
    return run_case(case, controller, gains=gains[0] if gains else "paper")


@pytest.fixture(scope="session")
def study_runs():
    """The paper study's closed-loop runs (every built-in controller on every case), once per test session,
    two at a time. ``study_runs[case, controller]`` -> RunResult."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    from hydroarc_mj.run.warmup import warm_up

    warm_up(STUDY_CONTROLLERS)  # compile once here; the forked workers inherit the compiled kernels
    jobs = [(c, k) for c in STUDY_CASES for k in STUDY_CONTROLLERS]
    with ProcessPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1))) as pool:
        return dict(zip(jobs, pool.map(_study_run, jobs)))


@pytest.fixture(scope="session")
def tuned_study_runs():
    """The study's runs with the tuned gains (controllers/tuned_gains.toml), ``[case, controller]``."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    from hydroarc_mj.run.warmup import warm_up

    warm_up(STUDY_CONTROLLERS)
    jobs = [(c, k, "tuned") for c in STUDY_CASES for k in STUDY_CONTROLLERS]
    with ProcessPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1))) as pool:
        return {job[:2]: r for job, r in zip(jobs, pool.map(_study_run, jobs))}
