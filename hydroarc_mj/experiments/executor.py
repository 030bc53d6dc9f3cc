"""The one executor: where a batch of independent tasks runs, for the study, sweeps, tuning, the
comparison and the benchmarks alike.

* ``serial``: one after another in this process (no start-up cost; controllers registered at run
  time with :func:`~hydroarc_mj.control.registry.register` work);
* ``threads``: this process, on threads. A run of a built-in controller is one GIL-free compiled
  call and the hydraulic callbacks keep no state, so runs proceed side by side; model building and
  Python controllers take turns on the GIL. Results are bit-identical to a serial run;
* ``local``: an embedded Dask ``LocalCluster`` of ``workers`` processes x ``threads`` threads
  (spawned interpreters: MuJoCo's callbacks are process-global, nothing is inherited);
* ``scheduler``: an existing Dask cluster by address (``tcp://host:port``).

:meth:`Executor.map` returns results in the order of the inputs; :meth:`Executor.stream` yields them as
they finish, with a bounded number in flight (a sweep of thousands of runs does not queue them all).
A task that raises inside the worker is the caller's to turn into a row: the functions given here
(:func:`run_safely`, the study's and sweep's tasks) never raise for a failing run; the
failure is a :class:`~hydroarc_mj.run.result.Failure` in the result. A task lost by the executor itself
(a worker killed) comes back from :meth:`stream` as the exception, never a lost batch.
"""

from __future__ import annotations

import itertools
import logging
import os
import time
from collections.abc import Callable, Iterable, Iterator

KINDS = ("serial", "threads", "local", "scheduler")
WINDOW_PER_THREAD = 2  # tasks in flight per worker thread: each has the next one queued, the rest wait here


class ExecutorError(RuntimeError):
    """The executor could not start (e.g. its scheduler cannot be reached)."""


def available_cores() -> int:
    """The cores this process may run on (its affinity mask, else os.cpu_count())."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


CONNECT_TIMEOUT_S = 30.0   # how long a run waits for a scheduler's address to answer before it is an ExecutorError


class Executor:
    """Runs independent tasks (module docstring). Use it as a context manager: a cluster starts on
    entry and is closed on exit; ``serial`` and ``threads`` start nothing.

    >>> with Executor("serial") as ex:
    ...     ex.map(abs, [-1, 2, -3])
    [1, 2, 3]
    """

    def __init__(self, kind: str = "serial", workers: int | None = None, threads: int = 1,
                 scheduler: str | None = None, connect_timeout: float = CONNECT_TIMEOUT_S):
        if kind not in KINDS:
            raise ValueError(f"executor kind must be one of {KINDS}; got {kind!r}")
        if kind == "scheduler" and not scheduler:
            raise ValueError("executor kind 'scheduler' needs the scheduler's address (tcp://host:port)")
        for name, value in (("workers", workers), ("threads", threads)):
            if value is not None and not (isinstance(value, int) and value >= 1):
                raise ValueError(f"executor {name} must be an integer >= 1; got {value!r}")
        if not (connect_timeout > 0):
            raise ValueError(f"executor connect_timeout must be > 0 s; got {connect_timeout!r}")
        self.kind, self.scheduler, self.connect_timeout = kind, scheduler, float(connect_timeout)
        self.workers = available_cores() if workers is None else workers
        self.threads = threads if kind != "threads" else (workers or available_cores())
        self.client = None
        self._cluster = None
        self._pool = None
        self.start_s: float | None = None   # seconds it took to start the cluster (None: nothing started)

    @classmethod
    def choose(cls, serial: bool = False, scheduler: str | None = None, workers: int | None = None,
               threads: int = 1) -> Executor:
        """The executor a command's options name: ``--serial``, ``--scheduler ADDRESS`` or the embedded
        LocalCluster of ``--workers`` processes (default: the cores) x ``threads`` threads."""
        if serial:
            return cls("serial")
        if scheduler:
            return cls("scheduler", scheduler=scheduler)
        return cls("local", workers=workers, threads=threads)

    def describe(self) -> str:
        if self.kind == "serial":
            return "this process"
        if self.kind == "threads":
            return f"this process, {self.threads} threads"
        if self.kind == "scheduler":
            return str(self.scheduler)
        return f"LocalCluster of {self.workers} processes x {self.threads} threads"

    # ------------------------------------------------------------------------------ life cycle
    def __enter__(self) -> Executor:
        t0 = time.perf_counter()
        if self.kind == "threads":
            from concurrent.futures import ThreadPoolExecutor

            from hydroarc_mj.arm import callbacks

            callbacks.install()   # once here rather than racing in the first runs
            self._pool = ThreadPoolExecutor(max_workers=self.threads)
        elif self.kind in ("local", "scheduler"):
            from distributed import Client, LocalCluster

            try:
                if self.kind == "scheduler":
                    self.client = Client(self.scheduler, timeout=f"{self.connect_timeout}s")
                else:
                    self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=self.threads,
                                                 processes=True, dashboard_address=None,
                                                 silence_logs=logging.ERROR)
                    self.client = Client(self._cluster)
            except (OSError, TimeoutError) as exc:
                self.close()
                raise ExecutorError(f"cannot reach the Dask scheduler {self.scheduler or '(LocalCluster)'}: "
                                    f"{type(exc).__name__}: {exc}") from None
            self.start_s = time.perf_counter() - t0
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        if self.client is not None:
            self.client.close()
            self.client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    @property
    def slots(self) -> int:
        """Tasks that run at once."""
        if self.client is not None:
            return max(1, sum(self.client.nthreads().values()))
        return self.threads if self.kind == "threads" else 1

    # ------------------------------------------------------------------------------ running
    def map(self, fn: Callable, items: Iterable) -> list:
        """``[fn(x) for x in items]``, on this executor, in the order of ``items``."""
        items = list(items)
        if self.kind == "serial" or len(items) <= 1 and self.client is None:
            return [fn(x) for x in items]
        if self._pool is not None:
            return list(self._pool.map(fn, items))
        self._require_started()
        return self.client.gather(self.client.map(fn, items, pure=False))

    def stream(self, fn: Callable, items: Iterable, key: Callable | None = None, retries: int = 0,
               window: int | None = None) -> Iterator[tuple]:
        """(item, fn(item)) as each finishes, at most ``window`` in flight (default: two per slot).
        On Dask, ``key(item)`` names the task and ``retries`` re-runs a task whose worker died; a task
        the cluster gave up on comes back as (item, the exception)."""
        if self.kind == "serial":
            for x in items:
                yield x, fn(x)
            return
        if self._pool is not None:
            yield from self._stream_threads(fn, items, window)
            return
        self._require_started()
        from distributed import as_completed

        pending = iter(items)
        inflight: dict = {}
        done = as_completed(with_results=True, raise_errors=False)

        def room() -> int:
            return (window or max(2, WINDOW_PER_THREAD * self.slots)) - len(inflight)

        def submit(n: int) -> None:
            for x in itertools.islice(pending, max(0, n)):
                kw = {"key": key(x)} if key is not None else {}
                fut = self.client.submit(fn, x, pure=False, retries=retries, **kw)
                inflight[fut.key] = x
                done.add(fut)

        submit(room())
        for fut, result in done:
            x = inflight.pop(fut.key)
            yield x, result
            fut.release()
            submit(room())

    def _stream_threads(self, fn, items, window):
        from concurrent.futures import FIRST_COMPLETED, wait

        pending = iter(items)
        inflight: dict = {}
        limit = window or max(2, WINDOW_PER_THREAD * self.threads)
        for x in itertools.islice(pending, limit):
            inflight[self._pool.submit(fn, x)] = x
        while inflight:
            finished, _ = wait(inflight, return_when=FIRST_COMPLETED)
            for fut in finished:
                x = inflight.pop(fut)
                exc = fut.exception()
                yield x, exc if exc is not None else fut.result()
            for x in itertools.islice(pending, limit - len(inflight)):
                inflight[self._pool.submit(fn, x)] = x

    def _require_started(self) -> None:
        if self.client is None:
            raise ExecutorError(f"the {self.kind} executor is not started: use it in a with block")

    def run_on_workers(self, fn: Callable) -> dict:
        """``fn()`` on every Dask worker (worker address -> result); {} without a cluster."""
        return {} if self.client is None else self.client.run(fn)


def run_safely(scenario):
    """One run of a validated :class:`~hydroarc_mj.run.scenario.Scenario` where it is scheduled (a
    Scenario pickles as data and is not validated again there): its
    :class:`~hydroarc_mj.run.result.RunResult`, or :meth:`RunResult.failed
    <hydroarc_mj.run.result.RunResult.failed>` carrying the :class:`~hydroarc_mj.run.result.Failure` if it
    raised; never raises."""
    from hydroarc_mj.run.build import run_scenario
    from hydroarc_mj.run.result import RunResult

    try:
        return run_scenario(scenario)
    except Exception as exc:   # one broken run must not take the batch down
        return RunResult.failed(scenario.name, scenario.controller.name or "?", exc)


def run_scenarios(scenarios, executor: Executor | None = None) -> list:
    """Every scenario's RunResult, in order, on ``executor`` (default: serial). A run that diverges is a
    result with its failure and what it logged, a run that raises a :meth:`RunResult.failed
    <hydroarc_mj.run.result.RunResult.failed>`: the batch itself does not raise for either.

    Each run builds its own MjModel/MjData and controller; a serial, threaded or Dask batch gives the
    same numbers bit for bit."""
    scenarios = list(scenarios)
    if executor is None:
        return [run_safely(s) for s in scenarios]
    return executor.map(run_safely, scenarios)
