"""The held-out scenarios (scenarios/heldout/, never seen by tuning) with the tuned gains: the payload the
observer-based ARC ends with on every held-out scenario and paper case, and every controller's tracking
within MARGIN x what was measured there (tests/measured_bounds.py, HELDOUT_TUNED)."""

import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from measured_bounds import HELDOUT_TUNED, MARGIN

from hydroarc_mj.control import registry
from hydroarc_mj.experiments.compare import comparison_scenarios, heldout_scenarios
from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.result import ERROR_KEY, PAYLOAD_KEY

SCENARIOS = comparison_scenarios()
CONTROLLERS = registry.builtin_names()


def _run(job):
    name, ctrl = job
    r = run_case(SCENARIOS[name][1], ctrl)
    return job, r.metrics()


@pytest.fixture(scope="module")
def runs():
    jobs = [(s, c) for s in heldout_scenarios() for c in CONTROLLERS]
    jobs += [(s, "observer") for s, (split, _) in SCENARIOS.items() if split == "training"]
    with ProcessPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1))) as pool:
        return dict(pool.map(_run, jobs))


def test_at_least_four_heldout_scenarios_none_of_them_a_training_case():
    held = heldout_scenarios()
    assert len(held) >= 4
    training = [sc for split, sc in SCENARIOS.values() if split == "training"]
    for sc in held.values():
        assert all(sc.canonical_json() != t.canonical_json() for t in training)
    payloads = {sc.plant.payload for sc in held.values()}
    assert {15.0, 45.0} <= payloads
    assert any(any(sc.disturbance.torque) for sc in held.values())
    assert any(sc.sensors.noise is not None and sc.sensors.noise.q > 5e-5 for sc in held.values())


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_observer_payload_estimate_ends_at_the_truth(runs, name):
    """Within 1.5 kg of zero with no payload, within 10 % of a payload of 10 kg or more."""
    m = runs[name, "observer"]
    truth = SCENARIOS[name][1].plant.payload
    est = m[PAYLOAD_KEY]
    assert m["diverged"] is None
    assert m["gain_set"] == "tuned"
    if truth == 0.0:
        assert abs(est) <= 1.5, est
    else:
        assert abs(est - truth) <= 0.1 * truth, (est, truth)
    # the excitation the estimate rests on, measured over the run (N m per kg of payload error)
    assert m["payload_excitation"] > 1.0, m["payload_excitation"]


@pytest.mark.parametrize("name, controller", sorted(HELDOUT_TUNED))
def test_tuned_tracking_on_heldout_within_measured_bounds(runs, name, controller):
    m = runs[name, controller]
    assert m["diverged"] is None and m["gain_set"] == "tuned"
    assert np.all(np.array(m[ERROR_KEY]) <= MARGIN * np.array(HELDOUT_TUNED[name, controller])), m[ERROR_KEY]


def test_every_heldout_run_has_a_bound():
    assert set(HELDOUT_TUNED) == {(s, c) for s in heldout_scenarios() for c in CONTROLLERS}


def test_compare_command_writes_its_tables(tmp_path, capsys):
    """hydroarc compare on a subset: one row per run, the tables in compare.md, bad input exits 2."""
    from hydroarc_mj import cli

    out = tmp_path / "cmp"
    assert cli.main(["compare", "--out", str(out), "--controller", "pid", "backstepping", "--gains", "tuned",
                     "--scenario", "no_load", "payload-45kg", "--duration", "0.6", "--serial"]) == 0
    import json

    rows = json.loads((out / "compare.json").read_text())["runs"]
    assert sorted((r["scenario"], r["controller"]) for r in rows) == [
        ("no_load", "backstepping"), ("no_load", "pid"), ("payload-45kg", "backstepping"), ("payload-45kg", "pid")]
    assert all(r["metrics"]["samples"] == 601 and r["metrics"]["gain_set"] == "tuned" for r in rows)
    md = (out / "compare.md").read_text()
    assert "## payload-45kg (held out; payload 45 kg)" in md and "| pid | tuned |" in md
    assert (out / "compare.csv").read_text().count("\n") == 5
    assert cli.main(["compare", "--out", str(out), "--scenario", "nope", "--serial"]) == 2
    assert "unknown scenario(s) ['nope']" in capsys.readouterr().err
