"""Every scene compiles without a warning and steps 2 s warning-free (MuJoCo Menagerie habit).

The scenes are built through ``build_model`` (which writes the hydraulic parameters into the
actuators) and stepped with the hydraulic callbacks installed, under deterministic pseudo-random
valve commands (a scrambled Halton sequence, fixed seed) spanning each actuator's ctrlrange.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.stats import qmc

from hydroarc_mj import callbacks
from hydroarc_mj.model import MJCF_DIR, ModelIds, build_model

SCENES = sorted(MJCF_DIR.glob("scene*.xml"))
DURATION = 2.0      # [s]
HOLD = 0.05         # [s] each command is held this long (a fresh command every plant step is just noise)


def test_there_is_a_scene():
    assert SCENES, f"no scene*.xml in {MJCF_DIR}"


@pytest.fixture
def mujoco_messages():
    """Everything MuJoCo passes to mju_warning while the test runs, plus Python warnings."""
    got: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(got.append)
    with warnings.catch_warnings(record=True) as py:
        warnings.simplefilter("always")
        yield got, py
    mujoco.set_mju_user_warning(previous)


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: Path(p).name)
def test_scene_compiles_and_steps_without_warnings(scene, mujoco_messages):
    got, py = mujoco_messages
    m = build_model(xml_path=scene)
    assert not got and not py, f"compiling {scene.name}: {got} {[str(w.message) for w in py]}"
    ids = ModelIds(m)
    d = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    d.qpos[ids.qpos] = m.jnt_range[ids.joints].mean(axis=1)
    callbacks.install()
    lo, hi = m.actuator_ctrlrange.T
    n_hold = int(round(HOLD / m.opt.timestep))
    n_cmd = int(round(DURATION / HOLD))
    halton = qmc.Halton(d=m.nu, scramble=True, seed=0).random(n_cmd)
    q_seen = []
    for row in halton:
        d.ctrl[:] = lo + row * (hi - lo)
        mujoco.mj_step(m, d, n_hold)
        q_seen.append(d.qpos[ids.qpos].copy())
    assert d.time == pytest.approx(DURATION)
    problems = {mujoco.mjtWarning(i).name: d.warning[i].number for i in range(len(d.warning))
                if d.warning[i].number > 0}
    assert not problems, f"{scene.name}: MuJoCo warnings (name: count) {problems}"
    assert not got, f"{scene.name}: {got}"
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.act))
    # the commands must have driven every joint (into its end stops, as it happens), not left it parked
    assert np.all(np.ptp(q_seen, axis=0) > 0.1), np.ptp(q_seen, axis=0)
