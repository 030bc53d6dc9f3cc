"""The spool as one more design step: the valve-aware end of the backstepping, the ARC laws and the PID.

The laws' step 2 ends in the desired valve opening x_d = u(Q_Ld) of eq. (23): the command an ideal valve
would need. A real servo valve's spool follows its command with a lag; where the controller's nominal model
has one (``nominal.params.valve_bandwidth_hz`` > 0, with ``valve_damping`` and ``valve_model``) the spool
position x_v becomes step 2's virtual control and this step computes the command from the spool model
(docs/controllers.md, "The valve step"):

first order, x_v' = w (u - x_v) (w = 2 pi bandwidth):
    z4 = x^_v - x_d,                     u = x^_v + (x_d' - k4 z4) / w;
second order, x_v' = w z, z' = w (u - x_v) - 2 zeta w z (z = x_v' / w, the plant's own state):
    z4 = x^_v - x_d,  z_d = (x_d' - k4 z4) / w,  z5 = z^ - z_d,
    u = x^_v + 2 zeta z^ + (z_d' - k5 z5) / w.

x^_v, z^ are the nominal spool driven by the commands the valve really got (saturated at +-u_max),
stepped over the controller period by the plant's exact zero-order-hold transition
(:func:`hydroarc_mj.arm.hydraulics.spool_coefficients`): the spool is not measured. With the model exact,
z4' = -k4 z4 and z5' = -k5 z5 - (what the step-3 error leaves); x^_v then follows x_d and u is the spool
model's inverse, u = x_d + x_d'/w (first order), x_d + 2 zeta x_d'/w + x_d''/w^2 (second order), at
the frequencies below the derivative filters. The derivatives x_d' and z_d' are the backward differences
over one period, low-passed with time constant ``valve_filter`` (dynamic surface control's filter, which
keeps the second difference of noisy measurements out of the command). The lead costs noise: white noise on x_d
leaves the step 29 times larger with the defaults; a tuning told of the valve searches the filter and the two
rates (:data:`VALVE_SEARCH_SPACE`) to trade the two. Sampled at dt, k4 and k5 are capped at 1/dt and 2/dt (the
sampled spool loop then stays inside the unit circle), and a nominal spool faster than w dt = 2 is taken as ideal
(it settles within about a period).

The bandwidth is uncertain (a relative error |w_true / w - 1| <= ``bandwidth_error``): the true spool
then leaves the model by e = x_v - x^_v, driven by (w_true - w)(u - x^_v) in the channel the command enters,
with |e| <= bandwidth_error / (1 - bandwidth_error) sup|u - x^_v| (first order; the second order's bound has the
same form), a load flow (dQ_L/du) e that step 2 does not know. The robust term is on the command, with that
drive's amplitude and step 2's own error z3 = P_L - P_Ld for its sign:
    u <- u - bandwidth_error |u - x^_v| tanh(z3 / eps3),
which opposes the flow error wherever |z3| >> eps3 [N] (a smooth sign: no switching at z3 = 0). It comes after
the derivatives: in the spool target, where an earlier form had it, the backward differences differentiate its
switching and the inverse's lead multiplies it, by about (1 - pole) / (w dt) per sample (10 at 10 Hz with the
1 ms filter), and on a 10 Hz spool that drove every valve into chatter (docs/controllers.md, "The valve step").

Told of the spool's deadband db (``valve_deadband`` [V], an overlap: the valve opens by x_v - db sign(x_v) past it)
the step aims the spool at the opening's inverse, s_d = x_d + db tanh(x_d / (:data:`DEADBAND_SMOOTHING` db)) in
place of x_d: within 2.3e-7 db of the exact inverse x_d + db sign(x_d) for |x_d| >= 2 db, and smooth through 0 (a
sign would throw the spool across the overlap on every noise crossing), at the price of a residual deadband: the
valve stays closed for |x_d| < 0.246 db. Told of a transport delay d (``valve_delay`` [s]: the command reaches the
spool d later) it aims at the opening a delay ahead, x_d + d x_d' (x_d' the backward difference, unfiltered: the
derivative filter's lag of ``valve_filter`` would put the prediction late, which measured worse than none; taken
before the deadband's inverse, whose steep middle it would overshoot): the nominal spool model, driven by the
commands as they are sent, is the spool as it will be d later, so z4 compares the two at one time (the first-order
prediction of a Smith predictor, for the valve's part of the loop only: the pressures and the motion are still fed
back late).

The PID ends in the same step with z3 = 0 and no robust term (it has no step 2 and no P_Ld); its command is its
x_d. With an ideal valve in the nominal model (order 0, no deadband, no delay) :func:`valve_step` returns the law's own
command array untouched: the laws are then what they were, bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from hydroarc_mj.arm.hydraulics import VALVE_MODELS, saturate, spool_coefficients, spool_step
from hydroarc_mj.control.controller import Gain

#: the valve step's options and defaults: the spool errors' rates k4, k5 in units of the nominal spool's w,
#: the derivative filters' time constant [s], the relative bandwidth error the robust term covers, and its
#: z3 scale in units of the actuator's A1 Ps
VALVE_STEP_DEFAULTS = dict(valve_k4=1.0, valve_k5=4.0, valve_filter=1e-3, valve_bandwidth_error=0.2,
                           valve_eps=0.01)
#: what a tuning searches of the valve step where the controller is told of a valve (:func:`valve_space`): the
#: derivative filter and the two rates (they trade the spool inverse's lead against the sensor noise it
#: amplifies) and the robust term's bandwidth error
VALVE_SEARCH_SPACE = dict(valve_filter=Gain(5e-4, 2e-2), valve_k4=Gain(0.2, 1.5), valve_k5=Gain(1.0, 6.0),
                          valve_bandwidth_error=Gain(0.0, 0.5, log=False))

#: the caps k4 dt and k5 dt that keep the sampled spool loop stable at any bandwidth it takes
K4_DT, K5_DT = 1.0, 2.0
#: the largest w dt the step takes (318 Hz at 1 kHz): a faster nominal spool is taken as ideal
FAST_SPOOL_DT = 2.0
#: the deadband inverse's smoothing width in units of the deadband (its slope through 0 is 1 + 1 / this = 5)
DEADBAND_SMOOTHING = 0.25


class ValveStep(NamedTuple):
    """The valve step's constants (order 0: the nominal valve is ideal and the step does nothing)."""

    order: int          # 0 ideal, 1 first order, 2 second order
    omega: float        # [rad/s] the nominal spool's w
    zeta: float         # its damping ratio (second order)
    a11: float          # the spool's exact transition over one controller period (spool_coefficients)
    a12: float
    a21: float
    a22: float
    b1: float
    b2: float
    k4: float           # [1/s] rate of z4
    k5: float           # [1/s] rate of z5
    filt: float         # exp(-dt / filter_s): the derivative filters' pole per period (0: unfiltered)
    delta: float        # the relative bandwidth error the robust term covers
    eps: np.ndarray     # (n,) [N] the robust term's z3 scale
    u_max: float        # [V]
    dt: float           # [s] the controller period
    deadband: float     # [V] the spool's deadband the step inverts (0: none)
    delay: float        # [s] the command's transport delay the step predicts over (0: none)


class ValveStepState(NamedTuple):
    """The spool model and the derivative filters, advanced in place each sample."""

    spool: np.ndarray   # (2, n) x^_v [V], z^ [V] (z = x_v' / w)
    last: np.ndarray    # (3, n) the previous sample's spool target, z_d and opening target [V]
    rate: np.ndarray    # (3, n) their filtered rates [V/s]
    samples: np.ndarray  # (1,) samples since reset (the first has no backward difference)


def valve_step_constants(nominal, dt: float, valve_k4=VALVE_STEP_DEFAULTS["valve_k4"],
                         valve_k5=VALVE_STEP_DEFAULTS["valve_k5"], valve_filter=VALVE_STEP_DEFAULTS["valve_filter"],
                         valve_bandwidth_error=VALVE_STEP_DEFAULTS["valve_bandwidth_error"],
                         valve_eps=VALVE_STEP_DEFAULTS["valve_eps"]) -> ValveStep:
    """The valve step of a nominal model at controller period ``dt``: order 0 where its spool is ideal, else
    the nominal spool (``valve_bandwidth_hz``, ``valve_damping``, ``valve_model``) with these options, each
    checked (a ValueError naming the option and its range); the nominal ``valve_deadband`` and ``valve_delay``
    (0: none) at any order."""
    for name, value, low in (("valve_k4", valve_k4, 0.0), ("valve_k5", valve_k5, 0.0),
                             ("valve_eps", valve_eps, 0.0)):
        if not (np.isfinite(value) and value > low):
            raise ValueError(f"controller option {name} must be a finite number > {low:g}; got {value!r}")
    if not (np.isfinite(valve_filter) and valve_filter >= 0):
        raise ValueError(f"controller option valve_filter must be >= 0 s (0: unfiltered); got {valve_filter!r}")
    if not (np.isfinite(valve_bandwidth_error) and 0 <= valve_bandwidth_error < 1):
        raise ValueError(f"controller option valve_bandwidth_error must be in [0, 1); got {valve_bandwidth_error!r}")
    p = nominal.params
    hyd = nominal.hydraulics
    omega = 2.0 * np.pi * p.valve_bandwidth_hz
    # a spool faster than FAST_SPOOL_DT / dt settles within about a period: the held command is its opening
    order = 0 if (p.valve_bandwidth_hz == 0 or omega * dt > FAST_SPOOL_DT) else VALVE_MODELS[p.valve_model]
    zeta = float(p.valve_damping) if order else 0.0
    coeffs = spool_coefficients(order, omega, zeta, dt) if order else (0.0,) * 6
    filt = float(np.exp(-dt / valve_filter)) if valve_filter > 0 else 0.0
    eps = float(valve_eps) * np.abs(np.asarray(hyd.A1, float)) * hyd.Ps
    # the law is written in continuous time; stepped at dt its spool loop stays inside the unit circle while
    # k4 dt <= 1 and k5 dt <= 2 (docs/controllers.md, "The valve step": the loop's spectral radius, 20-1000 Hz)
    k4 = min(float(valve_k4) * omega, K4_DT / dt)
    k5 = min(float(valve_k5) * omega, K5_DT / dt)
    return ValveStep(order, float(omega), zeta, *map(float, coeffs), k4, k5, filt,
                     float(valve_bandwidth_error), eps, float(hyd.u_max), float(dt), float(p.valve_deadband),
                     float(p.valve_delay))


def valve_space(space: dict, nominal) -> dict:
    """A valve-aware law's search space with :data:`VALVE_SEARCH_SPACE` where the nominal model has a valve."""
    if nominal.params.valve_bandwidth_hz == 0:
        return space
    return {**space, **VALVE_SEARCH_SPACE}


def valve_step_state(vs: ValveStep) -> ValveStepState:
    """The valve step's state at the start of a run: the spool at rest at 0 V (as the plant's)."""
    n = vs.eps.shape[0]
    return ValveStepState(np.zeros((2, n)), np.zeros((3, n)), np.zeros((3, n)), np.zeros(1))


@njit(cache=True)
def filtered_rate(vs, st, row, i, value, pole):
    """The backward difference of ``value`` (row 0: the spool target, 1: z_d, 2: the opening target before the
    deadband's inverse) for actuator i, low-passed with ``pole`` per period (0: unfiltered); keeps value."""
    if st.samples[0] > 0.0:
        raw = (value - st.last[row, i]) / vs.dt
        st.rate[row, i] = pole * st.rate[row, i] + (1.0 - pole) * raw
    st.last[row, i] = value
    return st.rate[row, i]


@njit(cache=True)
def spool_target(vs, opening):
    """The spool position that opens the valve by ``opening`` [V] past the deadband ``vs.deadband`` > 0 (smoothed
    through 0)."""
    return opening + vs.deadband * np.tanh(opening / (DEADBAND_SMOOTHING * vs.deadband))


@njit(cache=True)
def valve_step(vs, st, xd, z3):
    """The valve command from the law's desired opening ``xd`` (n,) [V] and step 2's error ``z3`` (n,) [N];
    advances ``st`` (the spool model under the command sent). An ideal spool with no deadband and no delay:
    ``xd`` itself, untouched."""
    if vs.order == 0 and vs.deadband == 0.0 and vs.delay == 0.0:
        return xd
    n = xd.shape[0]
    u = np.empty(n)
    w = vs.omega
    for i in range(n):
        x, z = st.spool[0, i], st.spool[1, i]
        target = saturate(xd[i], vs.u_max)
        if vs.delay > 0.0:
            target = saturate(target + vs.delay * filtered_rate(vs, st, 2, i, target, 0.0), vs.u_max)
        if vs.deadband > 0.0:
            target = saturate(spool_target(vs, target), vs.u_max)
        r1 = filtered_rate(vs, st, 0, i, target, vs.filt)
        z4 = x - target
        if vs.order == 0:
            ui = target
        elif vs.order == 1:
            ui = x + (r1 - vs.k4 * z4) / w
        else:
            zd = (r1 - vs.k4 * z4) / w
            r2 = filtered_rate(vs, st, 1, i, zd, vs.filt)
            ui = x + 2.0 * vs.zeta * z + (r2 - vs.k5 * (z - zd)) / w
        if vs.order > 0 and vs.delta > 0.0:
            # the robust term on the command itself, after the derivatives: in the target their lead would
            # multiply its switching (module docstring)
            ui -= vs.delta * abs(ui - x) * np.tanh(z3[i] / vs.eps[i])
        ui = saturate(ui, vs.u_max)
        u[i] = ui
        if vs.order > 0:
            st.spool[0, i], st.spool[1, i] = spool_step(vs.order, x, z, ui, vs.a11, vs.a12, vs.a21, vs.a22,
                                                        vs.b1, vs.b2, vs.u_max)
    st.samples[0] += 1.0
    return u
