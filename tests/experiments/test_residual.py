"""The residual policy search: its features read the observation's fields, a seed gives one result, a zero
policy is the PID's own run, and bad settings are named."""

from __future__ import annotations

import numpy as np
import pytest

from hydroarc_mj.envs.track import OBSERVATION_FIELDS, TrackEnv
from hydroarc_mj.experiments import residual
from hydroarc_mj.run.build import run_scenario
from hydroarc_mj.run.cases import get_case

pytestmark = pytest.mark.filterwarnings("ignore:.*(recommend using a symmetric|precision lowered).*")


def test_features_are_the_error_its_rate_and_the_reference_acceleration():
    n = 3
    obs = np.arange(len(OBSERVATION_FIELDS) * n, dtype=float)
    f = residual.features(obs, n)
    field = lambda name: obs[OBSERVATION_FIELDS.index(name) * n:(OBSERVATION_FIELDS.index(name) + 1) * n]
    assert np.array_equal(f[:, 0], field("e") / 1e-3)
    assert np.array_equal(f[:, 1], (field("qd") - field("qd_des")) / 1e-2)
    assert np.array_equal(f[:, 2], field("qdd_des"))
    w = np.zeros((n, 3))
    w[0, 0] = 1.0
    assert residual.act(w, obs)[0] == residual.RESIDUAL_MAX          # clipped
    assert np.array_equal(residual.act(np.zeros((2, n, 3)), np.stack([obs, obs])), np.zeros((2, n)))


def test_a_seed_gives_one_training_and_the_weights_move():
    a = residual.train(generations=2, pairs=1, seed=3, duration=0.2)
    b = residual.train(generations=2, pairs=1, seed=3, duration=0.2)
    assert np.array_equal(a.weights, b.weights) and a.history == b.history
    assert np.any(a.weights != 0) and a.episodes == 2 * 3
    assert [h["case"] for h in a.history] == ["no_load", "load"]
    c = residual.train(generations=2, pairs=1, seed=4, duration=0.2)
    assert not np.array_equal(a.weights, c.weights)


def test_a_zero_policy_is_the_pids_own_run():
    sc = get_case("noise").override({"duration": 0.5})
    a, b = residual.run_with_policy(sc, np.zeros((3, 3))), run_scenario(sc.with_controller("pid"))
    assert np.array_equal(a.q, b.q) and np.array_equal(a.u, b.u)
    moved = residual.run_with_policy(sc, np.full((3, 3), 0.05))
    assert not np.array_equal(moved.q, b.q)


@pytest.mark.parametrize(("kwargs", "match"), [({"generations": 0}, "generations must be an integer >= 1"),
                                               ({"pairs": 1.5}, "pairs must be an integer >= 1"),
                                               ({"sigma": 0.0}, "sigma must be a number > 0"),
                                               ({"step": float("nan")}, "step must be a number > 0")])
def test_bad_settings_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        residual.train(**kwargs)


def test_the_table_has_a_row_per_scenario_and_the_change():
    rows = [dict(split="training", scenario="no_load", before=[2.0, 4.0, 1.0], after=[1.0, 2.0, 0.5]),
            dict(split="held out", scenario="x", before=[1.0, 1.0, 1.0], after=None)]
    text = residual.table(rows, TrackEnv(get_case("no_load").override({"duration": 0.1})).joint_names)
    assert "| training | no_load | 2, 4, 1 | 1, 2, 0.5 | -50.0% |" in text
    assert "| held out | x | 1, 1, 1 | failed | n/a |" in text


def test_the_command_writes_its_record_table_figure_and_docs_block(tmp_path):
    root = tmp_path / "repo"
    (root / "docs").mkdir(parents=True)
    block = "<!-- hydroarc:residual-table begin (written by: hydroarc train-residual --docs) -->\nold\n" \
            "<!-- hydroarc:residual-table end -->\n"
    (root / "docs" / "envs.md").write_text("# envs\n" + block)
    out = tmp_path / "out"
    record = residual.run_training(out, generations=1, pairs=1, docs=root, duration=0.6)
    assert {p.name for p in out.iterdir()} == {"residual.json", "residual.md", "residual_curve.png"}
    assert (root / "docs" / "residual_curve.png").stat().st_size > 5000
    text = (root / "docs" / "envs.md").read_text()
    assert "old" not in text and "| held out | payload-45kg |" in text and "cut to 0.6 s" in text
    assert record["episodes"] == 3 and len(record["rows"]) == 9 and sorted(record["baseline_returns"]) == sorted(
        ["no_load", "load", "noise"])


def test_docs_without_the_block_are_refused_before_anything_runs(tmp_path):
    (tmp_path / "docs").mkdir()
    with pytest.raises(ValueError, match="residual-table"):
        residual.run_training(tmp_path / "out", generations=1, pairs=1, docs=tmp_path, duration=0.2)
    assert not (tmp_path / "out").exists()
