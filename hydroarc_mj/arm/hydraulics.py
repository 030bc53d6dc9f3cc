"""Chamber-pressure dynamics of a single-rod cylinder behind a critically lapped valve.

Paper eqs. (5)-(8), with what a robust plant adds (docs/reference-arm.md section 3):

* orifice flow through the signed, smoothed root ``g(dP) = dP (dP^2 + dP_lam^2)^(-1/4)``: equal to
  ``sign(dP) sqrt(|dP|)`` to 2.5e-5 relative for ``|dP| >= 100 dP_lam``, linear (laminar) near zero,
  analytic everywhere (so reverse flow past Ps or below Pr is sound and dQ/dP stays finite);
* a cavitation floor: a chamber at or below ``P_vapour`` cannot lose more pressure; the flow this
  clamp discards is reported (:func:`discarded_flow`, integrated per cylinder in the state).

Optional plant effects, each off by default (``ArmParams``; docs/reference-arm.md, "Optional plant
effects"): servo-valve spool dynamics (:func:`spool_coefficients`, :func:`spool_step`,
:func:`spool_rates`), a spool deadband (:func:`valve_opening`), internal and external leakage, port
relief valves and entrained air (:func:`effective_bulk_modulus`), all in :func:`extended_rates`.
The transport delay of the valve is MuJoCo's actuator delay (``hydroarc_mj.arm.model``).

These are plain scalar functions on floats, compiled with numba; the MuJoCo callback, the scipy
reference ODE and the tests all call these same functions (one implementation of each equation).
Per-cylinder parameters travel as one packed row whose layout is :class:`CylinderParam`; the same
row is what the compiled MuJoCo model stores in ``actuator_user`` for each cylinder actuator.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from numba import njit


class CylinderParam(IntEnum):
    """Layout of one cylinder's packed parameter row (``MjModel.actuator_user[i]``), defined once.

    ``TAG`` marks an actuator as a hydroarc cylinder, so that the process-global callbacks leave any
    other user-dynamics actuator alone. ``L0`` is the pin distance at x = 0 [m]; ``coulomb`` the seal
    friction level [N]; the rest are the :class:`~hydroarc_mj.arm.params.ArmParams` fields of that name.
    """

    TAG = 0
    A1 = 1
    A2 = 2
    Vh1 = 3
    Vh2 = 4
    kq1 = 5
    kq2 = 6
    beta_e = 7
    Ps = 8
    Pr = 9
    L0 = 10
    P_vapour = 11
    dP_laminar = 12
    u_max = 13
    coulomb = 14
    coulomb_velocity = 15
    # optional plant effects (all zero: the paper's model). n_act: activations the actuator must have
    # (3 + spool_order, :class:`CylinderAct`); extended: 1 if any effect is on (the callbacks then take
    # the path with the effects, else the paper model's arithmetic exactly).
    n_act = 16
    extended = 17
    spool_order = 18        # 0 ideal valve, 1 first order, 2 second order
    spool_omega = 19        # [rad/s] natural frequency (second order) or 1 / time constant (first order)
    spool_damping = 20      # damping ratio (second order)
    spool_h = 21            # [s] the step the transition coefficients below were computed for
    spool_a11 = 22          # exact zero-order-hold transition over one step (spool_coefficients)
    spool_a12 = 23
    spool_a21 = 24
    spool_a22 = 25
    spool_b1 = 26
    spool_b2 = 27
    valve_deadband = 28     # [V] spool overlap
    valve_delay = 29        # [s] transport delay of the command (MuJoCo's actuator delay does the delaying)
    leakage_internal = 30   # [m^3/(s Pa)] across the piston
    leakage_external = 31   # [m^3/(s Pa)] from each chamber to tank
    relief_pressure = 32    # [Pa] port relief setting; 0: no relief valve
    relief_gain = 33        # [m^3/(s Pa)] relief flow per Pa above the setting; inf: ideal relief
    air_fraction = 34       # entrained air volume fraction at atmospheric pressure
    p_atm = 35              # [Pa] atmospheric pressure (absolute) of the air law
    # 1 for a cylinder (its chamber volumes change with x), 0 for a rotary motor (fixed volumes: its x,
    # the shaft angle, enters the pressure equations through the flow D xd only)
    swept = 36
    # 1: the rod force from the next-step pressures act + h act_dot and the spool's exact step transition
    # (MuJoCo's Euler and implicit integrators, which step the activations by explicit Euler); 0: the force from
    # the current pressures and the spool's continuous rates (RK4 integrates the activations with the rest)
    force_lead = 37


class CylinderAct(IntEnum):
    """Layout of one cylinder actuator's activations (``MjData.act[actuator_actadr[i] + k]``), defined once.

    ``P1``, ``P2``: chamber pressures [Pa]. ``V_cav``: volume the cavitation floor has discarded since
    the reset [m^3], both chambers together (:func:`discarded_flow`). With a spool (``spool_order``
    1 or 2): ``spool``, the spool position in volts of command; with a second-order spool also
    ``spool_rate``, the spool velocity divided by the natural frequency [V] (in volts, like the
    position, so that it stays inside the actuator's activation range, which MuJoCo applies to every
    activation of an actuator). An actuator has ``3 + spool_order`` activations.
    """

    P1 = 0
    P2 = 1
    V_cav = 2
    spool = 3
    spool_rate = 4


N_CYLINDER_PARAMS = len(CylinderParam)
N_BASE_ACT = 3  # P1, P2, V_cav
TAG = 7.02e7  # arbitrary marker value ("hydroarc")
P_ATM = 101325.0  # [Pa] atmospheric pressure (absolute) assumed by the entrained-air law (ISO 2533)
VALVE_MODELS = {"first_order": 1, "second_order": 2}


@njit(cache=True)
def signed_root(dp, dp_lam):
    """Smoothed signed square root of a pressure drop [sqrt(Pa)].

    >>> round(signed_root(1e6, 1e4), 3), round(signed_root(-4e6, 1e4), 3)   # sqrt 1000, -2000
    (999.975, -1999.997)
    """
    return dp / (dp * dp + dp_lam * dp_lam) ** 0.25


@njit(cache=True)
def chamber_volumes(x, A1, A2, Vh1, Vh2):
    """Bore- and rod-side volumes V1 = Vh1 + A1 x, V2 = Vh2 - A2 x [m^3] (eq. 5)."""
    return Vh1 + A1 * x, Vh2 - A2 * x


@njit(cache=True)
def chamber_flows(u, P1, P2, kq1, kq2, Ps, Pr, dp_lam):
    """Valve flows (Q1 into the bore side, Q2 out of the rod side) [m^3/s], eqs. (6)-(8).

    u >= 0 connects chamber 1 to supply and chamber 2 to tank; u < 0 the other way round.
    """
    if u >= 0.0:
        Q1 = kq1 * u * signed_root(Ps - P1, dp_lam)
        Q2 = kq2 * u * signed_root(P2 - Pr, dp_lam)
    else:
        Q1 = kq1 * u * signed_root(P1 - Pr, dp_lam)
        Q2 = kq2 * u * signed_root(Ps - P2, dp_lam)
    return Q1, Q2


@njit(cache=True)
def saturate(u, u_max):
    """u clipped to +-u_max."""
    if u > u_max:
        return u_max
    if u < -u_max:
        return -u_max
    return u


@njit(cache=True)
def ideal_rates(u, P1, P2, x, xd, A1, A2, Vh1, Vh2, kq1, kq2, beta_e, Ps, Pr, dp_lam, u_max):
    """(dP1/dt, dP2/dt, V1, V2) of eq. (5) before the cavitation floor, valve command saturated."""
    u = saturate(u, u_max)
    V1, V2 = chamber_volumes(x, A1, A2, Vh1, Vh2)
    Q1, Q2 = chamber_flows(u, P1, P2, kq1, kq2, Ps, Pr, dp_lam)
    dP1 = beta_e / V1 * (-A1 * xd + Q1)
    dP2 = beta_e / V2 * (A2 * xd - Q2)
    return dP1, dP2, V1, V2


@njit(cache=True)
def floor_rate(P, rate, P_vap):
    """Cavitation floor: a chamber at vapour pressure cannot be pulled lower (rate 0 if negative there)."""
    if P <= P_vap and rate < 0.0:
        return 0.0
    return rate


@njit(cache=True)
def pressure_rates(u, P1, P2, x, xd, A1, A2, Vh1, Vh2, kq1, kq2, beta_e, Ps, Pr, P_vap, dp_lam, u_max):
    """dP1/dt, dP2/dt [Pa/s] of one cylinder (eq. 5), valve command saturated at +-u_max."""
    dP1, dP2, _, _ = ideal_rates(u, P1, P2, x, xd, A1, A2, Vh1, Vh2, kq1, kq2, beta_e, Ps, Pr, dp_lam, u_max)
    return floor_rate(P1, dP1, P_vap), floor_rate(P2, dP2, P_vap)


@njit(cache=True)
def discarded_flow(P, rate_raw, rate, V, beta, P_vap, h):
    """Flow the cavitation floor discards from one chamber [m^3/s] (>= 0).

    Two parts: the net outflow V/beta (rate - rate_raw) that :func:`floor_rate` drops while the
    chamber is at the floor, and, for an explicit step of h > 0 s, the part of the step
    P + h rate that the activation range (the floor) will cut off, V/beta (P_vap - (P + h rate)) / h.
    Integrated over a run, it is the volume that a mass-conserving model would have had to supply
    (vapour and released air filling the cavity).
    """
    q = 0.0
    if rate != rate_raw:
        q = V / beta * (rate - rate_raw)
    if h > 0.0:
        nxt = P + h * rate
        if nxt < P_vap:
            q += V / beta * (P_vap - nxt) / h
    return q


# ----------------------------------------------------------------------------- optional plant effects
@njit(cache=True)
def effective_bulk_modulus(P, beta_e, air, p_atm):
    """Effective bulk modulus [Pa] of oil with entrained air, at gauge pressure P.

    Isothermal air (Boyle: V_air = air V p_atm / p, p = P + p_atm absolute) mixed with oil of bulk
    modulus beta_e; the mixture's compliance is the volume-weighted sum of the two, the mixture rule
    of Merritt (*Hydraulic Control Systems*, Wiley 1967, sec. 2.5) with an isothermal gas (bulk modulus
    p), as in Jelali & Kroll (*Hydraulic Servo-systems*, Springer 2003, sec. 3.2):

        beta(p) = (1 - a + a p_atm / p) / ((1 - a) / beta_e + a p_atm / p^2)

    a is the air volume fraction at atmospheric pressure. beta -> beta_e for a -> 0 or p >> p_atm
    (at 6.9 MPa and a = 1 %: 0.7 % below beta_e), beta ~ p / a near atmospheric pressure.
    """
    if air == 0.0:
        return beta_e
    p = P + p_atm
    if p < 1.0:
        p = 1.0  # the law needs p > 0 absolute (the cavitation floor is above it: ArmParams checks)
    r = air * p_atm / p
    return (1.0 - air + r) / ((1.0 - air) / beta_e + r / p)


@njit(cache=True)
def valve_opening(x, deadband):
    """Spool opening of an overlapped spool [V]: zero within +-deadband, shifted by it outside."""
    if x > deadband:
        return x - deadband
    if x < -deadband:
        return x + deadband
    return 0.0


@njit(cache=True)
def spool_coefficients(order, omega, zeta, h):
    """Exact zero-order-hold discretization of the spool over one step h: (a11, a12, a21, a22, b1, b2).

    First order (order 1): x' = omega (u - x); x(t+h) = a11 x + b1 u with a11 = exp(-omega h).
    Second order (order 2), state (x, z) with z = x' / omega:
    x' = omega z, z' = omega (u - x) - 2 zeta omega z, i.e. s' = omega F s + omega g u with
    F = [[0, 1], [-1, -2 zeta]], g = [0, 1]; (x, z)(t+h) = exp(F tau) (x, z) + (I - exp(F tau)) [u, 0]
    with tau = omega h (F^-1 g = [-1, 0]). exp(F tau) = ec I + es tau (F + zeta I) by Cayley-Hamilton,
    ec = exp(-zeta tau) cosh(q tau), es = exp(-zeta tau) sinh(q tau) / (q tau), q^2 = zeta^2 - 1,
    written so that nothing overflows or cancels for any zeta > 0 and any tau (a 1 MHz spool on a
    0.1 ms step: tau ~ 800, exp(F tau) ~ 0, the spool follows the command within the step).
    """
    tau = omega * h
    if order == 1:
        a = np.exp(-tau)
        return a, 0.0, 0.0, 0.0, 1.0 - a, 0.0
    q2 = zeta * zeta - 1.0
    if q2 > 0.0:
        q = np.sqrt(q2)
        y = q * tau
        fast = np.exp((q - zeta) * tau)  # the slower-decaying mode
        if y > 20.0:
            ec = 0.5 * fast
            es = ec / y
        else:
            slow = np.exp(-(q + zeta) * tau)
            ec = 0.5 * (fast + slow)
            es = slow * np.expm1(2.0 * y) / (2.0 * y)
    elif q2 < 0.0:
        w = np.sqrt(-q2) * tau
        e = np.exp(-zeta * tau)
        ec = e * np.cos(w)
        es = e * (np.sin(w) / w if w > 1e-8 else 1.0)
    else:
        ec = np.exp(-tau)
        es = ec
    a11 = ec + es * tau * zeta
    a12 = es * tau
    a21 = -a12
    a22 = ec - es * tau * zeta
    return a11, a12, a21, a22, 1.0 - a11, -a21


@njit(cache=True)
def spool_step(order, x, z, u, a11, a12, a21, a22, b1, b2, u_max):
    """Spool state (x, z) one step later under the held, saturated command u, from the exact
    transition (:func:`spool_coefficients`); the spool stops at +-u_max (its velocity there set to 0
    if it points outward)."""
    if order == 1:
        xn = a11 * x + b1 * u
        zn = 0.0
    else:
        xn = a11 * x + a12 * z + b1 * u
        zn = a21 * x + a22 * z + b2 * u
    if xn > u_max:
        xn = u_max
        if zn > 0.0:
            zn = 0.0
    elif xn < -u_max:
        xn = -u_max
        if zn < 0.0:
            zn = 0.0
    return xn, zn


@njit(cache=True)
def spool_rates(order, omega, zeta, x, z, u):
    """(dx/dt, dz/dt) of the spool in continuous time (the scipy reference ODE); z = x' / omega."""
    if order == 1:
        return omega * (u - x), 0.0
    return omega * z, omega * (u - x) - 2.0 * zeta * omega * z


@njit(cache=True)
def extended_rates(opening, P1, P2, x, xd, A1, A2, Vh1, Vh2, kq1, kq2, beta_e, Ps, Pr, dp_lam,
                   C_int, C_ext, P_relief, g_relief, air, p_atm):
    """(dP1/dt, dP2/dt, V1, V2, beta1, beta2) of one cylinder with the optional effects, before the
    cavitation floor and the relief ceiling.

    opening: the valve opening in volts (spool position, saturated, less the deadband). Net flows into
    the chambers [m^3/s]:

        q1 = -A1 xd + Q1 - C_int (P1 - P2) - C_ext (P1 - Pr) - g_relief max(P1 - P_relief, 0)
        q2 =  A2 xd - Q2 + C_int (P1 - P2) - C_ext (P2 - Pr) - g_relief max(P2 - P_relief, 0)
        dPj/dt = beta(Pj) / Vj qj,   beta = effective_bulk_modulus

    The relief term is there for a finite gain and P_relief > 0 (an ideal relief, inf gain, is the
    ceiling :func:`ceiling_rate` plus the activation range instead).
    """
    V1, V2 = chamber_volumes(x, A1, A2, Vh1, Vh2)
    Q1, Q2 = chamber_flows(opening, P1, P2, kq1, kq2, Ps, Pr, dp_lam)
    qi = C_int * (P1 - P2)
    q1 = -A1 * xd + Q1 - qi - C_ext * (P1 - Pr)
    q2 = A2 * xd - Q2 + qi - C_ext * (P2 - Pr)
    if P_relief > 0.0 and g_relief < np.inf:
        if P1 > P_relief:
            q1 -= g_relief * (P1 - P_relief)
        if P2 > P_relief:
            q2 -= g_relief * (P2 - P_relief)
    b1 = effective_bulk_modulus(P1, beta_e, air, p_atm)
    b2 = effective_bulk_modulus(P2, beta_e, air, p_atm)
    return b1 / V1 * q1, b2 / V2 * q2, V1, V2, b1, b2


@njit(cache=True)
def ceiling_rate(P, rate, P_relief, g_relief):
    """Ideal relief valve (P_relief > 0, infinite gain): a chamber at the setting cannot gain pressure."""
    if P_relief > 0.0 and g_relief == np.inf and P >= P_relief and rate > 0.0:
        return 0.0
    return rate


@njit(cache=True)
def cylinder_rates(prm, opening, P1, P2, x, xd, h):
    """Chamber-pressure rates with every option of the packed row prm, and the discarded flow.

    Returns (dP1/dt, dP2/dt, q_cav): floor and ceiling applied; q_cav the flow the cavitation floor
    discards [m^3/s] (:func:`discarded_flow`, for a step h; h = 0 for a continuous-time caller).
    """
    P = CylinderParam
    r1, r2, V1, V2, b1, b2 = extended_rates(
        opening, P1, P2, x, xd, prm[P.A1], prm[P.A2], prm[P.Vh1], prm[P.Vh2], prm[P.kq1], prm[P.kq2],
        prm[P.beta_e], prm[P.Ps], prm[P.Pr], prm[P.dP_laminar], prm[P.leakage_internal],
        prm[P.leakage_external], prm[P.relief_pressure], prm[P.relief_gain], prm[P.air_fraction], prm[P.p_atm])
    P_vap = prm[P.P_vapour]
    d1 = ceiling_rate(P1, floor_rate(P1, r1, P_vap), prm[P.relief_pressure], prm[P.relief_gain])
    d2 = ceiling_rate(P2, floor_rate(P2, r2, P_vap), prm[P.relief_pressure], prm[P.relief_gain])
    q = discarded_flow(P1, r1, floor_rate(P1, r1, P_vap), V1, b1, P_vap, h) \
        + discarded_flow(P2, r2, floor_rate(P2, r2, P_vap), V2, b2, P_vap, h)
    return d1, d2, q


@njit(cache=True)
def paper_rates(prm, u, P1, P2, x, xd, h):
    """(dP1/dt, dP2/dt, q_cav) of the paper's model (no optional effect) from a packed row: exactly
    :func:`pressure_rates`' arithmetic, and the flow the cavitation floor discards (step h, 0 for a
    continuous-time caller)."""
    P = CylinderParam
    beta_e, P_vap = prm[P.beta_e], prm[P.P_vapour]
    r1, r2, V1, V2 = ideal_rates(u, P1, P2, x, xd, prm[P.A1], prm[P.A2], prm[P.Vh1], prm[P.Vh2], prm[P.kq1],
                                 prm[P.kq2], beta_e, prm[P.Ps], prm[P.Pr], prm[P.dP_laminar], prm[P.u_max])
    d1 = floor_rate(P1, r1, P_vap)
    d2 = floor_rate(P2, r2, P_vap)
    q = discarded_flow(P1, r1, d1, V1, beta_e, P_vap, h) + discarded_flow(P2, r2, d2, V2, beta_e, P_vap, h)
    return d1, d2, q


@njit(cache=True)
def cylinder_force(P1, P2, A1, A2):
    """Rod force A1 P1 - A2 P2 [N] (the paper's P_L)."""
    return A1 * P1 - A2 * P2


@njit(cache=True)
def seal_friction(xd, Fc, v_c):
    """Coulomb seal friction opposing the rod velocity [N], smoothed: Fc tanh(xd / v_c).

    A smooth law (rather than MuJoCo's frictionloss constraint) so that the plant converges with its
    step like the rest of the ODE and the scipy reference integrates the same equation. With
    v_c = 1 mm/s the force is within 2% of Fc above 2.3 mm/s (peak rod speeds are ~0.2 m/s).
    """
    return Fc * np.tanh(xd / v_c)


def spool_order(params) -> int:
    """0 for the ideal valve (valve_bandwidth_hz = 0), else 1 or 2 (valve_model)."""
    return 0 if params.valve_bandwidth_hz == 0 else VALVE_MODELS[params.valve_model]


def spool_omega(params) -> float:
    """[rad/s] 2 pi valve_bandwidth_hz: the natural frequency (second order) or 1 / time constant
    (first order, -3 dB at the bandwidth)."""
    return 2.0 * np.pi * params.valve_bandwidth_hz


def uses_plant_effects(params) -> bool:
    """True if any optional plant effect is on (the callbacks then take the extended path)."""
    return bool(spool_order(params) or params.valve_delay > 0 or params.valve_deadband > 0
                or np.any(params.leakage_internal > 0) or np.any(params.leakage_external > 0)
                or params.relief_pressure > 0 or params.air_fraction > 0)


def pack_params(params, L0, coulomb, timestep, force_lead: float = 1.0) -> np.ndarray:
    """(n, N_CYLINDER_PARAMS) packed rows (:class:`CylinderParam`) from an ArmParams, the x = 0
    lengths L0 [m], the Coulomb friction levels [N], the plant step [s] (for the spool's exact
    transition coefficients) and the integrator's ``force_lead`` (1 for MuJoCo's Euler and implicit
    integrators, 0 for RK4; :class:`CylinderParam`)."""
    P = CylinderParam
    out = np.zeros((params.n, N_CYLINDER_PARAMS))
    order = spool_order(params)
    omega = spool_omega(params)
    derived = {P.TAG: TAG, P.L0: L0, P.coulomb: coulomb, P.n_act: N_BASE_ACT + order,
               P.extended: float(uses_plant_effects(params)), P.spool_order: order, P.spool_omega: omega,
               P.spool_damping: params.valve_damping, P.spool_h: timestep, P.p_atm: P_ATM, P.swept: params.swept,
               P.force_lead: float(force_lead)}
    if order:
        coeffs = spool_coefficients(order, omega, params.valve_damping, timestep)
        for field, value in zip((P.spool_a11, P.spool_a12, P.spool_a21, P.spool_a22, P.spool_b1, P.spool_b2),
                                coeffs):
            derived[field] = value
    for field in CylinderParam:
        if field in derived:
            out[:, field] = derived[field]
        elif field.name.startswith("spool_"):
            out[:, field] = 0.0
        else:
            out[:, field] = getattr(params, field.name)
    return out
