"""The native vector env: env i with seed s is a single env with seed s, on one thread or two; Gymnasium
1.x's next-step autoreset; bad arguments."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import hydroarc_mj.envs  # noqa: F401  (registers the ids)
from hydroarc_mj.envs import TrackEnv, TrackVectorEnv
from hydroarc_mj.run.cases import get_case

pytestmark = pytest.mark.filterwarnings("ignore:.*(recommend using a symmetric|precision lowered).*")
N = 3


def scenario(duration: float = 0.3):
    return get_case("noise").override({"duration": duration})


def actions(steps: int, n: int = N, seed: int = 2) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, n, 3))


def single_rollout(seed: int, acts, **kwargs):
    env = TrackEnv(scenario(), **kwargs)
    obs, _ = env.reset(seed=seed)
    out, rewards = [obs], []
    for a in acts:
        obs, r, te, tr, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
    return np.array(out), np.array(rewards)


@pytest.mark.parametrize("threads", [1, 2])
def test_env_i_with_seed_s_is_a_single_env_with_seed_s(threads):
    acts = actions(20)
    venv = gym.make_vec("hydroarc/Track-v0", num_envs=N, vectorization_mode="vector_entry_point",
                        scenario=scenario(), residual="pid", threads=threads)
    assert isinstance(venv, TrackVectorEnv) and venv.threads == threads
    obs, infos = venv.reset(seed=40)
    traj, rewards = [obs], []
    for a in acts:
        obs, r, te, tr, infos = venv.step(a)
        traj.append(obs)
        rewards.append(r)
        assert not (te.any() or tr.any())
    traj, rewards = np.array(traj), np.array(rewards)
    for i in range(N):
        o, r = single_rollout(40 + i, acts[:, i], residual="pid")
        assert np.array_equal(traj[:, i], o) and np.array_equal(rewards[:, i], r), i
    assert not np.array_equal(traj[:, 0], traj[:, 1])     # the seeds differ, so do the runs
    assert infos["q"].shape == (N, 3) and infos["_q"].all()
    venv.close()


def test_next_step_autoreset():
    venv = TrackVectorEnv(num_envs=2, scenario=get_case("no_load").override({"duration": 0.05}))
    first, _ = venv.reset(seed=1)
    for _ in range(5):
        obs, r, te, tr, info = venv.step(np.zeros((2, 3)))
    assert tr.all() and not te.any() and np.allclose(info["t"], 0.05)
    obs, r, te, tr, info = venv.step(np.full((2, 3), 5.0))    # the resetting step: the action is ignored
    assert not (te.any() or tr.any()) and np.array_equal(r, np.zeros(2)) and np.array_equal(info["t"], [0.0, 0.0])
    assert np.array_equal(obs, first)      # no noise in case 1: every episode starts in the same state
    obs, r, te, tr, info = venv.step(np.zeros((2, 3)))
    assert np.allclose(info["t"], 0.01)


def test_an_env_that_ends_early_does_not_hold_up_the_others():
    venv = TrackVectorEnv(num_envs=2, scenario=get_case("no_load"), threads=2)
    venv.reset(seed=0)
    push = np.array([[10.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    for _ in range(60):
        _, _, te, tr, info = venv.step(push)
        if te[0]:
            break
    assert te[0] and not te[1] and not tr[1] and list(info["end_stop"][0]) == ["swing"] and not info["_end_stop"][1]


@pytest.mark.parametrize(("kwargs", "match"), [({"num_envs": 0}, "num_envs must be an integer >= 1"),
                                               ({"num_envs": 2, "threads": 0}, r"threads must be an integer in \[1, "),
                                               ({"num_envs": 2, "residual": "x"}, "residual: unknown controller")])
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TrackVectorEnv(**kwargs)


def test_bad_actions_are_named():
    venv = TrackVectorEnv(num_envs=2, scenario=scenario())
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 3\)"):
        venv.step(np.zeros(3))
    with pytest.raises(ValueError, match="action must be finite"):
        venv.step(np.array([[0.0, 0.0, 0.0], [np.inf, 0.0, 0.0]]))
