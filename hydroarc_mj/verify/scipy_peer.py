"""The arm and its hydraulics as one smooth ODE, integrated by scipy: the plant's independent cross-check.

State y = [q (3), qd (3), P1 (3), P2 (3), V_cav (3)] and, with a spool, [spool (3)] and, second
order, [spool_rate (3)] (the plant's activation layout, :class:`~hydroarc_mj.arm.hydraulics.CylinderAct`):

    M(q) qdd = dx/dq (A1 P1 - A2 P2 - Fc tanh(dx/dq qd / v_c)) - C(q, qd) qd - G(q) - b (dx/dq)^2 qd + T
    (dP1, dP2, dV_cav) = hydraulics.paper_rates(u(t), P1, P2, x(q), dx/dq qd, ...)       (paper model)
                       = hydraulics.cylinder_rates(opening, P1, P2, x(q), dx/dq qd, ...)  (any option on)
    opening = valve_opening(spool or u(t - valve_delay), deadband),  spool' = spool_rates(...)

M, C, G and x(q) come from the analytic model (:class:`~hydroarc_mj.arm.dynamics.ArmDynamics`), not
from MuJoCo's recursive algorithms, and the pressures go through the same functions as the MuJoCo
callback (one implementation of each equation). The spool is the continuous-time ODE (the plant uses
its exact one-step transition and the spool position at the end of each step in the flow); the
delayed command is u(t - valve_delay), 0 before (the plant's delay line starts at 0 V). ``b`` is the
tendon ``damping`` of the compiled model:
a tendon force -b dL/dt maps to the joint as -b (dx/dq)^2 qd because each cylinder length depends
on its own joint only (diagonal dx/dq).

The Coulomb seal friction is the same smooth law as in the plant (``hydraulics.seal_friction``).
What the ODE does not model, so a cross-check must avoid it: joint and cylinder end stops (MuJoCo
constraints), the actuator range clamp on the pressures (the cavitation floor and the ideal relief
ceiling inside the rates are modelled), and the spool's stroke stop at +-u_max (the flow uses the
spool position saturated at +-u_max, the state itself is not stopped).

The valve command is a function of time. The MuJoCo plant holds ``u(t_k)`` over plant step k; the
ODE integrates with ``u(t)`` itself, restarting the integrator at every breakpoint of the command
(where it jumps or kinks), so MuJoCo converges to this solution as its step shrinks.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from hydroarc_mj.arm.dynamics import ArmDynamics, coriolis_terms, cylinder_geometry, gravity_terms, mass_matrix_terms
from hydroarc_mj.arm.hydraulics import (
    N_BASE_ACT,
    CylinderParam,
    cylinder_rates,
    paper_rates,
    saturate,
    seal_friction,
    spool_order,
    spool_rates,
    valve_opening,
)
from hydroarc_mj.arm.model import ModelIds, build_model, packed_params
from hydroarc_mj.arm.params import ArmParams, default_params
from hydroarc_mj.arm.plant import SimulationDiverged, holding_pressures
from hydroarc_mj.control.controller import OpenLoop
from hydroarc_mj.run.motion import Hold
from hydroarc_mj.run.simulate import simulate

_TIME_SNAP = 1e-12  # [s] a time this close to a command knot counts as at the knot (k*h rounding)


class PiecewiseLinearCommand:
    """Valve command u(t) [V], linear between knots, right-continuous at a repeated knot time.

    ``times`` is non-decreasing; a time given twice makes a jump (the later value holds from that
    instant). Before the first knot the first value holds, after the last knot the last one.

    >>> u = PiecewiseLinearCommand([0, 0.5, 0.5, 1.0], [[0, 0, 0], [0, 0, 0], [2, 0, 0], [2, 1, 0]])
    """

    def __init__(self, times: Sequence[float], values):
        t = np.asarray(times, dtype=float)
        v = np.asarray(values, dtype=float)
        if t.ndim != 1 or t.size < 1 or not np.all(np.isfinite(t)):
            raise ValueError(f"command times must be a non-empty 1-D array of finite seconds; got {times!r}")
        if np.any(np.diff(t) < 0):
            raise ValueError("command times must be non-decreasing")
        if v.shape != (t.size, 3) or not np.all(np.isfinite(v)):
            raise ValueError(f"command values must be finite, shape ({t.size}, 3) volts; got shape {v.shape}")
        self.times, self.values = t, v

    @property
    def breakpoints(self) -> np.ndarray:
        """Times where u jumps or kinks (the ODE restarts its integrator there)."""
        return np.unique(self.times)

    def __call__(self, t: float) -> np.ndarray:
        return self.segment(t)[0]

    def segment(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(u(t), du/dt) on the piece that holds just after t."""
        t_knot = self.times
        k = int(np.searchsorted(t_knot, t + _TIME_SNAP, side="right"))  # knots at or before t
        if k == 0:
            return self.values[0].copy(), np.zeros(3)
        if k == t_knot.size:
            return self.values[-1].copy(), np.zeros(3)
        t0, t1 = t_knot[k - 1], t_knot[k]
        slope = (self.values[k] - self.values[k - 1]) / (t1 - t0)
        return self.values[k - 1] + slope * (t - t0), slope


class ReferenceSolution(NamedTuple):
    """ODE solution on the requested time grid, arrays (time, joint)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    x: np.ndarray
    nfev: int  # right-hand-side evaluations (plant steps for plant_open_loop)
    V_cav: np.ndarray | None = None   # discarded cavitation volume per cylinder [m^3]
    spool: np.ndarray | None = None   # spool positions [V] (None: ideal valve)


def state_size(order: int) -> int:
    """Length of the ODE state for a spool of this order (0: ideal valve): q, qd and the activations."""
    return 6 + 3 * (N_BASE_ACT + order)


@njit(cache=True)
def arm_rhs(y, u, chain, m_L, prm, damping, torque, out):
    """dy/dt of the arm + hydraulics ODE, written into out (state_size(spool order)). u: the valve
    command acting now (already delayed)."""
    q = y[0:3]
    qd = y[3:6]
    P1 = y[6:9]
    P2 = y[9:12]
    Mc, ML = mass_matrix_terms(chain, q)
    Cc, CL = coriolis_terms(chain, q, qd)
    Gc, GL = gravity_terms(chain, q)
    x, dx = cylinder_geometry(chain, q)
    M = Mc + ML * m_L
    C = Cc + CL * m_L
    tau = torque - (C @ qd) - (Gc + GL * m_L)
    P = CylinderParam
    for i in range(3):
        a = dx[i, i]
        tau[i] += (a * (prm[i, P.A1] * P1[i] - prm[i, P.A2] * P2[i]
                        - seal_friction(a * qd[i], prm[i, P.coulomb], prm[i, P.coulomb_velocity]))
                   - damping[i] * a * a * qd[i])
        if prm[i, P.extended] == 0.0:
            dP1, dP2, q_cav = paper_rates(prm[i], u[i], P1[i], P2[i], x[i], a * qd[i], 0.0)
        else:
            u_max = prm[i, P.u_max]
            valve = saturate(u[i], u_max)
            order = int(prm[i, P.spool_order])
            if order > 0:
                xv = y[15 + i]
                zv = y[18 + i] if order == 2 else 0.0
                dxv, dzv = spool_rates(order, prm[i, P.spool_omega], prm[i, P.spool_damping], xv, zv, valve)
                out[15 + i] = dxv
                if order == 2:
                    out[18 + i] = dzv
                valve = saturate(xv, u_max)
            dP1, dP2, q_cav = cylinder_rates(prm[i], valve_opening(valve, prm[i, P.valve_deadband]), P1[i], P2[i],
                                             x[i], a * qd[i], 0.0)
        out[6 + i] = dP1
        out[9 + i] = dP2
        out[12 + i] = q_cav
    out[0:3] = qd
    out[3:6] = np.linalg.solve(M, tau)


class ReferenceArm:
    """The ODE for one parameter set and payload; compiled once, integrated by :meth:`simulate`."""

    def __init__(self, params: ArmParams | None = None, payload: float = 0.0, joint_torque=(0.0, 0.0, 0.0)):
        self.params = default_params() if params is None else params
        m = build_model(self.params, payload=payload)
        ids = ModelIds(m)
        self.payload = float(payload)
        self.dynamics = ArmDynamics(m, self.params)
        self.prm = packed_params(m, ids)
        self.damping = np.array(m.tendon_damping[ids.tendons], dtype=float)
        torque = np.asarray(joint_torque, dtype=float)
        if torque.shape != (3,) or not np.all(np.isfinite(torque)):
            raise ValueError(f"joint_torque must be 3 finite values [N m]; got {joint_torque!r}")
        self.torque = torque
        self.joint_range = m.jnt_range[ids.joints].copy()
        self.spool_order = spool_order(self.params)
        self.n = state_size(self.spool_order)
        self.delay = float(self.params.valve_delay)

    def rhs(self, t: float, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """dy/dt at state y under the valve command u acting now."""
        out = np.empty(self.n)
        arm_rhs(np.ascontiguousarray(y, dtype=float), np.asarray(u, dtype=float), self.dynamics.chain,
                self.payload, self.prm, self.damping, self.torque, out)
        return out

    def initial_state(self, q0, qd0=None, P1_0=None, P2_0=None) -> np.ndarray:
        """[q, qd, P1, P2, V_cav, spool...]; pressures default to those that hold the arm at q0 (as
        HydraulicArm.reset), the spool at rest at 0 V, V_cav 0."""
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (3,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"q0 must be 3 finite angles (rad); got {q0!r}")
        lo, hi = self.joint_range.T
        if np.any(q0 < lo) or np.any(q0 > hi):
            raise ValueError(f"q0 = {q0.tolist()} rad is outside the joint ranges {self.joint_range.tolist()}")
        qd0 = np.zeros(3) if qd0 is None else np.asarray(qd0, dtype=float)
        force = self.dynamics.gravity(q0, self.payload) / self.dynamics.dxdq(q0)
        hP1, hP2 = holding_pressures(force, self.params)
        P1 = hP1 if P1_0 is None else np.broadcast_to(np.asarray(P1_0, dtype=float), (3,))
        P2 = hP2 if P2_0 is None else np.broadcast_to(np.asarray(P2_0, dtype=float), (3,))
        return np.concatenate([q0, qd0, P1, P2, np.zeros(self.n - 12)])

    def simulate(self, q0, command: Callable[[float], np.ndarray], t_end: float, t_eval=None,
                 breakpoints: Sequence[float] | None = None, qd0=None, P1_0=None, P2_0=None,
                 method: str = "DOP853", rtol: float = 1e-10, atol=None) -> ReferenceSolution:
        """Integrate from rest (or the given state) at t = 0 to t_end under the valve command u(t).

        ``command(t)`` returns 3 volts; a :class:`PiecewiseLinearCommand` is evaluated inside the
        compiled right-hand side, any other callable from Python at every evaluation. The integrator
        restarts at ``breakpoints`` (default: the command's own ``breakpoints`` attribute, if any) so
        that jumps and kinks in u are resolved. With ``valve_delay`` the valve sees 0 V until the
        delay, then ``command(t - valve_delay)`` (breakpoints shifted with it).
        ``atol`` defaults to 1e-10 of each state's scale (rad, rad/s, Ps, 1e-6 m^3, u_max).
        """
        t_end = float(t_end)
        if not (np.isfinite(t_end) and t_end > 0):
            raise ValueError(f"t_end must be > 0 s; got {t_end}")
        t_eval = np.linspace(0.0, t_end, 201) if t_eval is None else np.asarray(t_eval, dtype=float)
        if t_eval.ndim != 1 or np.any(np.diff(t_eval) <= 0) or t_eval[0] < 0 or t_eval[-1] > t_end * (1 + 1e-12):
            raise ValueError("t_eval must be increasing times in [0, t_end]")
        n = self.n
        if atol is None:
            atol = rtol * np.r_[np.ones(6), np.full(6, self.params.Ps), np.full(3, 1e-6),
                                np.full(n - 15, self.params.u_max)]
        if breakpoints is None:
            breakpoints = getattr(command, "breakpoints", ())
        delay = self.delay
        breakpoints = np.r_[[b + delay for b in breakpoints], delay if delay > 0 else []]
        edges = np.unique(np.r_[0.0, [b for b in breakpoints if 0.0 < b < t_end], t_end])
        y = self.initial_state(q0, qd0, P1_0, P2_0)
        out = np.full((t_eval.size, n), np.nan)
        nfev = 0
        chain, m_L, prm, damp, torque = self.dynamics.chain, self.payload, self.prm, self.damping, self.torque

        for a, b in zip(edges[:-1], edges[1:]):
            if a < delay * (1 - 1e-12):
                # the delay line still holds its initial 0 V
                def fun(t, yy):
                    dy = np.zeros(n)
                    arm_rhs(np.ascontiguousarray(yy), np.zeros(3), chain, m_L, prm, damp, torque, dy)
                    return dy
            elif hasattr(command, "segment"):
                # linear on the piece: evaluate u inside the compiled RHS, no Python call per step.
                # The right limit at a: a jump at a acts from a on, as in the plant's step k = a / h.
                u_a, slope = (np.asarray(v, dtype=float) for v in command.segment(a - delay))

                def fun(t, yy, u_a=u_a, slope=slope, a=a):
                    dy = np.zeros(n)
                    arm_rhs(np.ascontiguousarray(yy), u_a + slope * (t - a), chain, m_L, prm, damp, torque, dy)
                    return dy
            else:
                def fun(t, yy):
                    dy = np.zeros(n)
                    arm_rhs(np.ascontiguousarray(yy), np.asarray(command(t - delay), dtype=float), chain, m_L, prm,
                            damp, torque, dy)
                    return dy

            last = b == edges[-1]
            sel = (t_eval >= a) & ((t_eval <= b) if last else (t_eval < b))
            pts = np.unique(np.r_[t_eval[sel], b])
            sol = solve_ivp(fun, (a, b), y, method=method, t_eval=pts, rtol=rtol, atol=atol)
            if sol.status != 0:
                raise RuntimeError(f"reference ODE failed on [{a}, {b}] s: {sol.message}")
            nfev += sol.nfev
            out[sel] = sol.y[:, :sel.sum()].T
            y = sol.y[:, -1]
        x = np.array([self.dynamics.cylinder_x(row[0:3]) for row in out])
        return ReferenceSolution(t_eval, out[:, 0:3], out[:, 3:6], out[:, 6:9], out[:, 9:12], x, nfev, out[:, 12:15],
                                 out[:, 15:18] if self.spool_order else None)


def plant_open_loop(arm, q0, command, t_eval, joint_torque=(0.0, 0.0, 0.0)) -> ReferenceSolution:
    """Drive a plant (the MuJoCo arm) open loop through the closed loop: u(t_k) held over plant step k.

    ``joint_torque`` [N m] is the external torque (the ODE's T). ``t_eval`` must be multiples of the plant
    step. Returns the same arrays as the ODE, sampled at ``t_eval``.
    """
    h = arm.timestep
    t_eval = np.asarray(t_eval, dtype=float)
    k_eval = np.rint(t_eval / h).astype(np.int64)
    if np.any(np.abs(k_eval * h - t_eval) > 1e-9 * max(1.0, t_eval[-1])) or np.any(np.diff(k_eval) <= 0):
        raise ValueError(f"t_eval must be increasing multiples of the plant step {h} s")
    run = simulate(arm, OpenLoop(command, h), Hold(tuple(q0), max(int(k_eval[-1]), 1) * h), control_dt=h,
                   disturbance=joint_torque)
    if run.diverged:
        raise SimulationDiverged(run.t[-1], run.q[-1], run.qd[-1], np.r_[run.P1[-1], run.P2[-1]], run.diverged)
    x = np.array([arm.dynamics.cylinder_x(q) for q in run.q[k_eval]])
    spool = run.spool[k_eval] if arm.spool is not None else None
    return ReferenceSolution(t_eval, run.q[k_eval], run.qd[k_eval], run.P1[k_eval], run.P2[k_eval], x,
                             int(k_eval[-1]), run.V_cav[k_eval], spool)


class ScipyPlant:
    """The scipy ODE as a plant of the closed loop (:class:`~hydroarc_mj.run.simulate.Plant`): the peer a
    user would write without MuJoCo. Each ``step(u, n)`` integrates the ODE over n plant steps with u
    held, by ``solve_ivp`` (no end stops: see the module docstring; no valve delay: the held command
    acts at once)."""

    def __init__(self, params: ArmParams | None = None, payload: float = 0.0, timestep: float | None = None,
                 method: str = "LSODA", rtol: float = 1e-6):
        from hydroarc_mj.arm.model import DEFAULT_TIMESTEP

        self.ode = ReferenceArm(params, payload)
        if self.ode.delay > 0:
            raise ValueError(f"ScipyPlant: valve_delay = {self.ode.delay} s is not supported by the scipy peer "
                             "plant (ReferenceArm.simulate integrates a delayed command)")
        self.params, self.payload = self.ode.params, self.ode.payload
        self.timestep = DEFAULT_TIMESTEP if timestep is None else float(timestep)
        self.method, self.rtol = method, float(rtol)
        n = self.ode.n
        self.atol = self.rtol * np.r_[np.ones(6), np.full(6, self.params.Ps), np.full(3, 1e-6),
                                      np.full(n - 15, self.params.u_max)]
        self.nfev = 0
        self.reset(self.ode.joint_range.mean(axis=1))

    def reset(self, q) -> None:
        self.y = self.ode.initial_state(q)
        self.t = 0.0
        self.ode.torque = np.zeros(3)

    def set_disturbance(self, torque) -> None:
        torque = np.asarray(torque, dtype=float)
        if torque.shape != (3,) or not np.all(np.isfinite(torque)):
            raise ValueError(f"disturbance torque must be 3 finite values [N m]; got {torque!r}")
        self.ode.torque = torque

    def sample(self) -> np.ndarray:
        return self.y[:12].copy()

    @property
    def cylinder_force(self) -> np.ndarray:
        """A1 P1 - A2 P2 less the seal friction now (the ODE has no plant step to average over)."""
        prm, q, qd, P1, P2 = self.ode.prm, self.y[0:3], self.y[3:6], self.y[6:9], self.y[9:12]
        P = CylinderParam
        xd = self.ode.dynamics.dxdq(q) * qd
        return (prm[:, P.A1] * P1 - prm[:, P.A2] * P2
                - prm[:, P.coulomb] * np.tanh(xd / prm[:, P.coulomb_velocity]))

    @property
    def cavitation_volume(self) -> np.ndarray:
        return self.y[12:15].copy()

    @property
    def spool(self) -> np.ndarray | None:
        return self.y[15:18].copy() if self.ode.spool_order else None

    def step(self, u, n: int = 1) -> None:
        u = np.clip(np.asarray(u, dtype=float), -self.params.u_max, self.params.u_max)
        chain, m_L, prm, damp, torque = (self.ode.dynamics.chain, self.payload, self.ode.prm, self.ode.damping,
                                         self.ode.torque)
        size = self.ode.n

        def fun(_t, yy):
            dy = np.zeros(size)
            arm_rhs(yy, u, chain, m_L, prm, damp, torque, dy)
            return dy

        t1 = self.t + n * self.timestep
        sol = solve_ivp(fun, (self.t, t1), self.y, method=self.method, rtol=self.rtol, atol=self.atol)
        self.nfev += sol.nfev
        y = sol.y[:, -1]
        if sol.status != 0 or not np.all(np.isfinite(y)):
            raise SimulationDiverged(self.t, self.y[0:3], self.y[3:6], self.y[6:12],
                                     f"reference ODE failed at t = {self.t:.6f} s: {sol.message}")
        self.y, self.t = y, t1


# ----------------------------------------------------------------------------- the plant cross-check
CROSSCHECK_Q0 = (-0.1, 0.1, -1.5)
CROSSCHECK_PAYLOAD = 20.0  # [kg]
CROSSCHECK_T_END = 2.0     # [s]
CROSSCHECK_DT = 1e-3       # [s] comparison grid, a multiple of every plant step tried


def crosscheck_command() -> PiecewiseLinearCommand:
    """Steps and ramps of 1-2 V: joints move 0.11-0.21 rad, chamber pressures stay in 0.18-6.2 MPa.

    The steps come from rest or hold the valve open; closing a valve on a moving joint would
    cavitate a chamber (a clamp MuJoCo and the ODE treat differently).
    """
    return PiecewiseLinearCommand(
        [0.0, 0.1, 0.1, 0.5, 0.9, 1.2, 1.2, 1.6, 2.0],
        [[0, 0, 0], [0, 0, 0], [1.5, 1.5, -1.5], [1.5, 1.5, -1.5], [-1, -1.5, 1.5], [-1, -1.5, 1.5],
         [-1, 0.5, 2.0], [1, 1.5, 0], [1, -1, -1]])


def held_command(command: PiecewiseLinearCommand, dt: float, t_end: float) -> PiecewiseLinearCommand:
    """``command`` sampled every ``dt`` seconds and held over each sample, as a digital controller applies it: the
    reference ODE then sees the plant's own command, and the difference measures the integration alone."""
    times, values = [], []
    for k in range(int(round(t_end / dt))):
        u = command(k * dt)
        times += [k * dt, (k + 1) * dt]
        values += [u, u]
    return PiecewiseLinearCommand(times, values)


class CrosscheckErrors(NamedTuple):
    timestep: float
    q_rel: np.ndarray    # (3,) max |q_mj - q_ode| / motion amplitude, per joint
    qd_rel: np.ndarray   # (3,) max |qd_mj - qd_ode| / max |qd_ode|, per joint
    P_rel: float         # max over chambers of |P_mj - P_ode| / Ps
    wall_s: float        # wall time of the MuJoCo run
    spool_rel: float = float("nan")  # max |spool_mj - spool_ode| / u_max (nan: ideal valve)


def crosscheck(timesteps=None, params: ArmParams | None = None, integrator: str = "euler", hold: float | None = None):
    """MuJoCo plant vs the ODE, open loop under :func:`crosscheck_command`, for each plant step, with the
    plant's ``integrator`` (:data:`hydroarc_mj.arm.model.INTEGRATORS`). ``hold`` [s]: the command held over
    samples of that period in both (:func:`held_command`; a multiple of every step); None: the ramps as they are,
    each plant step holding the command of its start.

    Runs with the default cylinder friction (smooth Coulomb law and tendon damping). Returns
    (reference solution, [CrosscheckErrors per step]).
    """
    import time

    from hydroarc_mj.arm.model import DEFAULT_TIMESTEP
    from hydroarc_mj.arm.plant import HydraulicArm

    timesteps = (DEFAULT_TIMESTEP, DEFAULT_TIMESTEP / 2, DEFAULT_TIMESTEP / 4) if timesteps is None else timesteps

    params = default_params() if params is None else params
    command = crosscheck_command()
    if hold is not None:
        command = held_command(command, hold, CROSSCHECK_T_END)
    t_eval = np.arange(0.0, CROSSCHECK_T_END + 0.5 * CROSSCHECK_DT, CROSSCHECK_DT)
    ref = ReferenceArm(params, CROSSCHECK_PAYLOAD).simulate(CROSSCHECK_Q0, command, CROSSCHECK_T_END, t_eval)
    amp = np.max(np.abs(ref.q - ref.q[0]), axis=0)
    rows = []
    for h in timesteps:
        arm = HydraulicArm(payload=CROSSCHECK_PAYLOAD, params=params, timestep=h, integrator=integrator)
        t0 = time.perf_counter()
        mj = plant_open_loop(arm, CROSSCHECK_Q0, command, t_eval)
        wall = time.perf_counter() - t0
        P_err = max(np.max(np.abs(mj.P1 - ref.P1)), np.max(np.abs(mj.P2 - ref.P2))) / params.Ps
        spool_err = np.nan if ref.spool is None else float(np.max(np.abs(mj.spool - ref.spool)) / params.u_max)
        rows.append(CrosscheckErrors(h, np.max(np.abs(mj.q - ref.q), axis=0) / amp,
                                     np.max(np.abs(mj.qd - ref.qd), axis=0) / np.max(np.abs(ref.qd), axis=0),
                                     float(P_err), wall, spool_err))
    return ref, rows
