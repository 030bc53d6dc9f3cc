"""The fair comparison: every controller with each gain set on the training and the held-out scenarios.

``hydroarc compare --out DIR`` runs each selected controller with its "tuned" and "paper" gains on the
paper's three cases (what ``hydroarc tune`` trained on) and on every scenario of ``scenarios/heldout/``
(never seen by tuning), on Dask (an embedded LocalCluster, a scheduler's address, or in this process),
and writes ``DIR/compare.md`` (a table per scenario and the matrix of geometric-mean errors, each
against the tuned known-model backstepping baseline), ``DIR/compare.csv`` and ``DIR/compare.json``.
Per run it reports max|e| after 0.5 s per joint, their geometric mean, the valve's total variation,
the share of samples at the valve limit, the final payload estimate against the truth, and, for a
controller with the least-squares payload estimator, the payload excitation of the run [N m/kg] (a
torque error of d N m moves the estimate by about d / excitation kg).
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

from hydroarc_mj.arm.assets import SCENARIO_DIR
from hydroarc_mj.arm.params import JOINT_NAMES
from hydroarc_mj.control import registry
from hydroarc_mj.experiments.tuning import map_runs
from hydroarc_mj.reports.docs_tables import check_block, compare_table, write_block
from hydroarc_mj.reports.summary import strict_json
from hydroarc_mj.run.cases import PAPER_MACHINE, case_dir, get_case, machine_cases
from hydroarc_mj.run.result import PAYLOAD_KEY, SATURATION_KEY, TV_KEY, geometric_mean, settled_errors
from hydroarc_mj.run.scenario import Scenario, load_scenario

HELDOUT_DIR = SCENARIO_DIR / "heldout"
COMPARE_GAIN_SETS = ("tuned", "paper")
BASELINE = "backstepping"   # the non-adaptive known-model baseline every ARC is measured against


def heldout_dir(machine: str = PAPER_MACHINE) -> Path:
    """Where a shipped machine's held-out scenarios are: ``scenarios/heldout/`` for the paper arm, else
    ``scenarios/<machine>/heldout/``."""
    return HELDOUT_DIR if machine == PAPER_MACHINE else case_dir(machine) / "heldout"


def heldout_scenarios(machine: str = PAPER_MACHINE) -> dict[str, Scenario]:
    """A shipped machine's held-out scenarios (:func:`heldout_dir`), by name, sorted."""
    return {s.name: s for s in (load_scenario(p) for p in sorted(heldout_dir(machine).glob("*.toml")))}


def comparison_scenarios(machine: str = PAPER_MACHINE) -> dict[str, tuple[str, Scenario]]:
    """name -> ("training" | "held out", scenario): the machine's cases (what its tuning saw), then its
    held-out scenarios."""
    out = {name: ("training", get_case(name, machine)) for name in machine_cases(machine)}
    out.update({name: ("held out", s) for name, s in heldout_scenarios(machine).items()})
    return out


def docs_block(machine: str = PAPER_MACHINE) -> str:
    """The documentation block of a machine's comparison matrix: ``compare-table`` for the paper arm, else
    ``<machine>-compare-table``."""
    return "compare-table" if machine == PAPER_MACHINE else f"{machine}-compare-table"


@dataclass
class CompareReport:
    out: Path
    rows: list          # one dict per run: scenario, split, controller, gain_set, metrics
    wall_s: float
    files: list


def run_compare(out, controllers=None, gain_sets=None, executor=None, scenarios=None,
                duration: float | None = None, docs=None, machine: str = PAPER_MACHINE) -> CompareReport:
    """Run the comparison into ``out`` (see the module docstring) on ``executor`` (an
    :class:`~hydroarc_mj.experiments.executor.Executor`; None: here, one after another), on a shipped
    ``machine`` (its cases and held-out scenarios, its tuned gains). ``docs``: a checkout's root folder,
    whose README.md and docs/*.md get the matrix (block :func:`docs_block`); the whole comparison only
    (every built-in controller, both gain sets, every scenario, the whole motions)."""
    if docs is not None:
        if controllers or gain_sets or scenarios or duration is not None:
            raise ValueError("the documentation's comparison table is written by the whole comparison only")
        check_block(docs, docs_block(machine))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ctrls = list(dict.fromkeys(controllers or registry.builtin_names()))
    sets = list(dict.fromkeys(gain_sets or COMPARE_GAIN_SETS))
    chosen = comparison_scenarios(machine)
    if scenarios:
        unknown = sorted(set(scenarios) - set(chosen))
        if unknown:
            raise ValueError(f"unknown scenario(s) {unknown}; choose from {list(chosen)}")
        chosen = {k: v for k, v in chosen.items() if k in scenarios}
    tasks = []
    for name, (split, sc) in chosen.items():
        for ctrl in ctrls:
            for gs in sets:
                resolved = registry.resolve_gain_set(ctrl, None if gs == "tuned" else gs, machine)[0]
                changes = {"controller.name": ctrl, "controller.gain_set": resolved}
                if duration is not None:
                    changes["duration"] = duration
                tasks.append((dict(scenario=name, split=split, controller=ctrl, gain_set=gs, resolved=resolved,
                                   payload=sc.plant.payload), sc.override(changes)))
    t0 = time.perf_counter()
    results = map_runs([s for _, s in tasks], executor)
    wall = time.perf_counter() - t0
    rows = [dict(key, metrics=m) for (key, _), m in zip(tasks, results)]
    files = [write_json(rows, wall, out / "compare.json"), write_csv(rows, out / "compare.csv"),
             write_markdown(rows, wall, out / "compare.md")]
    if docs is not None:
        files += write_block(docs, docs_block(machine), compare_table(rows, BASELINE))
    return CompareReport(out, rows, wall, files)


def _errors(row) -> list:
    return settled_errors(row["metrics"])


def _joints(rows) -> tuple:
    """The joints of the runs (the first run's that names them; the paper arm's otherwise)."""
    return next((tuple(r["metrics"]["joints"]) for r in rows if r["metrics"].get("joints")), JOINT_NAMES)


def _status(m: dict) -> str:
    if m.get("failed"):
        return "FAILED: " + str(m.get("error", m.get("diverged")))
    if m.get("diverged"):
        return f"DIVERGED: {m['diverged']}"
    return "ok"


def _f(v, scale=1.0, digits=3) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v * scale:.{digits}g}"


def write_json(rows, wall, path: Path) -> Path:
    path.write_text(json.dumps(strict_json({"wall_s": wall, "runs": rows}), indent=1))
    return path


def write_csv(rows, path: Path) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        joints = _joints(rows)
        w.writerow(["scenario", "split", "controller", "gain_set", f"max_e_after_0.5s_{joints[0]}_rad", *joints[1:],
                    "geomean_rad", "tv_max_V_per_s", "saturation_max", "payload_true_kg", "payload_estimate_kg",
                    "payload_excitation_Nm_per_kg", "status"])
        for r in rows:
            m, e = r["metrics"], _errors(r)
            w.writerow([r["scenario"], r["split"], r["controller"], r["resolved"], *e, geometric_mean(e),
                        max(m.get(TV_KEY) or [math.nan]), max(m.get(SATURATION_KEY) or [math.nan]), r["payload"],
                        m.get(PAYLOAD_KEY), m.get("payload_excitation"), _status(m)])
    return path


def write_markdown(rows, wall, path: Path) -> Path:
    by = {(r["scenario"], r["controller"], r["gain_set"]): r for r in rows}
    scen = list(dict.fromkeys(r["scenario"] for r in rows))
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    sets = list(dict.fromkeys(r["gain_set"] for r in rows))
    split = {r["scenario"]: r["split"] for r in rows}
    machine = next((r["metrics"].get("machine") for r in rows if r["metrics"].get("machine")), PAPER_MACHINE)
    md = [f"# hydroarc comparison on {machine}: tuned and paper gains, training and held-out scenarios", "",
          f"{len(rows)} runs, {wall:.1f} s. Error: max|e| after 0.5 s [mrad]; geo: its geometric mean over the "
          f"joints; x {BASELINE}: geo over the tuned {BASELINE} baseline's (below 1: better than the baseline). "
          "TV: the largest valve total variation per second over the joints [V/s]. m_L: the final payload "
          "estimate [kg] (truth in brackets); excitation: the least-squares estimator's payload excitation "
          "[N m/kg].", "",
          "## Geometric mean of max|e| after 0.5 s [mrad]", "",
          "| controller | gains | " + " | ".join(f"{s} ({split[s]})" for s in scen) + " |",
          "|---|---|" + "---|" * len(scen)]
    for c in ctrls:
        for gs in sets:
            cells = []
            for s in scen:
                r = by.get((s, c, gs))
                cells.append("" if r is None else _f(geometric_mean(_errors(r)), 1e3))
            md.append(f"| {c} | {gs} | " + " | ".join(cells) + " |")
    md.append("")
    for s in scen:
        payload = next(r["payload"] for r in rows if r["scenario"] == s)
        md += [f"## {s} ({split[s]}; payload {payload:g} kg)", "",
               f"| controller | gains | max\\|e\\| {', '.join(_joints(rows))} | geo | x {BASELINE} | TV "
               "| m_L [kg] | excitation | status |", "|---|---|---|---|---|---|---|---|---|"]
        base = by.get((s, BASELINE, "tuned"))
        base_geo = geometric_mean(_errors(base)) if base is not None else math.nan
        for c in ctrls:
            for gs in sets:
                r = by.get((s, c, gs))
                if r is None:
                    continue
                m, e = r["metrics"], _errors(r)
                geo = geometric_mean(e)
                est = m.get(PAYLOAD_KEY)
                md.append(f"| {c} | {r['resolved']} | {', '.join(_f(v, 1e3) for v in e)} | {_f(geo, 1e3)} | "
                          f"{_f(geo / base_geo if base_geo else math.nan, 1.0, 2)} | "
                          f"{_f(max(m.get(TV_KEY) or [math.nan]), 1.0, 4)} | "
                          f"{'' if est is None else f'{est:.2f} ({payload:g})'} | "
                          f"{_f(m.get('payload_excitation'), 1.0, 3)} | {_status(m)} |")
        md.append("")
    path.write_text("\n".join(md))
    return path
