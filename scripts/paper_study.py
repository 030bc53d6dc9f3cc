#!/usr/bin/env python
"""The paper's comparative study: every selected controller on every selected case, in parallel.

    python scripts/paper_study.py --out results/
    python scripts/paper_study.py --out /tmp/quick --case no_load --controller observer overparam --duration 2

Writes into ``--out``: ``<case>-<controller>.npz/.json`` (arrays, metrics) and ``.rrd`` (rerun recording,
replay with ``rerun <file>.rrd``) per run; ``summary.md``, ``summary.csv``, ``summary.json`` (per-joint
errors of every run, the paper's findings marked reproduced or not, for the findings whose runs were
selected); the figures ``fig*.png``. A non-empty output folder is refused unless ``--overwrite``.

Runs go to worker processes (MuJoCo's Python callbacks are global per process); every run of the
noise case uses the same ``--seed``, so all controllers read the same noise. A run that diverges is
reported in the summary. Exit status: 0 when every run finished (diverged or not), 1 when a run
raised an error (reported in the summary too), 2 for bad arguments or a refused output folder.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import datetime
import json
import math
import multiprocessing
import os
import sys
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

import controllers  # noqa: E402
from hydroarc_mj.cases import CASES  # noqa: E402
from hydroarc_mj.params import JOINT_NAMES  # noqa: E402

# the files a study writes (and --overwrite clears): top-level files of the output folder only
STUDY_PATTERNS = ("*-*.npz", "*-*.json", "*-*.rrd", "fig*.png", "summary.md", "summary.csv", "summary.json")
ERROR_KEY = "max_abs_e_after_0.5s"


# ------------------------------------------------------------------------------------------- worker
def run_one(case: str, controller: str, duration, seed: int, out_dir: str, record: bool) -> dict:
    """One run in a worker process: simulate, save, record. Never raises (errors are returned)."""
    from hydroarc_mj.simulation import run_case

    t0 = time.perf_counter()
    try:
        result = run_case(case, controller, duration=duration, seed=seed)
    except Exception as exc:  # a broken controller must not take the whole study down
        return dict(case=case, controller=controller, result=None, rrd=None, wall_s=time.perf_counter() - t0,
                    error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    result.save(out_dir)
    rrd, error = None, None
    if record and result.t.size:
        from hydroarc_mj.recording import record_run

        try:
            rrd = str(record_run(result, Path(out_dir) / f"{case}-{controller}.rrd"))
        except Exception as exc:
            error = f"recording failed: {type(exc).__name__}: {exc}"
    return dict(case=case, controller=controller, result=result, rrd=rrd, wall_s=time.perf_counter() - t0,
                error=error, traceback=None)


# ------------------------------------------------------------------------------------------- folder
def study_files(out: Path) -> list[Path]:
    return sorted({p for pat in STUDY_PATTERNS for p in out.glob(pat) if p.is_file()})


def prepare_output(out: Path, overwrite: bool) -> str | None:
    """Make ``out`` ready; returns a refusal message when it holds anything and overwrite is off."""
    if out.exists() and not out.is_dir():
        return f"--out {out} exists and is not a folder"
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            entries = sorted(p.name for p in out.iterdir())
            shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
            return (f"--out {out} is not empty ({len(entries)} entries: {shown}); refusing to mix new results "
                    f"with old ones. Pass --overwrite to clear the study's files there, or choose another folder.")
        for p in study_files(out):
            p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    return None


# ------------------------------------------------------------------------------------------- summary
def failed_metrics(case: str, controller: str, error: str) -> dict:
    """Metrics stand-in for a run that raised, so that findings using it read 'not reproduced'."""
    nan3 = [float("nan")] * 3
    return {"case": case, "controller": controller, "joints": list(JOINT_NAMES), "max_abs_e": nan3,
            "rms_e": nan3, ERROR_KEY: nan3, "u_total_variation_per_s": nan3, "duration": 0.0, "samples": 0,
            "wall_time_s": 0.0, "diverged": f"run failed: {error}", "cavitation_samples": 0, "failed": True}


def _clean(obj):
    """NaN/inf -> None and numpy scalars -> Python, so that summary.json is strict JSON."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _fmt(v, scale: float = 1.0, digits: int = 3) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v * scale:.{digits}g}"


def _status(m: dict) -> str:
    if m.get("failed"):
        return "FAILED: " + str(m["diverged"]).removeprefix("run failed: ")
    if m.get("diverged"):
        return f"DIVERGED at {m['duration']:.3f} s: {m['diverged']}"
    return "ok"


def _finding_numbers(f: dict) -> str:
    parts = []
    for k, v in f["measured"].items():
        if isinstance(v, dict) and k != "diverged":
            parts.append(f"{k} = " + ", ".join(f"{j} {_fmt(x)}" for j, x in v.items()))
        elif k != "diverged":
            parts.append(f"{k} = {_fmt(v)}")
    if "diverged" in f["measured"]:
        parts.append("runs diverged/failed: " + ", ".join(f["measured"]["diverged"]))
    return "; ".join(parts)


def write_summary(out: Path, metrics: dict, findings: list, info: dict) -> list[Path]:
    md = ["# hydroarc paper study", "",
          f"{info['date']}; duration {info['duration']}; seed {info['seed']}; {info['jobs']} worker processes; "
          f"wall time {info['wall_time_s']:.1f} s.", "",
          "Tracking error e = q - q_d in mrad; after 0.5 s: the maximum over t >= 0.5 s (what the findings use); "
          "u TV: total variation of the valve command per second [V/s].", ""]
    for case, by_ctrl in metrics.items():
        md += [f"## {case}: {CASES[case].description}", "",
               "| controller | max\\|e\\| after 0.5 s (swing, boom, stick) | max\\|e\\| | RMS e | u TV swing, boom, stick "
               "| cavitation samples | run wall [s] | status |",
               "|---|---|---|---|---|---|---|---|"]
        for ctrl, m in by_ctrl.items():
            j3 = lambda key, s=1e3: ", ".join(_fmt(v, s) for v in m[key])
            md.append(f"| {ctrl} | {j3(ERROR_KEY)} | {j3('max_abs_e')} | {j3('rms_e')} | "
                      f"{j3('u_total_variation_per_s', 1.0)} | {m.get('cavitation_samples', 0)} | "
                      f"{_fmt(m.get('wall_time_s'), 1.0)} | {_status(m)} |")
        md.append("")
    md += ["## Findings of the paper", ""]
    if not findings:
        md.append("None of the paper's findings can be checked with the selected runs.")
    n_ok = sum(f["reproduced"] for f in findings)
    if findings:
        md += [f"{n_ok} of {len(findings)} reproduced.", ""]
    for f in findings:
        md.append(f"- **{'reproduced' if f['reproduced'] else 'NOT reproduced'}** ({f['case']}) {f['claim']}.  ")
        md.append(f"  {_finding_numbers(f)}")
    per_run = [f for f in info["files"] if f.endswith((".npz", ".rrd")) or (f.endswith(".json") and "-" in f)]
    md += ["", "## Files", "",
           f"- per run: `<case>-<controller>.npz` (arrays), `.json` (metrics), `.rrd` (rerun recording: "
           f"`rerun <case>-<controller>.rrd`); {len(per_run)} files",
           ] + [f"- {f}" for f in info["files"] if f not in per_run] + [""]
    md_path = out / "summary.md"
    md_path.write_text("\n".join(md))

    csv_path = out / "summary.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "controller", "joint", "max_abs_e_rad", "max_abs_e_after_0.5s_rad", "rms_e_rad",
                    "u_total_variation_per_s", "cavitation_samples", "duration_s", "status"])
        for case, by_ctrl in metrics.items():
            for ctrl, m in by_ctrl.items():
                for j, joint in enumerate(JOINT_NAMES):
                    w.writerow([case, ctrl, joint, m["max_abs_e"][j], m[ERROR_KEY][j], m["rms_e"][j],
                                m["u_total_variation_per_s"][j], m.get("cavitation_samples", 0),
                                m.get("duration"), _status(m)])

    json_path = out / "summary.json"
    json_path.write_text(json.dumps(_clean({"study": info, "runs": metrics, "findings": findings}), indent=2))
    return [md_path, csv_path, json_path]


# ------------------------------------------------------------------------------------------- main
def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"duration must be a number of seconds > 0; got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"duration must be a finite number of seconds > 0; got {text!r}")
    return v


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"jobs must be an integer >= 1; got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"jobs must be an integer >= 1; got {v}")
    return v


def parser() -> argparse.ArgumentParser:
    names = controllers.names()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: results)")
    p.add_argument("--case", nargs="+", action="extend", choices=list(CASES), help="cases (default: all)")
    p.add_argument("--controller", nargs="+", action="extend", choices=names, help="controllers (default: all)")
    p.add_argument("--duration", type=positive_float, default=None,
                   help="simulated time per run [s] (default: the whole reference motion)")
    p.add_argument("--seed", type=int, default=0, help="seed of the measurement noise")
    p.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1,
                   help="worker processes (default: cores); 1 runs everything in this process")
    p.add_argument("--overwrite", action="store_true", help="clear the study's files in a non-empty --out first")
    p.add_argument("--no-record", action="store_true", help="skip the rerun recordings")
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    cases = list(dict.fromkeys(args.case or CASES))
    ctrls = list(dict.fromkeys(args.controller or controllers.names()))
    out = args.out
    refusal = prepare_output(out, args.overwrite)
    if refusal:
        print(f"paper_study: {refusal}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    from hydroarc_mj.figures import write_figures
    from hydroarc_mj.findings import paper_findings

    tasks = [(case, ctrl) for case in cases for ctrl in ctrls]
    t0 = time.perf_counter()
    done = {}
    jobs = min(args.jobs, len(tasks))
    run_args = (args.duration, args.seed, str(out), not args.no_record)
    if jobs > 1:
        # compile the numba kernels once here (seconds when cached) so the workers load them
        from hydroarc_mj.simulation import warm_up

        print("paper_study: preparing compiled kernels (about a minute on a fresh checkout, then cached)...",
              file=sys.stderr, flush=True)
        warm_up(ctrls, jobs=jobs)
    with tqdm(total=len(tasks), desc="paper study", unit="run") as bar:
        def finished(r):
            done[(r["case"], r["controller"])] = r
            bar.set_postfix_str(f"{r['case']}-{r['controller']}")
            bar.update()

        if jobs == 1:   # in this process: no start-up cost, and controllers registered at run time work
            for case, ctrl in tasks:
                finished(run_one(case, ctrl, *run_args))
        else:
            # spawn: fresh interpreters, no state (callbacks, threads) inherited from this process
            ctx = multiprocessing.get_context("spawn")
            with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
                futures = [pool.submit(run_one, case, ctrl, *run_args) for case, ctrl in tasks]
                for fut in cf.as_completed(futures):
                    finished(fut.result())
    run_wall = time.perf_counter() - t0

    metrics, runs, failures = {}, {}, []
    for case, ctrl in tasks:   # keep the order of the command line, not of completion
        r = done[(case, ctrl)]
        if r["result"] is None:
            failures.append(r)
            metrics.setdefault(case, {})[ctrl] = failed_metrics(case, ctrl, r["error"])
            continue
        metrics.setdefault(case, {})[ctrl] = r["result"].metrics()
        runs.setdefault(case, {})[ctrl] = r["result"]
        if r["error"]:
            failures.append(r)
    findings = paper_findings(metrics)
    figures = write_figures(runs, out)
    wall = time.perf_counter() - t0
    rrds = sorted(out.glob("*.rrd"))
    info = {"date": datetime.datetime.now().isoformat(timespec="seconds"),
            "duration": "full reference motion" if args.duration is None else f"{args.duration} s",
            "seed": args.seed, "jobs": jobs, "cases": cases, "controllers": ctrls,
            "wall_time_s": wall, "runs_wall_time_s": run_wall,
            "recording_bytes": {p.name: p.stat().st_size for p in rrds},
            "files": sorted(p.name for p in study_files(out)) + ["summary.md", "summary.csv", "summary.json"]}
    info["files"] = sorted(set(info["files"]) | {p.name for p in figures})
    write_summary(out, metrics, findings, info)

    for r in failures:
        print(f"paper_study: {r['case']}-{r['controller']}: {r['error']}", file=sys.stderr)
        if r.get("traceback"):
            print(r["traceback"], file=sys.stderr)
    for case, by_ctrl in metrics.items():
        for ctrl, m in by_ctrl.items():
            if m.get("diverged") and not m.get("failed"):
                print(f"paper_study: {case}-{ctrl} diverged: {m['diverged']}", file=sys.stderr)
    for f in findings:
        print(f"[{'reproduced' if f['reproduced'] else 'NOT reproduced'}] {f['claim']}")
    total_mb = sum(p.stat().st_size for p in rrds) / 1e6
    print(f"{len(tasks)} runs in {wall:.1f} s (runs {run_wall:.1f} s, {info['jobs']} processes); "
          f"{len(rrds)} recordings, {total_mb:.1f} MB; summary in {out / 'summary.md'}")
    return 1 if any(r["result"] is None for r in failures) else 0


if __name__ == "__main__":
    sys.exit(main())
