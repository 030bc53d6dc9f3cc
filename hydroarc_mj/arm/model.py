"""Compile the MJCF arm with the hydraulic parameters written into it."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from hydroarc_mj.arm import callbacks
from hydroarc_mj.arm.assets import ARM_XML, DEFAULT_TIMESTEP, HOME_POSE, MAX_TIMESTEP, MJCF_DIR, SCENE_XML
from hydroarc_mj.arm.hydraulics import N_BASE_ACT, N_CYLINDER_PARAMS, CylinderParam, pack_params, spool_order
from hydroarc_mj.arm.params import JOINT_NAMES, ArmParams, default_params

__all__ = ["ARM_XML", "DEFAULT_TIMESTEP", "HOME_POSE", "MJCF_DIR", "SCENE_XML", "ModelIds", "arm_spec", "build_model",
           "check_payload", "check_step_stability", "compile_spec", "configure_model", "largest_stable_step",
           "min_chamber_volumes", "packed_params", "payload_geoms", "retracted_lengths", "set_payload"]

CYLINDER_NAMES = tuple(f"{j}_cyl" for j in JOINT_NAMES)
PAYLOAD_BODY = "payload"
MAX_PAYLOAD = 1000.0  # [kg]; far above the arm's capacity, only guards against typos
# Upper end of the chamber-pressure activation range: the range exists for its lower end (the
# cavitation floor); no chamber comes near this.
P_ACT_MAX = 1e9  # [Pa]
# A delay is a whole number N of plant steps when |delay - N h| is below this fraction of h.
DELAY_TOLERANCE = 1e-6


class ModelIds:
    """Ids looked up once by MJCF name (dm_control habit: no bare indices elsewhere)."""

    def __init__(self, m: mujoco.MjModel):
        n = lambda t, s: mujoco.mj_name2id(m, t, s)
        J, A, T, B, S, SE = (mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR,
                             mujoco.mjtObj.mjOBJ_TENDON, mujoco.mjtObj.mjOBJ_BODY,
                             mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_SENSOR)
        self.joints = np.array([n(J, j) for j in JOINT_NAMES])
        self.qpos = m.jnt_qposadr[self.joints]
        self.dof = m.jnt_dofadr[self.joints]
        self.actuators = np.array([n(A, c) for c in CYLINDER_NAMES])
        self.actadr = m.actuator_actadr[self.actuators]
        self.tendons = np.array([n(T, c) for c in CYLINDER_NAMES])
        self.payload = n(B, PAYLOAD_BODY)
        self.tip = n(S, "tip")

        def sens(name):
            sid = n(SE, name)
            adr, dim = m.sensor_adr[sid], m.sensor_dim[sid]
            return slice(adr, adr + dim)

        self.sensor_q = np.r_[[sens(f"q_{j}").start for j in JOINT_NAMES]]
        self.sensor_qd = np.r_[[sens(f"qd_{j}").start for j in JOINT_NAMES]]
        self.sensor_L = np.r_[[sens(f"L_{j}").start for j in JOINT_NAMES]]
        self.sensor_Ld = np.r_[[sens(f"Ld_{j}").start for j in JOINT_NAMES]]
        self.sensor_tip = sens("tip_pos")
        for kind, names, arr in (("joint", JOINT_NAMES, self.joints), ("actuator", CYLINDER_NAMES, self.actuators),
                                 ("tendon", CYLINDER_NAMES, self.tendons)):
            missing = [nm for nm, i in zip(names, arr) if i < 0]
            if missing:
                raise ValueError(f"the MJCF has no {kind} {missing[0]!r} (hydroarc expects the {kind}s {list(names)})")


def tendon_lengths(m: mujoco.MjModel, ids: ModelIds, q) -> np.ndarray:
    """The cylinders' pin distances [m] at joint angles q (kinematics only)."""
    d = mujoco.MjData(m)
    d.qpos[ids.qpos] = q
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_tendon(m, d)
    return d.ten_length[ids.tendons].copy()


def retracted_lengths(m: mujoco.MjModel, stroke_margin: float) -> np.ndarray:
    """Pin distance at x = 0: the shortest length over each joint's range minus the margin.

    Each cylinder length depends on its own joint only and is monotonic over the range, so the
    shortest length is at one end of the range.
    """
    ids = ModelIds(m)
    lo = m.jnt_range[ids.joints, 0]
    hi = m.jnt_range[ids.joints, 1]
    return np.minimum(tendon_lengths(m, ids, lo), tendon_lengths(m, ids, hi)) - stroke_margin


def arm_spec(params: ArmParams | None = None, xml_path: str | Path = SCENE_XML,
             timestep: float | None = None) -> mujoco.MjSpec:
    """The arm's MJCF as an MjSpec, its cylinder actuators shaped for hydroarc's parameters.

    Each cylinder actuator gets room for its packed parameter row (:class:`~hydroarc_mj.arm.hydraulics.CylinderParam`)
    as user data, the control range +-u_max, its number of activations (P1, P2, the cavitation volume and
    the spool states: :class:`~hydroarc_mj.arm.hydraulics.CylinderAct`) and the activation range from the
    vapour pressure up (to the relief setting for an ideal relief valve); with a valve delay, MuJoCo's
    actuator delay line for the plant step ``timestep`` (default: the MJCF's). The XML itself holds none
    of these.
    """
    params = default_params() if params is None else params
    spec = mujoco.MjSpec.from_file(str(xml_path))
    spec.nuser_actuator = N_CYLINDER_PARAMS
    h = spec.option.timestep if timestep is None else float(timestep)
    n_delay = _delay_steps(params.valve_delay, h)
    ideal_relief = params.relief_pressure > 0 and params.relief_gain == np.inf
    for name in CYLINDER_NAMES:
        act = spec.actuator(name)
        if act is None:
            raise ValueError(f"{xml_path}: no actuator {name!r}")
        act.ctrllimited = True
        act.ctrlrange = (-params.u_max, params.u_max)
        act.actdim = N_BASE_ACT + spool_order(params)
        act.actlimited = True
        act.actrange = (params.P_vapour, params.relief_pressure if ideal_relief else P_ACT_MAX)
        if n_delay:
            # read half a step before the sample N steps back: MuJoCo's zero-order hold then returns that
            # sample whatever the rounding of the accumulated time (the history stores d->time)
            act.delay = (n_delay - 0.5) * h
            act.nsample = n_delay + 1
            act.interp = 0
    return spec


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile an (edited) :func:`arm_spec`; pass the result to :func:`configure_model`."""
    with callbacks.for_compile():
        return spec.compile()


def configure_model(m: mujoco.MjModel, params: ArmParams | None = None, payload: float = 0.0,
                    timestep: float | None = None) -> mujoco.MjModel:
    """Write the hydraulic parameters, the payload mass and the step into a compiled arm (in place).

    The checks that need the plant step (the stability of the leakage and relief flows under the
    explicit step) are made here, as ValueErrors naming the field.
    """
    params = default_params() if params is None else params
    payload = check_payload(payload)
    if timestep is not None and not (np.isfinite(timestep) and 0 < timestep <= MAX_TIMESTEP):
        raise ValueError(f"timestep must be in (0, {MAX_TIMESTEP:g}] s; got {timestep}")
    if m.nuser_actuator < N_CYLINDER_PARAMS:
        raise ValueError("the model has no room for the cylinder parameters: compile it from arm_spec()")
    if timestep is not None:
        m.opt.timestep = timestep
    ids = ModelIds(m)
    m.actuator_user[ids.actuators] = pack_params(params, retracted_lengths(m, params.stroke_margin),
                                                 params.coulomb_friction, m.opt.timestep)
    if params.viscous_friction is not None:
        m.tendon_damping[ids.tendons] = params.viscous_friction
    check_step_stability(m, params, ids)
    set_payload(m, payload)
    return m


def build_model(params: ArmParams | None = None, payload: float = 0.0,
                xml_path: str | Path = SCENE_XML, timestep: float | None = None) -> mujoco.MjModel:
    """Compile the arm and write the hydraulic parameters and the payload mass into it (:func:`arm_spec`,
    :func:`compile_spec`, :func:`configure_model`)."""
    check_payload(payload)
    if timestep is not None and not (np.isfinite(timestep) and 0 < timestep <= MAX_TIMESTEP):
        raise ValueError(f"timestep must be in (0, {MAX_TIMESTEP:g}] s; got {timestep}")
    return configure_model(compile_spec(arm_spec(params, xml_path, timestep)), params, payload, timestep)


def _delay_steps(delay: float, h: float) -> int:
    """valve_delay as a whole number of plant steps, or a ValueError naming the field, value and step."""
    n = int(round(delay / h))
    if abs(delay - n * h) > DELAY_TOLERANCE * h:
        raise ValueError(f"ArmParams.valve_delay must be a non-negative whole multiple of the plant step {h} s; "
                         f"got {delay} s ({delay / h:.6g} steps)")
    return n


def min_chamber_volumes(m: mujoco.MjModel, params: ArmParams, ids: ModelIds | None = None) -> np.ndarray:
    """(3, 2) smallest bore- and rod-side volumes [m^3] over the stroke between the end stops."""
    ids = ModelIds(m) if ids is None else ids
    L0 = m.actuator_user[ids.actuators, CylinderParam.L0]
    lo, hi = m.tendon_range[ids.tendons].T
    return np.c_[params.Vh1 + params.A1 * (lo - L0), params.Vh2 - params.A2 * (hi - L0)]


def largest_stable_step(m: mujoco.MjModel, params: ArmParams, ids: ModelIds | None = None) -> np.ndarray:
    """(3,) largest plant step [s] for which the explicit step of the leakage and relief flows is stable.

    With the rod still, those flows make the chamber pressures a linear system dP/dt = -K P,
    K = beta_e [[(C_i + C_e + g) / V1, -C_i / V1], [-C_i / V2, (C_i + C_e + g) / V2]] (C_i, C_e the
    leakage coefficients, g the relief gain while it is open), whose eigenvalues are real and
    positive; Euler is stable for h lambda_max < 2. lambda_max grows with 1/V1 and 1/V2, so it is
    bounded by its value at the smallest volumes over the stroke; entrained air only lowers the bulk
    modulus. inf where none of those flows is on.
    """
    g = params.relief_gain if (params.relief_pressure > 0 and params.relief_gain < np.inf) else 0.0
    Ci = params.leakage_internal
    diag = Ci + params.leakage_external + g
    V = min_chamber_volumes(m, params, ids)
    a1, a2 = diag / V[:, 0], diag / V[:, 1]
    lam = 0.5 * params.beta_e * (a1 + a2 + np.sqrt((a1 - a2) ** 2 + 4 * Ci * Ci / (V[:, 0] * V[:, 1])))
    with np.errstate(divide="ignore"):
        return np.where(lam > 0, 2.0 / lam, np.inf)


def check_step_stability(m: mujoco.MjModel, params: ArmParams, ids: ModelIds | None = None) -> None:
    """ValueError naming the leakage/relief fields that make this model's plant step unstable."""
    h = m.opt.timestep
    h_max = largest_stable_step(m, params, ids)
    bad = np.flatnonzero(h_max < h)
    if bad.size:
        i = int(bad[np.argmin(h_max[bad])])
        fields = [f"leakage_internal = {params.leakage_internal.tolist()}" if np.any(params.leakage_internal) else "",
                  f"leakage_external = {params.leakage_external.tolist()}" if np.any(params.leakage_external) else "",
                  f"relief_gain = {params.relief_gain}" if params.relief_pressure > 0 and params.relief_gain < np.inf
                  else ""]
        raise ValueError(f"ArmParams {', '.join(f for f in fields if f)} [m^3/(s Pa)]: the explicit pressure step "
                         f"is stable only for a plant step <= {h_max[i]:.4g} s (cylinder {CYLINDER_NAMES[i]}); "
                         f"the plant step is {h} s. Use a smaller step or smaller coefficients.")


def check_payload(payload) -> float:
    try:
        payload = float(payload)
    except (TypeError, ValueError):
        raise ValueError(f"payload must be a number of kg in [0, {MAX_PAYLOAD}]; got {payload!r}") from None
    if not (np.isfinite(payload) and 0.0 <= payload <= MAX_PAYLOAD):
        raise ValueError(f"payload must be in [0, {MAX_PAYLOAD}] kg; got {payload}")
    return payload


def payload_geoms(m: mujoco.MjModel) -> np.ndarray:
    """Ids of the geoms that draw the payload (those of its body)."""
    pid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY)
    return np.flatnonzero(m.geom_bodyid == pid)


def set_payload(m: mujoco.MjModel, payload: float) -> None:
    """Set the point-mass payload at the stick tip [kg] in a compiled model."""
    payload = check_payload(payload)
    pid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY)
    m.body_mass[pid] = payload
    m.body_inertia[pid] = 0.0


def packed_params(m: mujoco.MjModel, ids: ModelIds | None = None) -> np.ndarray:
    """(3, N_CYLINDER_PARAMS) packed hydraulic parameter rows (CylinderParam) as stored in a compiled model."""
    ids = ModelIds(m) if ids is None else ids
    if m.nuser_actuator < N_CYLINDER_PARAMS or np.any(m.actuator_user[ids.actuators, CylinderParam.TAG] == 0):
        raise ValueError("this model has no hydroarc cylinder parameters: compile it with build_model()")
    return np.ascontiguousarray(m.actuator_user[ids.actuators, :N_CYLINDER_PARAMS])
