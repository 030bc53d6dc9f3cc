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

Tuning (measured on the no_load and load cases, see tests/controllers/test_pid.py): the gains must hold with
the unknown 30 kg payload, which lowers the oil-column frequencies (beta_e C_v x'^2 / M_ii) to about
35, 48, 50 rad/s, so kP is set near those (35, 50, 50 1/s: damping ratio ~0.5 loaded). kp was then
raised until the loaded arm started to ring: kp = (20, 30, 30) with ki = kp^2/4 limit-cycles at the
valve limits in the load case; kp = (15, 20, 20) with ki = 0.1 kp^2 was the best of a 12-point grid
(kp x kP x ki/kp^2) on the loaded case at no cost on the unloaded one. kd = 0: the hydraulics already
feed back velocity through C_v x' qd. A high-passed (dynamic) pressure feedback was tried at 2 and
5 rad/s and was worse: it lets the swing overshoot at the stops.
In the load case the swing's bore chamber reaches vapour pressure while braking the doubled inertia
(meter-in cavitation): the fixed-gain PID under-brakes there and overshoots by ~3e-2 rad.

Told of a spool (``nominal.params.valve_bandwidth_hz`` > 0: :mod:`controllers.valve_step`) the PID ends in the
same valve step as the model-based laws: u = valve_command(Q_cmd) becomes the spool's target and the command comes
from the spool model's inverse; the anti-windup still watches the target u. It has no robust term for the bandwidth
error (``valve_bandwidth_error`` = 0): that term acts on step 2's error z3 = P_L - P_Ld, which a law tracks and the PID
does not (its F_set is a feed-forward set point that P_L leaves by the payload, friction and the motion: with it as z3
the term pushed the swing's error from 2.1 to 8.9 mrad on case 1 at 80 Hz, measured). With an ideal valve in the
nominal model the PID is what it was, bit for bit.

On a machine of n joints each gain has n entries; the per-joint defaults there are n copies of the median
of the paper arm's three (:class:`~controllers.common.JointOptions`). A rotary motor's chamber volumes are
fixed (V1 = Vh1 + swept A1 x with swept = 0).
"""

from __future__ import annotations

import inspect
from typing import NamedTuple

import numpy as np
from numba import njit

from hydroarc_mj.arm.dynamics import gravity_terms, mass_gravity_terms
from hydroarc_mj.control.controller import Controller, Gain, Kernel, Measurement, NominalModel, no_theta

from .common import JointOptions, joint_space, valve_command
from .gain_sets import CommittedGains
from .independent import cylinder_kinematics, fit_cylinders
from .valve_step import (
    VALVE_STEP_DEFAULTS,
    ValveStep,
    ValveStepState,
    valve_space,
    valve_step,
    valve_step_constants,
    valve_step_state,
)

DEFAULT_KP = (15.0, 20.0, 20.0)      # position loop [1/s]
DEFAULT_KI = (22.5, 40.0, 40.0)      # integral [1/s^2] (= 0.1 kp^2)
DEFAULT_KD = (0.0, 0.0, 0.0)         # extra velocity-error feedback [-]
DEFAULT_KPRESS = (35.0, 50.0, 50.0)  # load-pressure feedback [1/s]


@njit(cache=True)
def pid_feedforward(chain, q, qdd_d, accel):
    """Payload-free nominal G(q) + diag(M(q)) qdd_d (accel = 0 drops the inertia part) [N m]."""
    if accel == 0.0:
        Gc, _ = gravity_terms(chain, q)
        return Gc
    # M and G from one kinematics pass
    Mc, _, Gc, _ = mass_gravity_terms(chain, q)
    out = Gc.copy()
    for i in range(q.shape[0]):
        out[i] += Mc[i, i] * qdd_d[i]
    return out


class PIDGains(NamedTuple):
    kp: np.ndarray       # [1/s]
    ki: np.ndarray       # [1/s^2]
    kd: np.ndarray       # [-]
    kpress: np.ndarray   # [1/s]
    accel: float         # 1: inertia feed-forward in the force set point; 0: gravity only
    dt: float            # controller period [s]
    valve: ValveStep     # the spool step (order 0 where the nominal valve is ideal)
    no_z3: np.ndarray    # (n,) zeros: the valve step's z3, whose robust term the PID does not take


class PIDState(NamedTuple):
    integ: np.ndarray    # integral of e [rad s], advanced in place
    valve: ValveStepState  # the spool model of the valve step


@njit(cache=True)
def pid_step(chain, fit, hyd, g, state, q, qd, P1, P2, ref):
    """One PID sample: returns u [V] and advances the integral in ``state`` in place.

    ``ref`` (4, n) is q_d and its first three derivatives at this sample. The payload-free nominal
    model gives the force set point (the controller is not told the payload); the inertia
    feed-forward uses the diagonal of M only: no coupling model.
    """
    G = pid_feedforward(chain, q, ref[2], g.accel)
    integ = state.integ
    kp, ki, kd, kpress = g.kp, g.ki, g.kd, g.kpress
    A1, A2, Vh1, Vh2, sw = hyd.A1, hyd.A2, hyd.Vh1, hyd.Vh2, hyd.swept
    n = q.shape[0]
    x, xp, _ = cylinder_kinematics(q, fit)
    QL = np.empty(n)
    e = np.empty(n)
    for i in range(n):
        e[i] = ref[0, i] - q[i]
        v = ref[1, i] + kp[i] * e[i] + ki[i] * integ[i] + kd[i] * (ref[1, i] - qd[i])
        V1 = Vh1[i] + sw[i] * A1[i] * x[i]     # (swept A1) x: exactly A1 x for a cylinder
        V2 = Vh2[i] - sw[i] * A2[i] * x[i]
        Cv = A1[i] * A1[i] / V1 + A2[i] * A2[i] / V2
        PL = A1[i] * P1[i] - A2[i] * P2[i]
        dF = G[i] / xp[i] - PL
        QL[i] = Cv * xp[i] * v + kpress[i] / hyd.beta_e * dF
    # unsaturated command first, to know where the valve saturates (anti-windup)
    u_raw = valve_command(QL, P1, P2, x, hyd, np.inf)
    u = np.empty(n)
    u_max = hyd.u_max
    for i in range(n):
        u[i] = min(max(u_raw[i], -u_max), u_max)
        # the integral raises the flow demand along sign(x' e); stop it where u is already at the limit
        push = e[i] * xp[i]
        if not ((u_raw[i] >= u_max and push > 0.0) or (u_raw[i] <= -u_max and push < 0.0)):
            integ[i] = integ[i] + g.dt * e[i]
    return valve_step(g.valve, state.valve, u, g.no_z3)   # no robust term: valve.delta = 0


class PID(CommittedGains, JointOptions, Controller):
    """Per-joint PID with velocity and gravity feed-forward and pressure feedback (module docstring).

    Options (each one number or one per joint, swing/boom/stick on the paper arm): kp [1/s], ki [1/s^2],
    kd [-], kpress [1/s]; accel_ff (False: gravity feed-forward only); valve_k4, valve_k5, valve_filter: the valve
    step's options (:mod:`controllers.valve_step`; no robust term), used where the nominal model has a valve. On
    n != 3 joints each default is n copies of the median of the paper arm's three.
    """

    name = "pid"
    label = "PID + feed-forward"
    valve_aware = True   # the spool step of controllers.valve_step
    theta_names = ()
    # what hydroarc tune searches: every gain, per joint (kd from 0, on a linear scale)
    search_space = dict(kp=Gain(2.0, 200.0, size=3), ki=Gain(0.1, 5000.0, size=3), kd=Gain(0.0, 2.0, log=False, size=3),
                        kpress=Gain(1.0, 500.0, size=3))
    defaults = dict(kp=DEFAULT_KP, ki=DEFAULT_KI, kd=DEFAULT_KD, kpress=DEFAULT_KPRESS)

    @classmethod
    def search_space_for(cls, nominal: NominalModel) -> dict[str, Gain]:
        """:attr:`search_space` with every gain of n entries, and the valve step's options it takes where the nominal
        model has a valve (not its robust term's, which needs step 2's error: module docstring)."""
        n = nominal.n_joints
        space = valve_space(dict(cls.search_space) if n == 3 else joint_space(cls.search_space, n), nominal)
        takes = inspect.signature(cls.__init__).parameters
        return {opt: g for opt, g in space.items() if opt in takes}

    def __init__(self, nominal: NominalModel, dt: float, kp=DEFAULT_KP, ki=DEFAULT_KI,
                 kd=DEFAULT_KD, kpress=DEFAULT_KPRESS, accel_ff: bool = True,
                 valve_k4=VALVE_STEP_DEFAULTS["valve_k4"], valve_k5=VALVE_STEP_DEFAULTS["valve_k5"],
                 valve_filter=VALVE_STEP_DEFAULTS["valve_filter"]):
        super().__init__(nominal, dt)
        # the feed-forward is the analytic model's gravity and mass-matrix diagonal
        self.init_joints(nominal)
        self.valve = valve_step_constants(nominal, self.dt, valve_k4, valve_k5, valve_filter, valve_bandwidth_error=0.0)
        self.gains = PIDGains(self.joint_numbers("kp", kp), self.joint_numbers("ki", ki, positive=False),
                              self.joint_numbers("kd", kd, positive=False),
                              self.joint_numbers("kpress", kpress, positive=False), 1.0 if accel_ff else 0.0, self.dt,
                              self.valve, np.zeros(self.n))
        self.hyd = nominal.hydraulics
        self.fit = fit_cylinders(nominal.dynamics, nominal.joint_range, nominal.hydraulics.swept, self.joints)

    def reset(self, t: float, meas: Measurement) -> None:
        self.state = PIDState(np.zeros(self.n), valve_step_state(self.gains.valve))

    def kernel(self) -> Kernel:
        return Kernel(pid_step, no_theta, (self.nominal.dynamics.chain, self.fit, self.hyd, self.gains), self.state)

    def update(self, t: float, meas: Measurement) -> np.ndarray:
        return pid_step(self.nominal.dynamics.chain, self.fit, self.hyd, self.gains, self.state,
                        np.asarray(meas.q, float), np.asarray(meas.qd, float), np.asarray(meas.P1, float),
                        np.asarray(meas.P2, float), meas.reference)
