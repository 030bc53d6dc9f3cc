"""Rerun recordings read back with rerun's own reader: entities, row counts, values, geometry."""

from __future__ import annotations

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

from hydroarc_mj.arm.model import build_model
from hydroarc_mj.arm.params import JOINT_NAMES
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import Controller
from hydroarc_mj.replay import recording
from hydroarc_mj.run.build import run_case

DURATION = 0.8   # [s] 0.5 s at rest, then the start of the move; short enough for a fast test
TEST_CONTROLLER = "test_recording_proportional"


class ProportionalValve(Controller):
    """u = -k (q - q_d) with a made-up 'estimate' that ramps, so every series has data."""

    name = TEST_CONTROLLER
    theta_names = ("m_L", "T_1")

    def __init__(self, nominal, dt):
        super().__init__(nominal, dt)
        self._theta = np.zeros(2)

    def reset(self, t, meas):
        self._theta = np.zeros(2)

    def update(self, t, meas):
        self._theta = self._theta + self.dt * np.array([20.0, -5.0])
        return -np.array([40.0, 60.0, 60.0]) * (meas.q - meas.reference[0])

    @property
    def theta_hat(self):
        return self._theta.copy()


registry.register(TEST_CONTROLLER, ProportionalValve)


@pytest.fixture(scope="module")
def run():
    return run_case("load", TEST_CONTROLLER, gains="paper", duration=DURATION)


@pytest.fixture(scope="module")
def rrd(run, tmp_path_factory):
    return recording.record_run(run, tmp_path_factory.mktemp("rrd") / "load-test.rrd")


@pytest.fixture(scope="module")
def chunks(rrd):
    """entity path -> (static chunks, temporal chunks)."""
    return rrd_chunks(rrd)


def test_expected_entities_exist(chunks, run):
    expected = [f"world/arm/{g}" for g in ("turret", "boom", "stick", "payload", "floor")]
    expected += [f"world/arm/{j}_cyl/{part}" for j in JOINT_NAMES for part in ("barrel", "rod")]
    expected += [f"world/tip/{w}{s}" for w in ("actual", "desired") for s in ("", "_path")]
    expected += [recording.ERROR, recording.VALVE, recording.entity_estimates("m_L"), recording.entity_estimates("T")]
    expected += [recording.entity_q(j) for j in JOINT_NAMES] + [recording.entity_pressure(j) for j in JOINT_NAMES]
    missing = [e for e in expected if e not in chunks]
    assert not missing, f"missing entities {missing}; have {sorted(chunks)}"


def test_blueprint_is_in_the_file(rrd):
    reader = RrdReader(rrd)
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) == 1
    assert reader.blueprints()[0].application_id == reader.recordings()[0].application_id


def series(chunks, path):
    """(time [ns], values (T, k)) of a scalar entity."""
    t_ns, vals = column(chunks[path][1], "Scalars:scalars")
    return t_ns, np.array(vals)


def test_row_counts(chunks, run):
    n = run.t.size
    assert n == int(round(DURATION / 1e-3)) + 1
    widths = {recording.ERROR: 3, recording.VALVE: 3, recording.entity_estimates("m_L"): 2,
              recording.entity_estimates("T"): 1}
    widths.update({recording.entity_q(j): 2 for j in JOINT_NAMES})   # no 'measured' in a noise-free case
    widths.update({recording.entity_pressure(j): 2 for j in JOINT_NAMES})
    for path, k in widths.items():
        t_ns, vals = series(chunks, path)
        assert vals.shape == (n, k), path
    n_pose = len(recording.decimation_indices(run.t, recording.DEFAULT_POSE_RATE))
    # 100 Hz poses on a 1 kHz run: one in ten samples plus the last one
    assert n_pose == (n - 1) // 10 + 1 + (1 if (n - 1) % 10 else 0)
    for path in ("world/arm/boom", "world/arm/boom_cyl/rod", "world/tip/actual"):
        assert sum(ch.num_rows for ch in chunks[path][1]) == n_pose, path


def test_logged_values_equal_run_arrays(chunks, run):
    t_ns, e = series(chunks, recording.ERROR)
    np.testing.assert_array_equal(t_ns, np.round(run.t * 1e9).astype(np.int64))
    np.testing.assert_array_equal(e, run.q - run.q_des)
    np.testing.assert_array_equal(series(chunks, recording.VALVE)[1], run.u)
    np.testing.assert_array_equal(series(chunks, recording.entity_q("stick"))[1], np.column_stack(
        [run.q[:, 2], run.q_des[:, 2]]))
    # pressures are logged in MPa
    np.testing.assert_allclose(series(chunks, recording.entity_pressure("boom"))[1],
                               np.column_stack([run.P1[:, 1], run.P2[:, 1]]) / 1e6, rtol=1e-15)
    theta = series(chunks, recording.entity_estimates("m_L"))[1]
    np.testing.assert_array_equal(theta[:, 0], run.theta_hat[:, 0])
    assert np.all(theta[:, 1] == 30.0)   # the true payload of the load case
    # T_1 has no known true value: it goes with the other estimates, alone
    np.testing.assert_array_equal(series(chunks, recording.entity_estimates("T"))[1][:, 0], run.theta_hat[:, 1])


def rotate_z(quat_xyzw):
    """The local +z axis of an xyzw quaternion, in the parent frame."""
    x, y, z, w = quat_xyzw
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def test_poses_match_mujoco(chunks, run):
    """Quaternion convention and cylinder geometry, against MuJoCo's own tendon length and body frames."""
    m = build_model(payload=run.payload)
    d = mujoco.MjData(m)
    idx = recording.decimation_indices(run.t, recording.DEFAULT_POSE_RATE)
    _, trans = column(chunks["world/arm/boom_cyl/barrel"][1], "Transform3D:translation")
    _, quat = column(chunks["world/arm/boom_cyl/barrel"][1], "Transform3D:quaternion")
    _, rod = column(chunks["world/arm/boom_cyl/rod"][1], "Transform3D:translation")
    _, stick_q = column(chunks["world/arm/stick"][1], "Transform3D:quaternion")
    tendon = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, "boom_cyl")
    stick, tip = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in ("stick", "payload"))
    qadr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in JOINT_NAMES]
    lengths = []
    for row, k in enumerate(idx):
        d.qpos[qadr] = run.q[k]
        mujoco.mj_forward(m, d)
        base, rod_pin = np.array(trans[row][0]), np.array(rod[row][0])
        L = d.ten_length[tendon]
        lengths.append(L)
        assert np.linalg.norm(rod_pin - base) == pytest.approx(L, abs=1e-6)
        np.testing.assert_allclose(rotate_z(quat[row][0]), (rod_pin - base) / L, atol=1e-6)
        # the stick capsule lies on the line from the stick pivot to the payload (MuJoCo's fromto may
        # point its z either way along it; the capsule is symmetric)
        link = d.xpos[tip] - d.xpos[stick]
        assert abs(rotate_z(stick_q[row][0]) @ link) / np.linalg.norm(link) == pytest.approx(1.0, abs=1e-6)
    assert np.ptp(lengths) > 1e-3, "the boom cylinder should change length during the run (stroke visible)"


def test_recording_is_small(rrd, run):
    # measured 0.55 MB for these 0.8 s (the 1 kHz scalar series are most of it; the brackets, mounts and
    # pedestal, the tip error and the blueprint's axis ranges add a fixed ~0.14 MB; a full 4.9 s run is
    # 2.1-2.8 MB); the same run with the 3D poses at the full 1 kHz instead of 100 Hz measured 0.82 MB
    assert rrd.stat().st_size < 0.6e6 * DURATION + 0.1e6


def test_noise_case_logs_measured_angles(tmp_path):
    res = run_case("noise", TEST_CONTROLLER, gains="paper", duration=0.05)
    path = recording.record_run(res, tmp_path / "noise.rrd")
    q = [ch for ch in RrdReader(path).stream().to_chunks()
         if ch.entity_path.lstrip("/") == recording.entity_q("stick") and not ch.is_static]
    _, vals = column(q, "Scalars:scalars")
    np.testing.assert_array_equal(np.array(vals), np.column_stack([res.q[:, 2], res.q_des[:, 2], res.q_meas[:, 2]]))


def test_bad_input(run, tmp_path):
    with pytest.raises(ValueError, match="pose_rate"):
        recording.record_run(run, tmp_path / "x.rrd", pose_rate=0.0)
    with pytest.raises(ValueError, match="q must have shape"):
        recording.replay_kinematics(build_model(), np.zeros((4, 2)))


def test_quat_z_to_handles_straight_down():
    v = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.3, -0.4, 0.5]])
    q = recording.quat_z_to(v)
    for qi, vi in zip(q, v):
        np.testing.assert_allclose(rotate_z(qi), vi / np.linalg.norm(vi), atol=1e-12)


def test_rerun_cli_verifies_the_file(rrd):
    """The viewer's own schema check (``rerun rrd verify``) accepts every component logged."""
    cli = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if cli is None:
        pytest.skip("rerun CLI not installed")
    env = dict(os.environ, RERUN_ANALYTICS="0")   # no telemetry from a test run
    proc = subprocess.run([cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "verified without error" in proc.stdout + proc.stderr


# ---------------------------------------------------------------------------------------- what a person sees
ESTIMATE_DURATION = 0.3   # [s] enough for every estimate to move a little
VISUAL_GEOMS = ("swing_ring", "swing_mount_arm", "swing_mount_post", "swing_lug", "boom_clevis", "stick_bracket",
                "stick_tail", "pedestal", "pedestal_foot")
BRACKET_LINKS = {"swing_lug": "turret", "boom_clevis": "turret", "stick_bracket": "boom", "stick_tail": "stick"}
THEME_BACKGROUNDS = ((0, 0, 0), (255, 255, 255))   # the viewer's dark and light themes, at their extremes
MIN_CONTRAST = 2.0        # WCAG contrast ratio of every series colour against both


def static_field(chunks, path, name):
    (row,) = [r for ch in chunks[path][0] for r in ch.to_record_batch().to_pylist() if r.get(name) is not None]
    return row[name]


def rgb(packed: int) -> tuple:
    """rerun's packed 0xRRGGBBAA colour as (r, g, b)."""
    return (packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255


def contrast(a, b) -> float:
    def luminance(c):
        lin = [v / 12.92 if v <= 0.03928 else ((v + 0.055) / 1.055) ** 2.4 for v in np.asarray(c) / 255]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]

    lo, hi = sorted((luminance(a), luminance(b)))
    return (hi + 0.05) / (lo + 0.05)


@pytest.fixture(scope="module")
def adaptive(tmp_path_factory):
    """controller -> (run, chunks) for the observer-based and the overparametrizing ARC in the load case."""
    out = {}
    for name in ("observer", "overparam"):
        res = run_case("load", name, gains="paper", duration=ESTIMATE_DURATION)
        out[name] = res, rrd_chunks(recording.record_run(res, tmp_path_factory.mktemp(name) / f"{name}.rrd"))
    return out


def estimate_entities(chunks) -> set:
    prefix = recording.entity_estimates("")
    return {p[len(prefix):] for p in chunks if p.startswith(prefix)}


def test_payload_is_drawn_only_with_a_payload(chunks, tmp_path):
    assert "world/arm/payload" in chunks   # the load case: 30 kg
    res = run_case("no_load", TEST_CONTROLLER, gains="paper", duration=0.05)
    bare = rrd_chunks(recording.record_run(res, tmp_path / "no_load.rrd"))
    assert "world/arm/payload" not in bare and "world/arm/stick" in bare


def rotate(quat_xyzw, v) -> np.ndarray:
    """v rotated by an xyzw quaternion."""
    u, w = np.array(quat_xyzw[:3]), quat_xyzw[3]
    return v + 2 * w * np.cross(u, v) + 2 * np.cross(u, np.cross(u, v))


def test_brackets_mounts_and_pedestal_are_drawn(chunks, run):
    """World-fixed parts have one static pose; a bracket rides on its link's entity with one static pose
    relative to it (no data per frame), and lands where MuJoCo puts it."""
    m = build_model(payload=run.payload)
    d = mujoco.MjData(m)
    d.qpos[[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in JOINT_NAMES]] = run.q[0]
    mujoco.mj_kinematics(m, d)
    for g in VISUAL_GEOMS:
        gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        parent = BRACKET_LINKS.get(g)
        path = f"world/arm/{g}" if parent is None else f"world/arm/{parent}/{g}"
        assert path in chunks, f"{path} missing"
        static, temporal = chunks[path]
        assert not temporal, f"{path}: a fixed pose needs no data per frame"
        (pos,) = static_field(chunks, path, "Transform3D:translation")
        (quat,) = static_field(chunks, path, "Transform3D:quaternion")
        if parent is not None:   # compose with the link's pose at the first frame
            _, link_pos = column(chunks[f"world/arm/{parent}"][1], "Transform3D:translation")
            _, link_quat = column(chunks[f"world/arm/{parent}"][1], "Transform3D:quaternion")
            pos = np.array(link_pos[0][0]) + rotate(link_quat[0][0], np.array(pos))
            quat_axis = rotate(link_quat[0][0], rotate(quat, np.array([0.0, 0.0, 1.0])))
        else:
            quat_axis = rotate(quat, np.array([0.0, 0.0, 1.0]))
        np.testing.assert_allclose(pos, d.geom_xpos[gid], atol=1e-6, err_msg=g)
        np.testing.assert_allclose(quat_axis, d.geom_xmat[gid].reshape(3, 3)[:, 2], atol=1e-6, err_msg=g)


def test_observer_estimates_beside_the_payload_with_units(adaptive):
    res, ch = adaptive["observer"]
    assert estimate_entities(ch) == {"m_L", "T", "Fc", "b"}
    names = list(res.theta_names)
    col = lambda n: res.theta_hat[:, names.index(n)]
    mass = recording.entity_estimates("m_L")
    assert static_field(ch, mass, "SeriesLines:names") == ["m_L estimate [kg]", "m_L true [kg]",
                                                          "obs_m_L (observer's own) [kg]",
                                                          "ls_m_L (least squares) [kg]"]
    np.testing.assert_array_equal(series(ch, mass)[1], np.column_stack([col("m_L"), np.full(res.t.size, 30.0),
                                                                        col("obs_m_L"), col("ls_m_L")]))
    T = recording.entity_estimates("T")
    t_names = [n for n in names if "T_" in n]
    assert len(t_names) == 9 and all(s.endswith("[N m]") for s in static_field(ch, T, "SeriesLines:names"))
    np.testing.assert_array_equal(series(ch, T)[1], np.column_stack([col(n) for n in t_names]))
    for key, unit in (("Fc", "N"), ("b", "N s/m")):
        labels = static_field(ch, recording.entity_estimates(key), "SeriesLines:names")
        assert len(labels) == 3 and all(lab.endswith(f"[{unit}]") for lab in labels), labels


def test_overparam_betas_on_their_own_plots(adaptive):
    res, ch = adaptive["overparam"]
    assert estimate_entities(ch) == {"m_L", "T", "Fc", "b", "beta_mL", "beta_T", "beta_mLT", "beta_mL2T"}
    names = list(res.theta_names)
    assert res.theta_bounds.shape == (len(names), 2)
    bound = np.max(np.abs(res.theta_bounds), axis=1)
    # m_L, m_L^2, m_L^3: each divided by its bound (60, 3600, 216000), so all three share [-1, 1]
    idx = [names.index(n) for n in ("beta_mL", "beta_mL2", "beta_mL3")]
    ratios = series(ch, recording.entity_estimates("beta_mL"))[1]
    np.testing.assert_allclose(ratios, res.theta_hat[:, idx] / bound[idx], rtol=1e-15)
    assert np.all(np.abs(ratios) <= 1.0) and np.ptp(ratios, axis=0).min() > 0
    assert static_field(ch, recording.entity_estimates("beta_mL"), "SeriesLines:names") == [
        "beta_mL / 60", "beta_mL2 / 3600", "beta_mL3 / 216000"]
    # the other families, one per plot, in their units
    for key, unit in (("beta_T", "N m"), ("beta_mLT", "kg N m"), ("beta_mL2T", "kg^2 N m")):
        idx = [names.index(f"{key}{j}") for j in (1, 2, 3)]
        np.testing.assert_array_equal(series(ch, recording.entity_estimates(key))[1], res.theta_hat[:, idx])
        labels = static_field(ch, recording.entity_estimates(key), "SeriesLines:names")
        assert all(s.endswith(f"[{unit}]") for s in labels), labels


def test_runs_carry_the_controllers_bounds(run, adaptive):
    res, _ = adaptive["observer"]
    assert res.theta_bounds.shape == (len(res.theta_names), 2)
    # the law's and the observer's own estimates, then the least-squares estimator's (same m_L, T_n bounds)
    np.testing.assert_array_equal(res.theta_bounds[:12], np.tile([[0.0, 60.0]] + [[-200.0, 200.0]] * 3, (3, 1)))
    assert np.all(np.isfinite(res.theta_bounds)) and np.all(res.theta_bounds[:, 0] < res.theta_bounds[:, 1])
    assert run.theta_bounds.shape == (2, 2) and np.all(np.isnan(run.theta_bounds))   # the test controller has none


def test_series_colours_are_distinct_and_show_on_both_themes(chunks, adaptive):
    recordings = {"test": chunks, **{name: ch for name, (_, ch) in adaptive.items()}}
    checked = 0
    for label, ch in recordings.items():
        for path in (p for p in ch if p.startswith(recording.PLOTS)):
            colors = [rgb(c) for c in static_field(ch, path, "SeriesLines:colors")]
            assert len(set(colors)) == len(colors), f"{label} {path}: repeated colours {colors}"
            for c in colors:
                worst = min(contrast(c, bg) for bg in THEME_BACKGROUNDS)
                assert worst >= MIN_CONTRAST, f"{label} {path}: colour {c} contrast {worst:.2f}"
            checked += 1
    assert checked >= 30


def test_tip_error_series_and_magnified_path(chunks, run):
    m = build_model(payload=run.payload)
    idx = recording.decimation_indices(run.t, recording.DEFAULT_POSE_RATE)
    tip = recording.site_path(m, run.q[idx], "tip")
    desired = recording.site_path(m, run.q_des[idx], "tip")
    t_ns, err = series(chunks, recording.TIP_ERROR)
    np.testing.assert_array_equal(t_ns, np.round(run.t[idx] * 1e9).astype(np.int64))
    np.testing.assert_allclose(err[:, 0], np.linalg.norm(tip - desired, axis=1) * 1e3, rtol=1e-12, atol=1e-12)
    assert err.max() > 0
    (strip,) = static_field(chunks, recording.TIP_MAGNIFIED, "LineStrips3D:strips")
    k = recording.magnification(err.max() / 1e3)
    np.testing.assert_allclose(np.array(strip), desired + k * (tip - desired), atol=1e-6)   # float32 in the file
    assert k >= 1 and np.log10(k) == int(np.log10(k))
    drawn = k * err.max() / 1e3
    assert k == 1 or recording.MAGNIFIED_TIP_ERROR / 10 ** 0.5 <= drawn <= recording.MAGNIFIED_TIP_ERROR * 10 ** 0.5


def test_magnification_is_the_nearest_power_of_ten():
    assert recording.magnification(0.8e-3) == 100       # 8 cm drawn
    assert recording.magnification(2.6e-3) == 10        # 2.6 cm (26 cm at x100 is farther from 8 cm)
    assert recording.magnification(0.5) == 1            # never shrunk
    assert recording.magnification(0.0) == 1 and recording.magnification(np.nan) == 1


def blueprint_rows(rrd) -> dict:
    """blueprint entity path -> its rows (dicts of component columns)."""
    reader = RrdReader(rrd)
    out = {}
    for ch in reader.stream(store=reader.blueprints()[0]).to_chunks():
        out.setdefault(ch.entity_path, []).extend(ch.to_record_batch().to_pylist())
    return out


def test_blueprint_plays_in_a_loop_and_frames_the_arm(rrd, run):
    rows = blueprint_rows(rrd)
    panel = {k: v for row in rows["/time_panel"] for k, v in row.items() if k.startswith("TimePanelBlueprint:")}
    assert panel["TimePanelBlueprint:play_state"] == [2]   # PlayState.Playing
    assert panel["TimePanelBlueprint:loop_mode"] == [3]    # LoopMode.All
    (eye,) = [row for path, r in rows.items() if path.endswith("/EyeControls3D") for row in r]
    position = np.array(eye["EyeControls3D:position"][0])
    target = np.array(eye["EyeControls3D:look_target"][0])
    m = build_model(payload=run.payload)
    sites = recording.replay_kinematics(m, run.q)["site_xpos"].reshape(-1, 3)   # pins and tip, whole run
    assert np.all(target >= sites.min(axis=0) - 0.1) and np.all(target <= sites.max(axis=0) + 0.1)
    axis = (target - position) / np.linalg.norm(target - position)
    rays = (sites - position) / np.linalg.norm(sites - position, axis=1, keepdims=True)
    half_angle = np.degrees(np.arccos(np.clip(rays @ axis, -1, 1))).max()
    assert half_angle < recording.EYE_FOV / 2, "every pin and the tip are inside the view"
    assert half_angle > recording.EYE_FOV / 6, "and they fill it (not the 6 m floor)"
