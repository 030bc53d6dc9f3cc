"""The controllers with real valves (``hydroarc valves``): the paper's case 1 with a spool in the plant.

The controllers' designs take the valve as ideal (the paper's assumption); the plant's spool is a second-order
system of :data:`DAMPING` (``valve_bandwidth_hz``, :mod:`hydroarc_mj.arm.hydraulics`). Two gain sets are
compared: "tuned" (tuned with the ideal valve) and "tuned_valve" (the same protocol with an 80 Hz, 0.7-damped
spool in the training plant, ``controllers/tuned_valve_gains.toml``). Three outputs:

* the table: case 1, every controller and gain set, the valve ideal and at :data:`TABLE_BANDWIDTHS`;
* the held-out valves: plants no tuning saw (:data:`HELDOUT`: other bandwidths, deadband and delay together,
  the excavator with its own valves), with the gain sets each controller has there;
* the picture: the geometric mean over the joints of max|e| after 0.5 s against the bandwidth
  (:data:`SWEEP_BANDWIDTHS`), every controller, both gain sets.

The metric is the study's (max|e| after 0.5 s, per joint). Every run is an independent scenario on the one
executor; a run that fails is a row with its failure, never a lost table.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hydroarc_mj.control import registry
from hydroarc_mj.experiments.executor import run_safely
from hydroarc_mj.run.build import case_scenario
from hydroarc_mj.run.cases import get_case
from hydroarc_mj.run.result import ERROR_KEY

DAMPING = 0.7
CASE = "no_load"
GAIN_SETS = ("tuned", "tuned_valve")
TABLE_BANDWIDTHS = (0.0, 300.0, 150.0, 80.0)                      # [Hz]; 0 the ideal valve
SWEEP_BANDWIDTHS = (20.0, 30.0, 50.0, 80.0, 120.0, 200.0, 300.0, 500.0, 1000.0)
#: held-out plants: (label, machine, case, plant fields)
HELDOUT = (
    ("50 Hz", "arm", CASE, {"valve_bandwidth_hz": 50.0, "valve_damping": DAMPING}),
    ("120 Hz", "arm", CASE, {"valve_bandwidth_hz": 120.0, "valve_damping": DAMPING}),
    ("80 Hz, damping 0.5", "arm", CASE, {"valve_bandwidth_hz": 80.0, "valve_damping": 0.5}),
    ("80 Hz, deadband 0.05 V, delay 2 ms", "arm", CASE,
     {"valve_bandwidth_hz": 80.0, "valve_damping": DAMPING, "valve_deadband": 0.05, "valve_delay": 2e-3}),
    ("80 Hz, case 2 (payload)", "arm", "load", {"valve_bandwidth_hz": 80.0, "valve_damping": DAMPING}),
    ("80 Hz, case 3 (noise)", "arm", "noise", {"valve_bandwidth_hz": 80.0, "valve_damping": DAMPING}),
    ("excavator, its own valves (10 Hz, damping 1)", "excavator", CASE,
     {"valve_bandwidth_hz": 10.0, "valve_damping": 1.0}),
)
DOCS_TABLE, DOCS_HELDOUT = "valve-table", "valve-heldout"


def valve_fields(bandwidth: float) -> dict:
    """The plant fields of a spool of ``bandwidth`` Hz (0: the ideal valve, no field)."""
    return {} if bandwidth == 0 else {"valve_bandwidth_hz": float(bandwidth), "valve_damping": DAMPING}


def scenario(controller: str, gain_set: str, fields: dict, case: str = CASE, machine: str = "arm"):
    """Case ``case`` of ``machine`` with ``controller`` on ``gain_set`` and the plant fields ``fields``."""
    base = get_case(case, machine)
    sc = case_scenario(base, controller, gains=gain_set)
    return sc.override({"plant.params": {**sc.plant.params, **fields}}) if fields else sc


def has_set(controller: str, gain_set: str, machine: str = "arm") -> bool:
    return gain_set in registry.gain_sets(controller, machine)


def jobs(controllers) -> list:
    """Every run: (kind, label, controller, gain set) -> scenario."""
    out = {}
    for c in controllers:
        for g in GAIN_SETS:
            if not has_set(c, g):
                continue
            for bw in sorted(set(TABLE_BANDWIDTHS) | set(SWEEP_BANDWIDTHS)):
                out["sweep", bw, c, g] = scenario(c, g, valve_fields(bw))
            for label, machine, case, fields in HELDOUT:
                if has_set(c, g, machine):
                    out["heldout", label, c, g] = scenario(c, g, fields, case, machine)
    return out


def run_one(sc) -> dict:
    """One run's error metric [rad] and failure (a run that raises is a failed row)."""
    r = run_safely(sc)
    m = r.metrics()
    failure = None if r.failure is None else r.failure.text
    return {"error": [float(v) for v in m.get(ERROR_KEY, [])], "failure": failure}


def measure(executor=None, controllers=None) -> dict:
    """{(kind, label, controller, gain set): {"error", "failure"}} for every run of :func:`jobs`."""
    controllers = list(controllers or registry.builtin_names())
    work = jobs(controllers)
    keys = list(work)
    if executor is None:
        results = [run_one(work[k]) for k in keys]
    else:
        results = executor.map(run_one, [work[k] for k in keys])
    return dict(zip(keys, results))


def cell(r: dict | None) -> str:
    if r is None:
        return "n/a"
    if r["failure"] or not r["error"]:
        return f"failed ({r['failure']})"
    return ", ".join(f"{1e3 * v:.3g}" for v in r["error"])


def table(res: dict, controllers) -> str:
    """Case 1, max|e| after 0.5 s per joint [mrad]: a row per valve, a column per controller and gain set."""
    cols = [(c, g) for c in controllers for g in GAIN_SETS if has_set(c, g)]
    head = "| valve | " + " | ".join(f"{c} ({g})" for c, g in cols) + " |"
    lines = [head, "|---" * (len(cols) + 1) + "|"]
    for bw in TABLE_BANDWIDTHS:
        label = "ideal" if bw == 0 else f"{bw:g} Hz"
        lines.append(f"| {label} | " + " | ".join(cell(res.get(("sweep", bw, c, g))) for c, g in cols) + " |")
    return "\n".join(lines) + "\n"


def heldout_table(res: dict, controllers) -> str:
    """The held-out plants, max|e| after 0.5 s per joint [mrad], tuned against tuned_valve."""
    lines = ["| plant | controller | tuned | tuned_valve |", "|---|---|---|---|"]
    for label, _, _, _ in HELDOUT:
        for c in controllers:
            row = [res.get(("heldout", label, c, g)) for g in GAIN_SETS]
            if any(r is not None for r in row):
                lines.append(f"| {label} | {c} | {cell(row[0])} | {cell(row[1])} |")
    return "\n".join(lines) + "\n"


def geometric(r: dict | None) -> float:
    if r is None or r["failure"] or not r["error"]:
        return math.nan
    return float(np.exp(np.mean(np.log(np.maximum(r["error"], 1e-12)))))


def figure(res: dict, controllers, path) -> Path:
    """max|e| after 0.5 s (geometric mean over joints) against the valve bandwidth, both gain sets
    (:func:`hydroarc_mj.reports.figures.valve_bandwidth`)."""
    from hydroarc_mj.reports.figures import valve_bandwidth

    curves = [dict(label=f"{c} ({g})", bandwidths=list(SWEEP_BANDWIDTHS), colour=k, dashed=g != "tuned",
                   error=[1e3 * geometric(res.get(("sweep", bw, c, g))) for bw in SWEEP_BANDWIDTHS],
                   ideal=1e3 * geometric(res.get(("sweep", 0.0, c, g))))
              for k, c in enumerate(controllers) for g in GAIN_SETS if has_set(c, g)]
    return valve_bandwidth(curves, path)


def run_valves(out, executor=None, docs=None) -> dict:
    """``hydroarc valves``: measure, write DIR/valves.md, valves.json and valve_bandwidth.png, and with ``docs``
    (a folder) the two tables into its valve-table and valve-heldout blocks and the figure into its docs/."""
    import json
    import shutil

    from hydroarc_mj.reports.docs_tables import check_block, write_block

    if docs is not None:
        for block in (DOCS_TABLE, DOCS_HELDOUT):
            check_block(Path(docs), block)
    controllers = list(registry.builtin_names())
    res = measure(executor, controllers)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t1, t2 = table(res, controllers), heldout_table(res, controllers)
    (out / "valves.md").write_text("# Controllers with real valves\n\n## Case 1\n\n" + t1 + "\n## Held out\n\n" + t2)
    (out / "valves.json").write_text(json.dumps([{"kind": k[0], "label": k[1], "controller": k[2], "gain_set": k[3],
                                                  **v} for k, v in res.items()], indent=1))
    fig = figure(res, controllers, out / "valve_bandwidth.png")
    if docs is not None:
        write_block(Path(docs), DOCS_TABLE, t1)
        write_block(Path(docs), DOCS_HELDOUT, t2)
        shutil.copy(fig, Path(docs) / "docs" / "valve_bandwidth.png")
    return res
