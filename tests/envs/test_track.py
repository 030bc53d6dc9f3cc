"""The Gymnasium environments: Gymnasium's own conformance check, the residual mode against the controller's
own run, seeding, the reward and the episode's ends, and bad arguments."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hydroarc_mj.envs  # noqa: F401  (registers the ids)
from hydroarc_mj.envs import ENV_IDS
from hydroarc_mj.envs.track import OBSERVATION_FIELDS, REWARD_WEIGHTS, TrackEnv
from hydroarc_mj.run.build import run_scenario
from hydroarc_mj.run.cases import get_case

pytestmark = pytest.mark.filterwarnings("ignore:.*(recommend using a symmetric|precision lowered).*")


def short(case: str = "no_load", machine: str = "arm", duration: float = 0.6):
    return get_case(case, machine).override({"duration": duration})


def play(env, actions):
    """(observations, rewards, terminated, truncated) of the reset and each action."""
    obs, _ = env.reset(seed=7)
    out = [obs]
    rewards, flags = [], []
    for a in actions:
        obs, r, te, tr, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        flags.append((te, tr))
        if te or tr:
            break
    return np.array(out), np.array(rewards), flags


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_gymnasium_check_env_passes(env_id):
    env = gym.make(env_id, scenario=short(machine=ENV_IDS[env_id]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # any warning of the checker but the action-scale advice fails the test
        warnings.filterwarnings("ignore", message=".*recommend using a symmetric and normalized space.*")
        check_env(env.unwrapped, skip_render_check=True)


def test_check_env_with_rendering(tmp_path):
    """The full check, render mode included, in a process that picks MuJoCo's offscreen OpenGL first."""
    script = textwrap.dedent("""
        import sys, warnings
        warnings.filterwarnings("ignore")
        import gymnasium as gym
        from gymnasium.utils.env_checker import check_env
        import hydroarc_mj.envs
        for env_id in hydroarc_mj.envs.ENV_IDS:
            try:
                env = gym.make(env_id, render_mode="rgb_array")
                env.reset()
                img = env.render()
            except RuntimeError as exc:
                if "OpenGL" in str(exc):
                    sys.exit(3)
                raise
            assert img.dtype.name == "uint8" and img.ndim == 3 and img.shape[2] == 3 and img.std() > 5, env_id
            check_env(gym.make(env_id).unwrapped)
        print("ok")
    """)
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    if proc.returncode == 3:
        pytest.skip("no OpenGL context for offscreen rendering here")
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stdout + proc.stderr


@pytest.mark.parametrize(("machine", "case", "controller"), [
    ("arm", "no_load", "pid"),
    ("arm", "noise", "observer"),
    ("excavator", "noise", "observer"),
])
def test_a_zero_residual_is_the_controllers_own_run_bit_for_bit(machine, case, controller):
    scenario = get_case(case, machine).override({"duration": 1.5})
    env = TrackEnv(scenario, residual=controller, action_rate=50.0)
    env.reset()
    steps = 0
    while True:
        _, _, terminated, truncated, _ = env.step(np.zeros(env.n_joints))
        steps += 1
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == env.episode_actions == 75
    a, b = env.result(), run_scenario(scenario.with_controller(controller))
    assert a.q.shape == b.q.shape == (1501, env.n_joints)
    assert np.max(np.abs(a.q - b.q)) == 0.0
    for field in ("q", "qd", "P1", "P2", "u", "q_meas", "F", "theta_hat"):
        assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True), field
    assert a.metrics() | {"wall_time_s": 0} == b.metrics() | {"wall_time_s": 0}


def test_a_residual_changes_the_run():
    """The identity above is not vacuous: a small constant residual moves the swing."""
    env = TrackEnv(short(), residual="pid")
    env.reset()
    for _ in range(20):
        env.step(np.array([0.2, 0.0, 0.0]))
    moved = env.result()
    base = run_scenario(short().with_controller("pid"))
    assert np.max(np.abs(moved.q[:, 0] - base.q[:moved.q.shape[0], 0])) > 1e-5


def test_seeded_rollouts_repeat_and_the_seed_is_the_noise():
    actions = np.random.default_rng(1).uniform(-0.5, 0.5, (30, 3))
    scenario = short("noise")
    a = play(TrackEnv(scenario, residual="pid"), actions)
    b = play(TrackEnv(scenario, residual="pid"), actions)
    for x, y in zip(a, b):
        assert np.array_equal(np.asarray(x), np.asarray(y))
    env = TrackEnv(scenario, residual="pid")
    o7, _ = env.reset(seed=7)
    o8, _ = env.reset(seed=8)
    assert not np.array_equal(o7, o8)                    # another noise draw
    assert np.array_equal(o7[12:21], o8[12:21])          # the reference does not depend on the seed


def test_the_observation_is_what_the_sensors_read_and_the_reference():
    env = TrackEnv(short())
    obs, info = env.reset()
    n = env.n_joints
    fields = {name: obs[i * n:(i + 1) * n] for i, name in enumerate(OBSERVATION_FIELDS)}
    assert np.array_equal(fields["q"], info["q"])        # no noise in case 1: the sensors read the truth
    assert np.array_equal(fields["q_des"], info["q_des"])
    assert np.array_equal(fields["e"], fields["q"] - fields["q_des"])
    obs, _, _, _, info = env.step(np.zeros(3))
    assert info["t"] == pytest.approx(0.01)
    assert np.array_equal(obs[:n], info["q"]) and np.array_equal(obs[7 * n:], info["q"] - info["q_des"])
    assert env.observation_space.contains(obs)


def test_reward_is_the_sum_of_its_terms_in_info():
    env = TrackEnv(short(), reward_weights={"effort": 2.0})
    env.reset()
    _, r, _, _, info = env.step(np.array([1.0, -0.5, 0.0]))
    terms = [info[f"reward_{k}"] for k in REWARD_WEIGHTS]
    assert r == pytest.approx(sum(terms), rel=1e-12)
    # the effort term by hand: the command held over the action's 10 samples, sum (u/u_max)^2 with u_max 10 V
    assert info["reward_effort"] == pytest.approx(-2.0 * (1.0 + 0.25) / 100.0, rel=1e-12)
    assert info["reward_tracking"] < 0 and info["reward_termination"] == 0.0
    assert np.array_equal(info["u"], [1.0, -0.5, 0.0])


def test_an_end_stop_terminates_with_the_penalty_per_action_left():
    env = TrackEnv(get_case("no_load"))
    env.reset()
    k = 0
    while True:
        _, r, terminated, truncated, info = env.step(np.array([10.0, 0.0, 0.0]))
        k += 1
        if terminated or truncated:
            break
    assert terminated and not truncated and info["end_stop"] == ["swing"]
    assert info["q"][0] >= env.joint_range[0, 1] - 1e-3
    assert info["reward_termination"] == -REWARD_WEIGHTS["termination"] * (env.episode_actions - k)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(3))


def test_a_diverging_plant_terminates_and_keeps_the_last_observation():
    env = TrackEnv(short().override({"plant.params.beta_e": 1e16}))
    obs0, _ = env.reset()
    obs, _, terminated, truncated, info = env.step(np.zeros(3))
    assert terminated and not truncated and "diverged" in info["failure"]
    assert np.array_equal(obs, obs0) and np.all(np.isfinite(obs))
    assert env.result().failure.kind == "diverged"


def test_truncation_at_the_motions_end():
    env = TrackEnv(short(duration=0.095), action_rate=100.0)     # 96 samples: 10 actions, the last one 5 samples
    env.reset()
    flags = [env.step(np.zeros(3))[2:4] for _ in range(env.episode_actions)]
    assert env.episode_actions == 10 and flags[-1] == (False, True) and not any(any(f) for f in flags[:-1])
    assert env.result().t.size == 96


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"residual": "nonesuch"}, "residual: unknown controller 'nonesuch'"),
    ({"action_rate": 300.0}, "action_rate must divide the controller rate 1000 Hz"),
    ({"action_rate": 2000.0}, "action_rate must divide"),
    ({"action_rate": 0.0}, "action_rate must divide"),
    ({"action_rate": "fast"}, "action_rate must be a number"),
    ({"reward_weights": {"speed": 1.0}}, "reward_weights: unknown term 'speed'"),
    ({"reward_weights": {"effort": -1.0}}, r"reward_weights.effort must be a finite number >= 0"),
    ({"scenario": 3}, "scenario must be a Scenario"),
    ({"scenario": "no/such/file.toml"}, "scenario: no/such/file.toml: no such file"),
    ({"render_mode": "human"}, "render_mode must be None or one of"),
])
def test_bad_arguments_name_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TrackEnv(**kwargs)


def test_a_malformed_scenario_file_is_named(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[plant]\npayload = -3.0\n')
    with pytest.raises(ValueError, match=r"scenario: .*bad.toml: plant.payload"):
        gym.make("hydroarc/Track-v0", scenario=str(bad))


@pytest.mark.parametrize(("action", "match"), [([1.0, 2.0], r"action must have shape \(3,\)"),
                                               ([np.nan, 0.0, 0.0], "action must be finite"),
                                               ("up", "action must be 3 valve commands")])
def test_a_bad_action_is_named(action, match):
    env = TrackEnv(short())
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_stable_baselines3_accepts_the_env():
    sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 is an optional extra ('rl')")
    from stable_baselines3.common.env_checker import check_env as sb3_check

    sb3_check(TrackEnv(short(), residual="pid"), warn=False)
    assert sb3.__version__
