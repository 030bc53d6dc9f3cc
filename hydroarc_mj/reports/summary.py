"""The study's report: summary.md (tables and the findings claim by claim), summary.csv, summary.json.

The joints (the per-joint numbers of the tables, the CSV's rows) are each run's own, from its metrics'
``joints``: a study of any machine. The study's ``info["machine"]`` (absent: the paper arm) names it."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from hydroarc_mj.run.cases import PAPER_MACHINE, get_case
from hydroarc_mj.run.result import ERROR_KEY, SETTLE_TIME, TV_KEY


def strict_json(obj):
    """NaN/inf -> None and numpy scalars -> Python, so that summary.json is strict JSON."""
    if isinstance(obj, dict):
        return {str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _fmt(v, scale: float = 1.0, digits: int = 3) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v * scale:.{digits}g}"


def metric_joints(m: dict) -> list[str]:
    """The joint names of a run's metrics (``joints``; metrics without them: ``joint 1``, ... by the number
    of per-joint values)."""
    if m.get("joints"):
        return [str(j) for j in m["joints"]]
    return [f"joint {k + 1}" for k in range(len(m.get(ERROR_KEY) or m.get("max_abs_e") or ()))]


def _case_joints(by_ctrl: dict) -> list[str]:
    """The joints of a case's runs (controller -> metrics), in order, every run's (one machine: the same)."""
    return list(dict.fromkeys(j for m in by_ctrl.values() for j in metric_joints(m)))


def case_description(case: str, machine: str = PAPER_MACHINE) -> str:
    """A case's description from its scenario file (a shipped machine's case), else its name."""
    try:
        return get_case(case, machine).description
    except (ValueError, TypeError):
        return case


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


def _findings_md(findings: list) -> list[str]:
    if not findings:
        return ["None of the paper's findings can be checked with the selected runs.", ""]
    md = [f"{sum(f['reproduced'] for f in findings)} of {len(findings)} reproduced.", ""]
    for f in findings:
        md.append(f"- **{'reproduced' if f['reproduced'] else 'NOT reproduced'}** ({f['case']}) {f['claim']}.  ")
        md.append(f"  {_finding_numbers(f)}")
    return md + [""]


def write_summary(out: Path, metrics_by_set: dict, findings_by_set: dict, info: dict) -> list[Path]:
    """summary.md/.csv/.json of a study: ``metrics_by_set`` gain set -> case -> controller -> metrics,
    ``findings_by_set`` gain set -> findings; the first gain set is the headline."""
    sets = list(metrics_by_set)
    headline = sets[0]
    machine = info.get("machine") or PAPER_MACHINE
    paper = machine == PAPER_MACHINE
    md = ["# hydroarc paper study" if paper else f"# hydroarc study: {machine}", "",
          f"{info['date']}; duration {info['duration']}; seed {info['seed']}; {info['jobs']} worker processes; "
          f"wall time {info['wall_time_s']:.1f} s; gain sets: {', '.join(sets)}.", "",
          f"Tracking error e = q - q_d in mrad; after {SETTLE_TIME:g} s: the maximum over t >= {SETTLE_TIME:g} s "
          "(what the findings use); "
          "u TV: total variation of the valve command per second [V/s]. Gains: tuned = each controller's "
          "gains from `hydroarc tune` (one trial budget and one set of constraints for every controller, "
          "controllers/tuned_gains.toml), paper = the paper's gains (the baselines' hand-set ones).", ""]
    for case in metrics_by_set[headline]:
        joints = ", ".join(_case_joints(metrics_by_set[headline][case]))
        md += [f"## {case}: {case_description(case, machine)}", "",
               f"| controller | gains | max\\|e\\| after {SETTLE_TIME:g} s ({joints}) | max\\|e\\| | RMS e "
               f"| u TV {joints} "
               "| cavitation samples | run wall [s] | status |",
               "|---|---|---|---|---|---|---|---|---|"]
        for ctrl in metrics_by_set[headline][case]:
            for gs in sets:
                m = metrics_by_set[gs][case][ctrl]
                j3 = lambda key, s=1e3, m=m: ", ".join(_fmt(v, s) for v in m[key])
                md.append(f"| {ctrl} | {m.get('gain_set') or gs} | {j3(ERROR_KEY)} | {j3('max_abs_e')} | "
                          f"{j3('rms_e')} | {j3(TV_KEY, 1.0)} | {m.get('cavitation_samples', 0)} | "
                          f"{_fmt(m.get('wall_time_s'), 1.0)} | {_status(m)} |")
        md.append("")
    for gs in sets if paper else ():   # the paper's findings are about the paper arm
        md += [f"## Findings of the paper, {gs} gains", ""] + _findings_md(findings_by_set[gs])
    per_run = [f for f in info["files"] if f.endswith((".npz", ".rrd")) or (f.endswith(".json") and "-" in f)]
    md += ["## Files", "",
           f"- per run: `<case>-<controller>.npz` (arrays), `.json` (metrics), `.rrd` (rerun recording: "
           f"`rerun <case>-<controller>.rrd`), `<case>-<controller>-paper.*` with paper gains; "
           f"{len(per_run)} files",
           ] + [f"- {f}" for f in info["files"] if f not in per_run] + [""]
    md_path = out / "summary.md"
    md_path.write_text("\n".join(md))

    csv_path = out / "summary.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "controller", "gain_set", "joint", "max_abs_e_rad", f"{ERROR_KEY}_rad", "rms_e_rad",
                    TV_KEY, "cavitation_samples", "duration_s", "status"])
        for gs in sets:
            for case, by_ctrl in metrics_by_set[gs].items():
                for ctrl, m in by_ctrl.items():
                    for j, joint in enumerate(metric_joints(m)):
                        w.writerow([case, ctrl, m.get("gain_set") or gs, joint, m["max_abs_e"][j], m[ERROR_KEY][j],
                                    m["rms_e"][j], m[TV_KEY][j], m.get("cavitation_samples", 0),
                                    m.get("duration"), _status(m)])

    json_path = out / "summary.json"
    json_path.write_text(json.dumps(strict_json({"study": info, "runs": metrics_by_set[headline],
                                            "findings": findings_by_set[headline],
                                            "runs_by_gain_set": metrics_by_set,
                                            "findings_by_gain_set": findings_by_set}), indent=2))
    return [md_path, csv_path, json_path]
