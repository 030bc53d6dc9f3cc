"""A recording of a machine other than the paper arm: the excavator (4 joints, a swing motor and three
cylinders, a mesh bucket), read back with rerun's own reader."""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from rerun.chunk import RrdReader
from rrd_reading import column, rrd_chunks  # tests/ is on sys.path (pytest rootdir)

from hydroarc_mj.arm.machine import load_machine
from hydroarc_mj.arm.model import ModelIds, set_pose
from hydroarc_mj.replay import recording
from hydroarc_mj.run.build import run_scenario
from hydroarc_mj.run.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
JOINTS = ("swing", "boom", "arm", "bucket")
DURATION = 1.0   # [s] 0.5 s at rest, then the start of the dig
# a body's first geom carries its motion (the turret's is the deck); the rest ride on it
BODY_ANCHORS = {"turret": "deck", "boom": "boom_lower", "arm": "arm_tail", "bucket": "bucket_side_left"}
CYLINDERS = ("boom_cyl", "arm_cyl", "bucket_cyl")   # the swing is a motor: no cylinder drawn
MESH_GEOMS = ("world/arm/bucket_side_left", "world/arm/bucket_side_left/bucket_side_right")
# made-up estimates on top of the PID run (which has none): each joint's, by name and by number
ESTIMATES = ("m_L", "T_swing", "T_boom", "T_arm", "T_bucket", "obs_T_arm", "ls_b_bucket", "beta_T1", "beta_T2",
             "beta_T3", "beta_T4", "beta_mL3T4")
THEME_BACKGROUNDS = ((0, 0, 0), (255, 255, 255))
MIN_CONTRAST = 2.0


@pytest.fixture(scope="module")
def run():
    r = run_scenario(load_scenario(ROOT / "scenarios/excavator/no_load.toml").with_controller("pid")
                     .override({"duration": DURATION}))
    assert r.joints == JOINTS and r.machine == "excavator" and r.q.shape[1] == 4
    ramp = np.linspace(0.0, 1.0, r.t.size)[:, None] * np.arange(1, len(ESTIMATES) + 1)
    return dataclasses.replace(r, theta_names=ESTIMATES, theta_hat=ramp,
                               theta_bounds=np.full((len(ESTIMATES), 2), np.nan))


@pytest.fixture(scope="module")
def rrd(run, tmp_path_factory):
    return recording.record_run(run, tmp_path_factory.mktemp("rrd") / "no_load-pid.rrd")


@pytest.fixture(scope="module")
def chunks(rrd):
    """entity path -> (static chunks, temporal chunks)."""
    return rrd_chunks(rrd)


@pytest.fixture(scope="module")
def model(run):
    return load_machine("excavator").build(payload=run.payload)


def series(chunks, path):
    _, vals = column(chunks[path][1], "Scalars:scalars")
    return np.array(vals)


def static_field(chunks, path, name):
    (row,) = [r for ch in chunks[path][0] for r in ch.to_record_batch().to_pylist() if r.get(name) is not None]
    return row[name]


def test_the_model_is_read_for_its_joints_and_cylinders(model):
    assert recording.machine_joints(model) == JOINTS
    assert [c[0] for c in recording.cylinders(model)] == list(CYLINDERS)
    assert recording.drawn_scale(model) == pytest.approx(8.0 / 1.93)
    with pytest.raises(ValueError, match=r"q must have shape \(time, 4\)"):
        recording.replay_kinematics(model, np.zeros((5, 3)))


def test_the_excavator_is_drawn(chunks, model):
    expected = [f"world/arm/{g}" for g in (*BODY_ANCHORS.values(), "floor", "track_left", "swing_ring")]
    expected += ["world/arm/deck/cab", "world/arm/boom_lower/boom_upper", "world/arm/arm_tail/arm_beam", *MESH_GEOMS]
    expected += [f"world/arm/{c}/{part}" for c in CYLINDERS for part in ("barrel", "rod")]
    expected += [f"world/tip/{w}{s}" for w in ("actual", "desired") for s in ("", "_path")]
    missing = [e for e in expected if e not in chunks]
    assert not missing, f"missing entities {missing}; have {sorted(chunks)}"
    assert not any(p.startswith("world/arm/swing_cyl") for p in chunks)
    assert "world/arm/payload" not in chunks   # no payload in this case
    # every drawn geom of the MJCF but the payload's is in the file, under its name
    names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(model.ngeom)} - {"payload"}
    drawn = {p.rsplit("/", 1)[-1] for p in chunks if p.startswith("world/arm/")}
    assert names <= drawn, names - drawn


def test_the_bucket_meshes_are_mujocos(chunks, model):
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "bucket_side_left")
    mesh = model.geom_dataid[gid]
    faces = model.mesh_face[model.mesh_faceadr[mesh]:model.mesh_faceadr[mesh] + model.mesh_facenum[mesh]]
    vert = model.mesh_vert[model.mesh_vertadr[mesh]:model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
    for path in MESH_GEOMS:
        positions = np.array(static_field(chunks, path, "Mesh3D:vertex_positions"))
        np.testing.assert_allclose(positions, vert[faces].reshape(-1, 3), atol=1e-6)   # float32 in the file
        triangles = np.array(static_field(chunks, path, "Mesh3D:triangle_indices"))
        assert triangles.shape == (len(faces), 3)
        normals = np.array(static_field(chunks, path, "Mesh3D:vertex_normals"))
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)


def rotate(quat_xyzw, v) -> np.ndarray:
    u, w = np.array(quat_xyzw[:3]), quat_xyzw[3]
    return v + 2 * w * np.cross(u, v) + 2 * np.cross(u, np.cross(u, v))


def test_bodies_and_cylinders_move_as_in_mujoco(chunks, run, model):
    d = mujoco.MjData(model)
    idx = recording.decimation_indices(run.t, recording.DEFAULT_POSE_RATE)
    qadr = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in JOINTS]
    poses = {g: (column(chunks[f"world/arm/{g}"][1], "Transform3D:translation")[1],
                 column(chunks[f"world/arm/{g}"][1], "Transform3D:quaternion")[1]) for g in BODY_ANCHORS.values()}
    barrel = {c: column(chunks[f"world/arm/{c}/barrel"][1], "Transform3D:translation")[1] for c in CYLINDERS}
    rod = {c: column(chunks[f"world/arm/{c}/rod"][1], "Transform3D:translation")[1] for c in CYLINDERS}
    assert all(len(v[0]) == len(idx) for v in poses.values())
    ids = ModelIds(model)
    assert [int(a) for a in ids.qpos] == [int(a) for a in qadr]
    for row, k in enumerate(idx):
        set_pose(model, d, ids, run.q[k])   # the bucket's four-bar closed by MuJoCo's kinematics
        for g, (pos, quat) in poses.items():
            gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g)
            np.testing.assert_allclose(pos[row][0], d.geom_xpos[gid], atol=1e-5, err_msg=g)
            xmat = d.geom_xmat[gid].reshape(3, 3)
            for axis in range(3):
                np.testing.assert_allclose(rotate(quat[row][0], np.eye(3)[axis]), xmat[:, axis], atol=1e-5)
        for c in CYLINDERS:
            tendon = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, c)
            length = np.linalg.norm(np.array(rod[c][row][0]) - np.array(barrel[c][row][0]))
            assert length == pytest.approx(np.linalg.norm(
                d.site_xpos[recording.cylinders(model)[CYLINDERS.index(c)][3]]
                - d.site_xpos[recording.cylinders(model)[CYLINDERS.index(c)][2]]), abs=1e-5)
            assert model.tendon_range[tendon][0] - 1e-3 <= length <= model.tendon_range[tendon][1] + 1e-3
    # the cylinders are drawn at the machine's size: the paper arm's radii scaled by 8 / 1.93
    scale = recording.drawn_scale(model)
    (radius,) = static_field(chunks, "world/arm/boom_cyl/barrel", "Capsules3D:radii")
    assert radius == pytest.approx(recording.BARREL_RADIUS * scale, rel=1e-6)


def test_four_joints_plots(chunks, run):
    for path in (recording.ERROR, recording.VALVE):
        names = static_field(chunks, path, "SeriesLines:names")
        assert [n.split()[0] for n in names] == list(JOINTS), names
    np.testing.assert_array_equal(series(chunks, recording.ERROR), run.q - run.q_des)
    np.testing.assert_array_equal(series(chunks, recording.VALVE), run.u)
    for j, joint in enumerate(JOINTS):
        np.testing.assert_array_equal(series(chunks, recording.entity_q(joint)),
                                      np.column_stack([run.q[:, j], run.q_des[:, j]]))
        np.testing.assert_allclose(series(chunks, recording.entity_pressure(joint)),
                                   np.column_stack([run.P1[:, j], run.P2[:, j]]) / 1e6, rtol=1e-15)
    tip = recording.tip_path(load_machine("excavator").build(), run.q_des[-1:])
    assert tip[0, 2] > 0.3   # the bucket's teeth, above the ground at the start of the dig


def rgb(packed: int) -> tuple:
    return (packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255


def contrast(a, b) -> float:
    def luminance(c):
        lin = [v / 12.92 if v <= 0.03928 else ((v + 0.055) / 1.055) ** 2.4 for v in np.asarray(c) / 255]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]

    lo, hi = sorted((luminance(a), luminance(b)))
    return (hi + 0.05) / (lo + 0.05)


def test_each_joints_estimates_in_its_colour(chunks):
    joint_colours = [recording.joint_color(k) for k in range(len(JOINTS))]
    assert len(set(joint_colours)) == len(JOINTS)
    colours = lambda key: [rgb(c) for c in static_field(chunks, recording.entity_estimates(key), "SeriesLines:colors")]
    names = lambda key: static_field(chunks, recording.entity_estimates(key), "SeriesLines:names")
    # T_<joint> by name, then the observer's own of the arm joint in the arm joint's light shade
    assert names("T")[:4] == [f"T_{j} estimate [N m]" for j in JOINTS]
    assert colours("T") == joint_colours + [recording.joint_color(2, recording.JOINT_PALETTE_LIGHT)]
    # beta_T1..beta_T4 by number; the least-squares b of the bucket in its dark shade
    assert colours("beta_T") == joint_colours
    assert colours("b") == [recording.joint_color(3, recording.JOINT_PALETTE_DARK)]
    assert colours("beta_mL3T") == [joint_colours[3]]   # a family the 3-joint arm does not have


def test_series_colours_are_distinct_and_show_on_both_themes(chunks):
    checked = 0
    for path in (p for p in chunks if p.startswith(recording.PLOTS)):
        colours = [rgb(c) for c in static_field(chunks, path, "SeriesLines:colors")]
        assert len(set(colours)) == len(colours), f"{path}: repeated colours {colours}"
        for c in colours:
            worst = min(contrast(c, bg) for bg in THEME_BACKGROUNDS)
            assert worst >= MIN_CONTRAST, f"{path}: colour {c} contrast {worst:.2f}"
        checked += 1
    assert checked >= 12
    for palette in (recording.JOINT_PALETTE, recording.JOINT_PALETTE_LIGHT, recording.JOINT_PALETTE_DARK):
        for c in palette:   # every joint colour, also those of machines of more joints
            assert min(contrast(c, bg) for bg in THEME_BACKGROUNDS) >= MIN_CONTRAST, c


def test_the_eye_looks_along_the_machine_camera_and_frames_the_machine(rrd, run, model):
    reader = RrdReader(rrd)
    rows = {}
    for ch in reader.stream(store=reader.blueprints()[0]).to_chunks():
        rows.setdefault(ch.entity_path, []).extend(ch.to_record_batch().to_pylist())
    (eye,) = [row for path, r in rows.items() if path.endswith("/EyeControls3D") for row in r]
    position = np.array(eye["EyeControls3D:position"][0])
    target = np.array(eye["EyeControls3D:look_target"][0])
    axis = (target - position) / np.linalg.norm(target - position)
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "machine")
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    mujoco.mj_camlight(model, d)
    np.testing.assert_allclose(axis, -d.cam_xmat[cam].reshape(3, 3)[:, 2], atol=1e-5)
    sites = recording.replay_kinematics(model, run.q, joints=JOINTS)["site_xpos"].reshape(-1, 3)
    rays = (sites - position) / np.linalg.norm(sites - position, axis=1, keepdims=True)
    half_angle = np.degrees(np.arccos(np.clip(rays @ axis, -1, 1))).max()
    assert half_angle < recording.EYE_FOV / 2, "every pin and the tip are inside the view"
    assert half_angle > recording.EYE_FOV / 6, "and they fill it (not the 50 m floor)"
    names = [v[0] for r in rows.values() for row in r for k, v in row.items() if k.endswith(":display_name") and v]
    assert any(n.startswith("excavator; tip paths") for n in names), names


def test_the_joints_come_from_the_result(run, tmp_path):
    """A result whose joints disagree with its arrays is refused, naming both."""
    bad = dataclasses.replace(run, joints=JOINTS[:3])
    with pytest.raises(ValueError, match="its joints are"):
        recording.record_run(bad, tmp_path / "bad.rrd")


def test_rerun_cli_verifies_the_file(rrd):
    """The viewer's own schema check accepts every component logged, the meshes too."""
    cli = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if cli is None:
        pytest.skip("rerun CLI not installed")
    env = dict(os.environ, RERUN_ANALYTICS="0")   # no telemetry from a test run
    proc = subprocess.run([cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "verified without error" in proc.stdout + proc.stderr
