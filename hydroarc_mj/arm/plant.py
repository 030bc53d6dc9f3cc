"""The hydraulic arm plant: MuJoCo rigid body + chamber pressures integrated in the same step."""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from numba import njit

from hydroarc_mj.arm import callbacks
from hydroarc_mj.arm.dynamics import ArmDynamics
from hydroarc_mj.arm.hydraulics import CylinderAct, spool_order
from hydroarc_mj.arm.machine import Machine, load_machine
from hydroarc_mj.arm.model import ModelIds, set_payload
from hydroarc_mj.arm.params import JOINT_NAMES, ArmParams


class NativePlant(NamedTuple):
    """One MuJoCo arm as the compiled loop sees it: struct and function addresses, and numpy views of
    the MjData buffers (valid for the life of the MjData; :meth:`HydraulicArm.native
    <hydroarc_mj.arm.plant.HydraulicArm.native>`)."""

    model: int                 # mjModel*
    data: int                  # mjData*
    mj_step: int               # address of mj_step(const mjModel*, mjData*)
    mj_step1: int              # address of mj_step1
    sensordata: np.ndarray     # views of d->sensordata, act, ctrl, qpos, qvel, actuator_force
    act: np.ndarray
    ctrl: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    actuator_force: np.ndarray
    warning_number: np.ndarray  # view of d->warning[i].number (int32)
    sensor_idx: np.ndarray      # (2n,) sensordata indices of q then qd
    act_idx: np.ndarray         # (2n,) act indices of P1 then P2
    v_cav_idx: np.ndarray       # (n,) act indices of the cavitation volumes
    spool_idx: np.ndarray       # (n,) act indices of the spool positions; empty (0,) for an ideal valve
    actuators: np.ndarray       # (n,) the hydraulic actuators (ctrl and actuator_force indices)
    warn_idx: np.ndarray        # the warnings that mean divergence


class SimulationDiverged(RuntimeError):
    """The plant state became non-finite. Carries the time and the last state."""

    def __init__(self, t: float, qpos, qvel, act, message: str = ""):
        self.t, self.qpos, self.qvel, self.act = t, np.array(qpos), np.array(qvel), np.array(act)
        super().__init__(message or (f"simulation diverged at t = {t:.6f} s: q = {self.qpos}, qd = {self.qvel}, "
                                     f"act (P1, P2, V_cav[, spool] per cylinder) = {self.act}"))


def check_command(u, n_joints: int = 3, joints: tuple[str, ...] = JOINT_NAMES) -> np.ndarray:
    """A valve command as a (n,) float array, or a ValueError naming what is wrong."""
    try:
        arr = np.asarray(u, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"valve command u must be {n_joints} numbers (volts); got {u!r}") from None
    if arr.shape != (n_joints,):
        raise ValueError(f"valve command u must have shape ({n_joints},) ({', '.join(joints)} volts); "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"valve command u must be finite; got {arr.tolist()}")
    return arr


@njit(cache=True)
def _put_command(ctrl, idx, u):
    """ctrl[idx] = u if every u is finite (then True); nothing written otherwise."""
    for i in range(u.shape[0]):
        if not np.isfinite(u[i]):
            return False
    for i in range(u.shape[0]):
        ctrl[idx[i]] = u[i]
    return True


@njit(cache=True)
def state_ok(qpos, qvel, act, warning_number, warn_idx):
    """No warning in warn_idx counted and qpos, qvel, act all finite."""
    for w in warn_idx:
        if warning_number[w] != 0:
            return False
    for arr in (qvel, act, qpos):
        for i in range(arr.shape[0]):
            if not np.isfinite(arr[i]):
                return False
    return True


def holding_pressures(force, params: ArmParams):
    """Chamber pressures (P1, P2) that give rod force ``force`` with P1 + P2 = Ps.

    With the valve closed any pair with A1 P1 - A2 P2 = F holds the arm; splitting the supply
    pressure between the chambers keeps both well inside (Pr, Ps) over the arm's load range.
    """
    force = np.asarray(force, dtype=float)
    P1 = (force + params.A2 * params.Ps) / (params.A1 + params.A2)
    return P1, params.Ps - P1


class HydraulicArm:
    """A hydraulic machine on MuJoCo (default: the paper's three-cylinder arm; ``machine=`` a shipped
    machine's name, an MJCF path or a :class:`~hydroarc_mj.arm.machine.Machine`).

    >>> arm = HydraulicArm(payload=0.0)
    >>> arm.reset(q=(0.0, 0.0, -1.57))    # at rest, pressures that hold the arm there
    >>> arm.step([0.5, 0.0, 0.0], n=80)   # swing valve open 0.5 V for 80 plant steps
    >>> round(arm.t, 9)
    0.01
    >>> bool(arm.qd[0] > 1e-2)               # the swing is moving [rad/s]
    True
    """

    def __init__(self, payload: float = 0.0, params: ArmParams | None = None, timestep: float | None = None,
                 machine: str | Machine | None = None, integrator: str | None = None):
        self.machine = load_machine(machine)
        self.params = self.machine.params() if params is None else params
        if not isinstance(self.params, ArmParams):
            raise ValueError(f"params must be an ArmParams; got {type(self.params).__name__}")
        self.model = self.machine.build(self.params, payload=payload, timestep=timestep, integrator=integrator)
        self.data = mujoco.MjData(self.model)
        self.ids = ModelIds(self.model)
        self.joint_names = self.ids.joint_names
        self.n = self.ids.n
        # q, qd (sensors) and P1, P2 (activations) gathered by one index each per sample
        self._sensor_idx = np.concatenate([self.ids.sensor_q, self.ids.sensor_qd])
        self._act_idx = np.concatenate([self.ids.actadr + CylinderAct.P1, self.ids.actadr + CylinderAct.P2])
        self.dynamics = ArmDynamics(self.model, self.params)
        self._payload = float(payload)
        self.spool_order = spool_order(self.params)
        self._warn = [mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                      mujoco.mjtWarning.mjWARN_BADQVEL]
        callbacks.install()
        self.reset()

    # ------------------------------------------------------------------ configuration
    @property
    def payload(self) -> float:
        return self._payload

    @payload.setter
    def payload(self, value: float) -> None:
        set_payload(self.model, value)
        self._payload = float(value)

    @property
    def joint_range(self) -> np.ndarray:
        return self.model.jnt_range[self.ids.joints].copy()

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    # ------------------------------------------------------------------ simulation
    def reset(self, q=None, P1=None, P2=None, qd=None) -> None:
        """At rest at q (default: the machine's ``home``), with chamber pressures that hold the arm still
        there (unless given); ``qd``: joint velocities to start with instead of rest (e.g. a state logged
        mid-motion).

        Everything else starts at zero (``mj_resetData``): the spool at rest at the command 0, the
        valve delay line holding 0 V, the cavitation volume 0.
        """
        n = self.n
        q = np.asarray(self.machine.home if q is None else q, dtype=float)
        if q.shape != (n,) or not np.all(np.isfinite(q)):
            raise ValueError(f"reset pose q must be {n} finite angles (rad: {', '.join(self.joint_names)}); "
                             f"got {q!r}")
        lo, hi = self.joint_range.T
        for j, name in enumerate(self.joint_names):
            if not lo[j] <= q[j] <= hi[j]:
                raise ValueError(f"reset pose q[{j}] ({name}) = {q[j]} rad is outside the joint range "
                                 f"[{lo[j]}, {hi[j]}]")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        tree = self.dynamics.tree_joints
        d.qpos[m.jnt_qposadr[tree]] = self.dynamics.tree_state(q)[0]   # a closed chain's dyads closing its loops
        force = self.dynamics.gravity(q, self._payload) / self.dynamics.dxdq(q)
        hP1, hP2 = holding_pressures(force, self.params)
        P1 = hP1 if P1 is None else np.broadcast_to(np.asarray(P1, dtype=float), (n,))
        P2 = hP2 if P2 is None else np.broadcast_to(np.asarray(P2, dtype=float), (n,))
        d.act[self.ids.actadr + CylinderAct.P1] = P1
        d.act[self.ids.actadr + CylinderAct.P2] = P2
        if qd is not None:
            qd = np.asarray(qd, dtype=float)
            if qd.shape != (n,) or not np.all(np.isfinite(qd)):
                raise ValueError(f"reset velocities qd must be {n} finite values (rad/s: "
                                 f"{', '.join(self.joint_names)}); got {qd!r}")
            d.qvel[m.jnt_dofadr[tree]] = self.dynamics.tree_state(q, qd)[1]
        mujoco.mj_forward(m, d)

    def step(self, u, n: int = 1) -> None:
        """Hold valve command u [V] (saturated at +-u_max by the plant) for n plant steps."""
        # Fast path for what the closed loop passes (a float (3,) array): the checks are compiled, the
        # full check_command runs only for other input or to raise its error. Validation order as before:
        # u first, then n, and nothing is written before both pass.
        fast = type(u) is np.ndarray and u.dtype == np.float64 and u.shape == (self.n,)
        if not fast:
            u = check_command(u, self.n, self.joint_names)
        if int(n) != n or n < 1:
            if fast:
                check_command(u, self.n, self.joint_names)
            raise ValueError(f"n must be a positive integer number of plant steps; got {n!r}")
        d = self.data
        if not _put_command(d.ctrl, self.ids.actuators, u):
            check_command(u, self.n, self.joint_names)  # raises: u is not finite
        mujoco.mj_step(self.model, d, int(n))
        # mj_step evaluates the sensors before it integrates; recompute the position and velocity stages
        # so that sensordata (q, qd, L, Ld) is at the same time as the pressures in d.act.
        mujoco.mj_step1(self.model, d)
        self._check_finite()

    def native(self):
        """This arm for the compiled closed loop (:class:`NativePlant`): the addresses of
        its MjModel, MjData and of ``mj_step``/``mj_step1``, and numpy views of the MjData buffers the
        loop reads and writes. Valid while this arm lives; the hydraulic callbacks are installed."""
        from hydroarc_mj.arm import native

        callbacks.install()
        # the loop calls the C functions of the library the bindings loaded: the callbacks installed
        # through the bindings must be the ones that library calls
        if native.global_pointer("mjcb_act_dyn") != callbacks.compiled()[0].address:
            raise RuntimeError("the MuJoCo library found for the compiled loop is not the one the bindings use")
        d = self.data
        adr = self.ids.actadr.astype(np.int64)
        spool_idx = adr + CylinderAct.spool if self.spool_order else np.zeros(0, dtype=np.int64)
        return NativePlant(self.model._address, d._address, native.function_address("mj_step"),
                           native.function_address("mj_step1"), d.sensordata, d.act, d.ctrl, d.qpos, d.qvel,
                           d.actuator_force, d.warning.number, self._sensor_idx.astype(np.int64),
                           self._act_idx.astype(np.int64), adr + CylinderAct.V_cav, spool_idx,
                           self.ids.actuators.astype(np.int64), np.array([int(w) for w in self._warn], dtype=np.int64))

    def set_disturbance(self, torque) -> None:
        """A constant external joint torque [N m] (MuJoCo's qfrc_applied) from now on."""
        torque = np.asarray(torque, dtype=float)
        if torque.shape != (self.n,) or not np.all(np.isfinite(torque)):
            raise ValueError(f"disturbance torque must be {self.n} finite values [N m] "
                             f"({', '.join(self.joint_names)}); got {torque!r}")
        self.data.qfrc_applied[self.ids.dof] = torque

    def sample(self) -> np.ndarray:
        """A fresh (4n,) array of the true [q, qd, P1, P2] now (what the closed loop reads)."""
        d = self.data
        return np.concatenate([d.sensordata[self._sensor_idx], d.act[self._act_idx]])

    def _check_finite(self) -> None:
        d = self.data
        # MuJoCo resets the data when it meets a bad qacc/qpos/qvel and only counts a warning: the
        # counters are checked together with the state (one compiled test, the warning indices cached)
        idx = self.__dict__.get("_warn_idx")
        if idx is None:
            idx = self._warn_idx = np.array([int(w) for w in self._warn], dtype=np.int64)
        if not state_ok(d.qpos, d.qvel, d.act, d.warning.number, idx):
            raise self.divergence()

    def divergence(self) -> SimulationDiverged:
        """The SimulationDiverged error for the state now (what step raises when the state turns bad)."""
        d = self.data
        return SimulationDiverged(d.time, d.qpos, d.qvel, d.act)

    # ------------------------------------------------------------------ state (SI units, copies)
    @property
    def t(self) -> float:
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        return self.data.sensordata[self.ids.sensor_q].copy()

    @property
    def qd(self) -> np.ndarray:
        return self.data.sensordata[self.ids.sensor_qd].copy()

    @property
    def P1(self) -> np.ndarray:
        return self.data.act[self.ids.actadr + CylinderAct.P1].copy()

    @property
    def P2(self) -> np.ndarray:
        return self.data.act[self.ids.actadr + CylinderAct.P2].copy()

    @property
    def cavitation_volume(self) -> np.ndarray:
        """Volume the cavitation floor has discarded since the reset, per cylinder [m^3]
        (``hydraulics.discarded_flow``): nonzero only when a chamber met the vapour pressure."""
        return self.data.act[self.ids.actadr + CylinderAct.V_cav].copy()

    @property
    def spool(self) -> np.ndarray | None:
        """Spool positions [V] (valve_bandwidth_hz > 0), or None for the ideal valve."""
        if not self.spool_order:
            return None
        return self.data.act[self.ids.actadr + CylinderAct.spool].copy()

    @property
    def spool_velocity(self) -> np.ndarray | None:
        """Spool velocities [V/s] (second-order spool), or None."""
        if self.spool_order != 2:
            return None
        return self.data.act[self.ids.actadr + CylinderAct.spool_rate] * (2 * np.pi * self.params.valve_bandwidth_hz)

    @property
    def x(self) -> np.ndarray:
        """Actuator displacements x = L - L0: a cylinder's [m], a motor's shaft angle [rad]."""
        return self.data.sensordata[self.ids.sensor_L] - self.dynamics.chain.L0

    @property
    def xd(self) -> np.ndarray:
        return self.data.sensordata[self.ids.sensor_Ld].copy()

    @property
    def u(self) -> np.ndarray:
        return self.data.ctrl[self.ids.actuators].copy()

    @property
    def cylinder_force(self) -> np.ndarray:
        return self.data.actuator_force[self.ids.actuators].copy()

    def get_state(self) -> np.ndarray:
        """Everything a step depends on, for exact save/restore: time, qpos, qvel, act (pressures,
        cavitation volume, spool), the valve delay line (MuJoCo's history), the inputs (ctrl,
        qfrc_applied) and the constraint solver's warm start (the end stops are constraints: restoring
        without it replays them only to ~1e-9)."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        out = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, out, spec)
        return out

    def set_state(self, state) -> None:
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_setState(self.model, self.data, np.asarray(state, dtype=float), spec)
        mujoco.mj_forward(self.model, self.data)
