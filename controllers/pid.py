"""Industrial baseline: per-joint PID on the joint angle with velocity and gravity feed-forward.

What a hydraulics engineer would tune on this arm without adaptation or coupling models. For
each joint, the valve is asked for a load flow (the same quantity the ARCs invert with eq. 23)

    Q_cmd = C_v(x) x' (qd_d + kp e + ki int e + kd (qd_d - qd)) + (kP / beta_e) (F_set - P_L),
    e = q_d - q,  C_v = A1^2/V1 + A2^2/V2,  F_set = (G_nom(q) + M_ii,nom(q) qdd_d) / x'(q),  P_L = A1 P1 - A2 P2,

and u = valve_command(Q_cmd) (eq. 23 with the nominal valve model). The first term is the
velocity feed-forward plus a PID position loop expressed as a velocity demand: a valve-controlled
cylinder is a velocity source, C_v x' qd is the flow that moves the rod at qd without changing P_L
(``compressibility_flow``), so qd_d alone tracks the desired motion open loop. The second term is
the gravity feed-forward as a load-force set point with pressure feedback: it drives P_L towards
the force that holds the payload-free nominal arm (dP_L/dt ~ kP (F_set - P_L)), which also damps the
oil-column resonance (about 50, 75, 120 rad/s for swing, boom, stick at the start pose:
omega_h^2 = beta_e C_v x'^2 / M_ii). The integral takes up the rest (payload, friction,
coupling); it is frozen while the valve is saturated in the direction the integral would push
(conditional-integration anti-windup).

The set point also carries a per-joint inertia feed-forward M_ii,nom(q) qdd_d / x' (diagonal of
the payload-free nominal M, no coupling): without it the pressure feedback resists every
acceleration and the no-load swing error triples.

Tuning (measured on the no_load and load cases, see tests/test_pid.py): the gains must hold with
the unknown 30 kg payload, which lowers the oil-column frequencies (beta_e C_v x'^2 / M_ii) to about
35, 48, 50 rad/s, so kP is set near those (35, 50, 50 1/s: damping ratio ~0.5 loaded). kp was then
raised until the loaded arm started to ring: kp = (20, 30, 30) with ki = kp^2/4 limit-cycles at the
valve limits in the load case; kp = (15, 20, 20) with ki = 0.1 kp^2 was the best of a 12-point grid
(kp x kP x ki/kp^2) on the loaded case at no cost on the unloaded one. kd = 0: the hydraulics already
feed back velocity through C_v x' qd. A high-passed (dynamic) pressure feedback (option
pressure_hpf) was tried at 2 and 5 rad/s and was worse: it lets the swing overshoot at the stops.
In the load case the swing's bore chamber reaches vapour pressure while braking the doubled inertia
(meter-in cavitation): the fixed-gain PID under-brakes there and overshoots by ~3e-2 rad.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hydroarc_mj.dynamics import gravity_terms, mass_matrix_terms
from hydroarc_mj.trajectory import reference_eval

from . import register
from .base import Controller, Measurement, NominalModel
from .common import HydraulicNominal, valve_command
from .independent import CylinderGeometry, _joint_range, _triplet, cylinder_kinematics

DEFAULT_KP = (15.0, 20.0, 20.0)      # position loop [1/s]
DEFAULT_KI = (22.5, 40.0, 40.0)      # integral [1/s^2] (= 0.1 kp^2)
DEFAULT_KD = (0.0, 0.0, 0.0)         # extra velocity-error feedback [-]
DEFAULT_KPRESS = (35.0, 50.0, 50.0)  # load-pressure feedback [1/s]
DEFAULT_HPF = 0.0                     # corner of the pressure feedback's high-pass [rad/s]


@njit(cache=True)
def pid_feedforward(chain, q, qdd_d, accel):
    """Payload-free nominal G(q) + diag(M(q)) qdd_d (accel = 0 drops the inertia part) [N m]."""
    Gc, _ = gravity_terms(chain, q)
    if accel == 0.0:
        return Gc
    Mc, _ = mass_matrix_terms(chain, q)
    out = Gc.copy()
    for i in range(q.shape[0]):
        out[i] += Mc[i, i] * qdd_d[i]
    return out


@njit(cache=True)
def pid_step(q, qd, P1, P2, ref, G, integ, lp, kp, ki, kd, kpress, w_hp, c0, c1, c2, L0,
             A1, A2, Vh1, Vh2, kq1, kq2, beta_e, Ps, Pr, dp_lam, u_max, dt):
    """One PID sample: (u [V], integral of e [rad s], low-passed force error [N]) after this sample.

    The pressure feedback acts on (F_set - P_L) minus its low-passed part lp (corner w_hp [rad/s]):
    w_hp = 0 is the static set point, w_hp > 0 dynamic pressure feedback.
    """
    n = q.shape[0]
    lp_out = lp.copy()
    x, xp, _ = cylinder_kinematics(q, c0, c1, c2, L0)
    QL = np.empty(n)
    e = np.empty(n)
    for i in range(n):
        e[i] = ref[0, i] - q[i]
        v = ref[1, i] + kp[i] * e[i] + ki[i] * integ[i] + kd[i] * (ref[1, i] - qd[i])
        V1 = Vh1[i] + A1[i] * x[i]
        V2 = Vh2[i] - A2[i] * x[i]
        Cv = A1[i] * A1[i] / V1 + A2[i] * A2[i] / V2
        PL = A1[i] * P1[i] - A2[i] * P2[i]
        dF = G[i] / xp[i] - PL
        QL[i] = Cv * xp[i] * v + kpress[i] / beta_e * (dF - lp[i])
        lp_out[i] = lp[i] + dt * w_hp * (dF - lp[i])
    # unsaturated command first, to know where the valve saturates (anti-windup)
    u_raw = valve_command(QL, P1, P2, x, A1, A2, Vh1, Vh2, kq1, kq2, beta_e, Ps, Pr, dp_lam, np.inf)
    u = np.empty(n)
    out = integ.copy()
    for i in range(n):
        u[i] = min(max(u_raw[i], -u_max), u_max)
        # the integral raises the flow demand along sign(x' e); stop it where u is already at the limit
        push = e[i] * xp[i]
        if not ((u_raw[i] >= u_max and push > 0.0) or (u_raw[i] <= -u_max and push < 0.0)):
            out[i] = integ[i] + dt * e[i]
    return u, out, lp_out


class PID(Controller):
    """Per-joint PID with velocity and gravity feed-forward and pressure feedback (module docstring).

    Options (each one number or 3, swing/boom/stick): kp [1/s], ki [1/s^2], kd [-], kpress [1/s].
    """

    name = "pid"
    theta_names = ()

    def __init__(self, nominal: NominalModel, reference, dt: float, kp=DEFAULT_KP, ki=DEFAULT_KI,
                 kd=DEFAULT_KD, kpress=DEFAULT_KPRESS, accel_ff: bool = True, pressure_hpf=DEFAULT_HPF,
                 joint_range=None):
        super().__init__(nominal, reference, dt)
        self.kp = _triplet("kp", kp)
        self.ki = _triplet("ki", ki, positive=False)
        self.kd = _triplet("kd", kd, positive=False)
        self.kpress = _triplet("kpress", kpress, positive=False)
        self.accel_ff = bool(accel_ff)
        if not (np.isfinite(pressure_hpf) and 0.0 <= pressure_hpf <= 0.5 / dt):
            raise ValueError(f"pressure_hpf must be in [0, {0.5 / dt}] rad/s; got {pressure_hpf}")
        self.w_hp = float(pressure_hpf)
        if joint_range is None:
            joint_range = _joint_range(nominal)
        self.hyd = HydraulicNominal(nominal.params)
        self.geometry = CylinderGeometry(nominal.dynamics, joint_range)
        self._ref_args = reference.args()
        self._ref = np.empty((4, 3))
        self._integ = np.zeros(3)
        self._lp = np.zeros(3)

    def reset(self, t: float, meas: Measurement) -> None:
        self._integ = np.zeros(3)
        self._lp = np.zeros(3)

    def update(self, t: float, meas: Measurement) -> np.ndarray:
        reference_eval(t, *self._ref_args, self._ref)
        q = np.asarray(meas.q, float)
        # payload-free nominal model (the controller is not told the payload); per-joint inertia
        # feed-forward from the diagonal of M only: no coupling model
        G = pid_feedforward(self.nominal.dynamics.chain, q, self._ref[2], 1.0 if self.accel_ff else 0.0)
        u, self._integ, self._lp = pid_step(
            q, np.asarray(meas.qd, float), np.asarray(meas.P1, float), np.asarray(meas.P2, float),
            self._ref, G, self._integ, self._lp, self.kp, self.ki, self.kd, self.kpress, self.w_hp,
            *self.geometry.args(), *self.hyd.args(), self.dt)
        return u


@register("pid")
def make(nominal: NominalModel, reference, dt: float, **options) -> PID:
    return PID(nominal, reference, dt, **options)
