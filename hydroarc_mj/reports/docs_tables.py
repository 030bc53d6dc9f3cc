"""Tables that commands measure and write into the documentation themselves, so that no number a run
measures is typed by hand: each sits in README.md or docs/*.md between two marker lines,

    <!-- hydroarc:NAME begin (written by: COMMAND) -->
    ...
    <!-- hydroarc:NAME end -->

and ``COMMAND --docs`` rewrites what is between them in every file that has them (nothing else of the
file changes): ``study-table`` by ``hydroarc study --docs`` (:func:`study_table`), ``compare-table`` by
``hydroarc compare --docs`` (:func:`compare_table`), ``sweep-<sweep file stem>`` by ``hydroarc sweep FILE
--docs`` (:func:`~hydroarc_mj.reports.sweep_report.error_table`).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from hydroarc_mj.control import registry
from hydroarc_mj.run.cases import PAPER_MACHINE
from hydroarc_mj.run.result import ERROR_KEY, TV_KEY, geometric_mean, settled_errors

#: the paper cases as the tables name them (another machine's cases go by their names)
CASE_LABELS = {"no_load": "1 no load", "load": "2 load 30 kg", "noise": "3 sensor noise"}
VALVE_JOINT = "swing"   # the study table's valve column: this joint's where the machine has it, else the first


def marker_pattern(name: str) -> re.Pattern:
    name = re.escape(name)
    return re.compile(rf"(<!-- hydroarc:{name} begin[^\n]*-->\n)(.*?)(<!-- hydroarc:{name} end -->)", re.S)


def read_block(text: str, name: str) -> str | None:
    """What is between the markers of block ``name`` in ``text`` (None if it has none)."""
    m = marker_pattern(name).search(text)
    return None if m is None else m.group(2)


def replace_block(text: str, name: str, content: str) -> str:
    """``text`` with block ``name``'s content replaced (every occurrence)."""
    body = content if content.endswith("\n") else content + "\n"
    return marker_pattern(name).sub(lambda m: m.group(1) + body + m.group(3), text)


def doc_files(root: Path) -> list[Path]:
    """README.md and docs/*.md under ``root``."""
    root = Path(root)
    return [p for p in [root / "README.md", *sorted((root / "docs").glob("*.md"))] if p.is_file()]


def check_block(root: Path, name: str) -> None:
    """A ValueError, before anything runs, when no documentation file under ``root`` has block ``name``."""
    if not any(read_block(p.read_text(), name) is not None for p in doc_files(root)):
        raise ValueError(f"--docs {root}: neither README.md nor docs/*.md there has the markers of block {name!r} "
                         f"('<!-- hydroarc:{name} begin -->' ... '<!-- hydroarc:{name} end -->')")


def write_block(root: Path, name: str, content: str) -> list[Path]:
    """Write block ``name`` into every documentation file under ``root`` that has its markers; the files
    written (a ValueError if none has them: the block would go nowhere)."""
    written = []
    for path in doc_files(root):
        text = path.read_text()
        if read_block(text, name) is None:
            continue
        new = replace_block(text, name, content)
        if new != text:
            path.write_text(new)
        written.append(path)
    if not written:
        raise ValueError(f"no file under {root} (README.md, docs/*.md) has the markers of block {name!r}")
    return written


def _mrad(values) -> str:
    return ", ".join("n/a" if v is None or not math.isfinite(v) else f"{1e3 * v:.3g}" for v in values)


def _tv(m: dict, j: int = 0) -> str:
    values = m.get(TV_KEY) or []
    tv = values[j] if j < len(values) else math.nan
    return "n/a" if tv is None or not math.isfinite(tv) else f"{tv:.4g}"


def _joints(metrics: dict) -> list[str]:
    """The joints of a study's metrics ({case: {controller: metrics}}): the runs' own ``joints``."""
    joints = list(dict.fromkeys(j for by_ctrl in metrics.values() for m in by_ctrl.values()
                                for j in m.get("joints") or ()))
    if not joints:   # metrics without their joints: by the number of per-joint values
        n = max((len(m.get(ERROR_KEY) or ()) for by_ctrl in metrics.values() for m in by_ctrl.values()), default=0)
        joints = [f"joint {k + 1}" for k in range(n)]
    return joints


def _machine(metrics: dict) -> str:
    return next((m.get("machine") or PAPER_MACHINE for by_ctrl in metrics.values() for m in by_ctrl.values()),
                PAPER_MACHINE)


def study_table(metrics_by_gain_set: dict) -> str:
    """The study's headline table: per case and controller, max|e| after 0.5 s and RMS e [mrad] with the
    tuned and with the paper gains, and the valve's total variation under each of the swing (where the
    machine has one, else its first joint). The joints are the runs' own (the metrics' ``joints``).

    ``metrics_by_gain_set``: {"tuned": {case: {controller: RunResult.metrics()}}, "paper": {...}}."""
    tuned, paper = metrics_by_gain_set["tuned"], metrics_by_gain_set["paper"]
    joints = _joints(tuned)
    valve = VALVE_JOINT if VALVE_JOINT in joints or not joints else joints[0]
    j = joints.index(valve) if joints else 0
    labels = CASE_LABELS if _machine(tuned) == PAPER_MACHINE else {}
    lines = [f"| case | controller | tuned: max\\|e\\| {', '.join(joints)} | RMS | paper gains: max\\|e\\| | RMS "
             f"| {valve} valve TV tuned / paper [V/s] |", "|---|---|---|---|---|---|---|"]
    for case, by_ctrl in tuned.items():
        for i, ctrl in enumerate(by_ctrl):
            t, p = by_ctrl[ctrl], paper[case][ctrl]
            lines.append(f"| {labels.get(case, case) if i == 0 else ''} | {_label(ctrl)} | {_mrad(t[ERROR_KEY])} "
                         f"| {_mrad(t['rms_e'])} | {_mrad(p[ERROR_KEY])} | {_mrad(p['rms_e'])} "
                         f"| {_tv(t, j)} / {_tv(p, j)} |")
    return "\n".join(lines) + "\n"


def compare_table(rows: list, baseline: str) -> str:
    """The comparison's matrix: per controller and gain set, the geometric mean over the joints of max|e|
    after 0.5 s [mrad] on every scenario, with its ratio to the tuned ``baseline``'s in brackets; bold
    where a tuned controller does not beat the tuned baseline.

    ``rows``: the comparison's rows (dicts with scenario, split, controller, gain_set and metrics)."""
    by = {(r["scenario"], r["controller"], r["gain_set"]): r["metrics"] for r in rows}
    scen = list(dict.fromkeys(r["scenario"] for r in rows))
    split = {r["scenario"]: r["split"] for r in rows}
    lines = ["| controller | gains | " + " | ".join(f"`{s}` ({split[s]})" for s in scen) + " |",
             "|---|---|" + "---|" * len(scen)]
    for c in dict.fromkeys(r["controller"] for r in rows):
        for gs in dict.fromkeys(r["gain_set"] for r in rows):
            cells = []
            for s in scen:
                m = by.get((s, c, gs))
                if m is None:
                    cells.append("")
                    continue
                geo = geometric_mean(settled_errors(m))
                if not math.isfinite(geo):
                    cells.append("n/a")   # diverged or failed: no error to compare
                    continue
                if (c, gs) == (baseline, "tuned"):
                    cells.append(f"{1e3 * geo:.3g}")
                    continue
                base = by.get((s, baseline, "tuned"))
                ratio = geo / geometric_mean(settled_errors(base)) if base is not None else math.nan
                cell = f"{1e3 * geo:.3g} ({ratio:.2g}x)" if math.isfinite(ratio) else f"{1e3 * geo:.3g}"
                cells.append(f"**{cell}**" if gs == "tuned" and not ratio < 1 else cell)
            lines.append(f"| {c} | {gs} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _label(name: str) -> str:
    try:
        return registry.label(name)
    except ValueError:
        return name
