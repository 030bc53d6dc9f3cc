"""``hydroarc check-machine PATH``: compile a machine (its MJCF and the hydraulics file beside it) and check
what a user gets wrong, per actuator.

For each cylinder, with the other joints at the rest pose (a rotary motor has no stroke: its chamber
volumes are its fixed ones, its holding pressures are checked as a cylinder's):

* **stroke against the joint range**: the pin distance at both ends of the joint's range must lie inside
  the cylinder's end stops (the tendon's ``range``): a cylinder that bottoms or tops out before its joint
  limit stops the joint short of its range;
* **chamber volumes**: V1 = Vh1 + A1 x and V2 = Vh2 - A2 x (x = 0 at the retracted length, ``stroke_margin``
  below the shortest pin distance over the joint range) must stay > 0 over the whole stroke, end stops
  included;
* **holding pressures at the rest pose**: with the valve closed the chambers hold the machine at ``home``
  with P1 + P2 = Ps; both must lie inside (Pr, Ps) (else the supply cannot hold it there);

and for the machine, the analytic model (:class:`~hydroarc_mj.arm.dynamics.ArmDynamics`, what the
controllers are built on) against MuJoCo's own: the mass matrix against ``mj_fullM`` and the gravity
torques against ``qfrc_bias`` at rest, at ``home`` and at the corners of the joint ranges, with and without
a payload, to :data:`MODEL_RTOL`.

A problem names the actuator and the field to change; :func:`check_machine` returns every row and
problem, the command prints a table per actuator and exits 2 when there is a problem.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import mujoco
import numpy as np

from hydroarc_mj.arm import callbacks
from hydroarc_mj.arm.assets import HOME_KEY
from hydroarc_mj.arm.dynamics import ArmDynamics
from hydroarc_mj.arm.hydraulics import chamber_volumes
from hydroarc_mj.arm.hydraulics_file import hydraulics_file
from hydroarc_mj.arm.loops import find_loops, home_qpos, mujoco_projection
from hydroarc_mj.arm.machine import load_machine
from hydroarc_mj.arm.model import ModelIds, build_model, retracted_lengths, set_payload, tendon_lengths
from hydroarc_mj.arm.params import ArmParams
from hydroarc_mj.arm.plant import holding_pressures

MODEL_RTOL = 1e-9          # analytic model against MuJoCo, relative to the largest entry
CHECK_PAYLOAD = 30.0       # [kg] the payload of the model check's loaded poses


class MachineError(ValueError):
    """A machine that cannot be built at all (its files missing, unreadable or not compiling)."""


@dataclasses.dataclass
class ActuatorRow:
    actuator: str
    kind: str                   # "cylinder" or "motor"
    joint: str
    joint_range: tuple          # [rad]
    length_at_limits: tuple     # pin distance at the lower and upper joint limit [m]
    end_stops: tuple            # the tendon's range [m] (None, None if it has none)
    stroke: tuple               # x over the joint range [m]
    volumes_min: tuple          # smallest V1, V2 over the stroke, end stops included [m^3]
    holding: tuple              # P1, P2 holding the machine at home [Pa]


@dataclasses.dataclass
class MachineReport:
    mjcf: Path
    hydraulics: Path
    rows: list
    model_error: float          # largest relative difference of M and G, analytic vs MuJoCo
    problems: list              # "actuator: field: what is wrong"

    @property
    def ok(self) -> bool:
        return not self.problems


def _model_error(m, ids, dyn: ArmDynamics, home: np.ndarray) -> float:
    """Largest relative difference between the analytic M, G and MuJoCo's at home and the range corners (a
    closed chain's MuJoCo M and G projected onto the machine's joints by S from MuJoCo's own Jacobians of its
    connects, at the analytic model's loop solution; a loop left open there counts as its gap over 1 m)."""
    lo, hi = m.jnt_range[ids.joints].T
    poses = [home] + [np.array(c) for c in itertools.product(*zip(lo, hi))]
    worst = 0.0
    d = mujoco.MjData(m)
    M = np.zeros((m.nv, m.nv))
    tree = dyn.tree_joints
    loops = find_loops(m, ids.joints, home_qpos(m))
    dof = m.jnt_dofadr[tree]
    with callbacks.suspended():   # the rigid body alone: no actuator force
        for payload in (0.0, CHECK_PAYLOAD):
            set_payload(m, payload)
            for q in poses:
                mujoco.mj_resetData(m, d)
                d.qpos[m.jnt_qposadr[tree]] = dyn.tree_state(q)[0]
                mujoco.mj_forward(m, d)
                mujoco.mj_fullM(m, d, M)
                S = mujoco_projection(m, d, loops, tree)
                Mj = S.T @ M[np.ix_(dof, dof)] @ S
                G = S.T @ d.qfrc_bias[dof]
                for _, _, (b0, x0), (b1, x1) in loops:
                    gap = (d.xpos[b0] + d.xmat[b0].reshape(3, 3) @ x0) - (d.xpos[b1] + d.xmat[b1].reshape(3, 3) @ x1)
                    worst = max(worst, float(np.linalg.norm(gap)))
                worst = max(worst, np.max(np.abs(dyn.mass_matrix(q, payload) - Mj)) / np.max(np.abs(Mj)),
                            np.max(np.abs(dyn.gravity(q, payload) - G)) / max(np.max(np.abs(G)), 1.0))
    set_payload(m, 0.0)
    return float(worst)


def check_machine(mjcf) -> MachineReport:
    """Build the machine of MJCF file ``mjcf`` (with its hydraulics file beside it) and check it (module
    docstring). A MachineError when it cannot be built; every other finding is a problem of the report."""
    mjcf = Path(mjcf)
    if not mjcf.is_file():
        raise MachineError(f"{mjcf}: no such MJCF file")
    toml = hydraulics_file(mjcf)
    params = ArmParams.from_file(toml)   # a HydraulicsFileError (a ValueError) names the actuator and field
    try:
        load_machine(mjcf)
        m = build_model(params, xml_path=mjcf)
    except ValueError as exc:
        raise MachineError(f"{mjcf.name}: {exc}" if mjcf.name not in str(exc) else str(exc)) from None
    ids = ModelIds(m)
    names = ids.actuator_names
    lo, hi = m.jnt_range[ids.joints].T
    L0 = retracted_lengths(m, params.stroke_margin)
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, HOME_KEY)
    if key < 0:
        raise MachineError(f"{mjcf.name}: no keyframe <key name=\"{HOME_KEY}\">: the rest pose")
    home = m.key_qpos[key][ids.qpos].copy()
    dyn = ArmDynamics(m, params)
    force = dyn.gravity(home, 0.0) / dyn.dxdq(home)
    P1h, P2h = holding_pressures(force, params)
    rows, problems = [], []
    for c, (act, joint, kind) in enumerate(zip(names, ids.joint_names, ids.kinds)):
        table = "motors" if kind == "motor" else "cylinders"
        sizes = f"{table}.{act}.{'displacement' if kind == 'motor' else 'A1 / A2'}"
        q_lo, q_hi = home.copy(), home.copy()
        q_lo[c], q_hi[c] = lo[c], hi[c]
        L_lo, L_hi = tendon_lengths(m, ids, q_lo)[c], tendon_lengths(m, ids, q_hi)[c]
        t = ids.tendons[c]
        stops = tuple(m.tendon_range[t]) if t >= 0 and m.tendon_limited[t] else (None, None)
        x_range = (min(L_lo, L_hi) - L0[c], max(L_lo, L_hi) - L0[c])
        x_top = max(x_range[1], stops[1] - L0[c]) if stops[1] is not None else x_range[1]
        sweep = 0.0 if kind == "motor" else 1.0   # a motor's volumes are fixed
        V1, _ = chamber_volumes(0.0, params.A1[c], params.A2[c], params.Vh1[c], params.Vh2[c])
        _, V2 = chamber_volumes(sweep * x_top, params.A1[c], params.A2[c], params.Vh1[c], params.Vh2[c])
        rows.append(ActuatorRow(act, kind, joint, (lo[c], hi[c]), (L_lo, L_hi), stops, x_range, (V1, V2),
                                (P1h[c], P2h[c])))
        if stops[0] is not None:
            for q_name, L in (("lower", L_lo), ("upper", L_hi)):
                if L < stops[0]:
                    problems.append(f"{act}: end stops: the cylinder bottoms out before the joint's {q_name} limit "
                                    f"(pin distance {L:.4f} m there, end stop {stops[0]:.4f} m): lower the tendon "
                                    f"range or narrow the joint {joint}'s range")
                if L > stops[1]:
                    problems.append(f"{act}: end stops: the cylinder tops out before the joint's {q_name} limit "
                                    f"(pin distance {L:.4f} m there, end stop {stops[1]:.4f} m): raise the tendon "
                                    f"range or narrow the joint {joint}'s range")
        if not V1 > 0:
            problems.append(f"{act}: {table}.{act}.Vh1: the bore-side volume at x = 0 is {V1:.3g} m^3: must be > 0")
        if not V2 > 0:
            problems.append(f"{act}: {table}.{act}.Vh2: the rod-side volume Vh2 - A2 x is {V2:.3g} m^3 at the "
                            f"longest stroke x = {x_top:.4f} m: must stay > 0 (Vh2 > {params.A2[c] * x_top:.4g} m^3)")
        for name, P in (("P1", P1h[c]), ("P2", P2h[c])):
            if not params.Pr < P < params.Ps:
                problems.append(f"{act}: holding pressure {name} = {P / 1e6:.3f} MPa at home lies outside (Pr, Ps) = "
                                f"({params.Pr / 1e6:g}, {params.Ps / 1e6:g}) MPa: the supply cannot hold the machine "
                                f"there (supply.Ps, or {sizes})")
    err = _model_error(m, ids, dyn, home)
    if not err <= MODEL_RTOL:
        problems.append(f"machine: the analytic model differs from MuJoCo's by {err:.2e} (relative; at most "
                        f"{MODEL_RTOL:g}): the MJCF holds something the controllers' model does not (armature, a "
                        f"joint the chain does not reach)")
    return MachineReport(mjcf, toml, rows, err, problems)


def report_text(report: MachineReport) -> str:
    """The report as the command prints it: a table per actuator, the model check, the problems."""
    lines = [f"machine {report.mjcf} with {report.hydraulics.name}", ""]
    for r in report.rows:
        if r.kind == "motor":
            lines += [f"{r.actuator} (motor, joint {r.joint})",
                      f"  joint range [rad]            {r.joint_range[0]:.4f} .. {r.joint_range[1]:.4f}",
                      f"  shaft angle at limits [rad]  {r.length_at_limits[0]:.4f}, {r.length_at_limits[1]:.4f}",
                      f"  fixed V1, V2 [m^3]           {r.volumes_min[0]:.4g}, {r.volumes_min[1]:.4g}",
                      f"  holding P1, P2 at home [MPa] {r.holding[0] / 1e6:.3f}, {r.holding[1] / 1e6:.3f}", ""]
            continue
        stops = "none" if r.end_stops[0] is None else f"{r.end_stops[0]:.4f} .. {r.end_stops[1]:.4f}"
        lines += [f"{r.actuator} (cylinder, joint {r.joint})",
                  f"  joint range [rad]            {r.joint_range[0]:.4f} .. {r.joint_range[1]:.4f}",
                  f"  pin distance at limits [m]   {r.length_at_limits[0]:.4f}, {r.length_at_limits[1]:.4f}",
                  f"  end stops [m]                {stops}",
                  f"  stroke x over the range [m]  {r.stroke[0]:.4f} .. {r.stroke[1]:.4f}",
                  f"  smallest V1, V2 [m^3]        {r.volumes_min[0]:.4g}, {r.volumes_min[1]:.4g}",
                  f"  holding P1, P2 at home [MPa] {r.holding[0] / 1e6:.3f}, {r.holding[1] / 1e6:.3f}", ""]
    lines.append(f"analytic model vs MuJoCo (M, G at home and the range corners, 0 and {CHECK_PAYLOAD:g} kg): "
                 f"largest relative difference {report.model_error:.2e} (at most {MODEL_RTOL:g})")
    lines += ["", "ok: no problem found" if report.ok else f"{len(report.problems)} problem(s):"]
    lines += [f"  {p}" for p in report.problems]
    return "\n".join(lines)
