"""Rerun recordings of finished runs: one ``.rrd`` per run, written after the run (never in the loop).

The machine the run ran on (``result.machine``: the paper arm, the excavator or an MJCF of the user's;
:func:`~hydroarc_mj.arm.machine.load_machine`) is replayed from the logged joint angles (the columns
``result.joints``): every geom's pose comes from ``mj_kinematics`` on the same MJCF (with the run's
payload), so the links, the pin brackets, the mounts, the pedestal and any mesh are drawn as the MJCF
has them (the payload only in a run with one); each cylinder (a hydraulic actuator on a spatial tendon
between two pins) is drawn as a barrel on its base pin and a rod on its rod pin, so the stroke shows as
the rod sliding out of the barrel. The tip paths (site ``tip``: desired, actual, and the actual path
with its error magnified, the factor in the 3D view's name) are static strips, the tip error a series at
the pose rate; the other scalar series (joint angles, tracking error, chamber pressures, valve commands,
parameter estimates grouped by unit) are sent at the full controller rate, one line or plot per joint.
Everything goes through ``send_columns`` on the simulation-time timeline ``"time"``, with a default
blueprint in the file: the 3D view's eye (from the direction of the machine's camera) frames the
machine's motion, the replay starts playing in a loop (the blueprint cannot place the time cursor), and
each plot leaves room below its data for its legend. Drawn sizes (cylinders, paths) scale with the
machine (``model.stat.extent``).

Replay with ``rerun <case>-<controller>.rrd``.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hydroarc_mj.arm.loops import close_loops, home_qpos
from hydroarc_mj.arm.machine import load_machine
from hydroarc_mj.arm.model import ModelIds, payload_geoms
from hydroarc_mj.arm.params import ArmParams

TIMELINE = "time"
APPLICATION_ID = "hydroarc"
DEFAULT_POSE_RATE = 100.0   # [Hz] 3D poses; the scalar series keep the full controller rate
PA_PER_MPA = 1e6
MM_PER_M = 1e3

# Drawn sizes are for the paper arm (1.3 m reach, its scene's <statistic extent>); another machine's are
# these times its extent over this one (the excavator's: 8 / 1.93).
REFERENCE_EXTENT = 1.93   # [m] mjcf/arm_scene.xml

# Visual cylinder: the barrel stops GAP short of the rod pin at the retracted end stop, the rod reaches
# OVERLAP into the barrel at the extended end stop, so neither ever looks detached.
BARREL_GAP = 0.02       # [m]
ROD_OVERLAP = 0.05      # [m]
BARREL_RADIUS = 0.032   # [m]
ROD_RADIUS = 0.014      # [m]
PATH_RADIUS = 0.004     # [m] the tip paths
TIP_RADIUS = 0.02       # [m] the tip points
FLOOR_THICKNESS = 0.002   # [m] a plane, drawn as a thin box

# The tip error is drawn magnified by the power of ten that makes its largest value nearest this long
# (between 2.5 and 25 cm: visible on the 1.3 m arm; scaled with the machine).
MAGNIFIED_TIP_ERROR = 0.08   # [m]

# Series colours show on both of the viewer's themes: a contrast ratio (WCAG) of 2 or more against black
# and against white (tests/replay/test_recording.py checks it). One colour per joint, by its place in the
# machine's joints (the paper arm's swing, boom, stick: blue, orange, green), then lighter and darker
# shades: the second and third series of a joint in one plot (the observer's own estimate, the
# least-squares estimate). A machine of more joints than colours reuses them from the start.
JOINT_PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75), (227, 119, 194))
JOINT_PALETTE_LIGHT = ((110, 170, 225), (240, 165, 90), (100, 200, 100), (190, 160, 220), (190, 140, 130),
                       (225, 140, 200))
JOINT_PALETTE_DARK = ((20, 80, 130), (200, 90, 0), (20, 110, 20), (100, 60, 150), (110, 60, 50), (180, 60, 140))
# series that belong to no joint, in this order (the rest of matplotlib's tab10, brightest first)
SERIES_COLORS = ((148, 103, 189), (227, 119, 194), (23, 190, 207), (188, 189, 34), (214, 39, 40),
                 (140, 86, 75))
DESIRED_COLOR = (150, 150, 150)   # reference values: q_d, the desired tip path, a true parameter value
MEASURED_COLOR = (188, 189, 34)
ACTUAL_TIP_COLOR = (214, 39, 40)
MAGNIFIED_TIP_COLOR = (23, 190, 207)
P1_COLOR, P2_COLOR = (214, 39, 40), (31, 119, 180)
BARREL_COLOR = (70, 80, 160)
ROD_COLOR = (200, 200, 210)
FLOOR_COLOR = (60, 70, 80, 120)

# Default 3D eye: the direction of the machine's camera (:data:`CAMERAS`: the excavator's "machine", the
# paper arm's "arm" in mjcf/arm_scene.xml; else MuJoCo's free camera, from <visual><global azimuth,
# elevation>), far enough to hold the bounding sphere of everything drawn during the run in a vertical
# field of view of EYE_FOV.
CAMERAS = ("machine", "arm")   # the camera whose direction the eye takes: the first the model has
EYE_AZIMUTH = 115.0     # [deg] MuJoCo's convention: the eye looks along (cos az, sin az) horizontally
EYE_ELEVATION = -16.0   # [deg] (the arm camera's; what eye_controls takes without a direction)
EYE_FOV = 50.0          # [deg] the viewer's is wider: the sphere fits with a margin (README screenshot)

# Legend room: the legend sits in the viewer's default corner (bottom left: setting the corner costs a
# blueprint chunk per view, 2 kB each), and each plot's y range reaches far enough below the data that the
# legend covers none of it. Sizes measured in the web viewer at 1600x900 (a larger window leaves more room):
VIEW_COLUMN_PX = 820    # the height of a column of views (a tab, or the 3D view over the tip error)
VIEW_CHROME_PX = 50     # a time series view's title bar and time axis
LEGEND_ROW_PX = 22      # one legend entry
LEGEND_PAD_PX = 16      # the legend box's margins and its offset from the plot's edge
LEGEND_MAX_SHARE = 0.6  # of the plot height, however many entries
Y_PAD_SHARE = 0.05      # of the data span, below and above the data

TIP_ERROR_SHARE = 0.25  # of the left column's height, under the 3D view
MAX_STACKED = 3         # plots one above the other in a tab; more go in a grid of two columns

# entity paths (tests and the blueprint use these)
WORLD = "world"
ARM = f"{WORLD}/arm"
TIP = f"{WORLD}/tip"
TIP_MAGNIFIED = f"{TIP}/magnified_path"   # desired + k (actual - desired), k in the 3D view's name
PLOTS = "plots"
TIP_SITE = "tip"

# Scalar series sharing a plot share an entity (one instance per series): one row id and time per
# sample instead of one per series, which nearly halves the file (4.4 -> 2.4 MB for a full overparam run).
# Instance order is given next to each path.
ERROR = f"{PLOTS}/error"          # e = q - q_d [rad], instances the run's joints
VALVE = f"{PLOTS}/valve"          # u [V], instances the run's joints
TIP_ERROR = f"{PLOTS}/tip_error"  # |p - p_d| [mm] at the 3D pose rate, one instance


def entity_q(joint: str) -> str:
    """q, q_d [rad] (and q measured in a noisy case) of one joint."""
    return f"{PLOTS}/q/{joint}"


def entity_pressure(joint: str) -> str:
    """P1, P2 [MPa] of one joint's cylinder."""
    return f"{PLOTS}/pressure/{joint}"


def entity_estimates(group: str) -> str:
    """The estimates of one :data:`ESTIMATE_GROUPS` key, in theta order, each true value after its estimate."""
    return f"{PLOTS}/estimates/{group}"


def _safe(name: str) -> str:
    # entity path parts may not hold '/', spaces or brackets
    return "".join(c if c.isalnum() or c in "_-." else "_" for c in str(name))


# ---------------------------------------------------------------------------------------- estimates
@dataclasses.dataclass(frozen=True)
class EstimateGroup:
    """Parameter estimates that share a plot: one unit, or each divided by its bound."""

    key: str            # entity_estimates(key)
    pattern: str        # a regular expression that the whole estimate name matches
    title: str
    unit: str           # of the plotted values ("" for a ratio)
    per_bound: bool = False   # plot each estimate divided by max(|lower|, |upper|) of its bounds
    tab: str = "estimates"


OBSERVER_PREFIX = "obs_"   # the observer-based ARC's own observer estimates (controllers/observer.py)
LS_PREFIX = "ls_"          # the least-squares payload estimator's (controllers/payload_estimator.py)
# how a second or third estimate of a quantity is coloured and named beside the controller's own
_SOURCES = ((OBSERVER_PREFIX, JOINT_PALETTE_LIGHT, "(observer's own)"),
            (LS_PREFIX, JOINT_PALETTE_DARK, "(least squares)"))

#: The one place that says which estimate goes to which plot, in which unit (first match wins). The
#: overparametrizing ARC's betas of m_L, m_L^2, m_L^3 (and m_L^4 ... on a machine of more joints) span five
#: decades and more (bounds 60, 3600, 216000), so each is divided by its bound; each other beta family
#: shares a unit and a scale across the joints.
ESTIMATE_GROUPS = (
    EstimateGroup("m_L", rf"({OBSERVER_PREFIX}|{LS_PREFIX})?m_L", "payload m_L", "kg"),
    EstimateGroup("T", rf"({OBSERVER_PREFIX}|{LS_PREFIX})?T_\w+", "lumped disturbance T", "N m"),
    EstimateGroup("Fc", rf"{LS_PREFIX}Fc_\w+", "Coulomb seal friction Fc", "N"),
    EstimateGroup("b", rf"{LS_PREFIX}b_\w+", "viscous friction b", "N s/m"),
    EstimateGroup("J", r"J_\w+", "inertia J", "kg m^2"),
    EstimateGroup("d", r"d_\w+", "lumped disturbance d", "N m"),
    EstimateGroup("beta_mL", r"beta_mL\d*", "betas of m_L, m_L^2, m_L^3, each / its bound", "", per_bound=True,
                  tab="betas"),
    EstimateGroup("beta_T", r"beta_T\d+", "betas of T", "N m", tab="betas"),
    EstimateGroup("beta_mLT", r"beta_mLT\d+", "betas of m_L T", "kg N m", tab="betas"),
    EstimateGroup("beta_mL2T", r"beta_mL2T\d+", "betas of m_L^2 T", "kg^2 N m", tab="betas"),
    EstimateGroup("beta_mL3T", r"beta_mL3T\d+", "betas of m_L^3 T", "kg^3 N m", tab="betas"),   # four joints
)
#: estimates no group takes (or a per-bound one whose bound is unknown): raw values, no unit known
OTHER_ESTIMATES = EstimateGroup("other", r".*", "other estimates", "")
ESTIMATE_TABS = ("estimates", "betas")

def joint_of_name_pattern(joints) -> re.Pattern:
    """What names an estimate's joint among ``joints`` (a run's): a joint name at the end (``T_boom``), or
    T_1..T_n / T1..Tn (numbered from 1 in the joints' order)."""
    names = sorted(map(str, joints), key=len, reverse=True)   # the longest first: a name that ends another's
    return re.compile(r"_(?P<name>" + "|".join(map(re.escape, names)) + r")$|T_?(?P<number>[1-9]\d*)$")


def estimate_group(name: str, bound: float = np.nan) -> EstimateGroup:
    """The plot of estimate ``name``; ``bound`` = max(|lower|, |upper|) (a per-bound group needs it > 0)."""
    for group in ESTIMATE_GROUPS:
        if re.fullmatch(group.pattern, name):
            if group.per_bound and not (np.isfinite(bound) and bound > 0):
                return OTHER_ESTIMATES
            return group
    return OTHER_ESTIMATES


def _estimate_joint(name: str, joints) -> int | None:
    """The place among ``joints`` of the joint estimate ``name`` belongs to (None: no joint's)."""
    joints = tuple(joints)
    match = joint_of_name_pattern(joints).search(name)
    if match is None:
        return None
    if match["name"]:
        return joints.index(match["name"])
    k = int(match["number"]) - 1
    return k if k < len(joints) else None


def joint_color(k: int, palette=JOINT_PALETTE) -> tuple:
    """The colour of the k-th joint (from 0) in ``palette``."""
    return palette[k % len(palette)]


def _label(text: str, unit: str) -> str:
    return f"{text} [{unit}]" if unit else text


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


def machine_joints(model: mujoco.MjModel) -> tuple[str, ...]:
    """The joints a model's hydraulic actuators drive, in the actuators' order (the columns of a run's q on
    it: :attr:`Machine.joints <hydroarc_mj.arm.machine.Machine.joints>`)."""
    return ModelIds(model, sensors=False).joint_names


def cylinders(model: mujoco.MjModel) -> list[tuple[str, int, int, int]]:
    """The machine's cylinders: (name, tendon id, base pin site id, rod pin site id) of each hydraulic
    actuator on a tendon (a spatial tendon between its two pins: :class:`ModelIds` checks), in the
    actuators' order (the name: the tendon's)."""
    out = []
    for tendon in ModelIds(model, sensors=False).tendons:
        if tendon < 0:
            continue   # a motor: nothing to draw beyond its joint's links
        adr = model.tendon_adr[tendon]
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TENDON, int(tendon)) or f"tendon{tendon}"
        out.append((name, int(tendon), int(model.wrap_objid[adr]), int(model.wrap_objid[adr + 1])))
    return out


def _qpos_adr(model: mujoco.MjModel, joints=None) -> np.ndarray:
    joints = machine_joints(model) if joints is None else tuple(joints)
    adr = []
    for j in joints:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if jid < 0:
            raise ValueError(f"the model has no joint {j!r}")
        adr.append(model.jnt_qposadr[jid])
    return np.array(adr, dtype=np.int64)


def _posing(model: mujoco.MjModel):
    """d -> the kinematics of d.qpos: a closed chain's dyads first set where they close its loops."""
    if not model.neq:
        return lambda d: mujoco.mj_kinematics(model, d)
    ids = ModelIds(model, sensors=False)
    loops, home, branches = ids.loops, home_qpos(model), ids.loop_branches
    return lambda d: close_loops(model, d, loops, home, branches)


def _check_q(q, n: int) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != n:
        raise ValueError(f"q must have shape (time, {n}): one column per joint; got {q.shape}")
    return q


def replay_kinematics(model: mujoco.MjModel, q: np.ndarray, qpos_adr=None, joints=None) -> dict:
    """Geom poses, site positions along the joint-angle history q (T, n) of ``joints`` (names; default the
    model's :func:`machine_joints`), or of the qpos addresses ``qpos_adr``.

    Returns ``geom_xpos`` (T, ngeom, 3), ``geom_xquat`` (T, ngeom, 4, xyzw) and ``site_xpos`` (T, nsite, 3).
    """
    qpos_adr = _qpos_adr(model, joints) if qpos_adr is None else np.asarray(qpos_adr)
    q = _check_q(q, len(qpos_adr))
    d = mujoco.MjData(model)
    T = len(q)
    gpos = np.empty((T, model.ngeom, 3))
    gquat = np.empty((T, model.ngeom, 4))
    spos = np.empty((T, model.nsite, 3))
    quat = np.empty(4)
    pose = _posing(model)
    for k in range(T):
        d.qpos[qpos_adr] = q[k]
        pose(d)
        gpos[k] = d.geom_xpos
        for g in range(model.ngeom):
            mujoco.mju_mat2Quat(quat, d.geom_xmat[g])
            gquat[k, g] = quat
        spos[k] = d.site_xpos
    return dict(geom_xpos=gpos, geom_xquat=wxyz_to_xyzw(gquat), site_xpos=spos)


def site_path(model: mujoco.MjModel, q: np.ndarray, site: str, joints=None) -> np.ndarray:
    """(T, 3) positions of one site along the joint-angle history q (T, n) of ``joints`` (names; default
    the model's :func:`machine_joints`) (the tip at the full rate)."""
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        raise ValueError(f"the model has no site {site!r}")
    return _path(model, q, joints, lambda d: d.site_xpos[sid])


def tip_path(model: mujoco.MjModel, q: np.ndarray, joints=None) -> np.ndarray:
    """(T, 3) positions of the tip along q: site ``tip``, else the payload body's origin (what the plant's
    ``tip_pos`` sensor reads)."""
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, TIP_SITE) >= 0:
        return site_path(model, q, TIP_SITE, joints)
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "payload")
    if bid < 0:
        raise ValueError(f"the model has neither a site {TIP_SITE!r} nor a body 'payload' (the tip)")
    return _path(model, q, joints, lambda d: d.xpos[bid])


def _path(model: mujoco.MjModel, q: np.ndarray, joints, point) -> np.ndarray:
    qpos_adr = _qpos_adr(model, joints)
    q = _check_q(q, len(qpos_adr))
    d = mujoco.MjData(model)
    out = np.empty((len(q), 3))
    pose = _posing(model)
    for k in range(len(q)):
        d.qpos[qpos_adr] = q[k]
        pose(d)
        out[k] = point(d)
    return out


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


def drawn_scale(model: mujoco.MjModel) -> float:
    """How much larger than the paper arm a model's drawn sizes are: its extent over REFERENCE_EXTENT (1 for
    the arm)."""
    extent = float(model.stat.extent)
    return extent / REFERENCE_EXTENT if np.isfinite(extent) and extent > 0 else 1.0


def camera_direction(model: mujoco.MjModel) -> np.ndarray:
    """The unit vector the machine's camera looks along (the first of CAMERAS the model has, at the model's
    reference pose), else that of MuJoCo's free camera (<visual><global azimuth, elevation>)."""
    for name in CAMERAS:
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cid >= 0:
            d = mujoco.MjData(model)
            mujoco.mj_kinematics(model, d)
            mujoco.mj_camlight(model, d)
            forward = -d.cam_xmat[cid].reshape(3, 3)[:, 2]   # a camera looks along its -z
            return forward / np.linalg.norm(forward)
    return eye_direction(model.vis.global_.azimuth, model.vis.global_.elevation)


def eye_direction(azimuth: float = EYE_AZIMUTH, elevation: float = EYE_ELEVATION) -> np.ndarray:
    """The unit vector an eye at MuJoCo's azimuth and elevation [deg] looks along."""
    az, el = np.radians(azimuth), np.radians(elevation)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def magnification(max_error: float, drawn: float = MAGNIFIED_TIP_ERROR) -> int:
    """The power of ten (>= 1) nearest to drawing an error of max_error [m] ``drawn`` [m] long."""
    if not (np.isfinite(max_error) and max_error > 0):
        return 1
    return int(10 ** max(0, round(float(np.log10(drawn / max_error)))))


def eye_controls(points: np.ndarray, forward: np.ndarray | None = None) -> rrb.EyeControls3D:
    """An orbital eye looking along ``forward`` (a unit vector; default: the paper arm camera's, EYE_AZIMUTH
    and EYE_ELEVATION; :func:`camera_direction` gives a model's) that frames ``points`` (n, 3): its distance
    holds their bounding sphere, whatever the machine's size."""
    lo, hi = np.nanmin(points, axis=0), np.nanmax(points, axis=0)
    centre = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 1e-3)
    forward = eye_direction() if forward is None else np.asarray(forward, dtype=float) / np.linalg.norm(forward)
    distance = radius / np.sin(np.radians(EYE_FOV) / 2)
    return rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=centre - distance * forward,
                             look_target=centre, eye_up=(0.0, 0.0, 1.0))


# ---------------------------------------------------------------------------------------- logging
def _geom_color(model: mujoco.MjModel, g: int) -> list:
    # MuJoCo draws a geom in its material's colour when it has one
    mat = model.geom_matid[g]
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    return [tuple(int(round(255 * c)) for c in rgba)]


def _mesh(model: mujoco.MjModel, g: int, color: list):
    """A mesh geom as a rerun Mesh3D in the geom's frame (MuJoCo's vertices and faces: the convex hull where
    the MJCF gave vertices only), flat-shaded: each triangle with its own vertices and normal."""
    mesh = model.geom_dataid[g]
    if mesh < 0 or model.mesh_facenum[mesh] == 0:
        return None
    v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
    vert = model.mesh_vert[v0:v0 + nv]
    tri = vert[model.mesh_face[f0:f0 + nf]]                 # (nf, 3 corners, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    return rr.Mesh3D(vertex_positions=tri.reshape(-1, 3), vertex_normals=np.repeat(normal, 3, axis=0),
                     triangle_indices=np.arange(3 * nf, dtype=np.uint32).reshape(-1, 3), albedo_factor=color[0])


def _geom_shape(model: mujoco.MjModel, g: int):
    """Static rerun shape of geom g in its own frame, or None for types not drawn."""
    gtype, size = model.geom_type[g], model.geom_size[g]
    color = _geom_color(model, g)
    G = mujoco.mjtGeom
    solid = rr.components.FillMode.Solid
    if gtype == G.mjGEOM_CAPSULE:
        # MuJoCo centres the capsule on its frame; rerun's starts at z = 0
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=color,
                             fill_mode=solid)
    if gtype == G.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=color, fill_mode=solid)
    if gtype == G.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode=solid)
    if gtype == G.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode=solid)
    if gtype == G.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=color, fill_mode=solid)
    if gtype == G.mjGEOM_PLANE:
        return rr.Boxes3D(half_sizes=[[size[0], size[1], FLOOR_THICKNESS * drawn_scale(model)]],
                          colors=[FLOOR_COLOR], fill_mode=solid)
    if gtype == G.mjGEOM_MESH:
        return _mesh(model, g, color)
    return None


@dataclasses.dataclass
class Plot:
    """Scalar series sharing one plot (and one entity): values (T, k), one name, colour, width each."""

    path: str
    title: str
    values: np.ndarray
    names: list
    colors: list
    widths: list

    def __post_init__(self):
        self.values = np.asarray(self.values, dtype=float)
        if self.values.ndim == 1:
            self.values = self.values[:, None]
        k = self.values.shape[1]
        if not len(self.names) == len(self.colors) == len(self.widths) == k:
            raise ValueError(f"{self.path}: {k} series need {k} names, colours and widths")

    def y_range(self, height_share: float) -> tuple[float, float] | None:
        """The data range, padded, with room below it for the legend, for a view ``height_share`` of a
        column high (None when there is no finite value: the viewer then picks the range)."""
        v = self.values[np.isfinite(self.values)]
        if v.size == 0:
            return None
        lo, hi = float(v.min()), float(v.max())
        span = hi - lo if hi > lo else max(abs(hi), 1.0)
        lo, hi = lo - Y_PAD_SHARE * span, hi + Y_PAD_SHARE * span
        plot_px = max(VIEW_COLUMN_PX * height_share - VIEW_CHROME_PX, 1.0)
        share = min((LEGEND_ROW_PX * self.values.shape[1] + LEGEND_PAD_PX) / plot_px, LEGEND_MAX_SHARE)
        return lo - (hi - lo) * share / (1.0 - share), hi

    def view(self, height_share: float) -> rrb.TimeSeriesView:
        y = self.y_range(height_share)
        return rrb.TimeSeriesView(origin=self.path, name=self.title,
                                  axis_y=rrb.ScalarAxis(range=y) if y is not None else None)

    def send(self, rec: rr.RecordingStream, times: rr.TimeColumn) -> None:
        k = self.values.shape[1]
        rec.log(self.path, rr.SeriesLines(colors=self.colors, names=self.names, widths=self.widths), static=True)
        rec.send_columns(self.path, indexes=[times],
                         columns=rr.Scalars.columns(scalars=self.values.ravel()).partition([k] * len(self.values)))


def result_joints(result) -> tuple[str, ...]:
    """The joint names of a run (``result.joints``: the columns of its arrays), checked against its q."""
    joints = tuple(str(j) for j in result.joints)
    if np.ndim(result.q) != 2 or np.shape(result.q)[1] != len(joints):
        raise ValueError(f"result {result.case}-{result.controller}: q has shape {np.shape(result.q)}, its joints "
                         f"are {list(joints)}")
    return joints


def _joint_plots(result, joints) -> dict:
    """Tabs of per-joint plots: {tab name: [Plot]}."""
    joint_colors = [joint_color(j) for j in range(len(joints))]
    noisy = result.q_meas is not None and not np.allclose(result.q_meas, result.q, equal_nan=True)
    angles, pressures = [], []
    for j, joint in enumerate(joints):
        cols = [result.q[:, j], result.q_des[:, j]] + ([result.q_meas[:, j]] if noisy else [])
        n = len(cols)
        angles.append(Plot(entity_q(joint), f"{joint}: q, q_d [rad]", np.column_stack(cols),
                           [f"{joint} q [rad]", f"{joint} q_d [rad]", f"{joint} q measured [rad]"][:n],
                           [joint_colors[j], DESIRED_COLOR, MEASURED_COLOR][:n], [1.5, 1.0, 0.8][:n]))
        pressures.append(Plot(entity_pressure(joint), f"{joint}: P1, P2 [MPa]",
                              np.column_stack([result.P1[:, j], result.P2[:, j]]) / PA_PER_MPA,
                              [f"{joint} P1 [MPa]", f"{joint} P2 [MPa]"], [P1_COLOR, P2_COLOR], [1.5, 1.5]))
    return {
        "error, valve": [
            Plot(ERROR, "tracking error e = q - q_d [rad]", result.q - result.q_des,
                 [f"{j} e [rad]" for j in joints], joint_colors, [1.5] * len(joints)),
            Plot(VALVE, "valve command u [V]", result.u, [f"{j} u [V]" for j in joints], joint_colors,
                 [1.5] * len(joints))],
        "joints": angles,
        "pressures": pressures,
    }


def estimate_plots(result, joints=None) -> list:
    """[(EstimateGroup, Plot)] for every group with members, in ESTIMATE_GROUPS order (then the others);
    ``joints``: the run's (default ``result.joints``), which colour each joint's estimates."""
    joints = tuple(result.joints) if joints is None else tuple(joints)
    names = list(result.theta_names)
    bounds = np.asarray(getattr(result, "theta_bounds", ()), dtype=float)
    if bounds.shape != (len(names), 2):
        bounds = np.full((len(names), 2), np.nan)
    bound = np.max(np.abs(bounds), axis=1)
    theta_true = dict(getattr(result, "theta_true", {}) or {})
    members: dict = {}
    for i, name in enumerate(names):
        members.setdefault(estimate_group(name, bound[i]), []).append(i)
    return [(group, _estimate_plot(group, members[group], names, result.theta_hat, bound, theta_true, joints))
            for group in (*ESTIMATE_GROUPS, OTHER_ESTIMATES) if group in members]


def _estimate_plot(group: EstimateGroup, idx: list, names: list, theta_hat: np.ndarray, bound: np.ndarray,
                   theta_true: dict, joints) -> Plot:
    cols, labels, colors, widths = [], [], [], []
    free = iter(SERIES_COLORS)
    for i in idx:
        name = names[i]
        scale = bound[i] if group.per_bound else 1.0
        joint = _estimate_joint(name, joints)
        palette, who = next(((pal, w) for prefix, pal, w in _SOURCES if name.startswith(prefix)),
                            (JOINT_PALETTE, "estimate"))
        color = joint_color(joint, palette) if joint is not None else None
        if color is None or color in colors:
            color = next((c for c in free if c not in colors), SERIES_COLORS[len(colors) % len(SERIES_COLORS)])
        cols.append(theta_hat[:, i] / scale)
        labels.append(_label(f"{name} / {scale:g}" if group.per_bound else f"{name} {who}", group.unit))
        colors.append(color)
        widths.append(1.5)
        if name in theta_true:
            cols.append(np.full(len(theta_hat), float(theta_true[name]) / scale))
            labels.append(_label(f"{name} true", group.unit))
            colors.append(DESIRED_COLOR)
            widths.append(2.0)
    return Plot(entity_estimates(group.key), _label(group.title, group.unit), np.column_stack(cols), labels,
                colors, widths)


def geom_entity(model: mujoco.MjModel, g: int, parent: str = ARM) -> str:
    """The entity path of geom g: under ARM, or under the entity of the first geom of its body."""
    return f"{parent}/{_safe(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f'geom{g}')}"


def _relative_pose(model: mujoco.MjModel, anchor: int, g: int) -> tuple[np.ndarray, np.ndarray]:
    """Pose (translation, xyzw quaternion) of geom g in the frame of geom ``anchor`` of the same body."""
    inv = np.empty(4)
    mujoco.mju_negQuat(inv, model.geom_quat[anchor])
    translation, quat = np.empty(3), np.empty(4)
    mujoco.mju_rotVecQuat(translation, model.geom_pos[g] - model.geom_pos[anchor], inv)
    mujoco.mju_mulQuat(quat, inv, model.geom_quat[g])
    return translation, wxyz_to_xyzw(quat)


def _drawn_points(model: mujoco.MjModel, kin: dict, geoms: list, tip_paths: list) -> np.ndarray:
    """Every point the 3D view draws during the run (geom frames, sites, tip paths): what the eye frames."""
    moving = [g for g in geoms if model.geom_bodyid[g] != 0]
    fixed = [g for g in geoms if model.geom_bodyid[g] == 0 and model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE]
    return np.concatenate([kin["geom_xpos"][:, moving].reshape(-1, 3), kin["site_xpos"].reshape(-1, 3),
                           model.geom_pos[fixed], *tip_paths])


def _log_arm(rec: rr.RecordingStream, model: mujoco.MjModel, kin: dict, geoms: list, t_pose: np.ndarray,
             tip_actual: np.ndarray, tip_desired: np.ndarray, tip_magnified: np.ndarray) -> None:
    """The geoms (ids ``geoms``), the cylinders and the tip paths along the replayed kinematics ``kin``."""
    scale = drawn_scale(model)
    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    times = rr.TimeColumn(TIMELINE, duration=t_pose)
    anchors: dict = {}   # moving body -> (geom, entity path) whose pose is sent along the run
    for g in geoms:
        body = model.geom_bodyid[g]
        if body == 0:   # world-fixed geom (the floor, the pedestal, mounts): one static pose
            path = geom_entity(model, g)
            rec.log(path, rr.Transform3D(translation=model.geom_pos[g],
                                         quaternion=wxyz_to_xyzw(model.geom_quat[g])), static=True)
        elif body not in anchors:   # the body's first geom carries the body's motion
            path = geom_entity(model, g)
            anchors[body] = g, path
            rec.send_columns(path, indexes=[times],
                             columns=rr.Transform3D.columns(translation=kin["geom_xpos"][:, g],
                                                            quaternion=kin["geom_xquat"][:, g]))
        else:   # a bracket on that body: a child entity, posed once relative to it (no data per frame)
            anchor, parent = anchors[body]
            path = geom_entity(model, g, parent)
            translation, quaternion = _relative_pose(model, anchor, g)
            rec.log(path, rr.Transform3D(translation=translation, quaternion=quaternion), static=True)
        rec.log(path, _geom_shape(model, g), static=True)
    for name, tendon, base_pin, rod_pin in cylinders(model):
        base = kin["site_xpos"][:, base_pin]
        rod = kin["site_xpos"][:, rod_pin]
        axis = rod - base
        if model.tendon_limited[tendon]:   # the stroke's end stops
            L_lo, L_hi = model.tendon_range[tendon]
        else:   # no end stops: the pin distances the run reached
            lengths = np.linalg.norm(axis, axis=1)
            L_lo, L_hi = float(np.min(lengths)), float(np.max(lengths))
        barrel_len = max(L_lo - BARREL_GAP * scale, 0.0)
        rod_len = min(L_hi - L_lo + ROD_OVERLAP * scale, L_lo)
        for part, origin, direction, length, radius, color in (
                ("barrel", base, axis, barrel_len, BARREL_RADIUS * scale, BARREL_COLOR),
                ("rod", rod, -axis, rod_len, ROD_RADIUS * scale, ROD_COLOR)):
            path = f"{ARM}/{_safe(name)}/{part}"
            rec.log(path, rr.Capsules3D(lengths=[length], radii=[radius], colors=[color],
                                        fill_mode=rr.components.FillMode.Solid), static=True)
            rec.send_columns(path, indexes=[times],
                             columns=rr.Transform3D.columns(translation=origin, quaternion=quat_z_to(direction)))
    for which, pts, color in (("desired", tip_desired, DESIRED_COLOR), ("actual", tip_actual, ACTUAL_TIP_COLOR)):
        rec.log(f"{TIP}/{which}_path", rr.LineStrips3D([pts], radii=[PATH_RADIUS * scale], colors=[color]),
                static=True)
        rec.log(f"{TIP}/{which}", rr.Points3D.from_fields(radii=[TIP_RADIUS * scale], colors=[color]), static=True)
        rec.send_columns(f"{TIP}/{which}", indexes=[times], columns=rr.Points3D.columns(positions=pts))
    rec.log(TIP_MAGNIFIED, rr.LineStrips3D([tip_magnified], radii=[PATH_RADIUS * scale],
                                           colors=[MAGNIFIED_TIP_COLOR]), static=True)


def _tab(name: str, plots: list) -> rrb.Container:
    """Up to MAX_STACKED plots one above the other; more in a grid of two columns."""
    if len(plots) <= MAX_STACKED:
        return rrb.Vertical(*[p.view(1 / len(plots)) for p in plots], name=name)
    rows = -(-len(plots) // 2)
    return rrb.Grid(*[p.view(1 / rows) for p in plots], grid_columns=2, name=name)


def default_blueprint(plots_by_tab: dict, tip_error: Plot, eye: rrb.EyeControls3D | None,
                      magnified: int, machine: str = "arm") -> rrb.Blueprint:
    """3D machine over the tip error on the left; tabs of plots on the right (error and valve first)."""
    view_3d = rrb.Spatial3DView(
        origin=WORLD, eye_controls=eye, line_grid=rrb.LineGrid3D(visible=False),
        name=f"{machine}; tip paths: desired grey, actual red, error x{magnified} cyan")
    tabs = [_tab(name, plots) for name, plots in plots_by_tab.items() if plots]
    shares = (1 - TIP_ERROR_SHARE, TIP_ERROR_SHARE)
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(view_3d, tip_error.view(TIP_ERROR_SHARE), row_shares=shares), rrb.Tabs(*tabs),
                       column_shares=[1, 1]),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="playing", loop_mode="all"),
        collapse_panels=True,
    )


def record_run(result, path, *, application_id: str = APPLICATION_ID, recording_id: str | None = None,
               pose_rate: float = DEFAULT_POSE_RATE, params: ArmParams | None = None) -> Path:
    """Write ``result`` (a :class:`~hydroarc_mj.run.result.RunResult`) to the rerun file ``path``: the
    machine it ran on (``result.machine``; ``params`` default: that machine's hydraulics file), its joints
    (``result.joints``).

    ``pose_rate`` [Hz] decimates the 3D poses only (file size); the scalar series stay at full rate.
    """
    path = Path(path)
    t = np.asarray(result.t, dtype=float)
    if t.size == 0:
        raise ValueError(f"result {result.case}-{result.controller} has no samples to record")
    idx = decimation_indices(t, pose_rate)
    joints = result_joints(result)
    machine = load_machine(getattr(result, "machine", None))
    model = machine.build(params, payload=result.payload)
    kin = replay_kinematics(model, result.q[idx], joints=joints)
    hidden = set() if result.payload > 0 else set(payload_geoms(model).tolist())
    geoms = [g for g in range(model.ngeom) if g not in hidden and _geom_shape(model, g) is not None]
    # the tip error at the pose rate, as a series and magnified by a power of ten in the 3D view
    tip = tip_path(model, result.q[idx], joints)
    tip_desired = tip_path(model, result.q_des[idx], joints)
    tip_error = np.linalg.norm(tip - tip_desired, axis=1)
    magnified = magnification(float(np.nanmax(tip_error)), MAGNIFIED_TIP_ERROR * drawn_scale(model))
    tip_magnified = tip_desired + magnified * (tip - tip_desired)
    error_plot = Plot(TIP_ERROR, "tip error |p - p_d| [mm]", tip_error * MM_PER_M, ["|p - p_d| [mm]"],
                      [ACTUAL_TIP_COLOR], [1.5])
    plots_by_tab = _joint_plots(result, joints)
    estimates = estimate_plots(result, joints)
    for tab in ESTIMATE_TABS:
        plots_by_tab[tab] = [plot for group, plot in estimates if group.tab == tab]
    eye = eye_controls(_drawn_points(model, kin, geoms, [tip, tip_desired, tip_magnified]), camera_direction(model))
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application_id, recording_id=recording_id or f"{result.case}-{result.controller}")
    try:
        rec.save(path, default_blueprint=default_blueprint(plots_by_tab, error_plot, eye, magnified, machine.name))
        rec.send_recording_name(f"{result.case} / {result.controller}")
        _log_arm(rec, model, kin, geoms, t[idx], tip, tip_desired, tip_magnified)
        error_plot.send(rec, rr.TimeColumn(TIMELINE, duration=t[idx]))
        times = rr.TimeColumn(TIMELINE, duration=t)
        for plot in [p for plots in plots_by_tab.values() for p in plots]:
            plot.send(rec, times)
        rec.flush()
    finally:
        rec.disconnect()
    return path
