"""The tuning protocol (hydroarc tune) and the gain sets: the objective and constraints by hand, the search
space's mapping, the committed tuned gains reproducing their recorded objective, tuned as the default and
paper gains one option away."""

import json
import math

import numpy as np
import pytest

from hydroarc_controllers.gain_sets import tuned_records
from hydroarc_mj import cli
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import Controller, Gain
from hydroarc_mj.experiments import tuning
from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.result import ERROR_KEY, SATURATION_KEY, TV_KEY
from hydroarc_mj.run.scenario import ScenarioError

BUILTIN = registry.builtin_names()


def _metrics(err, tv=(100.0, 100.0, 100.0), sat=(0.0, 0.0, 0.0), diverged=None):
    return {ERROR_KEY: list(err), TV_KEY: list(tv), SATURATION_KEY: list(sat), "diverged": diverged}


def test_score_by_hand():
    """Objective: the geometric mean of the 9 nominal max|e|; each constraint from its worst run."""
    nominal = {"no_load": (1e-4, 2e-4, 4e-4), "load": (1e-3, 1e-3, 1e-3), "noise": (2e-4, 2e-4, 2e-4)}
    metrics = {}
    for case, err in nominal.items():
        tv = (1500.0, 900.0, 200.0) if case == "noise" else (5000.0, 5000.0, 5000.0)   # only the noise case counts
        sat = (0.0, 0.02, 0.0) if case == "load" else (0.0, 0.0, 0.0)
        metrics[case, "nominal"] = _metrics(err, tv, sat)
        scale = 6.0 if case == "no_load" else 1.0   # perturbed/nominal = 6 on no_load's joints
        metrics[case, "perturbed"] = _metrics(np.asarray(err) * scale)
    ev = tuning.score(metrics)
    by_hand = (1e-4 * 2e-4 * 4e-4 * 1e-9 * 8e-12) ** (1.0 / 9.0)
    assert ev.objective == pytest.approx(by_hand, rel=1e-12)
    assert ev.constraints == pytest.approx({"valve_tv": 0.5, "saturation": 0.01, "robustness": 1.0, "diverged": 0.0})
    assert not ev.feasible
    # within every limit: feasible
    ok = {k: _metrics(m[ERROR_KEY], (900.0,) * 3) for k, m in metrics.items()}
    ok.update({(c, "perturbed"): _metrics(np.asarray(nominal[c]) * 2.9) for c in nominal})
    good = tuning.score(ok)
    assert good.feasible and good.constraints["robustness"] == pytest.approx(2.9 / 3 - 1)
    # a diverged perturbed run: infeasible, finite numbers for Optuna
    ok["load", "perturbed"] = _metrics([math.nan] * 3, diverged="NaN at t = 1.2 s")
    bad = tuning.score(ok)
    assert not bad.feasible and bad.constraints["diverged"] == 1.0 and bad.constraints["robustness"] == 1e6
    assert bad.objective == good.objective   # the nominal runs are unchanged
    ok["noise", "nominal"] = {"error": "ValueError: x", "failed": True}
    assert tuning.score(ok).objective == tuning.INFEASIBLE_OBJECTIVE


def test_search_space_maps_to_options_and_holds_fixed_entries():
    space = {"k1": Gain(10.0, 100.0), "K2": Gain(1.0, 10.0, size=3), "G": Gain((5.0, 1.0), (5.0, 2.0), size=2)}
    assert tuning.parameter_names(space) == ["k1", "K2[0]", "K2[1]", "K2[2]", "G[1]"]
    params = {"k1": 20.0, "K2[0]": 2.0, "K2[1]": 3.0, "K2[2]": 4.0, "G[1]": 1.5}
    assert tuning.options_from_params(space, params) == {"k1": 20.0, "K2": [2.0, 3.0, 4.0], "G": [5.0, 1.5]}
    # the paper gains as the first trial, clipped into the ranges (backstepping: K2 = 12000, 12000, 4000)
    bs = tuning.search_space("backstepping")
    start = tuning.default_params_of("backstepping", bs)
    assert start == {"k1": 60.0, "K2[0]": 12000.0, "K2[1]": 12000.0, "K2[2]": 4000.0,
                     "K3[0]": 300.0, "K3[1]": 300.0, "K3[2]": 300.0}
    for name in BUILTIN:   # every built-in controller states its space, and every range is a real range
        for opt, g in tuning.search_space(name).items():
            assert opt in registry.option_names(name), (name, opt)
            lo, hi = np.broadcast_to(g.low, (g.size,)), np.broadcast_to(g.high, (g.size,))
            assert np.all(lo <= hi) and (not g.log or np.all(lo > 0)), (name, opt)


@pytest.mark.parametrize("name", BUILTIN)
def test_committed_tuned_gains_reproduce_their_recorded_objective(name):
    """The gains in controllers/tuned_gains.toml, evaluated again, give the objective and constraints the
    tuning recorded (to 1e-9): a change of the plant, a controller or the protocol shows here."""
    assert_reproduces(name, tuned_records()[name])


def assert_reproduces(name: str, record: dict, machine: str = "arm") -> None:
    """A committed tuning record, evaluated again on its machine's training cases (with the plant fields it
    trained with): its objective and constraints (to 1e-9), feasible, under the paper arm's trial budget, no
    worse than feasible paper gains."""
    hold = tuning.Hold(**record["hold"]) if "hold" in record else None
    ev = tuning.evaluate(name, dict(record["gains"]), machine=machine, plant=record.get("plant"),
                         nominal=record.get("nominal"), hold=hold)
    if hold is not None:   # the held set's own objective on the machine's plant, as recorded
        again = tuning.hold_of(name, hold.gain_set, machine=machine)
        assert again.gain_set == hold.gain_set and again.reference == pytest.approx(hold.reference, rel=1e-9, abs=0)
    assert ev.objective == pytest.approx(record["objective"], rel=1e-9, abs=0)
    for key, value in record["constraints"].items():
        assert ev.constraints[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    assert ev.feasible
    assert record["trials"] == tuned_records()[BUILTIN[0]]["trials"], "one trial budget for every controller"
    assert record["objective"] <= record["objective_paper"] or not record["paper_feasible"]


VALVE_TUNED = sorted(tuned_records("arm", "tuned_valve"))


@pytest.mark.parametrize("name", VALVE_TUNED)
def test_the_valve_tuned_gains_reproduce_their_recorded_objective(name):
    """controllers/tuned_valve_gains.toml: tuned with an 80 Hz, 0.7-damped spool in the training plant (a valve-aware
    law told of it or not, controllers/valve_step.py); each record names that plant (and what the law was told) and
    reproduces its objective and constraints on it."""
    record = tuned_records("arm", "tuned_valve")[name]
    valve = {"valve_bandwidth_hz": 80, "valve_damping": 0.7}
    assert record["plant"] == valve
    assert "--plant valve_bandwidth_hz=80 valve_damping=0.7" in record["command"]
    if "nominal" in record:     # tuned told of the spool: a valve-aware law, its valve step searched with the gains
        assert registry.factory(name).valve_aware
        assert record["nominal"] == valve and "--nominal valve_bandwidth_hz=80 valve_damping=0.7" in record["command"]
        searched = set(tuning.search_space(name, nominal=valve)) - set(tuning.search_space(name))
        assert searched and searched <= set(record["gains"]), "the valve step's searched options are recorded"
    assert_reproduces(name, record)


def test_the_valve_tuned_set_is_a_gain_set_of_the_controllers_it_has():
    """A controller whose valve tuning found no feasible trial (docs/valves.md) has no tuned_valve set; a valve-aware
    law's set was tuned told of the valve (hydroarc valves runs it valve-aware: its realistic variant)."""
    assert VALVE_TUNED and set(VALVE_TUNED) <= set(BUILTIN)
    for name in VALVE_TUNED:
        assert ("nominal" in tuned_records("arm", "tuned_valve")[name]) == registry.factory(name).valve_aware, name
    for name in BUILTIN:
        expected = {"paper", "tuned"} | ({"tuned_valve"} if name in VALVE_TUNED else set())
        assert set(registry.gain_sets(name)) == expected, name


@pytest.mark.parametrize("option, key", [("--plant", "plant.params"), ("--nominal", "controller.nominal")])
def test_a_bad_plant_or_nominal_field_for_tuning_is_named(tmp_path, capsys, option, key):
    tune = ["tune", "--controller", "observer", "--trials", "1", "--out", str(tmp_path / "t"), option]
    assert cli.main(tune + ["valve_bandwith_hz=80"]) == 2
    assert f"{key}.valve_bandwith_hz: unknown parameter" in capsys.readouterr().err
    assert cli.main(tune + ["valve_bandwidth_hz"]) == 2
    assert f"{option} 'valve_bandwidth_hz': expected FIELD=VALUE" in capsys.readouterr().err
    assert not (tmp_path / "t").exists()


def test_a_tuning_told_of_a_valve_searches_the_valve_step():
    """Told of a valve, a valve-aware law's search space gains the valve step's options (PID's all but the robust
    term's, which it does not take), and every training run tells the controller of it."""
    told = {"valve_bandwidth_hz": 80, "valve_damping": 0.7}
    space = tuning.search_space("observer", nominal=told)
    assert {"valve_filter", "valve_k4", "valve_k5", "valve_bandwidth_error"} <= set(space)
    assert "valve_filter" not in tuning.search_space("observer")
    pid = tuning.search_space("pid", nominal=told)
    assert {"valve_filter", "valve_k4", "valve_k5"} <= set(pid) and "valve_bandwidth_error" not in pid
    assert "valve_filter" not in tuning.search_space("pid")
    runs = tuning.training_scenarios("observer", tuning.paper_options("observer", space), nominal=told)
    assert all(sc.nominal_valve() == told for _, sc in runs)


EXCAVATOR_TUNED = sorted(tuned_records("excavator"))


@pytest.mark.parametrize("name", EXCAVATOR_TUNED)
def test_the_excavators_tuned_gains_reproduce_their_recorded_objective(name):
    """controllers/tuned_gains.excavator.toml: each record, evaluated again on the excavator's training cases,
    gives its objective and constraints (to 1e-9), under the one budget, and beats or equals the paper gains."""
    record = tuned_records("excavator")[name]
    assert record["machine"] == "excavator" and "--machine excavator" in record["command"]
    assert_reproduces(name, record, "excavator")


def test_search_spaces_on_the_excavator_are_sized_and_scaled():
    """n = 4 entries per joint; a torque-unit range scaled per joint by the machine (the swing's by its drive's
    torque, 24.7x the arm's median), the others as on the arm."""
    arm, exc = tuning.search_space("backstepping"), tuning.search_space("backstepping", "excavator")
    assert exc["K2"].size == 4 and exc["K3"].size == 4 and exc["K3"].low == arm["K3"].low
    assert exc["K2"].low[0] == pytest.approx(arm["K2"].low * 24.6857602, rel=1e-6)
    start = tuning.default_params_of("backstepping", exc, "excavator")
    assert start["K3[3]"] == 300.0 and start["K2[0]"] == pytest.approx(12000.0 * 24.6857602, rel=1e-6)


def test_tuned_gains_are_the_default_and_paper_gains_one_option_away(tmp_path, capsys):
    record = tuned_records()["backstepping"]
    tuned = run_case("no_load", "backstepping", duration=0.6)
    paper = run_case("no_load", "backstepping", duration=0.6, gains="paper")
    assert tuned.gain_set == "tuned" and tuned.gains == record["gains"]
    assert paper.gain_set == "paper" and paper.gains == {}
    assert not np.array_equal(tuned.u, paper.u)
    over = run_case("no_load", "backstepping", duration=0.1, controller_options={"k1": 50.0})
    assert over.gains == {**record["gains"], "k1": 50.0}
    # the command: --gains paper
    assert cli.main(["run", "no_load", "--controller", "backstepping", "--duration", "0.6", "--gains", "paper",
                     "--out", str(tmp_path)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["gain_set"] == "paper" and printed[ERROR_KEY] == paper.metrics()[ERROR_KEY]
    # a gain set the controller does not have: named in the error
    from hydroarc_mj.run.cases import get_case

    with pytest.raises(ScenarioError) as err:
        get_case("no_load").override({"controller.name": "pid", "controller.gain_set": "fast"})
    assert err.value.path == ("controller", "gain_set") and "has no gain set 'fast'" in str(err.value)


class _Untunable(Controller):
    name = "test_tuning_untunable"

    def reset(self, t, meas):
        pass

    def update(self, t, meas):
        return np.zeros(3)


def test_a_controller_without_tuned_gains_runs_its_own_and_cannot_be_tuned(capsys):
    registry.register("test_tuning_untunable", _Untunable)
    assert registry.resolve_gain_set("test_tuning_untunable", None) == ("paper", {})
    assert cli.main(["tune", "--controller", "test_tuning_untunable", "--trials", "2", "--out", "x"]) == 2
    assert "states no search_space" in capsys.readouterr().err
    assert cli.main(["tune", "--controller", "nope", "--trials", "2", "--out", "x"]) == 2
    with pytest.raises(SystemExit) as exc:
        cli.main(["tune", "--controller", "pid", "--trials", "0", "--out", "x"])
    assert exc.value.code == 2


def test_tuning_is_seeded_and_starts_from_the_paper_gains(tmp_path):
    """Two tunings with one seed make one history; its first trial is the paper gains."""
    a = tuning.tune("backstepping", 3, tmp_path / "a", seed=5, progress=False)
    b = tuning.tune("backstepping", 3, tmp_path / "b", seed=5, progress=False)
    assert [h["options"] for h in a.history] == [h["options"] for h in b.history]
    assert [h["objective"] for h in a.history] == [h["objective"] for h in b.history]
    start = a.history[0]
    assert start["options"] == {"k1": 60.0, "K2": [12000.0, 12000.0, 4000.0], "K3": [300.0, 300.0, 300.0]}
    assert start["objective"] == tuning.evaluate("backstepping", {}).objective
    assert len({json.dumps(h["options"]) for h in a.history}) == 3
    assert (tmp_path / "a" / "history.csv").read_text().count("\n") == 4
    assert (tmp_path / "a" / "history.png").stat().st_size > 5e3


def test_a_tuning_starts_from_gain_sets_and_scenario_files(tmp_path, monkeypatch):
    """--start: the trials right after the paper gains are the named gain set's and a scenario file's gains,
    clipped into the ranges, an option the source lacks at the paper gains'; the record names the starts and keeps
    the gains they ran (the
    runs replaced by a stand-in objective, k1 [rad]: what is checked is which gains the trials get)."""
    space = tuning.search_space("backstepping")
    tuned = registry.resolve_gain_set("backstepping", "tuned")[1]
    assert tuning.start_options("backstepping", "tuned") == tuned
    scenario = tmp_path / "start.toml"
    scenario.write_text('[controller]\nname = "backstepping"\ngain_set = "paper"\ngains = { k1 = 1e9 }\n')
    paper = tuning.default_params_of("backstepping", space)
    params = tuning.params_of_options(space, tuning.start_options("backstepping", str(scenario)), paper)
    assert params["k1"] == space["k1"].high and params["K2[1]"] == paper["K2[1]"]
    def stand_in(name, options, *args):
        return tuning.Evaluation(float(options["k1"]), dict.fromkeys(tuning.CONSTRAINTS, -1.0), {})

    monkeypatch.setattr(tuning, "evaluate", stand_in)
    report = tuning.tune("backstepping", 3, tmp_path / "t", seed=5, progress=False, starts=("tuned", str(scenario)))
    assert report.history[1]["options"] == {k: tuned[k] for k in space}
    assert report.history[2]["options"]["k1"] == space["k1"].high
    assert report.best["starts"] == ["tuned", str(scenario)]
    # the gains each start ran, kept with its name: a gain set named as a start may change after the tuning
    assert report.best["start_gains"] == {"tuned": report.history[1]["options"],
                                          str(scenario): report.history[2]["options"]}
    assert report.best["objective"] == min(h["options"]["k1"] for h in report.history)


@pytest.mark.parametrize("source, message", [("tuned_vlave", "has no gain set 'tuned_vlave'"),
                                             ("nowhere.toml", "nowhere.toml"),
                                             ("scenarios/examples/observer-real-valve.toml",
                                              "its controller.name is 'observer', not 'overparam'")])
def test_a_bad_tuning_start_is_named(tmp_path, capsys, source, message):
    tune = ["tune", "--controller", "overparam", "--trials", "1", "--out", str(tmp_path / "t"), "--start", source]
    assert cli.main(tune) == 2
    err = capsys.readouterr().err
    assert f"--start {source!r}" in err and message in err
    assert not (tmp_path / "t").exists()


def test_narrowed_space_by_hand():
    """--narrow: the box the starts span, widened by a fraction of each range on its own scale, clipped into it."""
    space = {"k1": Gain(10.0, 1e4), "K2": Gain(0.0, 10.0, log=False, size=2), "G": Gain(5.0, 5.0)}
    points = [{"k1": 100.0, "K2[0]": 2.0, "K2[1]": 9.0}, {"k1": 1000.0, "K2[0]": 3.0, "K2[1]": 9.5}]
    box = tuning.narrowed_space(space, points, 0.1)
    # k1: log10 from 2 to 3, widened by 0.1 x 3 decades on each side; K2: linear, 0.1 x 10 each side, clipped at 10
    assert box["k1"].low[0] == pytest.approx(10 ** 1.7) and box["k1"].high[0] == pytest.approx(10 ** 3.3)
    assert box["K2"].low == pytest.approx((1.0, 8.0)) and box["K2"].high == pytest.approx((4.0, 10.0))
    assert box["G"] == space["G"]._replace(low=(5.0,), high=(5.0,)) and box["k1"].log and not box["K2"].log
    whole = tuning.narrowed_space(space, points, 1.0)
    assert whole["k1"].low[0] == pytest.approx(10.0) and whole["K2"].high == pytest.approx((10.0, 10.0))
    with pytest.raises(tuning.TuningError, match="--narrow needs at least one --start"):
        tuning.narrowed_space(space, [], 0.1)
    for bad in (0.0, 1.5, -0.1, 1e-17, math.nan):
        with pytest.raises(tuning.TuningError, match=r"--narrow must be a fraction of each range in \[0.001, 1\]"):
            tuning.narrowed_space(space, points, bad)
    # a start on a log range's top (exp(log v) need not be v) and the narrowest box: every start inside, searched
    top = [{"k1": 1e4, "K2[0]": 10.0, "K2[1]": 0.0}, {"k1": 5000.000000000001, "K2[0]": 10.0, "K2[1]": 0.0}]
    thin = tuning.narrowed_space(space, top, tuning.MIN_NARROW)
    assert thin["k1"].high[0] == 1e4 and thin["k1"].low[0] <= 5000.000000000001 < 1e4
    assert thin["K2"].low[0] < 10.0 == thin["K2"].high[0] and thin["K2"].low[1] == 0.0 < thin["K2"].high[1]


def test_the_hold_constraint_by_hand():
    """--hold: the nominal runs on the machine's own plant within HOLD_RATIO of the held set's objective there."""
    metrics = {(c, k): _metrics((1e-4, 1e-4, 1e-4)) for c in tuning.TRAINING_CASES for k in ("nominal", "perturbed")}
    held = {"no_load": (1e-4, 2e-4, 4e-4), "load": (1e-3, 1e-3, 1e-3), "noise": (2e-4, 2e-4, 2e-4)}
    metrics.update({(c, tuning.HELD): _metrics(err) for c, err in held.items()})
    by_hand = (1e-4 * 2e-4 * 4e-4 * 1e-9 * 8e-12) ** (1.0 / 9.0)
    hold = tuning.Hold("tuned", reference=2e-4)
    ev = tuning.score(metrics, hold)
    assert ev.objective == pytest.approx(1e-4, rel=1e-12), "the objective stays the training plant's"
    assert ev.constraints["hold"] == pytest.approx(by_hand / (1.2 * 2e-4) - 1.0, rel=1e-12)
    assert not ev.feasible                     # 3.42e-4 > 1.2 x 2e-4
    assert tuning.score(metrics, hold._replace(reference=3e-4)).feasible
    assert "hold" not in tuning.score(metrics).constraints
    metrics["load", tuning.HELD] = _metrics([math.nan] * 3, diverged="NaN at t = 0.3 s")
    bad = tuning.score(metrics, hold._replace(reference=3e-4))
    assert bad.constraints["hold"] == pytest.approx(tuning.INFEASIBLE_OBJECTIVE / (1.2 * 3e-4) - 1.0)
    assert bad.constraints["diverged"] == 1.0


def test_a_narrowed_held_tuning_searches_the_box_and_records_both(tmp_path, monkeypatch):
    """--narrow and --hold: after the paper gains and the starts, every trial inside the starts' box; the record
    names the fraction and the held set's objective; the history keeps the hold column (the runs replaced by
    stand-ins, k1 [rad] as the objective)."""
    calls = []

    def stand_in(name, options, executor, machine, plant, nominal, hold):
        calls.append(hold)
        constraints = dict.fromkeys(tuning.CONSTRAINTS, -1.0) | {"hold": options["k1"] / 100.0 - 1.0}
        return tuning.Evaluation(float(options["k1"]), constraints, {})

    monkeypatch.setattr(tuning, "evaluate", stand_in)
    monkeypatch.setattr(tuning, "held_objective", lambda name, options, *args: 1.5e-4)
    starts = ("tuned", "tuned_valve")
    report = tuning.tune("backstepping", 12, tmp_path / "t", seed=3, progress=False, starts=starts, narrow=0.05,
                         hold="tuned", plant={"valve_bandwidth_hz": 80}, nominal={"valve_bandwidth_hz": 80})
    assert calls and all(h == tuning.Hold("tuned", 1.5e-4) for h in calls)
    full = tuning.search_space("backstepping", nominal={"valve_bandwidth_hz": 80})
    paper = tuning.default_params_of("backstepping", full)
    box = tuning.narrowed_space(full, tuning.start_params("backstepping", full, starts, paper), 0.05)
    assert report.history[0]["options"] == tuning.paper_options("backstepping", full)
    for h in report.history[1:]:
        for opt, g in box.items():
            v = np.broadcast_to(np.asarray(h["options"][opt], float), (g.size,))
            assert np.all(v >= np.asarray(g.low) * (1 - 1e-12)) and np.all(v <= np.asarray(g.high) * (1 + 1e-12)), opt
    assert report.best["narrow"] == 0.05 and report.best["hold"] == {"gain_set": "tuned", "reference": 1.5e-4,
                                                                      "ratio": tuning.HOLD_RATIO}
    feasible = [h for h in report.history if all(v <= 0.0 for v in h["constraints"].values())]
    assert report.best["objective"] == min(h["objective"] for h in feasible), "the best feasible trial, held"
    assert report.best["constraints"]["hold"] == pytest.approx(report.best["objective"] / 100.0 - 1.0)
    back = tuning.read_history(tmp_path / "t" / "history.csv")
    assert [h["constraints"] for h in back] == [h["constraints"] for h in report.history]


@pytest.mark.parametrize("extra, message", [(["--hold", "tuned_vlave"], "--hold 'tuned_vlave'"),
                                            (["--narrow", "0.1"], "--narrow needs at least one --start"),
                                            (["--narrow", "0"], "--narrow must be a fraction"),
                                            (["--start", "tuned", "--narrow", "0"], "--narrow must be a fraction")])
def test_a_bad_hold_or_narrow_is_named(tmp_path, capsys, extra, message):
    tune = ["tune", "--controller", "backstepping", "--trials", "1", "--out", str(tmp_path / "t"), *extra]
    assert cli.main(tune) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "t").exists()


def test_a_tuning_holds_fixed_options_and_records_them(tmp_path, monkeypatch, capsys):
    """--fix: options outside the search space held in every trial (the paper gains' too) and written with the
    gains and as ``fixed`` (the runs replaced by a stand-in objective, k1 [rad]); an option the search space has,
    one the controller does not take, or a value it refuses, exits 2 naming it, before any trial."""
    seen = []

    def stand_in(name, options, *args):
        seen.append(dict(options))
        return tuning.Evaluation(float(options["k1"]), dict.fromkeys(tuning.CONSTRAINTS, -1.0), {})

    monkeypatch.setattr(tuning, "evaluate", stand_in)
    fixed = {"betas": "from_theta", "payload_estimator": "ls"}
    report = tuning.tune("overparam", 3, tmp_path / "t", seed=1, progress=False, fixed=fixed)
    assert len(seen) == 3 and all(o["betas"] == "from_theta" and o["payload_estimator"] == "ls" for o in seen)
    assert seen[0] == {**fixed, **tuning.paper_options("overparam", tuning.search_space("overparam"))}
    assert report.best["fixed"] == fixed and report.best["gains"]["betas"] == "from_theta"
    monkeypatch.undo()
    tune = ["tune", "--controller", "overparam", "--trials", "1", "--out", str(tmp_path / "u"), "--fix"]
    for items, message in [(["K3=100"], "--fix K3: searched by the tuning of 'overparam'"),
                           (["betas=bogus"], "controller.gains.betas: controller option betas must be one of"),
                           (["beta=from_theta"], "controller.gains.beta: controller 'overparam': unknown option"),
                           (["betas"], "--fix 'betas': expected FIELD=VALUE")]:
        assert cli.main(tune + items) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "u").exists()
