"""The controllers with real valves (``hydroarc valves``): the paper's case 1 with a spool in the plant.

The plant's spool is a second-order system of :data:`DAMPING` (``valve_bandwidth_hz``,
:mod:`hydroarc_mj.arm.hydraulics`). Each controller runs in the variants of :data:`VARIANTS`: its ideal-valve design
with the "tuned" gains (tuned with the ideal valve) and with the "tuned_valve" gains (the same protocol with an 80
Hz, 0.7-damped spool in the training plant, ``controllers/tuned_valve_gains.toml``), and, for a law with a valve
step (:attr:`~hydroarc_mj.control.controller.Controller.valve_aware`, :mod:`controllers.valve_step`), its
valve-aware design told of the plant's spool with each set. Five outputs:

* the table: case 1, every controller and variant, the valve ideal and at :data:`TABLE_BANDWIDTHS`;
* what a real valve costs: the table's geometric means at :data:`REAL_BANDWIDTH` and with the ideal valve, and
  their ratios (:func:`targets_table`);
* the held-out valves: plants no tuning saw (:data:`HELDOUT`: other bandwidths, a belief 20 % off the true
  bandwidth, deadband and delay together, the excavator with its own valves), each with what the valve-aware
  design is told;
* the picture: the geometric mean over the joints of max|e| after 0.5 s against the bandwidth
  (:data:`SWEEP_BANDWIDTHS`), a panel per controller, a line per variant;
* the README's table: the study's three cases with the ideal valve and at :data:`REAL_BANDWIDTH`, today's design
  beside the realistic variant (:func:`readme_table`).

The metric is the study's (max|e| after 0.5 s, per joint). Every run is an independent scenario on the one
executor; a run that fails is a row with its failure, never a lost table.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from hydroarc_mj.control import registry
from hydroarc_mj.experiments.executor import run_safely
from hydroarc_mj.run.build import case_scenario
from hydroarc_mj.run.cases import get_case
from hydroarc_mj.run.result import ERROR_KEY

DAMPING = 0.7
CASE = "no_load"
GAIN_SETS = ("tuned", "tuned_valve")


class Variant(NamedTuple):
    """A controller's design (valve-aware: told of the plant's spool) and gain set."""

    aware: bool
    gain_set: str

    @property
    def label(self) -> str:
        return f"{'valve-aware' if self.aware else 'ideal-valve'}, {self.gain_set}"


VARIANTS = tuple(Variant(aware, g) for aware in (False, True) for g in GAIN_SETS)
TABLE_BANDWIDTHS = (0.0, 300.0, 150.0, 80.0)                      # [Hz]; 0 the ideal valve
README_CASES = ("no_load", "load", "noise")                        # the study's cases, the README's rows
REAL_BANDWIDTH = 80.0                                              # [Hz] the realistic valve: tuned_valve's
SWEEP_BANDWIDTHS = (20.0, 30.0, 50.0, 80.0, 120.0, 200.0, 300.0, 500.0, 1000.0)


def valve_fields(bandwidth: float, damping: float = DAMPING) -> dict:
    """The spool fields of ``bandwidth`` Hz (0: the ideal valve, no field)."""
    return {} if bandwidth == 0 else {"valve_bandwidth_hz": float(bandwidth), "valve_damping": float(damping)}


#: held-out plants: (label, machine, case, plant fields, the spool the valve-aware design is told of)
HELDOUT = (
    ("50 Hz", "arm", CASE, valve_fields(50.0), valve_fields(50.0)),
    ("120 Hz", "arm", CASE, valve_fields(120.0), valve_fields(120.0)),
    ("80 Hz, damping 0.5", "arm", CASE, valve_fields(80.0, 0.5), valve_fields(80.0, 0.5)),
    ("80 Hz believed 64 Hz", "arm", CASE, valve_fields(80.0), valve_fields(64.0)),
    ("80 Hz believed 96 Hz", "arm", CASE, valve_fields(80.0), valve_fields(96.0)),
    ("80 Hz, deadband 0.05 V, delay 2 ms", "arm", CASE,
     {**valve_fields(80.0), "valve_deadband": 0.05, "valve_delay": 2e-3}, valve_fields(80.0)),
    ("80 Hz, deadband 0.05 V, delay 2 ms, told of both", "arm", CASE,
     {**valve_fields(80.0), "valve_deadband": 0.05, "valve_delay": 2e-3},
     {**valve_fields(80.0), "valve_deadband": 0.05, "valve_delay": 2e-3}),
    ("80 Hz, case 2 (payload)", "arm", "load", valve_fields(80.0), valve_fields(80.0)),
    ("80 Hz, case 3 (noise)", "arm", "noise", valve_fields(80.0), valve_fields(80.0)),
    ("excavator, its own valves (10 Hz, damping 1)", "excavator", CASE, valve_fields(10.0, 1.0),
     valve_fields(10.0, 1.0)),
)
DOCS_TABLE, DOCS_HELDOUT, DOCS_README = "valve-table", "valve-heldout", "valve-readme"
DOCS_TARGETS = "valve-targets"


def scenario(controller: str, gain_set: str, fields: dict, case: str = CASE, machine: str = "arm",
             told: dict | None = None):
    """Case ``case`` of ``machine`` with ``controller`` on ``gain_set``, the plant fields ``fields`` and the spool
    fields ``told`` in the controller's nominal model (none: it is told nothing, the ideal valve)."""
    base = get_case(case, machine)
    sc = case_scenario(base, controller, gains=gain_set)
    if fields:
        sc = sc.override({"plant.params": {**sc.plant.params, **fields}})
    if told:
        sc = sc.override({"controller.nominal": {**sc.controller.nominal, **told}})
    return sc


def variant_scenario(controller: str, v: Variant, fields: dict, told: dict, case: str = CASE, machine: str = "arm"):
    """:func:`scenario` of variant ``v``: its gain set, and the spool ``told`` where it is valve-aware."""
    return scenario(controller, v.gain_set, fields, case, machine, told if v.aware else None)


def has_variant(controller: str, v: Variant, machine: str = "arm") -> bool:
    """Whether ``controller`` has gain set ``v.gain_set`` on ``machine`` and, for a valve-aware variant, a valve
    step."""
    if v.aware and not getattr(registry.factory(controller), "valve_aware", False):
        return False
    return v.gain_set in registry.gain_sets(controller, machine)


def jobs(controllers) -> list:
    """Every run: (kind, label, controller, variant) -> scenario."""
    out = {}
    for c in controllers:
        for v in VARIANTS:
            if not has_variant(c, v):
                continue
            for bw in sorted(set(TABLE_BANDWIDTHS) | set(SWEEP_BANDWIDTHS)):
                out["sweep", bw, c, v] = variant_scenario(c, v, valve_fields(bw), valve_fields(bw))
            for label, machine, case, fields, told in HELDOUT:
                if has_variant(c, v, machine):
                    out["heldout", label, c, v] = variant_scenario(c, v, fields, told, case, machine)
        for case in README_CASES[1:]:     # case 1's are the sweep's
            for bw, v in ((0.0, VARIANTS[0]), (REAL_BANDWIDTH, VARIANTS[0]), (REAL_BANDWIDTH, realistic(c))):
                out[readme_key(case, bw, c, v)] = variant_scenario(c, v, valve_fields(bw), valve_fields(bw), case)
    return out


def readme_key(case: str, bandwidth: float, controller: str, v: Variant) -> tuple:
    """The key of the run of ``case`` at ``bandwidth`` (0: ideal) in the README's table (case 1: the sweep's)."""
    if case == CASE:
        return ("sweep", bandwidth, controller, v)
    return ("readme", f"{case}, {'ideal' if bandwidth == 0 else f'{bandwidth:g} Hz'}", controller, v)


def run_one(sc) -> dict:
    """One run's error metric [rad] and failure (a run that raises is a failed row)."""
    r = run_safely(sc)
    m = r.metrics()
    failure = None if r.failure is None else r.failure.text
    return {"error": [float(v) for v in m.get(ERROR_KEY, [])], "failure": failure}


def measure(executor=None, controllers=None) -> dict:
    """{(kind, label, controller, variant): {"error", "failure"}} for every run of :func:`jobs`."""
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
    """Case 1, max|e| after 0.5 s per joint [mrad]: a row per controller and variant, a column per valve."""
    labels = ["ideal" if bw == 0 else f"{bw:g} Hz" for bw in TABLE_BANDWIDTHS]
    lines = ["| controller | design, gains | " + " | ".join(labels) + " |", "|---" * (len(labels) + 2) + "|"]
    for c in controllers:
        for v in VARIANTS:
            row = [res.get(("sweep", bw, c, v)) for bw in TABLE_BANDWIDTHS]
            if any(r is not None for r in row):
                lines.append(f"| {c} | {v.label} | " + " | ".join(cell(r) for r in row) + " |")
    return "\n".join(lines) + "\n"


def heldout_table(res: dict, controllers) -> str:
    """The held-out plants, max|e| after 0.5 s per joint [mrad], a column per variant."""
    lines = ["| plant | controller | " + " | ".join(v.label for v in VARIANTS) + " |",
             "|---" * (len(VARIANTS) + 2) + "|"]
    for label, _, _, _, _ in HELDOUT:
        for c in controllers:
            row = [res.get(("heldout", label, c, v)) for v in VARIANTS]
            if any(r is not None for r in row):
                lines.append(f"| {label} | {c} | " + " | ".join(cell(r) for r in row) + " |")
    return "\n".join(lines) + "\n"


def realistic(controller: str) -> Variant:
    """The variant a user with a real valve runs: the valve-aware design where the law has a valve step, else the
    ideal-valve one; with the tuned_valve gains where it has them, else the tuned ones (a built-in law's tuned_valve
    set is tuned told of the valve where it has a valve step: tests/experiments/test_tuning.py)."""
    for v in (VARIANTS[3], VARIANTS[2], VARIANTS[1], VARIANTS[0]):
        if has_variant(controller, v):
            return v
    return VARIANTS[0]


def readme_table(res: dict, controllers) -> str:
    """The README's realistic-valve columns: the study's cases, max|e| after 0.5 s per joint [mrad], the ideal valve
    (tuned gains), an 80 Hz valve with the same, and an 80 Hz valve with the controller's :func:`realistic`
    variant."""
    from hydroarc_mj.reports.docs_tables import CASE_LABELS

    bw = REAL_BANDWIDTH
    lines = [f"| case | controller | ideal valve (tuned) | {bw:g} Hz valve, ideal-valve design (tuned) | {bw:g} Hz "
             "valve, for the valve | which |", "|---|---|---|---|---|---|"]
    for case in README_CASES:
        for i, c in enumerate(controllers):
            v = realistic(c)
            lines.append(f"| {CASE_LABELS[case] if i == 0 else ''} | {c} "
                         f"| {cell(res.get(readme_key(case, 0.0, c, VARIANTS[0])))} "
                         f"| {cell(res.get(readme_key(case, bw, c, VARIANTS[0])))} "
                         f"| {cell(res.get(readme_key(case, bw, c, v)))} | {v.label} |")
    return "\n".join(lines) + "\n"


def geometric(r: dict | None) -> float:
    if r is None or r["failure"] or not r["error"]:
        return math.nan
    return float(np.exp(np.mean(np.log(np.maximum(r["error"], 1e-12)))))


def targets_table(res: dict, controllers) -> str:
    """Case 1, the geometric mean over the joints of max|e| after 0.5 s [mrad] with the ideal valve and at
    :data:`REAL_BANDWIDTH` in every variant, and the ratios that say what a real valve costs: the realistic
    variant (:func:`realistic`) at that valve against its own gains with the ideal valve and against the tuned
    set's, today's design (ideal-valve, tuned) against it, its gains' price with the ideal valve, and per design
    the tuned_valve set against the tuned one at that valve (each ratio below 1 where its first term is the smaller
    error, so "today / realistic" above 1 where the realistic variant is better)."""
    bw = REAL_BANDWIDTH

    def g(b, c, v):
        return geometric(res.get(("sweep", b, c, v)))

    def fmt(x):
        return "n/a" if not math.isfinite(x) else f"{x:.3g}"

    ideal_tuned, ideal_valve, aware_tuned, aware_valve = (VARIANTS[0], VARIANTS[1], VARIANTS[2], VARIANTS[3])
    head = ["controller", "realistic variant", "ideal: tuned", "ideal: realistic's gains",
            *(f"{bw:g} Hz: {v.label}" for v in VARIANTS), f"{bw:g} Hz realistic / its gains' ideal",
            f"{bw:g} Hz realistic / tuned ideal", f"today / {bw:g} Hz realistic", "realistic's gains / tuned, ideal",
            f"tuned_valve / tuned at {bw:g} Hz: ideal-valve design", "valve-aware design"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for c in controllers:
        r = realistic(c)
        a_t, a_r, real, today = g(0.0, c, ideal_tuned), g(0.0, c, r), g(bw, c, r), g(bw, c, ideal_tuned)
        row = [c, r.label, fmt(1e3 * a_t), fmt(1e3 * a_r), *(fmt(1e3 * g(bw, c, v)) for v in VARIANTS),
               fmt(real / a_r), fmt(real / a_t), fmt(today / real), fmt(a_r / a_t),
               fmt(g(bw, c, ideal_valve) / today), fmt(g(bw, c, aware_valve) / g(bw, c, aware_tuned))]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def figure(res: dict, controllers, path) -> Path:
    """max|e| after 0.5 s (geometric mean over joints) against the valve bandwidth, a panel per controller and a
    line per variant (:func:`hydroarc_mj.reports.figures.valve_bandwidth`)."""
    from hydroarc_mj.reports.figures import valve_bandwidth

    panels = {c: [dict(label=v.label, bandwidths=list(SWEEP_BANDWIDTHS), colour=k,
                       error=[1e3 * geometric(res.get(("sweep", bw, c, v))) for bw in SWEEP_BANDWIDTHS],
                       ideal=1e3 * geometric(res.get(("sweep", 0.0, c, v))))
                  for k, v in enumerate(VARIANTS) if has_variant(c, v)]
              for c in controllers}
    return valve_bandwidth(panels, path)


def run_valves(out, executor=None, docs=None) -> dict:
    """``hydroarc valves``: measure, write DIR/valves.md, valves.json and valve_bandwidth.png, and with ``docs``
    (a folder) the tables into its valve-table, valve-targets, valve-heldout and valve-readme blocks and the figure into
    its docs/."""
    import json
    import shutil

    from hydroarc_mj.reports.docs_tables import check_block, write_block

    if docs is not None:
        for block in (DOCS_TABLE, DOCS_HELDOUT, DOCS_README, DOCS_TARGETS):
            check_block(Path(docs), block)
    controllers = list(registry.builtin_names())
    res = measure(executor, controllers)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t1, t2, t3 = table(res, controllers), heldout_table(res, controllers), targets_table(res, controllers)
    (out / "valves.md").write_text("# Controllers with real valves\n\n## Case 1\n\n" + t1 + "\n## What a real valve "
                                   "costs\n\n" + t3 + "\n## Held out\n\n" + t2)
    (out / "valves.json").write_text(json.dumps([{"kind": k[0], "label": k[1], "controller": k[2],
                                                  "valve_aware": k[3].aware, "gain_set": k[3].gain_set, **v}
                                                 for k, v in res.items()], indent=1))
    fig = figure(res, controllers, out / "valve_bandwidth.png")
    if docs is not None:
        write_block(Path(docs), DOCS_TABLE, t1)
        write_block(Path(docs), DOCS_HELDOUT, t2)
        write_block(Path(docs), DOCS_TARGETS, t3)
        write_block(Path(docs), DOCS_README, readme_table(res, controllers))
        shutil.copy(fig, Path(docs) / "docs" / "valve_bandwidth.png")
    return res
