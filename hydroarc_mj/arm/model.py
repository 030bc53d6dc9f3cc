"""Compile the MJCF arm with the hydraulic parameters written into it."""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco
import numpy as np

from hydroarc_mj.arm import callbacks
from hydroarc_mj.arm.assets import ARM_XML, DEFAULT_TIMESTEP, HOME_POSE, MAX_TIMESTEP, MJCF_DIR, SCENE_XML
from hydroarc_mj.arm.hydraulics import N_BASE_ACT, N_CYLINDER_PARAMS, CylinderParam, pack_params, spool_order
from hydroarc_mj.arm.loops import close_loops, find_loops, home_branches, home_qpos
from hydroarc_mj.arm.params import JOINT_NAMES, ArmParams, default_params

#: the plant integrators a scenario can name: MuJoCo's Euler (the pressures a semi-implicit Euler step with
#: the force from the next-step pressures) and its RK4 (the pressures integrated with the rest, fourth order)
INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4}
DEFAULT_INTEGRATOR = "euler"   # a scenario's plant.integrator where it names none

__all__ = ["ARM_XML", "DEFAULT_INTEGRATOR", "DEFAULT_TIMESTEP", "HOME_POSE", "INTEGRATORS", "MJCF_DIR", "SCENE_XML",
           "ModelIds", "arm_spec", "build_model", "check_payload", "check_spool_step", "check_step_stability",
           "compile_spec", "configure_model", "integrator_lead", "largest_stable_step", "min_chamber_volumes",
           "packed_params", "payload_geoms", "real_stability_limit", "retracted_lengths", "set_payload"]

CYLINDER_NAMES = tuple(f"{j}_cyl" for j in JOINT_NAMES)   # the paper arm's
PAYLOAD_BODY = "payload"
MAX_PAYLOAD = 100000.0  # [kg]; far above any shipped machine (the excavator holds 2.7 t): guards against typos
# Upper end of the chamber-pressure activation range: the range exists for its lower end (the
# cavitation floor); no chamber comes near this.
P_ACT_MAX = 1e9  # [Pa]
# A delay is a whole number N of plant steps when |delay - N h| is below this fraction of h.
DELAY_TOLERANCE = 1e-6


def hydraulic_actuators(m: mujoco.MjModel) -> np.ndarray:
    """Ids of the model's hydraulic actuators, in the model's order: every actuator with user dynamics and
    a user bias (MJCF classes "cylinder" and "motor") on a tendon (a cylinder) or a hinge joint (a motor)."""
    trn = (int(mujoco.mjtTrn.mjTRN_TENDON), int(mujoco.mjtTrn.mjTRN_JOINT))
    return np.array([i for i in range(m.nu) if m.actuator_dyntype[i] == int(mujoco.mjtDyn.mjDYN_USER)
                     and m.actuator_biastype[i] == int(mujoco.mjtBias.mjBIAS_USER)
                     and int(m.actuator_trntype[i]) in trn], dtype=np.int64)


def _path_joints(m: mujoco.MjModel, a: int, b: int) -> list[int]:
    """The joints between bodies a and b in the kinematic tree (those that change their relative pose)."""
    def chain(body):
        out = [body]
        while body != 0:
            body = int(m.body_parentid[body])
            out.append(body)
        return out

    ca, cb = chain(a), chain(b)
    common = set(ca) & set(cb)
    bodies = [x for x in ca + cb if x not in common]
    return [j for j in range(m.njnt) if m.jnt_bodyid[j] in bodies]


#: prefix of the MJCF text element ``<custom><text name="joint:<actuator>" data="<joint>"/></custom>`` that names
#: the joint a cylinder moves where its pins are not on the two bodies of one joint (a cylinder driving a joint
#: through a closed chain: the bucket's four-bar linkage)
JOINT_TEXT_PREFIX = "joint:"


def named_joint(m: mujoco.MjModel, actuator: str) -> int | None:
    """The joint the MJCF's text ``joint:<actuator>`` names (None where it has none; ValueError naming the text
    if the joint does not exist)."""
    tid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXT, JOINT_TEXT_PREFIX + actuator)
    if tid < 0:
        return None
    adr, size = m.text_adr[tid], m.text_size[tid]
    joint = bytes(m.text_data[adr:adr + size]).split(b"\0")[0].decode()
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)
    if j < 0:
        raise ValueError(f"cylinder {actuator!r}: <text name=\"{JOINT_TEXT_PREFIX}{actuator}\"> names joint "
                         f"{joint!r}, which the MJCF does not have")
    return j


def cylinder_joint(m: mujoco.MjModel, tendon: int, name: str = "") -> int:
    """The joint a cylinder drives: the one the MJCF's text ``joint:<name>`` names (:func:`named_joint`), else
    the one joint between the bodies of its two pins (ValueError if none or several)."""
    adr, num = m.tendon_adr[tendon], m.tendon_num[tendon]
    if num != 2 or any(m.wrap_type[adr + w] != int(mujoco.mjtWrap.mjWRAP_SITE) for w in range(2)):
        raise ValueError(f"cylinder {name!r}: its tendon must be a spatial tendon between two sites (its pins)")
    named = named_joint(m, name)
    if named is not None:
        return named
    bodies = [int(m.site_bodyid[m.wrap_objid[adr + w]]) for w in range(2)]
    joints = _path_joints(m, *bodies)
    if len(joints) != 1:
        found = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints]
        raise ValueError(f"cylinder {name!r}: its pins must be on two bodies with exactly one joint between them "
                         f"(the joint it drives), or the MJCF must name that joint (<text name="
                         f"\"{JOINT_TEXT_PREFIX}{name}\" data=\"<joint>\"/>); found {found or 'none'}")
    return joints[0]


class ModelIds:
    """Ids of a machine's parts, found once in its compiled model (dm_control habit: no bare indices
    elsewhere).

    The machine's joints are those its hydraulic actuators drive (:func:`hydraulic_actuators`), in the
    actuators' order: a motor's transmission joint, a cylinder's :func:`cylinder_joint`. Each must be a
    hinge. Sensors ``q_<joint>``, ``qd_<joint>``, ``L_<joint>``, ``Ld_<joint>`` and ``tip_pos`` are read by
    name (:func:`arm_spec` adds those a machine's MJCF lacks).
    """

    def __init__(self, m: mujoco.MjModel, sensors: bool = True):
        """``sensors=False``: the parts alone, for a model compiled before :func:`add_sensors`."""
        n = lambda t, s: mujoco.mj_name2id(m, t, s)
        J, A, B, S, SE = (mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_BODY,
                          mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_SENSOR)
        self.model = m
        self.actuators = hydraulic_actuators(m)
        if self.actuators.size == 0:
            raise ValueError("the MJCF has no hydraulic actuator (a `general` of class \"cylinder\" on a spatial "
                             "tendon, or of class \"motor\" on a hinge joint: docs/machines.md)")
        self.actuator_names = tuple(mujoco.mj_id2name(m, A, int(a)) or f"actuator {a}" for a in self.actuators)
        self.motor = np.array([m.actuator_trntype[a] == int(mujoco.mjtTrn.mjTRN_JOINT) for a in self.actuators],
                              dtype=bool)
        self.kinds = tuple("motor" if mo else "cylinder" for mo in self.motor)
        self.tendons = np.array([-1 if mo else m.actuator_trnid[a, 0] for a, mo in zip(self.actuators, self.motor)],
                                dtype=np.int64)
        self.gear = np.array([m.actuator_gear[a, 0] for a in self.actuators])
        self.joints = np.array([m.actuator_trnid[a, 0] if mo else cylinder_joint(m, t, name)
                                for a, mo, t, name in zip(self.actuators, self.motor, self.tendons,
                                                          self.actuator_names)], dtype=np.int64)
        self.joint_names = tuple(mujoco.mj_id2name(m, J, int(j)) for j in self.joints)
        for j, name, act in zip(self.joints, self.joint_names, self.actuator_names):
            if m.jnt_type[j] != int(mujoco.mjtJoint.mjJNT_HINGE):
                raise ValueError(f"actuator {act!r} drives joint {name!r}, which is not a hinge (hydroarc's machines "
                                 f"are chains of hinge joints)")
        if len(set(self.joints.tolist())) != len(self.joints):
            pairs = dict(zip(self.actuator_names, self.joint_names))
            raise ValueError(f"two hydraulic actuators drive the same joint: {pairs}")
        self.qpos = m.jnt_qposadr[self.joints]
        self.dof = m.jnt_dofadr[self.joints]
        self.actadr = m.actuator_actadr[self.actuators]
        self.payload = n(B, PAYLOAD_BODY)
        if self.payload < 0:
            raise ValueError(f"the MJCF has no body {PAYLOAD_BODY!r} (the payload: a point mass the plant sets)")
        self.tip = n(S, "tip")
        if not sensors:
            return

        def sens(name):
            sid = n(SE, name)
            if sid < 0:
                raise ValueError(f"the MJCF has no sensor {name!r} (build the model with build_model(), which adds "
                                 f"the sensors hydroarc reads)")
            adr, dim = m.sensor_adr[sid], m.sensor_dim[sid]
            return slice(adr, adr + dim)

        self.sensor_q = np.r_[[sens(f"q_{j}").start for j in self.joint_names]]
        self.sensor_qd = np.r_[[sens(f"qd_{j}").start for j in self.joint_names]]
        self.sensor_L = np.r_[[sens(f"L_{j}").start for j in self.joint_names]]
        self.sensor_Ld = np.r_[[sens(f"Ld_{j}").start for j in self.joint_names]]
        self.sensor_tip = sens("tip_pos")

    @property
    def n(self) -> int:
        return len(self.joints)

    @functools.cached_property
    def loops(self) -> list:
        """The machine's closed loops (hydroarc_mj.arm.loops.find_loops; empty for a serial chain)."""
        return find_loops(self.model, self.joints, home_qpos(self.model)) if self.model.neq else []

    @functools.cached_property
    def loop_branches(self) -> list[float]:
        """Each loop's branch in the home pose (hydroarc_mj.arm.loops.home_branches)."""
        return home_branches(self.model, self.loops, home_qpos(self.model))


def set_pose(m: mujoco.MjModel, d: mujoco.MjData, ids: ModelIds, q) -> None:
    """Put the machine's joint angles q in d.qpos (a closed chain's dyads where they close its loops) and do
    the kinematics."""
    d.qpos[ids.qpos] = q
    if ids.loops:
        close_loops(m, d, ids.loops, home_qpos(m), ids.loop_branches)
    else:
        mujoco.mj_kinematics(m, d)


def add_sensors(spec: mujoco.MjSpec) -> ModelIds:
    """Add the sensors hydroarc reads that the spec lacks: ``q_<joint>``, ``qd_<joint>`` (joint position and
    velocity), ``L_<joint>``, ``Ld_<joint>`` (a cylinder's tendon length and velocity, a motor's shaft angle
    and speed) and ``tip_pos`` (site ``tip``, else the payload body). Returns the machine's parts as the
    spec compiled before (:class:`ModelIds` without sensors; its ids index the spec's actuators too)."""
    have = {sen.name for sen in spec.sensors}
    T, O = mujoco.mjtSensor, mujoco.mjtObj
    with callbacks.for_compile():
        m = spec.compile()
    ids = ModelIds(m, sensors=False)
    for joint, act, tendon in zip(ids.joint_names, ids.actuator_names, ids.tendons):
        wanted = [(f"q_{joint}", T.mjSENS_JOINTPOS, O.mjOBJ_JOINT, joint),
                  (f"qd_{joint}", T.mjSENS_JOINTVEL, O.mjOBJ_JOINT, joint)]
        if tendon < 0:
            wanted += [(f"L_{joint}", T.mjSENS_ACTUATORPOS, O.mjOBJ_ACTUATOR, act),
                       (f"Ld_{joint}", T.mjSENS_ACTUATORVEL, O.mjOBJ_ACTUATOR, act)]
        else:
            name = mujoco.mj_id2name(m, O.mjOBJ_TENDON, int(tendon))
            wanted += [(f"L_{joint}", T.mjSENS_TENDONPOS, O.mjOBJ_TENDON, name),
                       (f"Ld_{joint}", T.mjSENS_TENDONVEL, O.mjOBJ_TENDON, name)]
        for name, kind, objtype, objname in wanted:
            if name not in have:
                spec.add_sensor(name=name, type=kind, objtype=objtype, objname=objname)
    if "tip_pos" not in have:
        tip = spec.site("tip")
        if tip is not None:
            spec.add_sensor(name="tip_pos", type=T.mjSENS_FRAMEPOS, objtype=O.mjOBJ_SITE, objname="tip")
        else:
            spec.add_sensor(name="tip_pos", type=T.mjSENS_FRAMEPOS, objtype=O.mjOBJ_BODY, objname=PAYLOAD_BODY)
    return ids


def tendon_lengths(m: mujoco.MjModel, ids: ModelIds, q) -> np.ndarray:
    """The actuators' lengths at joint angles q (kinematics only): a cylinder's pin distance [m], a motor's
    shaft angle gear * q [rad]."""
    d = mujoco.MjData(m)
    set_pose(m, d, ids, q)
    mujoco.mj_comPos(m, d)
    mujoco.mj_tendon(m, d)
    out = np.where(ids.motor, 0.0, d.ten_length[np.maximum(ids.tendons, 0)])
    out[ids.motor] = ids.gear[ids.motor] * np.asarray(q, float)[ids.motor]
    return out


def retracted_lengths(m: mujoco.MjModel, stroke_margin: float, ids: ModelIds | None = None) -> np.ndarray:
    """Each actuator's length at x = 0: a cylinder's shortest pin distance over its joint's range minus
    the margin; 0 for a motor (x is its shaft angle).

    Each cylinder length depends on its own joint only and is monotonic over the range, so the
    shortest length is at one end of the range.
    """
    ids = ModelIds(m) if ids is None else ids
    lo = m.jnt_range[ids.joints, 0]
    hi = m.jnt_range[ids.joints, 1]
    out = np.minimum(tendon_lengths(m, ids, lo), tendon_lengths(m, ids, hi)) - stroke_margin
    out[ids.motor] = 0.0
    return out


def stroke_ends(m: mujoco.MjModel, ids: ModelIds) -> np.ndarray:
    """(n, 2) the actuators' length limits: a cylinder's end stops (tendon range), a motor's shaft angles
    at its joint's range."""
    out = np.zeros((ids.n, 2))
    cyl = ~ids.motor
    out[cyl] = m.tendon_range[ids.tendons[cyl]]
    rng = m.jnt_range[ids.joints[ids.motor]]
    g = ids.gear[ids.motor][:, None]
    out[ids.motor] = np.sort(g * rng, axis=1)
    return out


def arm_spec(params: ArmParams | None = None, xml_path: str | Path = SCENE_XML,
             timestep: float | None = None) -> mujoco.MjSpec:
    """A machine's MJCF as an MjSpec, its hydraulic actuators shaped for hydroarc's parameters.

    The sensors hydroarc reads are added where the MJCF lacks them (:func:`add_sensors`). Each hydraulic
    actuator (a cylinder or a motor) gets room for its packed parameter row
    (:class:`~hydroarc_mj.arm.hydraulics.CylinderParam`) as user data, the control range +-u_max, its
    number of activations (P1, P2, the cavitation volume and the spool states:
    :class:`~hydroarc_mj.arm.hydraulics.CylinderAct`) and the activation range from the vapour pressure up
    (to the relief setting for an ideal relief valve); with a valve delay, MuJoCo's actuator delay line
    for the plant step ``timestep`` (default: the MJCF's). The XML itself holds none of these.
    """
    params = default_params() if params is None else params
    spec = mujoco.MjSpec.from_file(str(xml_path))
    ids = add_sensors(spec)
    spec.nuser_actuator = N_CYLINDER_PARAMS
    h = spec.option.timestep if timestep is None else float(timestep)
    n_delay = _delay_steps(params.valve_delay, h)
    ideal_relief = params.relief_pressure > 0 and params.relief_gain == np.inf
    if ids.n != params.n:
        raise ValueError(f"{Path(xml_path).name}: {ids.n} hydraulic actuators {list(ids.actuator_names)}, but the "
                         f"parameters are for {params.n} (kinds {list(params.kinds)})")
    for a, name, is_kind, kind in zip(ids.actuators, ids.actuator_names, ids.kinds, params.kinds):
        if is_kind != kind:
            raise ValueError(f"actuator {name!r} is a {is_kind} in the MJCF but a {kind} in the parameters")
        act = spec.actuators[int(a)]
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


def integrator_lead(m: mujoco.MjModel) -> float:
    """The packed ``force_lead`` for the model's integrator: 0 for RK4 (it integrates the activations with the
    rest), 1 for Euler and the implicit ones (they step the activations by explicit Euler)."""
    return 0.0 if m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 else 1.0


def configure_model(m: mujoco.MjModel, params: ArmParams | None = None, payload: float = 0.0,
                    timestep: float | None = None, integrator: str | None = None) -> mujoco.MjModel:
    """Write the hydraulic parameters, the payload mass, the step and the integrator (:data:`INTEGRATORS`;
    default: the MJCF's) into a compiled arm (in place).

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
    if integrator is not None:
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}; got {integrator!r}")
        m.opt.integrator = INTEGRATORS[integrator]
    ids = ModelIds(m)
    m.actuator_user[ids.actuators] = pack_params(params, retracted_lengths(m, params.stroke_margin, ids),
                                                 params.coulomb_friction, m.opt.timestep, integrator_lead(m))
    if params.viscous_friction is not None:
        cyl = ~ids.motor
        m.tendon_damping[ids.tendons[cyl]] = params.viscous_friction[cyl]
        # a motor's viscous friction [N m s/rad] at its shaft is gear^2 times that at its joint
        m.dof_damping[ids.dof[ids.motor]] = params.viscous_friction[ids.motor] * ids.gear[ids.motor] ** 2
    check_step_stability(m, params, ids)
    check_spool_step(m, params)
    set_payload(m, payload)
    return m


def build_model(params: ArmParams | None = None, payload: float = 0.0,
                xml_path: str | Path = SCENE_XML, timestep: float | None = None,
                integrator: str | None = None) -> mujoco.MjModel:
    """Compile the arm and write the hydraulic parameters and the payload mass into it (:func:`arm_spec`,
    :func:`compile_spec`, :func:`configure_model`)."""
    check_payload(payload)
    if timestep is not None and not (np.isfinite(timestep) and 0 < timestep <= MAX_TIMESTEP):
        raise ValueError(f"timestep must be in (0, {MAX_TIMESTEP:g}] s; got {timestep}")
    return configure_model(compile_spec(arm_spec(params, xml_path, timestep)), params, payload, timestep, integrator)


def _delay_steps(delay: float, h: float) -> int:
    """valve_delay as a whole number of plant steps, or a ValueError naming the field, value and step."""
    n = int(round(delay / h))
    if abs(delay - n * h) > DELAY_TOLERANCE * h:
        raise ValueError(f"ArmParams.valve_delay must be a non-negative whole multiple of the plant step {h} s; "
                         f"got {delay} s ({delay / h:.6g} steps)")
    return n


def min_chamber_volumes(m: mujoco.MjModel, params: ArmParams, ids: ModelIds | None = None) -> np.ndarray:
    """(n, 2) smallest bore- and rod-side volumes [m^3] over the stroke between the end stops (a motor's:
    its fixed volumes)."""
    ids = ModelIds(m) if ids is None else ids
    L0 = m.actuator_user[ids.actuators, CylinderParam.L0]
    lo, hi = stroke_ends(m, ids).T
    sw = params.swept
    return np.c_[params.Vh1 + sw * params.A1 * (lo - L0), params.Vh2 - sw * params.A2 * (hi - L0)]


def largest_stable_step(m: mujoco.MjModel, params: ArmParams, ids: ModelIds | None = None) -> np.ndarray:
    """(n,) largest plant step [s] for which the explicit step of the leakage and relief flows is stable.

    With the rod still, those flows make the chamber pressures a linear system dP/dt = -K P,
    K = beta_e [[(C_i + C_e + g) / V1, -C_i / V1], [-C_i / V2, (C_i + C_e + g) / V2]] (C_i, C_e the
    leakage coefficients, g the relief gain while it is open), whose eigenvalues are real and
    positive; Euler is stable for h lambda_max < 2. lambda_max grows with 1/V1 and 1/V2, so it is
    bounded by its value at the smallest volumes over the stroke; entrained air only lowers the bulk
    modulus. inf where none of those flows is on.
    """
    ids = ModelIds(m) if ids is None else ids
    g = params.relief_gain if (params.relief_pressure > 0 and params.relief_gain < np.inf) else 0.0
    Ci = params.leakage_internal
    diag = Ci + params.leakage_external + g
    V = min_chamber_volumes(m, params, ids)
    a1, a2 = diag / V[:, 0], diag / V[:, 1]
    lam = 0.5 * params.beta_e * (a1 + a2 + np.sqrt((a1 - a2) ** 2 + 4 * Ci * Ci / (V[:, 0] * V[:, 1])))
    with np.errstate(divide="ignore"):
        return np.where(lam > 0, real_stability_limit(m) / lam, np.inf)


#: h lambda on the negative real axis up to which a step is stable: Euler 2, classical RK4 2.785
REAL_STABILITY = {int(mujoco.mjtIntegrator.mjINT_RK4): 2.785}
#: |h lambda| up to which RK4 is stable for an eigenvalue anywhere in the left half-plane, with a margin: its region's
#: boundary is 2.62 at its nearest (120 degrees from the positive real axis), 2.785 on the negative real axis
RK4_DISK = 2.5


def real_stability_limit(m: mujoco.MjModel) -> float:
    """h lambda up to which the model's integrator is stable for a real, negative eigenvalue lambda."""
    return REAL_STABILITY.get(int(m.opt.integrator), 2.0)


def check_spool_step(m: mujoco.MjModel, params: ArmParams) -> None:
    """ValueError naming valve_bandwidth_hz where RK4 integrates a spool too fast for its step (Euler takes the
    spool's exact transition and is stable for any bandwidth), or naming valve_delay under RK4."""
    if integrator_lead(m) != 0.0:
        return
    if params.valve_delay > 0:
        # RK4 evaluates its stages at t + h/2 and t + h, where MuJoCo's delay line hands back a later sample
        # than the step's own (measured: a 1 ms delay on 0.5 ms steps, 0.23 % of the motion off the ODE)
        raise ValueError(f"ArmParams.valve_delay = {params.valve_delay:g} s: a valve delay needs integrator \"euler\" "
                         "(RK4 reads MuJoCo's delay line at its stage times, not at the step's start)")
    order = spool_order(params)
    if not order:
        return
    omega = 2.0 * np.pi * params.valve_bandwidth_hz
    # first order: eigenvalue -omega; second order: |lambda| = omega (complex for damping < 1, else the faster
    # real root omega (zeta + sqrt(zeta^2 - 1)))
    lam = omega if order == 1 or params.valve_damping <= 1 else \
        omega * (params.valve_damping + np.sqrt(params.valve_damping ** 2 - 1))
    if lam * m.opt.timestep > RK4_DISK:
        h_max = RK4_DISK / lam
        raise ValueError(f"ArmParams.valve_bandwidth_hz = {params.valve_bandwidth_hz:g} Hz: RK4 integrates the spool "
                         f"stably only for a plant step <= {h_max:.4g} s; the plant step is {m.opt.timestep:g} s. Use "
                         f"a smaller step or integrator \"euler\" (the spool's exact step transition)")


def check_step_stability(m: mujoco.MjModel, params: ArmParams, ids: ModelIds | None = None) -> None:
    """ValueError naming the leakage/relief fields that make this model's plant step unstable."""
    h = m.opt.timestep
    ids = ModelIds(m) if ids is None else ids
    h_max = largest_stable_step(m, params, ids)
    bad = np.flatnonzero(h_max < h)
    if bad.size:
        i = int(bad[np.argmin(h_max[bad])])
        fields = [f"leakage_internal = {params.leakage_internal.tolist()}" if np.any(params.leakage_internal) else "",
                  f"leakage_external = {params.leakage_external.tolist()}" if np.any(params.leakage_external) else "",
                  f"relief_gain = {params.relief_gain}" if params.relief_pressure > 0 and params.relief_gain < np.inf
                  else ""]
        raise ValueError(f"ArmParams {', '.join(f for f in fields if f)} [m^3/(s Pa)]: the pressure step "
                         f"is stable only for a plant step <= {h_max[i]:.4g} s (actuator {ids.actuator_names[i]}); "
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
    """(n, N_CYLINDER_PARAMS) packed hydraulic parameter rows (CylinderParam) as stored in a compiled model."""
    ids = ModelIds(m) if ids is None else ids
    if m.nuser_actuator < N_CYLINDER_PARAMS or np.any(m.actuator_user[ids.actuators, CylinderParam.TAG] == 0):
        raise ValueError("this model has no hydroarc cylinder parameters: compile it with build_model()")
    return np.ascontiguousarray(m.actuator_user[ids.actuators, :N_CYLINDER_PARAMS])
