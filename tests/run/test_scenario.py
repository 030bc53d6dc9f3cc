"""Scenario files: the schema (every bad-input class, its message and exit status), a file against the
same run built by hand, the paper cases as files, seeds and sensor noise."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hydroarc_mj import cli
from hydroarc_mj.arm.params import ArmParams, default_params, field_names
from hydroarc_mj.arm.plant import HydraulicArm
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import Controller, nominal_model
from hydroarc_mj.run.build import run_case, run_scenario
from hydroarc_mj.run.cases import CASES, PAPER_CASES, PAPER_DIR
from hydroarc_mj.run.motion import ReferenceMotion
from hydroarc_mj.run.scenario import Scenario, ScenarioError, SensorNoise, load_scenario, scenario_from_dict
from hydroarc_mj.run.simulate import simulate

LOG_ARRAYS = ("t", "q", "q_des", "qd", "qd_des", "u", "P1", "P2", "F", "q_meas", "theta_hat")


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


# ----------------------------------------------------------------------------- bad input
BAD = [
    # (file body, key path and message the one line must hold)
    ("[plant]\npaylod = 1.0\n",
     "plant.paylod: unknown key; allowed here: machine, payload, timestep, integrator, params"),
    ("[plant]\nparams = { bogus = 1 }\n", "plant.params.bogus: unknown parameter; the ArmParams fields are ['A1'"),
    ("[plant]\npayload = \"heavy\"\n", 'plant.payload: must be a number; got "heavy"'),
    ("[plant]\npayload = true\n", "plant.payload: must be a number; got true"),
    ("[plant]\npayload = -5.0\n", "plant.payload: must be in [0, 100000] kg; got -5"),
    ("[plant]\ntimestep = 0.5\n", "plant.timestep: must be in (0, 0.01] s; got 0.5"),
    ("[plant]\nparams = { beta_e = -1.0 }\n", "plant.params.beta_e: must be > 0; got -1.0"),
    ("[plant]\nparams = { beta_e = \"soft\" }\n", "plant.params.beta_e: must be a number; got 'soft'"),
    ("[plant]\nparams = { coulomb_friction = [1, 2] }\n",
     "plant.params.coulomb_friction: must have 3 values (swing, boom, stick); got shape (2,)"),
    ("[plant]\nparams = { Pr = 8e6 }\n", "plant.params.Ps: must be > Pr (supply above tank)"),
    ("[motion]\nq_start = [0.0, 0.0, -2.5]\n",
     "motion.q_start: stick -2.5 rad is outside its joint range [-2.27, -0.87] rad"),
    ("[motion]\nq_goal = [0.0, 0.0, 1.0]\n",
     "motion.q_goal: stick 1 rad is outside its joint range [-2.27, -0.87] rad"),
    ("[motion]\nq_goal = [0.0, \"up\", -1.0]\n", 'motion.q_goal[1]: must be a number; got "up"'),
    ("[motion]\nq_goal = [0.0, -1.0]\n",
     "motion.q_goal: must have 3 angles [rad], one per joint of machine arm (swing, boom, stick); got 2"),
    ("[motion]\nv_max = 0.0\n", "motion.v_max: must be > 0 and finite; got 0.0"),
    ("[motion]\nv_max = -0.5\n", "motion.v_max: must be > 0 and finite; got -0.5"),
    ("[motion]\ncycles = 1.5\n", "motion.cycles: must be an integer; got 1.5"),
    ("[motion]\nspeed = 1.0\n", "motion.speed: unknown key; allowed here: q_start, q_goal, v_max, a_max, t_rest"),
    ("[sensors]\nnoise = { q = -1e-5 }\n", "sensors.noise.q: must be a standard deviation >= 0; got -1e-05"),
    ("[sensors]\nnoise = { Q = 1e-5 }\n", "sensors.noise.Q: unknown key; allowed here: q, qd, P"),
    ("[disturbance]\ntorque = [1.0, 2.0]\n",
     "disturbance.torque: must have 3 values [N m] (swing, boom, stick); got 2"),
    ("[controller]\nname = \"nope\"\n",
     "controller.name: unknown controller 'nope'; registered controllers: ['backstepping', 'independent'"),
    ("[controller]\nname = \"observer\"\ngains = { K2 = [1.0, 2.0] }\n",
     "controller.gains.K2: controller option K2 must have shape (3,); got shape (2,)"),
    ("[controller]\nname = \"observer\"\ngains = { K9 = 1.0 }\n",
     "controller.gains.K9: controller 'observer': unknown option(s) ['K9']; its options are ['k1', 'K2'"),
    ("[controller]\nname = \"pid\"\nnominal = { beta_e = 0.0 }\n", "controller.nominal.beta_e: must be > 0; got 0.0"),
    ("[controller]\nname = \"pid\"\nrate = 3000.0\n",
     "controller.rate: the controller period 1/rate = 0.000333333 s must be a whole multiple of plant.timestep"),
    ("duration = -1.0\n", "duration: must be > 0 s; got -1"),
    ("seed = -3\n", "seed: must be an integer >= 0; got -3"),
    ("name = \"a/b\"\n", "name: must be a file stem"),
    ("[plant]\npayload = \n", "not valid TOML: "),
]


@pytest.mark.parametrize("body, expected", BAD, ids=[b[1].split(":")[0] + f"-{i}" for i, b in enumerate(BAD)])
def test_bad_scenario_exits_2_with_one_message_naming_file_key_and_range(tmp_path, capsys, body, expected):
    path = write(tmp_path, body)
    out = tmp_path / "out"
    rc = cli.main(["run", str(path), "--out", str(out), "--controller", "pid"] if "[controller]" not in body
                  else ["run", str(path), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"hydroarc run: {path}: "), err
    assert expected in err, err
    assert not out.exists(), "nothing is written on bad input"


def test_the_python_api_refuses_the_same_with_value_errors():
    # a motion far outside the stick's range, run as a new user would: refused, naming the field and the range
    with pytest.raises(ValueError, match=r"motion\.q_goal: stick 1 rad is outside its joint range \[-2\.27, -0\.87\]"):
        run_case("no_load", "pid", gains="paper", motion=ReferenceMotion(q_goal=(0, 0, 1.0)))
    with pytest.raises(ValueError, match=r"ReferenceMotion\.q_goal: stick 1 rad is outside its joint range"):
        ReferenceMotion(q_goal=(0, 0, 1.0)).check_within(HydraulicArm().joint_range)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['bogus'\]; the fields are \['A1'"):
        ArmParams.from_file(bogus=1)
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['gain'\]; its options are \['kp'"):
        run_case("no_load", "pid", gains="paper", duration=0.01, controller_options={"gain": 1.0})
    with pytest.raises(ValueError, match=r"plant\.payload: must be in \[0, 100000\] kg; got -1"):
        CASES["load"].override({"plant.payload": -1.0})
    with pytest.raises(ValueError, match=r"ReferenceMotion\.q_start must be finite angles \[rad\], one per joint"):
        ReferenceMotion(q_start=(0.0, np.nan, -1.5))
    with pytest.raises(ScenarioError, match=r"controller\.name: required"):
        run_scenario(CASES["no_load"])
    # a Scenario built directly is validated too (pydantic's ValidationError is a ValueError)
    with pytest.raises(ValueError, match="bogus"):
        Scenario(plant={"params": {"bogus": 1.0}})


def test_every_arm_params_field_is_accepted_without_listing_them():
    """plant.params takes the ArmParams fields as they are (new ones included), checked by ArmParams."""
    p = default_params()
    for name in field_names():
        value = getattr(p, name)
        if value is None:
            continue
        value = value.tolist() if isinstance(value, np.ndarray) else value
        s = scenario_from_dict({"plant": {"params": {name: value}}})
        assert s.plant_params().as_dict() == p.as_dict()


# ----------------------------------------------------------------------------- the paper cases as files
def test_paper_cases_are_the_files_and_case_1_is_the_default():
    assert sorted(p.stem for p in PAPER_DIR.glob("*.toml")) == sorted(PAPER_CASES)
    assert tuple(CASES) == PAPER_CASES
    # the schema's defaults are case 1
    assert Scenario().canonical_json() == CASES["no_load"].canonical_json()
    assert CASES["load"].plant.payload == 30.0 and CASES["load"].noise_model() is None
    assert CASES["noise"].noise_model() == SensorNoise(q=5e-5, qd=5e-3, P=1e4)
    for case in CASES.values():
        assert case.controller.name is None   # the study, run_case and hydroarc run name it
        assert case.reference_motion() == ReferenceMotion()


def test_run_id_is_the_run_not_its_name():
    a = CASES["load"].with_controller("pid")
    assert a.run_id() == a.override({"name": "other", "description": "x"}).run_id()
    assert a.run_id() != a.override({"plant.payload": 30.000001}).run_id()
    assert a.run_id() != CASES["load"].with_controller("observer").run_id()
    # values are stored as the class they feed normalises them: an int or a scalar reads as the same run
    b = a.override({"plant.params.coulomb_friction": 100})
    assert b.plant.params["coulomb_friction"] == [100.0, 100.0, 100.0]
    assert b.run_id() == a.override({"plant.params.coulomb_friction": [100.0, 100.0, 100.0]}).run_id()


# ----------------------------------------------------------------------------- a file is the run built by hand
SCENARIO = """
name = "boom-heavy"
duration = 0.6
seed = 3

[plant]
payload = 15.0
timestep = 1.25e-4
params = { beta_e = 2.0e8, Ps = 7.5e6, coulomb_friction = [100, 100, 100] }

[motion]
q_start = [0.2, 0.0, -1.8]
q_goal = [-0.4, 0.5, -1.1]
v_max = 0.5
a_max = 4.0
cycles = 2

[sensors]
noise = { q = 2e-5, qd = 2e-3, P = 5e3 }

[disturbance]
torque = [20.0, -50.0, 30.0]

[controller]
name = "observer"
rate = 1000.0
gain_set = "paper"
gains = { K2 = [620, 500, 480] }
nominal = { beta_e = 2.7148e8, Ps = 6.9e6 }
"""


def _by_hand():
    """The same run as the file, built from the library's classes directly (what run_case did before)."""
    true = default_params().replace(beta_e=2.0e8, Ps=7.5e6, coulomb_friction=(100.0, 100.0, 100.0))
    arm = HydraulicArm(payload=15.0, params=true, timestep=1.25e-4)
    ctrl = registry.make_controller("observer", nominal_model(true.replace(beta_e=2.7148e8, Ps=6.9e6)), 1e-3,
                                    K2=(620.0, 500.0, 480.0))
    motion = ReferenceMotion(q_start=(0.2, 0.0, -1.8), q_goal=(-0.4, 0.5, -1.1), v_max=0.5, a_max=4.0, cycles=2)
    return simulate(arm, ctrl, motion, duration=0.6, noise=SensorNoise(q=2e-5, qd=2e-3, P=5e3), seed=3,
                    case_name="boom-heavy", disturbance=(20.0, -50.0, 30.0))


def test_scenario_file_reproduces_the_run_bit_for_bit(tmp_path, capsys):
    path = write(tmp_path, SCENARIO, "boom-heavy.toml")
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["boom-heavy.json", "boom-heavy.npz",
                                                                    "boom-heavy.parquet"]
    saved = np.load(tmp_path / "out" / "boom-heavy.npz")
    hand = _by_hand()
    # run_case with the same settings: the same path
    base = CASES["no_load"].override({"name": "boom-heavy", "plant.payload": 15.0,
                                      "sensors.noise": {"q": 2e-5, "qd": 2e-3, "P": 5e3},
                                      "disturbance.torque": [20.0, -50.0, 30.0]})
    true = default_params().replace(beta_e=2.0e8, Ps=7.5e6, coulomb_friction=(100.0, 100.0, 100.0))
    via_run_case = run_case(base, "observer", gains="paper", duration=0.6, seed=3, params=true,
                            nominal_params=true.replace(beta_e=2.7148e8, Ps=6.9e6),
                            motion=ReferenceMotion(q_start=(0.2, 0.0, -1.8), q_goal=(-0.4, 0.5, -1.1), v_max=0.5,
                                                      a_max=4.0, cycles=2),
                            controller_options={"K2": np.array([620.0, 500.0, 480.0])})
    assert hand.diverged is None and hand.t.size == 601
    for name in LOG_ARRAYS:
        assert np.array_equal(saved[name], getattr(hand, name)), name
        assert np.array_equal(getattr(via_run_case, name), getattr(hand, name)), name
    assert printed["samples"] == 601 and printed["diverged"] is None
    assert load_scenario(path).run_id() == via_run_case_id(base, true)


def via_run_case_id(base, true):
    return base.override({"duration": 0.6, "seed": 3, "controller.name": "observer",
                          "plant.params": {"beta_e": 2.0e8, "Ps": 7.5e6, "coulomb_friction": [100.0] * 3},
                          "controller.nominal": {"beta_e": 2.7148e8, "Ps": 6.9e6},
                          "motion": {"q_start": [0.2, 0.0, -1.8], "q_goal": [-0.4, 0.5, -1.1], "v_max": 0.5,
                                     "a_max": 4.0, "cycles": 2},
                          "controller.gain_set": "paper", "controller.gains": {"K2": [620, 500, 480]}}).run_id()


# ----------------------------------------------------------------------------- seeds and sensor noise
class _Listener(Controller):
    """Ignores what it reads (a fixed valve sequence) and keeps every Measurement it was handed."""

    name = "test_scenario_listener"
    theta_names = ()

    def __init__(self, nominal, dt):
        super().__init__(nominal, dt)
        self.read = []

    def reset(self, t, meas):
        pass

    def update(self, t, meas):
        self.read.append(np.concatenate([meas.q, meas.qd, meas.P1, meas.P2]))
        return np.array([1.5 * np.sin(7.0 * t), -1.0 * np.sin(5.0 * t), 0.8 * np.cos(3.0 * t)])


_listeners: list = []


def _make_listener(nominal, dt):
    _listeners.append(_Listener(nominal, dt))
    return _listeners[-1]


registry.register("test_scenario_listener", _make_listener)
NOISE = {"q": 2e-5, "qd": 3e-3, "P": 4e4}


def _listen(noise, seed):
    sc = CASES["no_load"].override({"controller.name": "test_scenario_listener", "duration": 0.6, "seed": seed,
                                    "sensors.noise": noise})
    _listeners.clear()
    res = run_scenario(sc)
    (listener,) = [c for c in _listeners if c.read]   # the one that ran (the schema builds one to check it)
    return res, np.array(listener.read)


def test_noise_reaches_what_the_controller_reads_only():
    exact, read_exact = _listen(None, 0)
    noisy, read_noisy = _listen(NOISE, 5)
    assert exact.diverged is None and noisy.diverged is None
    moved = np.ptp(exact.q, axis=0)
    assert np.all(moved > 1e-3), moved   # the arm moves under the fixed valve sequence
    for name in ("q", "qd", "P1", "P2", "F", "u"):
        assert np.array_equal(getattr(exact, name), getattr(noisy, name)), f"noise reached the plant: {name}"
    true = np.hstack([exact.q, exact.qd, exact.P1, exact.P2])
    assert np.array_equal(read_exact, true)   # exact sensors read the true state
    err = read_noisy - true
    expected = np.repeat([NOISE["q"], NOISE["qd"], NOISE["P"], NOISE["P"]], 3)
    assert np.all(np.abs(err.std(axis=0) / expected - 1) < 0.12), err.std(axis=0) / expected
    assert np.all(np.abs(err.mean(axis=0)) < 0.2 * expected), err.mean(axis=0) / expected
    assert np.array_equal(noisy.q_meas - noisy.q, err[:, :3])


def test_same_seed_same_run_other_seed_other_run():
    a, read_a = _listen(NOISE, 5)
    b, read_b = _listen(NOISE, 5)
    c, read_c = _listen(NOISE, 6)
    assert np.array_equal(read_a, read_b) and np.array_equal(a.q_meas, b.q_meas)
    assert not np.array_equal(read_a, read_c)
    # closed loop: the controller acts on what it reads, so the seed moves the arm
    runs = [run_scenario(CASES["noise"].override({"controller.name": "pid", "duration": 0.3, "seed": s}))
            for s in (1, 1, 2)]
    for name in LOG_ARRAYS:
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name)), name
    assert not np.array_equal(runs[0].q, runs[2].q) and not np.array_equal(runs[0].u, runs[2].u)


@pytest.mark.parametrize("path", sorted((Path(__file__).parents[2] / "scenarios" / "examples").glob("*.toml")),
                         ids=lambda p: p.name)
def test_every_example_file_loads(path):
    """The examples the docs point users to stay valid: a sweep file (it names a base) as a sweep, else a scenario."""
    import tomllib

    from hydroarc_mj.experiments.sweep import load_sweep

    if "base" in tomllib.loads(path.read_text()):
        assert load_sweep(path).runs
    else:
        assert load_scenario(path).name == path.stem
