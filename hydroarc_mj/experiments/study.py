"""The paper's comparative study: every selected controller on every selected case, in parallel.

:func:`run_study` runs each controller with each selected gain set (default both: "tuned", the
gains ``hydroarc tune`` found under one budget for every controller, and "paper", the paper's gains and
the baselines' hand-set ones) and writes into its output folder ``<case>-<controller>.npz/.json``
(arrays, metrics) and ``.rrd`` (Rerun recording) per tuned run, ``<case>-<controller>-paper.*`` per
run with paper gains; ``summary.md``, ``summary.csv``, ``summary.json`` (per-joint errors of every run,
the paper's findings marked reproduced or not under each gain set, for the findings whose runs were
selected); the figures ``fig*.png`` (tuned) and ``fig*-paper.png``. A non-empty output folder is
refused unless ``overwrite``.

Runs go to worker processes (MuJoCo's callbacks are global per process); every run of the noise
case uses the same seed, so all controllers read the same noise. A run that diverges or raises is
reported in the summary, never a crashed study.
"""

from __future__ import annotations

import datetime
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from hydroarc_mj.control import registry
from hydroarc_mj.experiments.executor import Executor, run_safely
from hydroarc_mj.replay.recording import record_run
from hydroarc_mj.reports.docs_tables import check_block, study_table, write_block
from hydroarc_mj.reports.figures import write_figures
from hydroarc_mj.reports.findings import paper_findings
from hydroarc_mj.reports.summary import write_summary
from hydroarc_mj.run.build import case_scenario
from hydroarc_mj.run.cases import PAPER_MACHINE, get_case, machine_cases
from hydroarc_mj.run.result import RunResult
from hydroarc_mj.run.warmup import warm_up

# the files a study writes (and overwrite clears): top-level files of the output folder only
STUDY_PATTERNS = ("*-*.npz", "*-*.json", "*-*.rrd", "fig*.png", "summary.md", "summary.csv", "summary.json")


class OutputRefused(ValueError):
    """The output folder holds other files and overwriting was not asked for."""


@dataclass
class StudyReport:
    out: Path
    metrics: dict                 # case -> controller -> RunResult.metrics() (or a failed stand-in)
    findings: list                # hydroarc_mj.reports.findings dicts
    failures: list = field(default_factory=list)   # the runs that raised or failed to record (run_one's dicts)
    info: dict = field(default_factory=dict)
    metrics_by_gain_set: dict = field(default_factory=dict)    # gain set -> case -> controller -> metrics
    findings_by_gain_set: dict = field(default_factory=dict)   # gain set -> findings

    @property
    def raised(self) -> bool:
        """True when a run raised an error (not merely diverged)."""
        return any(r["result"].error for r in self.failures)


STUDY_GAIN_SETS = ("tuned", "paper")   # the first is the headline (figures and files without a suffix)
STUDY_BLOCK = "study-table"   # the docs block of the paper study's table; another machine's: <machine>-study-table


def run_stem(case: str, controller: str, gain_set: str, machine: str = PAPER_MACHINE) -> str:
    """File stem of a study run: ``<case>-<controller>``, with ``-<gain set>`` unless it is the tuned set
    (or the controller has no other)."""
    plain = gain_set == "tuned" or "tuned" not in registry.gain_sets(controller, machine)
    return f"{case}-{controller}" if plain else f"{case}-{controller}-{gain_set}"


class StudyRun(NamedTuple):
    """One run of the study: a paper case, a controller and its resolved gain set, and where it writes."""

    case: str
    controller: str
    gain_set: str
    duration: float | None
    seed: int
    out_dir: str
    record: bool
    machine: str = PAPER_MACHINE


def run_one(task: StudyRun) -> dict:
    """One run where it is scheduled: simulate, save, record. Never raises: a run that raises is a
    :meth:`RunResult.failed <hydroarc_mj.run.result.RunResult.failed>` (its failure says why), a recording
    that fails is named in ``recording_error``."""
    t0 = time.perf_counter()
    key = dict(case=task.case, controller=task.controller, gain_set=task.gain_set)
    try:
        scenario = case_scenario(get_case(task.case, task.machine), task.controller, duration=task.duration,
                                 seed=task.seed, gains=task.gain_set)
    except Exception as exc:   # a broken controller must not take the whole study down
        result = RunResult.failed(task.case, task.controller, exc)
    else:
        result = run_safely(scenario)
    rrd, recording_error = None, None
    if result.t.size:
        stem = run_stem(task.case, task.controller, task.gain_set, task.machine)
        result.save(task.out_dir, stem)
        if task.record:
            try:
                rrd = str(record_run(result, Path(task.out_dir) / f"{stem}.rrd"))
            except Exception as exc:
                recording_error = f"recording failed: {type(exc).__name__}: {exc}"
    return dict(key, result=result, rrd=rrd, wall_s=time.perf_counter() - t0, recording_error=recording_error)


def study_files(out: Path) -> list[Path]:
    return sorted({p for pat in STUDY_PATTERNS for p in out.glob(pat) if p.is_file()})


def prepare_output(out: Path, overwrite: bool) -> None:
    """Make ``out`` ready; OutputRefused when it holds anything and overwrite is off (nothing is touched)."""
    if out.exists() and not out.is_dir():
        raise OutputRefused(f"--out {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            entries = sorted(p.name for p in out.iterdir())
            shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
            raise OutputRefused(f"--out {out} is not empty ({len(entries)} entries: {shown}); refusing to mix new "
                                f"results with old ones. Pass --overwrite to clear the study's files there, or "
                                f"choose another folder.")
        for p in study_files(out):
            p.unlink()
    out.mkdir(parents=True, exist_ok=True)


def run_study(out, cases=None, controllers=None, duration=None, seed: int = 0, jobs: int = 1,
              overwrite: bool = False, record: bool = True, progress: bool = True,
              gain_sets=None, docs=None, machine: str = PAPER_MACHINE) -> StudyReport:
    """Run the study into ``out`` and write its summary and figures (see the module docstring).

    ``gain_sets``: the gain sets to run (default :data:`STUDY_GAIN_SETS`); "tuned" is each controller's
    tuned set where it has one, else its paper set (then run once for both). ``docs``: a checkout's root
    folder, whose README.md and docs/*.md get the study table (:func:`~hydroarc_mj.reports.docs_tables.study_table`)
    from these runs; only the whole study (every paper case, the built-in controllers, both gain sets,
    the whole motion, seed 0) may write it. ``machine``: a shipped machine whose cases
    (``scenarios/<machine>/``, :func:`~hydroarc_mj.run.cases.machine_cases`) are run instead of the paper's;
    the paper's findings are checked on the paper arm only."""
    out = Path(out)
    known = machine_cases(machine)
    cases = list(dict.fromkeys(cases or known))
    ctrls = list(dict.fromkeys(controllers or registry.names()))
    for c in cases:
        if c not in known:
            raise ValueError(f"unknown case {c!r}; choose from {sorted(known)}")
    for c in ctrls:
        registry.factory(c)   # an unknown name is a ValueError listing the registered ones
    sets = list(dict.fromkeys(gain_sets or STUDY_GAIN_SETS))
    resolved = {(gs, c): registry.resolve_gain_set(c, None if gs == "tuned" else gs, machine)[0]
                for gs in sets for c in ctrls}
    block = STUDY_BLOCK if machine == PAPER_MACHINE else f"{machine}-{STUDY_BLOCK}"
    if docs is not None:
        whole = (sorted(cases) == sorted(known) and sorted(ctrls) == registry.builtin_names()
                 and sorted(sets) == sorted(STUDY_GAIN_SETS) and duration is None and seed == 0)
        if not whole:
            raise ValueError("the documentation's study table is written by the whole study only (every case, the "
                             "built-in controllers, both gain sets, the whole motion, seed 0)")
        check_block(docs, block)
    prepare_output(out, overwrite)
    keys = list(dict.fromkeys((case, ctrl, resolved[gs, ctrl]) for gs in sets for case in cases for ctrl in ctrls))
    tasks = [StudyRun(*k, duration, seed, str(out), record, machine) for k in keys]
    t0 = time.perf_counter()
    done = {}
    jobs = max(1, min(int(jobs), len(tasks)))
    if jobs > 1:
        # compile the numba kernels once here (seconds when cached) so the workers load them
        print("study: preparing compiled kernels (about a minute on a fresh checkout, then cached)...",
              file=sys.stderr, flush=True)
        warm_up(ctrls, jobs=jobs)
    from tqdm import tqdm

    # one process: no start-up cost, and controllers registered at run time work; else an embedded
    # LocalCluster of fresh interpreters, one thread each (MuJoCo's callbacks are process-global)
    executor = Executor("serial") if jobs == 1 else Executor("local", workers=jobs)
    desc = "paper study" if machine == PAPER_MACHINE else f"{machine} study"
    with executor, tqdm(total=len(tasks), desc=desc, unit="run", disable=not progress) as bar:
        for task, r in executor.stream(run_one, tasks, window=len(tasks)):
            if isinstance(r, BaseException):   # the executor lost the task (its worker died)
                r = dict(case=task.case, controller=task.controller, gain_set=task.gain_set, rrd=None,
                         result=RunResult.failed(task.case, task.controller, r), wall_s=0.0, recording_error=None)
            done[(r["case"], r["controller"], r["gain_set"])] = r
            bar.set_postfix_str(f"{r['case']}-{r['controller']} {r['gain_set']}")
            bar.update()
    run_wall = time.perf_counter() - t0

    failures = [r for r in (done[k] for k in keys) if r["result"].error or r["recording_error"]]
    by_set, findings_by_set, figures = {}, {}, []
    for gs in sets:
        metrics, runs = {}, {}
        for case in cases:   # keep the order asked for, not of completion
            for ctrl in ctrls:
                r = done[(case, ctrl, resolved[gs, ctrl])]
                metrics.setdefault(case, {})[ctrl] = r["result"].metrics()
                if r["result"].t.size:
                    runs.setdefault(case, {})[ctrl] = r["result"]
        by_set[gs], findings_by_set[gs] = metrics, paper_findings(metrics) if machine == PAPER_MACHINE else []
        figures += write_figures(runs, out, suffix="" if gs == sets[0] else f"-{gs}")
    metrics, findings = by_set[sets[0]], findings_by_set[sets[0]]
    wall = time.perf_counter() - t0
    rrds = sorted(out.glob("*.rrd"))
    info = {"date": datetime.datetime.now().isoformat(timespec="seconds"),
            "duration": "full reference motion" if duration is None else f"{duration} s",
            "machine": machine, "seed": seed, "jobs": jobs, "cases": cases, "controllers": ctrls, "gain_sets": sets,
            "runs": len(tasks),
            "wall_time_s": wall, "runs_wall_time_s": run_wall,
            "recording_bytes": {p.name: p.stat().st_size for p in rrds},
            "files": sorted(p.name for p in study_files(out)) + ["summary.md", "summary.csv", "summary.json"]}
    info["files"] = sorted(set(info["files"]) | {p.name for p in figures})
    write_summary(out, by_set, findings_by_set, info)
    if docs is not None:
        info["docs_written"] = [str(p) for p in write_block(docs, block, study_table(by_set))]
    return StudyReport(out, metrics, findings, failures, info, by_set, findings_by_set)
