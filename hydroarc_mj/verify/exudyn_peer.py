"""The EXUDYN peer of the benchmark: the same arm with EXUDYN's native hydraulic actuator, closed loop.

Importing this module needs ``exudyn`` (``pip install exudyn``, or the extra ``pip install -e ".[bench]"``);
``hydroarc bench`` skips the EXUDYN comparison, saying so, where it is not installed. Nothing else in
hydroarc uses it.

The arm is built from the compiled MuJoCo model's own numbers (:class:`~hydroarc_mj.arm.dynamics.Chain`:
body frames, masses, centres of mass, inertias, joint axes, pin positions) as an EXUDYN
``ObjectKinematicTree`` in the same three joint coordinates, and each cylinder as an
``ObjectConnectorHydraulicActuatorSimple`` between the same pins, with the parameter file's
numbers: EXUDYN's chamber equations are eqs. (5)-(8) (dP = beta_e / V (-+A xd + Q), V = Vh +- A x, the
valve flow ``valveOpening * nominalFlow * sqrt(dP)`` to supply or tank by the sign of the opening),
so the valve command u maps to the openings u kq1 / Qn (bore side) and -u kq2 / Qn (rod side). The
tendon's viscous friction is the actuator damping. What EXUDYN's simple actuator does not have, and
this peer leaves out: the Coulomb seal friction (50 N, 1 % of the peak boom force), the smoothed
root near zero pressure drop, the cavitation floor, the stroke end stops and the joint limits (the
reference motion stays clear of them); the pressures' semi-implicit coupling is EXUDYN's integrator's.

Closed loop as an EXUDYN user writes it: the controller (the same object and compiled law as in the
MuJoCo loop) is called at 1 kHz from ``PreStepUserFunction``, which reads the state and sets the valve
openings held over the next 8 steps of the plant step (0.125 ms). The solver is EXUDYN's default
implicit generalized-alpha with modified Newton, or an explicit one (``solver="RK44"``).
"""

from __future__ import annotations

import time

import exudyn as exu
import numpy as np
from exudyn.itemInterface import (
    MarkerBodyPosition,
    MarkerKinematicTreeRigid,
    NodeGenericODE1,
    NodeGenericODE2,
    ObjectConnectorHydraulicActuatorSimple,
    ObjectGround,
    ObjectKinematicTree,
)

from hydroarc_mj.arm.dynamics import ArmDynamics
from hydroarc_mj.arm.model import HOME_POSE, build_model
from hydroarc_mj.arm.params import ArmParams, default_params
from hydroarc_mj.arm.plant import HydraulicArm
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import Measurement
from hydroarc_mj.run.motion import ReferenceMotion, reference_eval

DESCRIPTION = ("its HydraulicActuatorSimple on the same arm (kinematic tree from the compiled model), controller "
               "from PreStepUserFunction, generalized-alpha at the same step; no Coulomb seal friction")

_JOINT_TYPES = {(0, 0, 1): exu.JointType.RevoluteZ, (0, 1, 0): exu.JointType.RevoluteY,
                (1, 0, 0): exu.JointType.RevoluteX}


class ExudynArm:
    """The arm in EXUDYN, at rest at ``q`` with the MuJoCo plant's holding pressures."""

    def __init__(self, params: ArmParams | None = None, payload: float = 0.0, timestep: float | None = None,
                 q=HOME_POSE, solver: str = "GeneralizedAlpha"):
        self.params = default_params() if params is None else params
        model = build_model(self.params, payload=payload, timestep=timestep)
        self.timestep = float(model.opt.timestep)
        chain = ArmDynamics(model, self.params).chain
        # the joint coordinates: EXUDYN's revolute joints turn about +x, +y or +z; a MuJoCo axis of -y is the
        # same joint with the opposite sign of its angle
        types, self.sign = [], np.empty(3)
        for j, axis in enumerate(chain.jaxis):
            key = tuple(int(round(abs(a))) for a in axis)
            if key not in _JOINT_TYPES or not np.allclose(np.abs(axis), key) or np.any(chain.jpos[j] != 0):
                raise ValueError("the EXUDYN peer supports joints along a body axis through the body origin")
            types.append(_JOINT_TYPES[key])
            self.sign[j] = float(np.sum(axis))
        for b in range(chain.parent.shape[0]):
            if not np.allclose(chain.rot[b], np.eye(3)):
                raise ValueError("the EXUDYN peer supports body frames aligned with their parents'")
        # the payload is a point mass fixed to the stick: one link with the combined inertia
        links = list(range(len(types)))
        masses, coms, inertias = [], [], []
        for j in links:
            b = chain.jbody[j]
            m, c, inertia = float(chain.mass[b]), chain.com[b].copy(), chain.inertia[b].copy()
            for child in range(chain.parent.shape[0]):
                if child == chain.payload and chain.parent[child] == b and payload > 0:
                    mp, cp = payload, chain.pos[child] + chain.com[child]
                    mt = m + mp
                    ct = (m * c + mp * cp) / mt
                    steiner = lambda mass, d: mass * (d @ d * np.eye(3) - np.outer(d, d))
                    inertia = inertia + steiner(m, c - ct) + steiner(mp, cp - ct)
                    m, c = mt, ct
            masses.append(m)
            coms.append(c)
            inertias.append(inertia)
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        q0 = np.asarray(q, float)
        self.node = mbs.AddNode(NodeGenericODE2(referenceCoordinates=[0.0] * 3,
                                                initialCoordinates=list(self.sign * q0),
                                                initialCoordinates_t=[0.0] * 3, numberOfODE2Coordinates=3))
        offsets = [chain.pos[chain.jbody[j]] for j in links]
        link_of_body = {int(b): j for j, b in enumerate(chain.jbody)}
        parents = [link_of_body.get(int(chain.parent[chain.jbody[j]]), -1) for j in links]
        self.tree = mbs.AddObject(ObjectKinematicTree(
            nodeNumber=self.node, jointTypes=types, linkParents=parents,
            jointTransformations=exu.Matrix3DList([np.eye(3)] * 3), jointOffsets=exu.Vector3DList(offsets),
            linkInertiasCOM=exu.Matrix3DList(inertias), linkCOMs=exu.Vector3DList(coms), linkMasses=masses,
            baseOffset=[0.0, 0.0, 0.0], gravity=list(model.opt.gravity)))
        ground = mbs.AddObject(ObjectGround())
        # pressures from the MuJoCo plant's reset (the same holding pressures, the same arithmetic)
        arm = HydraulicArm(payload=payload, params=self.params, timestep=timestep)
        arm.reset(q0)
        P1, P2 = arm.P1, arm.P2
        p = self.params
        self.Qn = float(max(np.max(p.kq1), np.max(p.kq2)) * p.u_max)
        self.kq1, self.kq2 = np.asarray(p.kq1, float), np.asarray(p.kq2, float)
        self.u_max = float(p.u_max)
        self.pressure_nodes, self.actuators = [], []
        for c in range(chain.L0.shape[0]):
            markers = []
            for e in range(2):
                b = chain.pin_body[c, e]
                if b < 0:
                    markers.append(mbs.AddMarker(MarkerBodyPosition(bodyNumber=ground,
                                                                    localPosition=list(chain.pin_pos[c, e]))))
                else:
                    link = int(np.flatnonzero(chain.jbody == b)[0])
                    markers.append(mbs.AddMarker(MarkerKinematicTreeRigid(objectNumber=self.tree, linkNumber=link,
                                                                          localPosition=list(chain.pin_pos[c, e]))))
            nP = mbs.AddNode(NodeGenericODE1(referenceCoordinates=[0.0, 0.0], initialCoordinates=[P1[c], P2[c]],
                                             numberOfODE1Coordinates=2))
            self.pressure_nodes.append(nP)
            self.actuators.append(mbs.AddObject(ObjectConnectorHydraulicActuatorSimple(
                markerNumbers=markers, nodeNumbers=[nP], offsetLength=float(chain.L0[c]), strokeLength=1.0,
                chamberCrossSection0=float(p.A1[c]), chamberCrossSection1=float(p.A2[c]),
                hoseVolume0=float(p.Vh1[c]), hoseVolume1=float(p.Vh2[c]), valveOpening0=0.0, valveOpening1=0.0,
                actuatorDamping=float(model.tendon_damping[c]), oilBulkModulus=float(p.beta_e),
                cylinderBulkModulus=0.0, hoseBulkModulus=0.0, nominalFlow=self.Qn, systemPressure=float(p.Ps),
                tankPressure=float(p.Pr), useChamberVolumeChange=True)))
        mbs.Assemble()
        self.SC, self.mbs = SC, mbs
        s = exu.SimulationSettings()
        s.timeIntegration.verboseMode = 0
        s.solution.file.write = False
        s.solution.sensors.writePeriod = 1e9
        s.show.computationTime = False
        s.show.statistics = False
        s.linearSolver.solverType = exu.LinearSolverType.EXUdense
        if solver == "GeneralizedAlpha":
            s.timeIntegration.newton.useModifiedNewton = True
            s.timeIntegration.generalizedAlpha.spectralRadius = 1.0
        else:
            s.timeIntegration.explicitIntegration.dynamicSolverType = getattr(exu.DynamicSolverType, solver)
        self.solver = solver
        self.settings = s

    def state(self):
        """(q, qd, P1, P2) in the MuJoCo model's joint signs."""
        mbs = self.mbs
        q = np.asarray(mbs.GetNodeOutput(self.node, exu.OutputVariableType.Coordinates)) * self.sign
        qd = np.asarray(mbs.GetNodeOutput(self.node, exu.OutputVariableType.Coordinates_t)) * self.sign
        P = np.array([mbs.GetNodeOutput(n, exu.OutputVariableType.Coordinates) for n in self.pressure_nodes])
        return q, qd, P[:, 0].copy(), P[:, 1].copy()

    def set_command(self, u):
        u = np.clip(np.asarray(u, float), -self.u_max, self.u_max)
        for c, obj in enumerate(self.actuators):
            self.mbs.SetObjectParameter(obj, "valveOpening0", float(u[c] * self.kq1[c] / self.Qn))
            self.mbs.SetObjectParameter(obj, "valveOpening1", float(-u[c] * self.kq2[c] / self.Qn))

    def run(self, duration: float, on_sample, control_dt: float = 1e-3) -> float:
        """Integrate for ``duration`` s, calling ``on_sample(k, t)`` at every control sample; wall time [s]."""
        mbs, s, h = self.mbs, self.settings, self.timestep
        n_sub = int(round(control_dt / h))
        steps = int(round(duration / h))
        s.timeIntegration.numberOfSteps = steps
        s.timeIntegration.endTime = steps * h
        counter = [0]

        def pre_step(mbs_, t):
            i = counter[0]
            counter[0] += 1
            if i % n_sub == 0:
                on_sample(i // n_sub, (i // n_sub) * control_dt)
            return True

        mbs.SetPreStepUserFunction(pre_step)
        t0 = time.perf_counter()
        if self.solver == "GeneralizedAlpha":
            mbs.SolveDynamic(s)
        else:
            mbs.SolveDynamic(s, solverType=getattr(exu.DynamicSolverType, self.solver))
        return time.perf_counter() - t0


def closed_loop(controller: str, duration: float | None = None, solver: str = "GeneralizedAlpha",
                case_payload: float = 0.0) -> dict:
    """The controller on the EXUDYN arm along the study's reference motion (case 1: no load, friction as
    the peer has it): real-time factor and the largest joint-angle difference to the MuJoCo run."""
    from hydroarc_mj.control.controller import nominal_model
    from hydroarc_mj.run.build import run_case
    from hydroarc_mj.run.simulate import CONTROL_DT

    reference = ReferenceMotion()
    duration = reference.duration if duration is None else float(duration)
    arm = ExudynArm(payload=case_payload, q=reference.q_start, solver=solver)
    ctrl = registry.make_controller(controller, nominal_model(arm.params), CONTROL_DT)
    args = reference.args()
    n = int(np.floor(duration / CONTROL_DT + 1e-9))
    q_log = np.full((n + 1, 3), np.nan)

    def on_sample(k, t):
        ref = np.empty((4, 3))
        reference_eval(t, *args, ref)
        q, qd, P1, P2 = arm.state()
        meas = Measurement(q, qd, P1, P2, ref)
        if k == 0:
            ctrl.reset(t, meas)
        if k <= n:
            q_log[k] = q
        arm.set_command(ctrl.update(t, meas))

    wall = arm.run(n * CONTROL_DT, on_sample)
    q_final = arm.state()[0]
    q_log[n] = q_final
    mj = run_case("no_load", controller, duration=n * CONTROL_DT)
    m = min(len(mj.q), n + 1)
    return dict(rtf=n * CONTROL_DT / wall, duration=n * CONTROL_DT,
                q_diff=float(np.nanmax(np.abs(mj.q[:m] - q_log[:m]))))


def open_loop(u_seq, solver: str = "GeneralizedAlpha") -> dict:
    """The EXUDYN arm alone under a recorded command sequence (one row per 1 ms sample, held): the plant's
    own cost with only the command set from Python each sample; real-time factor and the final state."""
    from hydroarc_mj.run.simulate import CONTROL_DT

    u_seq = np.asarray(u_seq, float)
    arm = ExudynArm(q=ReferenceMotion().q_start, solver=solver)
    n = u_seq.shape[0]
    wall = arm.run(n * CONTROL_DT, lambda k, t: arm.set_command(u_seq[min(k, n - 1)]))
    return dict(rtf=n * CONTROL_DT / wall, q=arm.state()[0])
