"""Rerun recordings of finished runs: one ``.rrd`` per run, written after the run (never in the loop).

The arm is replayed from the logged joint angles: every geom's pose comes from ``mj_kinematics`` on the
same MJCF (with the run's payload), each cylinder is drawn as a barrel on its base pin and a rod on its
rod pin, so the stroke shows as the rod sliding out of the barrel. The stick-tip paths (desired and
actual) are static strips; the scalar series (joint angles, tracking error, chamber pressures, valve
commands, parameter estimates) are sent at the full controller rate. Everything goes through
``send_columns`` on the simulation-time timeline ``"time"``, with a default blueprint in the file.

Replay with ``rerun <case>-<controller>.rrd``.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .model import build_model
from .params import JOINT_NAMES, ArmParams

TIMELINE = "time"
APPLICATION_ID = "hydroarc"
DEFAULT_POSE_RATE = 100.0   # [Hz] 3D poses; the scalar series keep the full controller rate
PA_PER_MPA = 1e6

# Visual cylinder: the barrel stops GAP short of the rod pin at the retracted end stop, the rod reaches
# OVERLAP into the barrel at the extended end stop, so neither ever looks detached.
BARREL_GAP = 0.02       # [m]
ROD_OVERLAP = 0.05      # [m]
BARREL_RADIUS = 0.032   # [m]
ROD_RADIUS = 0.014      # [m]

JOINT_COLORS = {"swing": (31, 119, 180), "boom": (255, 127, 14), "stick": (44, 160, 44)}
DESIRED_COLOR = (120, 120, 120)
BARREL_COLOR = (70, 80, 160)
ROD_COLOR = (200, 200, 210)
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))   # matplotlib's tab10

# entity paths (tests and the blueprint use these)
WORLD = "world"
ARM = f"{WORLD}/arm"
TIP = f"{WORLD}/tip"
PLOTS = "plots"


# Scalar series sharing a plot share an entity (one instance per series): one row id and time per
# sample instead of one per series, which nearly halves the file (4.4 -> 2.4 MB for a full overparam run).
# Instance order is given next to each path.
ERROR = f"{PLOTS}/error"          # e = q - q_d [rad], instances JOINT_NAMES
VALVE = f"{PLOTS}/valve"          # u [V], instances JOINT_NAMES
THETA_OTHER = f"{PLOTS}/estimates"   # estimates without a known true value, instances in theta order


def entity_q(joint: str) -> str:
    """q, q_d [rad] (and q measured in a noisy case) of one joint."""
    return f"{PLOTS}/q/{joint}"


def entity_pressure(joint: str) -> str:
    """P1, P2 [MPa] of one joint's cylinder."""
    return f"{PLOTS}/pressure/{joint}"


def entity_theta(name: str) -> str:
    """estimate, true value of a parameter whose true value is known."""
    return f"{PLOTS}/theta/{_safe(name)}"


def _safe(name: str) -> str:
    # entity path parts may not hold '/', spaces or brackets
    return "".join(c if c.isalnum() or c in "_-." else "_" for c in str(name))


# ---------------------------------------------------------------------------------------- geometry
def quat_z_to(v: np.ndarray) -> np.ndarray:
    """(n, 4) xyzw quaternions rotating +z onto the unit vectors v (n, 3) (Capsules3D run along +z)."""
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    w = 1.0 + v[:, 2]
    q = np.column_stack([-v[:, 1], v[:, 0], np.zeros(len(v)), w])
    flip = w < 1e-9   # v = -z: the half-way construction is undefined, turn about x instead
    q[flip] = (1.0, 0.0, 0.0, 0.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """MuJoCo quaternions are wxyz, rerun's are xyzw."""
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def replay_kinematics(model: mujoco.MjModel, q: np.ndarray, qpos_adr=None) -> dict:
    """Geom poses, site positions along the joint-angle history q (T, 3).

    Returns ``geom_xpos`` (T, ngeom, 3), ``geom_xquat`` (T, ngeom, 4, xyzw) and ``site_xpos`` (T, nsite, 3).
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 3:
        raise ValueError(f"q must have shape (time, 3); got {q.shape}")
    if qpos_adr is None:
        qpos_adr = np.array([model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]
                             for j in JOINT_NAMES])
    d = mujoco.MjData(model)
    T = len(q)
    gpos = np.empty((T, model.ngeom, 3))
    gquat = np.empty((T, model.ngeom, 4))
    spos = np.empty((T, model.nsite, 3))
    quat = np.empty(4)
    for k in range(T):
        d.qpos[qpos_adr] = q[k]
        mujoco.mj_kinematics(model, d)
        gpos[k] = d.geom_xpos
        for g in range(model.ngeom):
            mujoco.mju_mat2Quat(quat, d.geom_xmat[g])
            gquat[k, g] = quat
        spos[k] = d.site_xpos
    return dict(geom_xpos=gpos, geom_xquat=wxyz_to_xyzw(gquat), site_xpos=spos)


def decimation_indices(t: np.ndarray, rate: float) -> np.ndarray:
    """Sample indices at about ``rate`` Hz, always keeping the first and the last sample."""
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"pose_rate must be > 0 Hz; got {rate}")
    n = len(t)
    if n < 2:
        return np.arange(n)
    dt = float(np.median(np.diff(t)))
    stride = max(1, int(round(1.0 / (rate * dt)))) if dt > 0 else 1
    idx = np.arange(0, n, stride)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


# ---------------------------------------------------------------------------------------- logging
def _geom_shape(model: mujoco.MjModel, g: int):
    """Static rerun shape of geom g in its own frame, or None for types not drawn."""
    gtype, size = model.geom_type[g], model.geom_size[g]
    rgba = model.geom_rgba[g]
    color = [tuple(int(round(255 * c)) for c in rgba)]
    G = mujoco.mjtGeom
    if gtype == G.mjGEOM_CAPSULE:
        # MuJoCo centres the capsule on its frame; rerun's starts at z = 0
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=color)
    if gtype == G.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=color)
    if gtype == G.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode=rr.components.FillMode.Solid)
    if gtype == G.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode=rr.components.FillMode.Solid)
    if gtype == G.mjGEOM_PLANE:
        return rr.Boxes3D(half_sizes=[[size[0], size[1], 0.002]], colors=[(60, 70, 80, 120)],
                          fill_mode=rr.components.FillMode.Solid)
    return None


def _send_scalars(rec: rr.RecordingStream, path: str, times: rr.TimeColumn, values, names, colors,
                  widths=None) -> None:
    """values (T, k): k series on one entity, styled by a static SeriesLines."""
    values = np.asarray(values, dtype=float)
    values = values[:, None] if values.ndim == 1 else values
    k = values.shape[1]
    widths = [1.5] * k if widths is None else list(widths)
    rec.log(path, rr.SeriesLines(colors=list(colors), names=list(names), widths=widths), static=True)
    rec.send_columns(path, indexes=[times],
                     columns=rr.Scalars.columns(scalars=values.ravel()).partition([k] * values.shape[0]))


def _log_arm(rec: rr.RecordingStream, model: mujoco.MjModel, q: np.ndarray, q_des: np.ndarray,
             t_pose: np.ndarray) -> None:
    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    kin = replay_kinematics(model, q)
    times = rr.TimeColumn(TIMELINE, duration=t_pose)
    name = lambda obj, i: mujoco.mj_id2name(model, obj, i)
    for g in range(model.ngeom):
        shape = _geom_shape(model, g)
        if shape is None:
            continue
        path = f"{ARM}/{_safe(name(mujoco.mjtObj.mjOBJ_GEOM, g) or f'geom{g}')}"
        rec.log(path, shape, static=True)
        if model.geom_bodyid[g] == 0:   # world-fixed geom (the floor): one static pose
            rec.log(path, rr.Transform3D(translation=model.geom_pos[g],
                                         quaternion=wxyz_to_xyzw(model.geom_quat[g])), static=True)
        else:
            rec.send_columns(path, indexes=[times],
                             columns=rr.Transform3D.columns(translation=kin["geom_xpos"][:, g],
                                                            quaternion=kin["geom_xquat"][:, g]))
    site = lambda s: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s)
    for joint in JOINT_NAMES:
        tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, f"{joint}_cyl")
        L_lo, L_hi = model.tendon_range[tid]
        base = kin["site_xpos"][:, site(f"{joint}_base_pin")]
        rod = kin["site_xpos"][:, site(f"{joint}_rod_pin")]
        axis = rod - base
        barrel_len = L_lo - BARREL_GAP
        rod_len = min(L_hi - L_lo + ROD_OVERLAP, L_lo)
        for part, origin, direction, length, radius, color in (
                ("barrel", base, axis, barrel_len, BARREL_RADIUS, BARREL_COLOR),
                ("rod", rod, -axis, rod_len, ROD_RADIUS, ROD_COLOR)):
            path = f"{ARM}/{joint}_cyl/{part}"
            rec.log(path, rr.Capsules3D(lengths=[length], radii=[radius], colors=[color]), static=True)
            rec.send_columns(path, indexes=[times],
                             columns=rr.Transform3D.columns(translation=origin, quaternion=quat_z_to(direction)))
    tip = site("tip")
    tip_actual = kin["site_xpos"][:, tip]
    tip_desired = replay_kinematics(model, q_des)["site_xpos"][:, tip]
    for which, pts, color in (("desired", tip_desired, DESIRED_COLOR), ("actual", tip_actual, (214, 39, 40))):
        rec.log(f"{TIP}/{which}_path", rr.LineStrips3D([pts], radii=[0.004], colors=[color]), static=True)
        rec.log(f"{TIP}/{which}", rr.Points3D.from_fields(radii=[0.02], colors=[color]), static=True)
        rec.send_columns(f"{TIP}/{which}", indexes=[times], columns=rr.Points3D.columns(positions=pts))


def _log_series(rec: rr.RecordingStream, result) -> None:
    t = np.asarray(result.t, dtype=float)
    times = rr.TimeColumn(TIMELINE, duration=t)
    joint_colors = [JOINT_COLORS[j] for j in JOINT_NAMES]
    _send_scalars(rec, ERROR, times, result.q - result.q_des, [f"{j} e [rad]" for j in JOINT_NAMES], joint_colors)
    _send_scalars(rec, VALVE, times, result.u, [f"{j} u [V]" for j in JOINT_NAMES], joint_colors)
    noisy = result.q_meas is not None and not np.allclose(result.q_meas, result.q, equal_nan=True)
    for j, joint in enumerate(JOINT_NAMES):
        cols = [result.q[:, j], result.q_des[:, j]] + ([result.q_meas[:, j]] if noisy else [])
        names = [f"{joint} q [rad]", f"{joint} q_d [rad]", f"{joint} q measured [rad]"][:len(cols)]
        colors = [JOINT_COLORS[joint], DESIRED_COLOR, (180, 180, 60)][:len(cols)]
        _send_scalars(rec, entity_q(joint), times, np.column_stack(cols), names, colors, [1.5, 1.0, 0.8][:len(cols)])
        _send_scalars(rec, entity_pressure(joint), times,
                      np.column_stack([result.P1[:, j], result.P2[:, j]]) / PA_PER_MPA,
                      [f"{joint} P1 [MPa]", f"{joint} P2 [MPa]"], [(214, 39, 40), (31, 119, 180)])
    theta_true = dict(getattr(result, "theta_true", {}) or {})
    names = list(result.theta_names)
    other = [i for i, n in enumerate(names) if n not in theta_true]
    for i, name in enumerate(names):
        if name in theta_true:
            _send_scalars(rec, entity_theta(name), times,
                          np.column_stack([result.theta_hat[:, i], np.full(t.size, float(theta_true[name]))]),
                          [f"{name} estimate", f"{name} true"], [(148, 103, 189), (0, 0, 0)], [1.5, 1.0])
    if other:
        palette = [PALETTE[k % len(PALETTE)] for k in range(len(other))]
        _send_scalars(rec, THETA_OTHER, times, result.theta_hat[:, other], [f"{names[i]} estimate" for i in other],
                      palette)


def default_blueprint(theta_names=(), theta_true=None) -> rrb.Blueprint:
    """3D arm on the left; tabs of plots on the right (error and valve first)."""
    theta_true = theta_true or {}
    tabs = [
        rrb.Vertical(rrb.TimeSeriesView(origin=ERROR, name="tracking error e = q - q_d [rad]"),
                     rrb.TimeSeriesView(origin=VALVE, name="valve command u [V]"), name="error, valve"),
        rrb.Vertical(*[rrb.TimeSeriesView(origin=entity_q(j), name=f"{j}: q, q_d [rad]") for j in JOINT_NAMES],
                     name="joints"),
        rrb.Vertical(*[rrb.TimeSeriesView(origin=entity_pressure(j), name=f"{j}: P1, P2 [MPa]")
                       for j in JOINT_NAMES], name="pressures"),
    ]
    if theta_names:
        views = [rrb.TimeSeriesView(origin=entity_theta(n), name=f"{n}: estimate vs true")
                 for n in theta_names if n in theta_true]
        if any(n not in theta_true for n in theta_names):
            views.append(rrb.TimeSeriesView(origin=THETA_OTHER, name="other estimates"))
        tabs.append(rrb.Vertical(*views, name="estimates"))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Spatial3DView(origin=WORLD, name="arm"), rrb.Tabs(*tabs), column_shares=[1, 1]),
        collapse_panels=True,
    )


def record_run(result, path, *, application_id: str = APPLICATION_ID, recording_id: str | None = None,
               pose_rate: float = DEFAULT_POSE_RATE, params: ArmParams | None = None) -> Path:
    """Write ``result`` (a :class:`~hydroarc_mj.simulation.RunResult`) to the rerun file ``path``.

    ``pose_rate`` [Hz] decimates the 3D poses only (file size); the scalar series stay at full rate.
    """
    path = Path(path)
    t = np.asarray(result.t, dtype=float)
    if t.size == 0:
        raise ValueError(f"result {result.case}-{result.controller} has no samples to record")
    idx = decimation_indices(t, pose_rate)
    model = build_model(params, payload=result.payload)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application_id, recording_id=recording_id or f"{result.case}-{result.controller}")
    try:
        rec.save(path, default_blueprint=default_blueprint(result.theta_names, getattr(result, "theta_true", {})))
        rec.send_recording_name(f"{result.case} / {result.controller}")
        _log_arm(rec, model, result.q[idx], result.q_des[idx], t[idx])
        _log_series(rec, result)
        rec.flush()
    finally:
        rec.disconnect()
    return path
