"""The reports of a machine other than the paper arm: a 4-joint excavator run's figures (a panel per
joint), summary (a row per joint), sweep report and study table, the joints read from the runs."""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from hydroarc_mj.reports import docs_tables, figures, summary, sweep_report
from hydroarc_mj.run.build import run_scenario
from hydroarc_mj.run.result import ERROR_KEY
from hydroarc_mj.run.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
JOINTS = ("swing", "boom", "arm", "bucket")
DURATION = 1.0   # [s] past the settling time (0.5 s): every metric has a value


@pytest.fixture(scope="module")
def run():
    r = run_scenario(load_scenario(ROOT / "scenarios/excavator/no_load.toml").with_controller("pid")
                     .override({"duration": DURATION}))
    assert r.joints == JOINTS and r.machine == "excavator"
    return r


@pytest.fixture
def made(monkeypatch):
    """The matplotlib figures the reports make while it is in use (they close them; the axes stay readable)."""
    out = []
    subplots = plt.subplots

    def spy(*args, **kwargs):
        fig, axes = subplots(*args, **kwargs)
        out.append(fig)
        return fig, axes

    monkeypatch.setattr(plt, "subplots", spy)
    yield out
    for fig in out:
        plt.close(fig)


def panels(fig) -> list:
    return [ax for ax in fig.axes if ax.get_visible()]


def test_tracking_errors_have_a_panel_per_joint(run, tmp_path, made):
    path = figures.tracking_errors("no_load", {"pid": run}, tmp_path / "e.png", controllers=("pid",))
    assert path.is_file()
    (fig,) = made
    assert [ax.get_ylabel() for ax in panels(fig)] == [f"{j} e [mrad]" for j in JOINTS]
    np.testing.assert_array_equal(panels(fig)[3].lines[0].get_ydata(), (run.q[:, 3] - run.q_des[:, 3]) * 1e3)
    assert "paper" not in fig.get_suptitle()   # the paper's figure numbers are the paper arm's


def test_the_valve_figure_is_the_swings_else_the_first_joints(run, tmp_path, made):
    figures.valve_input("no_load", {"pid": run}, tmp_path / "v.png", controllers=("pid",))
    np.testing.assert_array_equal(panels(made[-1])[0].lines[0].get_ydata(), run.u[:, 0])
    assert made[-1].get_suptitle().startswith("Control input for swing joint")
    figures.valve_input("no_load", {"pid": run}, tmp_path / "v.png", joint="bucket", controllers=("pid",))
    np.testing.assert_array_equal(panels(made[-1])[0].lines[0].get_ydata(), run.u[:, 3])
    no_swing = dataclasses.replace(run, joints=("slew", "boom", "arm", "bucket"))
    figures.valve_input("no_load", {"pid": no_swing}, tmp_path / "v.png", controllers=("pid",))
    assert made[-1].get_suptitle().startswith("Control input for slew joint")
    with pytest.raises(ValueError, match="no joint 'stick'"):
        figures.valve_input("no_load", {"pid": run}, tmp_path / "v.png", joint="stick", controllers=("pid",))


def test_write_figures_names_and_draws_the_machines_joints(run, tmp_path, made):
    runs = {"no_load": {"pid": run}}
    written = {p.name for p in figures.write_figures(runs, tmp_path)}
    # PID is no paper ARC: the per-case figures show the paper's three ARCs only, so only Fig. 2 here
    assert written == {figures.DESIRED_NAME}
    (fig,) = made
    ax_q, ax_v = fig.axes
    assert [t.get_text() for t in ax_q.get_legend().get_texts()] == list(JOINTS)
    assert ax_q.get_title() == "Desired trajectories"   # not the paper's Fig. 2
    goal = load_scenario(ROOT / "scenarios/excavator/no_load.toml").reference_motion().q_goal
    assert [line.get_ydata().max() if g > s else line.get_ydata().min()
            for line, g, s in zip(ax_q.lines, goal, run.q_des[0])] == pytest.approx(list(goal))
    # a run under an ARC's name: its tracking and valve figures, the valve one named after the swing
    arc = {"no_load": {"observer": dataclasses.replace(run, controller="observer")}}
    written = {p.name for p in figures.write_figures(arc, tmp_path, suffix="-x")}
    assert written == {"fig3_5_tracking_error_no_load-x.png", "fig6_valve_swing_no_load-x.png"}
    renamed = {"no_load": {"observer": dataclasses.replace(run, controller="observer", joints=("a", "b", "c", "d"))}}
    assert "fig6_valve_a_no_load-x.png" in {p.name for p in figures.write_figures(renamed, tmp_path, suffix="-x")}


def test_runs_of_different_machines_are_not_one_figure(run, tmp_path):
    other = dataclasses.replace(run, joints=("a", "b", "c", "d"))
    with pytest.raises(ValueError, match="same joints"):
        figures.tracking_errors("no_load", {"observer": run, "overparam": other}, tmp_path / "e.png")


def test_the_summary_has_a_row_per_joint(run, tmp_path):
    m = run.metrics()
    info = {"date": "today", "duration": f"{DURATION} s", "seed": 0, "jobs": 1, "wall_time_s": 1.0, "files": [],
            "machine": "excavator"}
    summary.write_summary(tmp_path, {"tuned": {"no_load": {"pid": m}}}, {"tuned": []}, info)
    with (tmp_path / "summary.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["joint"] for r in rows] == list(JOINTS)
    assert [float(r[f"{ERROR_KEY}_rad"]) for r in rows] == pytest.approx(m[ERROR_KEY])
    md = (tmp_path / "summary.md").read_text()
    assert md.startswith("# hydroarc study: excavator")
    assert "## no_load: excavator: no payload" in md   # the excavator case's own description
    assert "(swing, boom, arm, bucket)" in md and "u TV swing, boom, arm, bucket" in md
    assert "Findings of the paper" not in md


def sweep_rows(run, n: int = 12) -> list[dict]:
    """Rows shaped like a sweep's table of the excavator: per-joint columns ``<metric>_<joint>``."""
    rng = np.random.default_rng(1)
    rows = []
    for k in range(n):
        e = rng.uniform(1e-4, 2e-3, len(run.joints))
        row = {"run_id": f"r{k}", "controller": ("a", "b")[k % 2], "status": "ok", ERROR_KEY: float(e.max()),
               "gain": float(k), "diverged": None, "error": None}
        row.update({f"{ERROR_KEY}_{j}": float(v) for j, v in zip(run.joints, e)})
        row.update({f"rms_e_{j}": 0.0 for j in run.joints})
        rows.append(row)
    return rows


def test_the_sweep_report_reads_the_joints_from_its_rows(run, tmp_path, made):
    rows = sweep_rows(run)
    assert sweep_report.sweep_joints(rows) == list(JOINTS)
    table = sweep_report.error_table(rows, ["a", "b"]).splitlines()
    assert "median (swing, boom, arm, bucket)" in table[0]
    cells = table[2].split(" | ")
    assert len(cells[2].split(", ")) == 4 and len(cells[3].split(", ")) == 4
    mine = [r for r in rows if r["controller"] == "a"]
    assert float(cells[2].split(", ")[3]) == pytest.approx(1e3 * np.median([r[f"{ERROR_KEY}_bucket"] for r in mine]),
                                                           rel=1e-2)

    class Sweep:
        controllers = ["a", "b"]

    assert sweep_report.error_box(rows, Sweep, tmp_path / "box.png").is_file()
    (fig,) = made
    assert [ax.get_title() for ax in panels(fig)] == list(JOINTS)


def test_the_study_table_of_the_excavator(run):
    m = run.metrics()
    table = docs_tables.study_table({"tuned": {"load": {"pid": m}}, "paper": {"load": {"pid": m}}}).splitlines()
    assert table[0].startswith("| case | controller | tuned: max\\|e\\| swing, boom, arm, bucket | RMS |")
    assert "| swing valve TV tuned / paper [V/s] |" in table[0]
    assert table[2].startswith("| load | ")   # not the paper's "2 load 30 kg"
    tv = m["u_total_variation_per_s"][0]
    assert table[2].endswith(f"| {tv:.4g} / {tv:.4g} |")


def test_the_paper_arms_table_keeps_its_header():
    """The paper arm's runs (joints swing, boom, stick) give the header the committed table has."""
    committed = docs_tables.read_block((ROOT / "README.md").read_text(), "study-table").splitlines()
    m = {"joints": ["swing", "boom", "stick"], "machine": "arm", ERROR_KEY: [1e-3] * 3, "rms_e": [1e-3] * 3,
         "u_total_variation_per_s": [1.0, 2.0, 3.0]}
    table = docs_tables.study_table({"tuned": {"no_load": {"pid": m}}, "paper": {"no_load": {"pid": m}}})
    lines = table.splitlines()
    assert lines[:2] == committed[:2]
    assert lines[2].startswith("| 1 no load | ") and lines[2].endswith("| 1 / 1 |")
    assert not math.isnan(float(lines[2].split(" | ")[2].split(", ")[0]))
