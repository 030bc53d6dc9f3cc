"""The study and run commands (``hydroarc study``, ``hydroarc run``; the scripts wrap them) on short runs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hydroarc_mj import cli
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import Controller

ROOT = Path(__file__).resolve().parents[2]
STUDY = ("study",)
SCENARIO = ("run",)
ENV = dict(os.environ, RERUN_ANALYTICS="0")


def run_script(*args, timeout=240):
    """``hydroarc ARGS`` in a fresh process (what a user types), from the repository root."""
    return subprocess.run([sys.executable, "-m", "hydroarc_mj.cli", *map(str, _flatten(args))], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def _flatten(args):
    for a in args:
        yield from (a if isinstance(a, tuple) else (a,))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """independent + observer on case 1 for 0.6 s (long enough for an error after 0.5 s), 2 processes."""
    out = tmp_path_factory.mktemp("study") / "results"
    proc = run_script(STUDY, "--out", out, "--case", "no_load", "--controller", "independent", "observer",
                      "--duration", "0.6", "--jobs", "2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc


def test_study_writes_every_file(study):
    out, proc = study
    names = {p.name for p in out.iterdir()}
    for ctrl in ("independent", "observer"):
        for ext in ("npz", "json", "rrd"):   # tuned gains without a suffix, paper gains with one
            assert {f"no_load-{ctrl}.{ext}", f"no_load-{ctrl}-paper.{ext}"} <= names
    assert {"summary.md", "summary.csv", "summary.json"} <= names
    assert {"fig2_desired_trajectories.png", "fig3_5_tracking_error_no_load.png", "fig6_valve_swing_no_load.png",
            "fig3_5_tracking_error_no_load-paper.png", "fig6_valve_swing_no_load-paper.png"} <= names
    assert not any(n.startswith(("load", "noise")) or "_load" in n and "no_load" not in n for n in names), \
        "only the selected case"
    for png in out.glob("*.png"):
        assert 5e3 < png.stat().st_size < 300e3, png.name
    assert "observer ARC max|e| after 0.5 s" in proc.stdout


def test_summary_matches_run_files(study):
    out, _ = study
    summary = json.loads((out / "summary.json").read_text())
    assert summary["study"]["cases"] == ["no_load"]
    assert summary["study"]["controllers"] == ["independent", "observer"]
    assert summary["study"]["gain_sets"] == ["tuned", "paper"]
    for ctrl in ("independent", "observer"):
        run = json.loads((out / f"no_load-{ctrl}.json").read_text())
        assert run["gain_set"] == "tuned"
        assert summary["runs"]["no_load"][ctrl]["max_abs_e_after_0.5s"] == run["max_abs_e_after_0.5s"]
        paper = json.loads((out / f"no_load-{ctrl}-paper.json").read_text())
        assert paper["gain_set"] == "paper"
        assert summary["runs_by_gain_set"]["paper"]["no_load"][ctrl]["max_abs_e_after_0.5s"] == \
            paper["max_abs_e_after_0.5s"]
        assert run["samples"] == 601
        arrays = np.load(out / f"no_load-{ctrl}.npz")
        assert np.max(np.abs(arrays["q"] - arrays["q_des"]), axis=0).tolist() == run["max_abs_e"]
    # only the finding whose two runs were selected, with its numbers
    (finding,) = summary["findings"]
    assert finding["id"] == "no_load:observer_vs_independent"
    ind = summary["runs"]["no_load"]["independent"]["max_abs_e_after_0.5s"]
    obs = summary["runs"]["no_load"]["observer"]["max_abs_e_after_0.5s"]
    factors = finding["measured"]["factor_independent_over_observer"]
    assert list(factors.values()) == pytest.approx([a / b for a, b in zip(ind, obs)])
    assert finding["reproduced"] == all(f >= 5 for f in factors.values())
    assert [f["id"] for f in summary["findings_by_gain_set"]["paper"]] == ["no_load:observer_vs_independent"]
    rows = (out / "summary.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 2 * 2 * 3   # header, 2 controllers x 2 gain sets x 3 joints
    md = (out / "summary.md").read_text()
    assert "## Findings of the paper, tuned gains" in md and "## Findings of the paper, paper gains" in md
    assert "independent" in md and "observer" in md


def test_refuses_non_empty_folder_and_overwrite_clears(study):
    out, _ = study
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    proc = run_script(STUDY, "--out", out, "--case", "no_load", "--controller", "pid", "--duration", "0.05")
    assert proc.returncode == 2
    assert "not empty" in proc.stderr and "--overwrite" in proc.stderr
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before, "a refused study must not write"
    # --overwrite clears the old study's files (not only those it rewrites), and leaves other files alone
    (out / "notes.txt").write_text("mine")
    proc = run_script(STUDY, "--out", out, "--case", "no_load", "--controller", "pid", "--duration", "0.05",
                      "--overwrite", "--no-record", "--jobs", "1")
    assert proc.returncode == 0, proc.stderr[-3000:]
    names = {p.name for p in out.iterdir()}
    assert "notes.txt" in names
    assert "no_load-pid.npz" in names and "no_load-pid.rrd" not in names
    assert not any(n.startswith(("no_load-observer", "no_load-independent")) for n in names)
    assert json.loads((out / "summary.json").read_text())["findings"] == []


class _Failing(Controller):
    """mode 'nan': returns NaN after 0.1 s (a diverging controller); mode 'raise': raises."""

    theta_names = ()

    def __init__(self, nominal, dt, mode):
        super().__init__(nominal, dt)
        self.mode = mode
        self.name = f"test_study_{mode}"

    def reset(self, t, meas):
        pass

    def update(self, t, meas):
        if t >= 0.1:
            if self.mode == "raise":
                raise RuntimeError("broken on purpose")
            return np.full(3, np.nan)
        return np.zeros(3)


for _mode in ("nan", "raise"):
    registry.register(f"test_study_{_mode}", lambda nominal, dt, _m=_mode: _Failing(nominal, dt, _m))


def test_divergence_and_errors_are_reported_not_raised(tmp_path, capsys):
    rc = cli.main(["study", "--out", str(tmp_path), "--case", "no_load", "--controller", "test_study_nan",
                   "test_study_raise", "--duration", "0.3", "--jobs", "1"])
    assert rc == 1   # a run raised
    summary = json.loads((tmp_path / "summary.json").read_text())
    diverged = summary["runs"]["no_load"]["test_study_nan"]
    assert "invalid command" in diverged["diverged"] and diverged["samples"] == 100
    failed = summary["runs"]["no_load"]["test_study_raise"]
    assert failed["failed"] and "broken on purpose" in failed["diverged"]
    md = (tmp_path / "summary.md").read_text()
    assert "DIVERGED at 0.099 s" in md and "FAILED: RuntimeError: broken on purpose" in md
    assert (tmp_path / "no_load-test_study_nan.rrd").exists()   # the partial run is still recorded
    assert not (tmp_path / "no_load-test_study_raise.npz").exists()
    assert "broken on purpose" in capsys.readouterr().err


def test_bad_arguments(tmp_path):
    for bad in (["--duration", "-1"], ["--jobs", "0"], ["--case", "moon"], ["--controller", "nope"]):
        with pytest.raises(SystemExit) as exc:
            cli.main(["study", "--out", str(tmp_path / "x"), *bad])
        assert exc.value.code == 2
    (tmp_path / "file").write_text("")
    assert cli.main(["study", "--out", str(tmp_path / "file")]) == 2


def test_run_scenario(tmp_path):
    """A paper case by name (its file, scenarios/paper/load.toml) with the controller named on the command line."""
    proc = run_script(SCENARIO, "load", "--controller", "pid", "--out", tmp_path, "--duration", "0.2",
                      "--seed", "3", "--record")
    assert proc.returncode == 0, proc.stderr[-3000:]
    printed = json.loads(proc.stdout)
    saved = json.loads((tmp_path / "load-pid.json").read_text())
    assert printed == saved and saved["samples"] == 201
    assert (tmp_path / "load-pid.npz").exists() and (tmp_path / "load-pid.rrd").exists()
    proc = run_script(SCENARIO, "heavy", "--controller", "pid", "--out", tmp_path)
    assert proc.returncode == 2 and "heavy: no such file (or name a paper case: no_load, load, noise)" in proc.stderr
    proc = run_script(SCENARIO, ROOT / "scenarios" / "paper" / "load.toml", "--out", tmp_path / "none")
    assert proc.returncode == 2 and "load.toml: controller.name: required" in proc.stderr
    assert not (tmp_path / "none").exists()


def test_console_command_lists_its_subcommands():
    """The installed ``hydroarc`` entry point (pyproject [project.scripts]) and its subcommands."""
    import shutil

    exe = shutil.which("hydroarc", path=str(Path(sys.executable).parent)) or shutil.which("hydroarc")
    assert exe, "the hydroarc console command is not installed"
    proc = subprocess.run([exe, "--help"], capture_output=True, text=True, env=ENV, timeout=60)
    assert proc.returncode == 0
    for sub in ("study", "run", "bench", "crosscheck", "convergence"):
        assert sub in proc.stdout, sub


@pytest.mark.parametrize("script, subcommand", [("paper_study.py", "study"), ("run_scenario.py", "run"),
                                                ("bench.py", "bench"), ("plant_crosscheck.py", "crosscheck"),
                                                ("step_convergence.py", "convergence")])
def test_scripts_are_thin_wrappers_of_the_command(script, subcommand):
    text = (ROOT / "scripts" / script).read_text()
    assert f'main(["{subcommand}", *sys.argv[1:]])' in text
    assert len(text.splitlines()) < 20
