"""The 2-joint crane of docs/machines.md, built from that page alone: it passes check-machine and tracks a
motion under the backstepping and the independent ARC (a machine of neither shipped kind: two joints, no
sensors in its MJCF, every number from the page)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from hydroarc_mj.run.build import run_scenario
from hydroarc_mj.run.result import ERROR_KEY
from hydroarc_mj.run.scenario import scenario_from_dict
from hydroarc_mj.verify.machine_check import check_machine

DOC = Path(__file__).resolve().parents[2] / "docs" / "machines.md"
SECTION = "## A complete small example"
# max|e| after 0.5 s per joint (boom, jib) [rad] on this move (0.3 and 0.4 rad) with paper gains and a 200 kg
# payload the controllers are not told: measured 0.0312, 0.00163 (backstepping) and 0.0285, 0.00889
# (independent ARC); bounds 1.5x those. A law that does nothing leaves errors of the whole move.
BOUNDS = {"backstepping": (0.0468, 0.00245), "independent": (0.0428, 0.0133)}


def crane_files(folder: Path) -> Path:
    text = DOC.read_text()
    section = text[text.index(SECTION):]
    xml = re.search(r"```xml\n(.*?)```", section, re.S).group(1)
    toml = re.search(r"```toml\n(.*?)```", section, re.S).group(1)
    (folder / "crane.xml").write_text(xml)
    (folder / "crane.toml").write_text(toml)
    return folder / "crane.xml"


@pytest.fixture(scope="module")
def crane(tmp_path_factory):
    return crane_files(tmp_path_factory.mktemp("crane"))


def test_the_docs_crane_passes_check_machine(crane):
    report = check_machine(crane)
    assert report.ok, report.problems
    assert [r.joint for r in report.rows] == ["boom", "jib"]
    assert report.model_error < 1e-12


def scenario(crane: Path, controller: str):
    return scenario_from_dict({"name": "crane", "plant": {"machine": str(crane), "payload": 200.0},
                               "motion": {"q_start": [0.3, -1.2], "q_goal": [0.6, -0.8], "v_max": 0.3, "a_max": 1.0,
                                          "t_rest": 0.5, "t_dwell": 0.5, "t_end_rest": 0.5},
                               "controller": {"name": controller, "gain_set": "paper"}})


@pytest.mark.parametrize("controller", sorted(BOUNDS))
def test_the_docs_crane_tracks_under_the_backstepping_and_the_independent_arc(crane, controller):
    r = run_scenario(scenario(crane, controller))
    assert r.failure is None, r.failure
    assert r.joints == ("boom", "jib")
    err = np.asarray(r.metrics()[ERROR_KEY])
    assert np.all(err < BOUNDS[controller]), err
