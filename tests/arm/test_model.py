"""Every scene compiles without a warning and steps 2 s warning-free (MuJoCo Menagerie habit).

The scenes are built through ``build_model`` (which writes the hydraulic parameters into the
actuators) and stepped with the hydraulic callbacks installed, under deterministic pseudo-random
valve commands (a scrambled Halton sequence, fixed seed) spanning each actuator's ctrlrange.
"""

from __future__ import annotations

import itertools
import warnings

import mujoco
import numpy as np
import pytest
from scipy.stats import qmc

from hydroarc_mj.arm import callbacks
from hydroarc_mj.arm.machine import load_machine, shipped
from hydroarc_mj.arm.model import MJCF_DIR, ModelIds, arm_spec, build_model, compile_spec, configure_model, set_payload

SCENES = sorted(shipped())   # every shipped machine, compiled as the plant compiles it (its scene)
DURATION = 2.0      # [s]
HOLD = 0.05         # [s] each command is held this long (a fresh command every plant step is just noise)
MOVED = {"arm": 0.1, "excavator": 0.02}   # [rad] the least each joint must move under those commands


def test_there_is_a_scene():
    assert "arm" in SCENES and load_machine("arm").scene.name == "arm_scene.xml", f"machines in {MJCF_DIR}: {SCENES}"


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


@pytest.mark.parametrize("scene", SCENES)
def test_scene_compiles_and_steps_without_warnings(scene, mujoco_messages):
    got, py = mujoco_messages
    m = load_machine(scene).build()
    assert not got and not py, f"compiling {scene}: {got} {[str(w.message) for w in py]}"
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
    # the commands must have driven every joint, not left it parked: the arm into its end stops (each joint's
    # range of motion here 0.36-0.75 rad); the excavator's valves move it slower (0.027-0.072 rad in these 2 s)
    assert np.all(np.ptp(q_seen, axis=0) > MOVED[scene]), np.ptp(q_seen, axis=0)


# ---------------------------------------------------------------------------------------- drawn-only geometry
# mjcf/arm.xml: the default class of the geoms that are drawn only (brackets, mounts, pedestal), in a
# geom group of their own
VISUAL_CLASS = "visual"
VISUAL_GROUP = 2
VISUAL_GEOMS = {"swing_ring", "swing_mount_arm", "swing_mount_post", "swing_lug", "boom_clevis", "stick_bracket",
                "stick_tail", "pedestal", "pedestal_foot"}
PINS = [f"{j}_{end}_pin" for j in ("swing", "boom", "stick") for end in ("base", "rod")]
N_STATES = 50
# rigid-body and linkage numbers of the compiled model that the drawn-only geoms must leave alone
RIGID_FIELDS = ("body_pos", "body_quat", "body_ipos", "body_iquat", "body_mass", "body_inertia", "jnt_pos",
                "jnt_axis", "jnt_range", "site_pos", "tendon_range", "tendon_damping", "actuator_user")


def stripped_spec() -> mujoco.MjSpec:
    """The scene with every geom of the visual class deleted."""
    spec = arm_spec()
    visual = [g for g in spec.geoms if g.classname.name == VISUAL_CLASS]
    assert {g.name for g in visual} == VISUAL_GEOMS
    for g in visual:
        spec.delete(g)
    return spec


def stripped_model(params=None, payload: float = 0.0, timestep=None, integrator=None) -> mujoco.MjModel:
    """``build_model`` on the scene without its visual-class geoms."""
    return configure_model(compile_spec(stripped_spec()), params, payload, timestep, integrator)


def test_visual_geoms_have_no_mass_and_no_contact():
    m = build_model()
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g): g for g in range(m.ngeom)}
    group = {n for n, g in names.items() if m.geom_group[g] == VISUAL_GROUP}
    assert group == VISUAL_GEOMS, "the visual group holds exactly the drawn-only geoms (a viewer can toggle them)"
    for name in VISUAL_GEOMS:
        g = names[name]
        assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0, name
    assert m.ngeom - stripped_model().ngeom == len(VISUAL_GEOMS)


def test_visual_geoms_leave_the_rigid_body_unchanged():
    """Mass matrix and bias forces (Coriolis, centrifugal, gravity) equal the model without the drawn-only
    geoms at random states and payloads; so do the compiled rigid-body numbers."""
    full, bare = build_model(), stripped_model()
    for field in RIGID_FIELDS:
        np.testing.assert_array_equal(getattr(full, field), getattr(bare, field), err_msg=field)
    ids = ModelIds(full)
    lo, hi = full.jnt_range[ids.joints].T
    rng = np.random.default_rng(0)
    data = [mujoco.MjData(full), mujoco.MjData(bare)]
    for _ in range(N_STATES):
        payload, q, qd = rng.uniform(0.0, 60.0), rng.uniform(lo, hi), rng.normal(0.0, 1.0, 3)
        out = []
        for m, d in zip((full, bare), data):
            set_payload(m, payload)
            d.qpos[ids.qpos], d.qvel[ids.dof] = q, qd
            mujoco.mj_forward(m, d)
            M = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, M)
            out.append((M, d.qfrc_bias.copy()))
        (M_full, bias_full), (M_bare, bias_bare) = out
        np.testing.assert_allclose(M_full, M_bare, rtol=0, atol=1e-12)
        np.testing.assert_allclose(bias_full, bias_bare, rtol=0, atol=1e-12)


def test_open_loop_run_is_bit_identical_without_visual_geoms(monkeypatch):
    from hydroarc_mj.arm import machine, plant

    t = np.arange(0.0, 0.5, 1e-3)
    u = np.column_stack([1.5 * np.sin(7 * t), 1.0 * np.sin(5 * t + 1), -1.2 * np.sin(9 * t)])

    def run() -> np.ndarray:
        arm = plant.HydraulicArm(payload=20.0)
        arm.reset(q=(0.1, 0.2, -1.3))
        log = []
        for uk in u:
            arm.step(uk, n=8)
            log.append(np.concatenate([arm.q, arm.P1, arm.P2]))
        return np.array(log)

    with_geoms = run()
    monkeypatch.setattr(machine, "build_model",
                        lambda params, payload, xml_path, timestep, integrator: stripped_model(params, payload,
                                                                                             timestep, integrator))
    without = run()
    assert np.ptp(with_geoms[:, :3], axis=0).min() > 0.01, "the valves must move every joint"
    np.testing.assert_array_equal(with_geoms, without)


def _inside(m: mujoco.MjModel, g: int, p: np.ndarray) -> bool:
    """Whether point p (in the frame of geom g's body) lies in geom g (box, cylinder, capsule, sphere)."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, m.geom_quat[g])
    x = R.reshape(3, 3).T @ (p - m.geom_pos[g])
    size, G = m.geom_size[g], mujoco.mjtGeom
    if m.geom_type[g] == G.mjGEOM_BOX:
        return bool(np.all(np.abs(x) <= size))
    if m.geom_type[g] == G.mjGEOM_CYLINDER:
        return bool(np.hypot(x[0], x[1]) <= size[0] and abs(x[2]) <= size[1])
    if m.geom_type[g] == G.mjGEOM_CAPSULE:
        return bool(np.linalg.norm(x - [0.0, 0.0, np.clip(x[2], -size[1], size[1])]) <= size[0])
    if m.geom_type[g] == G.mjGEOM_SPHERE:
        return bool(np.linalg.norm(x) <= size[0])
    return False   # the floor plane carries nothing


def floating_pins(m: mujoco.MjModel) -> list[str]:
    """The cylinder pins that lie in no geom of the body that carries them."""
    out = []
    for pin in PINS:
        s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, pin)
        body = m.site_bodyid[s]
        if not any(_inside(m, g, m.site_pos[s]) for g in np.flatnonzero(m.geom_bodyid == body)):
            out.append(pin)
    return out


def test_every_pin_sits_on_drawn_metal():
    assert floating_pins(build_model()) == []
    # the check has teeth: without the brackets and the mount, these pins hang in the air
    assert set(floating_pins(stripped_model())) == {"swing_base_pin", "swing_rod_pin", "stick_base_pin",
                                                    "stick_rod_pin"}


def test_pedestal_stands_on_the_floor_below_the_arm():
    m = build_model()
    geom = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
    floor_z = m.geom_pos[geom("floor")][2]
    pedestal = geom("pedestal")
    bottom, top = m.geom_pos[pedestal][2] + np.array([-1.0, 1.0]) * m.geom_size[pedestal][1]
    turret = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "turret")
    assert bottom == pytest.approx(floor_z, abs=1e-12) and top == pytest.approx(m.body_pos[turret][2], abs=1e-12)
    # no pose of the joint range puts the payload sphere into the floor
    ids = ModelIds(m)
    d = mujoco.MjData(m)
    payload = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "payload")
    lowest = np.inf
    for q in itertools.product(*(np.linspace(lo, hi, 15) for lo, hi in m.jnt_range[ids.joints])):
        d.qpos[ids.qpos] = q
        mujoco.mj_kinematics(m, d)
        lowest = min(lowest, d.geom_xpos[payload][2] - m.geom_size[payload][0])
    assert floor_z < lowest < floor_z + 0.05
