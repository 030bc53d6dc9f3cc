"""Identification on synthetic logs: a plant with numbers the fit is not told, its log with sensor noise, the
fitted values within stated bounds of the truth (and inside their intervals), the held-out error below the
starting model's, warnings for what a log at rest cannot excite, and bad input named before anything is
written."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from hydroarc_mj.experiments.executor import Executor
from hydroarc_mj.experiments.identify import identified_toml, identify, run_identify
from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.cases import get_case
from hydroarc_mj.run.machine_log import read_log, write_log
from hydroarc_mj.run.scenario import scenario_from_dict

TRUTH = {"beta_e": 2.0e8, "coulomb_friction": [80.0, 80.0, 80.0]}
PAYLOAD = 12.0


@pytest.fixture(scope="module")
def arm_log(tmp_path_factory):
    """The paper's case 3 (its sensor noise) on an arm with another bulk modulus, seal friction and payload."""
    sc = get_case("noise").override({"plant.params.beta_e": TRUTH["beta_e"], "plant.payload": PAYLOAD,
                                     "plant.params.coulomb_friction": TRUTH["coulomb_friction"], "duration": 3.0})
    path = write_log(run_case(sc, "pid"), tmp_path_factory.mktemp("logs") / "arm.parquet")
    return read_log(path, ("swing", "boom", "stick"))


@pytest.fixture(scope="module")
def arm_fit(arm_log):
    with Executor("threads", workers=2) as ex:
        return identify(arm_log, "arm", ["beta_e", "payload", "coulomb_friction"], window=0.5, executor=ex)


def test_the_fit_finds_the_arms_numbers(arm_fit):
    """Bounds from the measured fit (3 s of log: beta_e -0.65 %, payload -0.07 kg, friction +6 % at most;
    held out 0.07-0.11 mrad) with a margin of 2-3x; a 5 % error in how beta_e enters the model fails them. The
    equation error before it (measured beta_e +0.9 %, payload +0.11 kg, friction -6.4 .. -0.2 %) is where the
    output error started."""
    assert arm_fit.started_from == "equation"
    eq = {k: v.value for k, v in arm_fit.equation.estimates.items()}
    assert abs(eq["beta_e"] / TRUTH["beta_e"] - 1) < 0.02 and abs(eq["payload"] - PAYLOAD) < 0.3, eq
    assert all(abs(eq[f"coulomb_friction[{c}]"] / 80.0 - 1) < 0.15 for c in ("swing_cyl", "boom_cyl", "stick_cyl"))
    got = {r["label"]: r for r in arm_fit.parameters}
    assert abs(got["beta_e"]["value"] / TRUTH["beta_e"] - 1) < 0.02
    assert abs(got["payload"]["value"] - PAYLOAD) < 0.25
    for name in ("swing_cyl", "boom_cyl", "stick_cyl"):
        assert abs(got[f"coulomb_friction[{name}]"]["value"] / 80.0 - 1) < 0.12
    truths = {"beta_e": TRUTH["beta_e"], "payload": PAYLOAD}
    for label, r in got.items():
        truth = truths.get(label, 80.0)
        assert r["low"] <= truth <= r["high"], (label, r)     # the intervals cover the truth
    assert arm_fit.warnings == []
    for joint, v in arm_fit.validation.items():                # held out: the fitted model tracks the log
        assert v["fitted"] < 0.3 * v["start"] and v["fitted"] < 2.5e-4, (joint, v)


def test_the_identified_table_is_a_scenarios_plant(arm_fit):
    import tomllib

    data = tomllib.loads(identified_toml(arm_fit))
    sc = scenario_from_dict(data)
    assert sc.plant.payload == pytest.approx(PAYLOAD, abs=0.5)
    assert sc.plant_params().beta_e == pytest.approx(TRUTH["beta_e"], rel=0.01)


def test_a_log_at_rest_excites_neither_the_bulk_modulus_nor_the_friction(tmp_path):
    sc = get_case("no_load").override({"motion.t_rest": 5.0, "duration": 2.0,
                                       "plant.params.coulomb_friction": TRUTH["coulomb_friction"]})
    log = read_log(write_log(run_case(sc, "pid"), tmp_path / "rest.parquet"), ("swing", "boom", "stick"))
    fit = identify(log, "arm", ["beta_e", "coulomb_friction"], window=0.5)
    named = " ".join(fit.warnings)
    assert "beta_e" in named and "coulomb_friction[boom_cyl]" in named and "does not excite" in named


def test_no_payload_is_identified_as_none_not_as_unexcited(tmp_path):
    """Measured on 0.5 s of case 3 (at rest, no payload): 0.08 +- 0.38 kg, no warning; its standard error is
    taken against the payload's unit (6 kg on the arm), not against a value near zero."""
    sc = get_case("noise").override({"duration": 0.5})
    log = read_log(write_log(run_case(sc, "pid"), tmp_path / "rest.parquet"), ("swing", "boom", "stick"))
    fit = identify(log, "arm", ["payload"], window=0.1)
    (r,) = fit.parameters
    assert abs(r["value"]) < 0.5 and r["low"] <= 0.0 <= r["high"] and fit.warnings == [], (r, fit.warnings)


def test_the_excavators_payload(tmp_path):
    """Measured: 898.6 kg, standard error 7.2 kg from 3 s of log (the equation error before it 911.0 +- 2.9 kg;
    from 2 s, 891.3 +- 10.7 kg); the bound is 4x the measured error."""
    sc = get_case("noise", "excavator").override({"plant.payload": 900.0, "duration": 3.0})
    log = read_log(write_log(run_case(sc, "pid"), tmp_path / "x.parquet"), ("swing", "boom", "arm", "bucket"))
    fit = identify(log, "excavator", ["payload"], window=0.5)
    (r,) = fit.parameters
    assert abs(r["value"] - 900.0) < 6.0 and r["low"] <= 900.0 <= r["high"], r


def test_bad_input_is_named_and_nothing_is_written(arm_log, tmp_path):
    bad = tmp_path / "bad.csv"
    lines = ["t,u_swing,u_boom,u_stick,q_swing,q_boom,q_stick"]
    lines += [f"{k * 1e-3},0,0,0,0,0,{'nan' if k == 3 else -1.57}" for k in range(10)]
    bad.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "hydroarc_mj.cli", "identify", str(bad), "--fit", "beta_e",
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "column 'q_stick', row 3 (line 5 of the file): nan" in proc.stderr
    assert not out.exists()
    with pytest.raises(ValueError, match="not a joint of the machine"):
        run_identify(arm_log.source, "excavator", ["beta_e"], out)
    with pytest.raises(ValueError, match="unknown parameter 'bulk'"):
        run_identify(arm_log.source, "arm", ["bulk"], out)
    tiny = dataclasses.replace(arm_log, **{f: getattr(arm_log, f)[:5] for f in ("t", "u", "q", "qd", "P1", "P2")})
    with pytest.raises(ValueError, match="5 samples .* are too few for a fit and a validation"):
        identify(tiny, "arm", ["beta_e"], window=0.5)
    assert not out.exists()
    assert np.isfinite(arm_log.q).all()


def test_the_commands_help_lists_the_fittable_parameters():
    from hydroarc_mj import cli
    from hydroarc_mj.experiments.identify import FITTABLE, METHODS

    sub = next(a for a in cli.parser()._actions if a.dest == "command").choices["identify"]
    text = next(a for a in sub._actions if a.dest == "fit").help
    listed = text.split(": ", 1)[1].split(" (")[0].split(", ")
    assert listed == list(FITTABLE)
    method = next(a for a in sub._actions if a.dest == "method")
    assert tuple(method.choices) == METHODS
