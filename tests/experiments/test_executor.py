"""The one executor: serial, threads and an embedded Dask cluster give the same runs bit for bit, and a
failing run is a result carrying its failure record, never a lost batch."""

from __future__ import annotations

import numpy as np
import pytest

from hydroarc_mj.experiments.executor import Executor, ExecutorError, run_safely, run_scenarios
from hydroarc_mj.run.build import case_scenario
from hydroarc_mj.run.cases import get_case
from hydroarc_mj.run.result import Failure, RunResult

ARRAYS = ("t", "q", "qd", "u", "P1", "P2", "F", "q_meas", "theta_hat", "V_cav")


def assert_same_run(a: RunResult, b: RunResult) -> None:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, (name, x.shape, y.shape)
        assert np.array_equal(x, y, equal_nan=True), name
    assert (a.failure is None) == (b.failure is None)
    if a.failure is not None:
        fa, fb = a.failure, b.failure
        assert (fa.kind, fa.error_type, fa.t) == (fb.kind, fb.error_type, fb.t)
        if a.failure.kind != "error":   # an error's message may name what that process has registered
            assert a.diverged == b.diverged and a.failure == b.failure


@pytest.fixture(scope="module")
def batch(params):
    """Six runs: three that run through, one that diverges, one that raises (no controller named), one more."""
    return [case_scenario("load", "observer", duration=0.4), case_scenario("no_load", "overparam", duration=0.4),
            case_scenario("noise", "independent", duration=0.4, seed=3),
            case_scenario("no_load", "pid", duration=0.2, params=params.replace(beta_e=1e16)),
            get_case("no_load"), case_scenario("load", "pid", duration=0.4)]


@pytest.fixture(scope="module")
def serial_results(batch):
    return run_scenarios(batch)


def test_threads_equal_the_runs_one_by_one(batch, serial_results):
    """Every run comes back, in order: bit-identical to serial runs, a diverging run with what it logged
    and where it stopped, a raising run as a failed result; two arms with different payloads side by side."""
    with Executor("threads", workers=2) as ex:
        threaded = run_scenarios(batch, ex)
    assert len(threaded) == len(batch)
    for a, b in zip(threaded, serial_results):
        assert_same_run(a, b)
    assert [r.failure is None for r in threaded] == [True, True, True, False, False, True]
    diverged = threaded[3]
    assert diverged.failure.kind == "diverged" and diverged.failure.error_type == "SimulationDiverged"
    assert "diverged at t =" in diverged.diverged and diverged.t.size > 0
    assert 0.0 < diverged.failure.t <= 0.2 and set(diverged.failure.state) == {"q", "qd", "P1", "P2"}
    raised = threaded[4]
    assert raised.failure.kind == "error" and raised.t.size == 0
    assert raised.error.startswith("ScenarioError: controller.name: required")
    m = raised.metrics()
    assert m["failed"] and m["samples"] == 0 and "run failed" in m["diverged"]
    assert m["failure"]["kind"] == "error" and m["failure"]["t"] is None


@pytest.mark.slow
def test_a_local_dask_cluster_equals_the_runs_one_by_one(batch, serial_results):
    with Executor("local", workers=2) as ex:
        assert ex.start_s is not None and ex.slots == 2
        on_dask = run_scenarios(batch, ex)
    for a, b in zip(on_dask, serial_results):
        assert_same_run(a, b)


def test_stream_yields_every_item_once_whatever_the_order():
    with Executor("threads", workers=2) as ex:
        got = dict(ex.stream(lambda x: x * x, range(20), window=3))
    assert got == {x: x * x for x in range(20)}


def test_stream_hands_back_a_task_that_raised_as_its_exception():
    def f(x):
        if x == 2:
            raise RuntimeError("lost")
        return x

    with Executor("threads", workers=2) as ex:
        got = dict(ex.stream(f, range(4)))
    assert isinstance(got[2], RuntimeError) and [got[k] for k in (0, 1, 3)] == [0, 1, 3]


@pytest.mark.parametrize("kwargs, match", [
    (dict(kind="gpu"), "kind must be one of"),
    (dict(kind="scheduler"), "needs the scheduler's address"),
    (dict(kind="local", workers=0), "workers must be an integer >= 1"),
    (dict(kind="local", threads=1.5), "threads must be an integer >= 1"),
])
def test_bad_executor_options_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Executor(**kwargs)


def test_an_unreachable_scheduler_is_an_executor_error():
    """After the connect timeout (CONNECT_TIMEOUT_S by default; 2 s here, to keep the suite short)."""
    with pytest.raises(ExecutorError, match="cannot reach the Dask scheduler tcp://127.0.0.1:9"):
        with Executor("scheduler", scheduler="tcp://127.0.0.1:9", connect_timeout=2.0):
            pass


def test_a_cluster_executor_outside_a_with_block_refuses():
    with pytest.raises(ExecutorError, match="not started"):
        Executor("local").map(abs, [1, 2])


def test_run_safely_turns_an_exception_into_the_failure_record():
    r = run_safely(get_case("load"))
    assert r.failure.kind == "error" and r.failure.error_type == "ScenarioError" and r.case == "load"
    assert r.failure.detail.startswith("Traceback") and "required" in r.failure.message


def test_failure_kinds_are_checked():
    with pytest.raises(ValueError, match="Failure.kind must be one of"):
        Failure("oops", "X", "y")
    f = Failure.from_exception(KeyError("k"), with_traceback=False)
    assert (f.kind, f.text, f.t, f.state) == ("error", "KeyError: 'k'", None, None)
