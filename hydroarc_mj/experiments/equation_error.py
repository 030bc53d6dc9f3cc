"""The equation-error stage of ``hydroarc identify``: the pressure and motion equations regressed on a log.

Where a log has the chamber pressures, two of the plant's equations are linear in several parameters once
the logged signals and their derivatives are put in. Per actuator i and chamber (the model of
:func:`hydroarc_mj.arm.hydraulics.extended_rates`, with the valve's opening o computed from the logged
commands through the believed delay, spool and deadband):

    dP1/dt = beta_e [ (-A1 xd - C_ext (P1 - Pr)) / V1 + s Q1(o, P1) / V1 - C_int (P1 - P2) / V1 ]
    dP2/dt = beta_e [ ( A2 xd - C_ext (P2 - Pr)) / V2 - s Q2(o, P2) / V2 + C_int (P1 - P2) / V2 ]

with s the flow-gain scale: linear in (beta_e, beta_e s, beta_e C_int,i) where beta_e is fitted, in (s, C_int,i)
where it is not. Per joint (the rigid-body model of :class:`~hydroarc_mj.arm.dynamics.ArmDynamics`, linear in
the payload m):

    (dx/dq)^T (A1 P1 - A2 P2) - (M_c qdd + C_c qd + G_c)
        = m (M_L qdd + C_L qd + G_L) + (dx/dq)^T (Fc tanh(xd / v_c) + b xd)

linear in the payload, the Coulomb levels Fc,i and the viscous coefficients b_i. A field that is not fitted
keeps its believed value and moves to the known side.

The derivatives come from a Savitzky-Golay filter (cubic): dP/dt as the filter's derivative of the logged
pressures; the velocities and accelerations as its first and second derivatives of the logged q, also where
qd is logged (on the excavator's noise case, 5e-5 rad on q against 5e-3 rad/s on qd, the velocity sensor's
noise in the -A xd column biased beta_e by -45 %, the derivative of q's by -2 %); and every regressor column
(computed sample by sample from the logged signals) through the same filter, so that both sides of each
equation are smoothed alike. Each equation is solved at every window of :data:`WINDOWS_S` and the one that
leaves the least of it unexplained is kept (a short window keeps the noise, a long one smooths the dynamics
away: 50-100 ms on the paper arm's noisy log, 400 ms on the slower excavator's). Each equation's rows are
divided by the RMS of their left side (every actuator and chamber weighs the same), the samples near a stroke
end, at the cavitation floor or above a relief setting are left out, and ``numpy.linalg.lstsq`` solves the
stacked rows (columns scaled to unit norm). Standard errors: the cluster-robust sandwich over blocks of
:data:`BLOCK_S` seconds (the filter correlates neighbouring rows), carried to (s, C_int) from
(beta_e s, beta_e C_int) by the delta method.

The values are the output-error stage's starting point (:mod:`hydroarc_mj.experiments.identify`); they are
biased where the model's assumptions fail (a disturbance torque the log does not hold, entrained air, which
makes the bulk modulus depend on pressure: the pressure equation is then not used for beta_e).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
from numba import njit

from hydroarc_mj.arm import hydraulics
from hydroarc_mj.arm.dynamics import (
    ArmDynamics,
    christoffel_matrix,
    cylinder_geometry,
    mass_gravity_terms,
    mass_matrix_derivatives,
)
from hydroarc_mj.arm.model import ModelIds, stroke_ends

WINDOWS_S = (0.025, 0.05, 0.1, 0.2, 0.4)   # [s] the Savitzky-Golay windows tried
SMOOTH_ORDER = 3
BLOCK_S = 0.1          # [s] the blocks of rows taken as independent for the standard errors
END_MARGIN = 2e-3      # [m or rad of x] samples closer than this to a stroke end are left out
PRESSURE_FIELDS = ("beta_e", "flow_gain_scale", "leakage_internal")
MOTION_FIELDS = ("payload", "coulomb_friction", "viscous_friction")
FIELDS = PRESSURE_FIELDS + MOTION_FIELDS


@dataclasses.dataclass(frozen=True)
class Estimate:
    """One parameter from the equation error: its label, value and standard error, and which equation."""

    label: str
    value: float
    std_error: float
    equation: str


@dataclasses.dataclass(frozen=True)
class EquationFit:
    """The equation-error stage: an estimate per parameter it determines, and per equation how many rows it
    used and the share of its left side's variance the fit leaves (the residual's over the left side's)."""

    estimates: dict[str, Estimate]
    rows: dict[str, int]
    unexplained: dict[str, float]
    window_s: dict[str, float]
    notes: list[str]


def spool_positions(u: np.ndarray, params, n_sub: int, h: float) -> np.ndarray:
    """(n n_sub, actuators) the valve's spool position [V] at the end of every plant step of a log: the logged
    commands (held over a sample, saturated) through the believed delay (whole plant steps) and spool (its
    exact step transition, as the plant has it); the command itself for an ideal valve."""
    na = u.shape[1]
    steps = np.repeat(np.clip(u, -params.u_max, params.u_max), n_sub, axis=0)       # command of each plant step
    delay = int(round(params.valve_delay / h))
    if delay:
        steps = np.concatenate([np.zeros((delay, na)), steps[:-delay]])
    order = hydraulics.spool_order(params)
    if not order:
        return steps
    coeffs = hydraulics.spool_coefficients(order, hydraulics.spool_omega(params), params.valve_damping, h)
    return spool_track(order, np.ascontiguousarray(steps), *coeffs, params.u_max)


@njit(cache=True)
def spool_track(order, steps, a11, a12, a21, a22, b1, b2, u_max):
    """The spool position after each plant step under the held commands ``steps``, from rest
    (:func:`hydroarc_mj.arm.hydraulics.spool_step`, the plant's own transition)."""
    pos = np.empty_like(steps)
    for i in range(steps.shape[1]):
        x, z = 0.0, 0.0
        for k in range(steps.shape[0]):
            x, z = hydraulics.spool_step(order, x, z, steps[k, i], a11, a12, a21, a22, b1, b2, u_max)
            pos[k, i] = x
    return pos


@njit(cache=True)
def openings(pos, deadband):
    """The opening [V] of every spool position (:func:`hydroarc_mj.arm.hydraulics.valve_opening`)."""
    out = np.empty_like(pos)
    for k in range(pos.shape[0]):
        for i in range(pos.shape[1]):
            out[k, i] = hydraulics.valve_opening(pos[k, i], deadband)
    return out


def valve_openings(u: np.ndarray, params, n_sub: int, h: float) -> np.ndarray:
    """(n, actuators) the valve opening [V] about each sample time: the spool positions
    (:func:`spool_positions`) less the believed deadband; the value at sample k is the mean of the openings of
    the plant step before it and the plant step after it (the command changes at a sample; a plant step's flow
    uses the spool position at its end)."""
    opening = openings(spool_positions(u, params, n_sub, h), params.valve_deadband)
    after = opening[::n_sub]
    before = np.concatenate([after[:1], opening[n_sub - 1::n_sub][:-1]])
    return 0.5 * (before + after)


def orifice_flows(o, P1, P2, params):
    """(Q1, Q2) [m^3/s] of eqs. (6)-(8) per sample and actuator at the believed flow gains (the plant's own
    :func:`hydroarc_mj.arm.hydraulics.chamber_flows`)."""
    vec = lambda v: np.ascontiguousarray(np.broadcast_to(np.asarray(v, float), (o.shape[1],)))
    return flow_table(np.ascontiguousarray(o, float), np.ascontiguousarray(P1, float), np.ascontiguousarray(P2, float),
                      vec(params.kq1), vec(params.kq2), params.Ps, params.Pr, params.dP_laminar)


@njit(cache=True)
def flow_table(o, P1, P2, kq1, kq2, Ps, Pr, dp_lam):
    Q1 = np.empty_like(o)
    Q2 = np.empty_like(o)
    for k in range(o.shape[0]):
        for i in range(o.shape[1]):
            Q1[k, i], Q2[k, i] = hydraulics.chamber_flows(o[k, i], P1[k, i], P2[k, i], kq1[i], kq2[i], Ps, Pr, dp_lam)
    return Q1, Q2


def sandwich(X: np.ndarray, r: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """Cluster-robust covariance of an OLS fit: (X^T X)^-1 (sum_b X_b^T r_b r_b^T X_b) (X^T X)^-1 G / (G - 1)."""
    bread = np.linalg.pinv(X.T @ X)
    meat = np.zeros_like(bread)
    labels = np.unique(blocks)
    for b in labels:
        g = X[blocks == b].T @ r[blocks == b]
        meat += np.outer(g, g)
    G = labels.size
    return bread @ meat @ bread * (G / max(G - 1, 1))


def stack(parts: list) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    """The rows of several equations as one regression: parts are (output, known, {column: values}, blocks)
    each; a column an equation lacks is zero in its rows."""
    names = list(dict.fromkeys(k for _, _, entries, _ in parts for k in entries))
    columns = {k: np.concatenate([e.get(k, np.zeros(y.size)) for y, _, e, _ in parts]) for k in names}
    return (columns, np.concatenate([y for y, _, _, _ in parts]), np.concatenate([c for _, c, _, _ in parts]),
            np.concatenate([b for _, _, _, b in parts]))


def regress(columns: dict, output: np.ndarray, known: np.ndarray, blocks: np.ndarray):
    """Least squares of output - known on the columns: (names, theta, covariance, unexplained share)."""
    names = list(columns)
    X = np.column_stack([columns[c] for c in names])
    # columns of unit norm: theirs differ by twenty orders of magnitude (1/beta_e against a leakage's dP/V)
    norms = np.linalg.norm(X, axis=0)
    norms[norms == 0] = 1.0
    Xs = X / norms
    y = output - known
    theta_s, *_ = np.linalg.lstsq(Xs, y, rcond=None)
    r = y - Xs @ theta_s
    cov = sandwich(Xs, r, blocks) / np.outer(norms, norms)
    return names, theta_s / norms, cov, float(np.sum(r ** 2) / max(np.sum(y ** 2), 1e-300))


class Geometry(NamedTuple):
    """Per logged sample, from the logged q: cylinder strokes x (n, a), dx/dq (n, a, j), and the rigid-body terms
    M = Mc + m ML, dM/dq (dMc, dML: (n, j, j, j), dM[k] = dM/dq_k), G = Gc + m GL."""

    x: np.ndarray
    J: np.ndarray
    Mc: np.ndarray
    ML: np.ndarray
    dMc: np.ndarray
    dML: np.ndarray
    Gc: np.ndarray
    GL: np.ndarray


def geometry(chain, q: np.ndarray) -> Geometry:
    """The :class:`Geometry` of every sample of q (the model's own functions, sample by sample)."""
    x, J, Mc, ML, dMc, dML, Gc, GL = ([] for _ in range(8))
    for qk in np.ascontiguousarray(q, float):
        xk, Jk = cylinder_geometry(chain, qk)
        Mck, MLk, Gck, GLk = mass_gravity_terms(chain, qk)
        dMck, dMLk = mass_matrix_derivatives(chain, qk)
        for lst, v in zip((x, J, Mc, ML, dMc, dML, Gc, GL), (xk, Jk, Mck, MLk, dMck, dMLk, Gck, GLk)):
            lst.append(v)
    return Geometry(*(np.array(v) for v in (x, J, Mc, ML, dMc, dML, Gc, GL)))


@njit(cache=True)
def coriolis(dM: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """C(q, qd) qd per sample from dM/dq (:func:`hydroarc_mj.arm.dynamics.christoffel_matrix`, sample by
    sample)."""
    out = np.empty_like(qd)
    n = qd.shape[1]
    for k in range(qd.shape[0]):
        v = qd[k].copy()
        C = christoffel_matrix(dM[k], v)
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += C[i, j] * v[j]
            out[k, i] = s
    return out


def estimate(log, machine, params, payload: float, viscous, plist, n_sub: int, h: float) -> EquationFit:
    """The equation-error estimates of the parameters ``plist`` (identify's Parameter list) that the
    equations above determine, with the believed values of the rest (``viscous``: the actuators' viscous
    friction as the model has it); each equation at the filter window of :data:`WINDOWS_S` that leaves the
    least of it unexplained; empty where the log has no pressures."""
    wanted = [p for p in plist if p.field in FIELDS]
    fields = {p.field for p in wanted}
    out = EquationFit({}, {}, {}, {}, [])
    if log.P1 is None or log.P2 is None or not wanted:
        return out
    dt = float(np.median(np.diff(log.t)))
    m = machine.build(params)
    ids = ModelIds(m)
    chain = ArmDynamics(m, params).chain
    geo = geometry(chain, log.q)
    ends = stroke_ends(m, ids)
    length = geo.x + chain.L0                                      # a cylinder's pin-to-pin length
    cyl = params.swept > 0
    near_end = np.any(cyl & ((length - ends[:, 0] < END_MARGIN) | (ends[:, 1] - length < END_MARGIN)), axis=1)
    openings = valve_openings(log.u, params, n_sub, h) if fields & set(PRESSURE_FIELDS) else None
    context = Context(log, params, payload, np.asarray(viscous, float), wanted, geo, near_end, openings, dt)
    for name, equation, used in (("pressure", pressure_rows, PRESSURE_FIELDS), ("motion", motion_rows, MOTION_FIELDS)):
        if not fields & set(used):
            continue
        if name == "pressure" and params.air_fraction > 0:
            out.notes.append("equation error: entrained air makes the bulk modulus depend on pressure; the "
                             "pressure equation is not used")
            continue
        best = None
        for seconds in WINDOWS_S:
            w = int(round(seconds / dt)) | 1
            if w < SMOOTH_ORDER + 2 or 3 * w > log.t.size:
                continue
            columns, y, known, blk = stack(equation(context, w))
            if y.size <= 10 * len(columns):
                continue
            result = regress(columns, y, known, blk)
            if best is None or result[3] < best[1][3]:
                best = (seconds, result, y.size)
        if best is None:
            out.notes.append(f"equation error: the log is too short for the {name} equation; not used")
            continue
        seconds, (names, theta, cov, share), size = best
        out.rows[name], out.unexplained[name], out.window_s[name] = size, share, seconds
        for j, label in enumerate(names):
            if name == "pressure" and "beta_e" in names and label != "beta_e":
                # theta_j = beta_e s (or beta_e C_int): the value theta_j / theta_b, by the delta method
                b = names.index("beta_e")
                g = np.zeros(len(names))
                g[j], g[b] = 1.0 / theta[b], -theta[j] / theta[b] ** 2
                value, se = theta[j] / theta[b], math.sqrt(max(g @ cov @ g, 0.0))
            else:
                value, se = theta[j], math.sqrt(max(cov[j, j], 0.0))
            out.estimates[label] = Estimate(label, float(value), float(se), name)
    return out


class Context(NamedTuple):
    """What both equations read: the log, the believed parameters, the parameters fitted, the per-sample
    geometry, the samples near a stroke end, the valve openings and the sample period."""

    log: object
    params: object
    payload: float
    viscous: np.ndarray
    wanted: list
    geo: Geometry
    near_end: np.ndarray
    openings: np.ndarray | None
    dt: float


def filters(c: Context, w: int):
    """(smooth(a, deriv), rows kept, blocks) for a filter window of w samples."""
    from scipy.signal import savgol_filter

    n = c.log.t.size
    keep = ~c.near_end.copy()
    keep[:w // 2] = keep[n - w // 2:] = False
    blocks = np.floor((c.log.t - c.log.t[0]) / BLOCK_S).astype(int)
    sg = lambda a, d=0: savgol_filter(a, w, SMOOTH_ORDER, deriv=d, delta=c.dt, axis=0, mode="interp")
    return sg, keep, blocks


def pressure_rows(c: Context, w: int) -> list:
    """The pressure equation's rows (:func:`stack`'s parts), both chambers of every actuator."""
    sg, keep, blocks = filters(c, w)
    p, log, na = c.params, c.log, c.geo.x.shape[1]
    vec = lambda v: np.broadcast_to(np.asarray(v, float), (na,))
    fields = {q.field for q in c.wanted}
    beta, scale_fitted = "beta_e" in fields, "flow_gain_scale" in fields
    leak = {q.index: q for q in c.wanted if q.field == "leakage_internal"}
    P1, P2 = log.P1, log.P2
    xd = np.einsum("kij,kj->ki", c.geo.J, sg(log.q, 1))
    Q1, Q2 = orifice_flows(c.openings, P1, P2, p)
    xv = c.geo.x * p.swept
    V1, V2 = p.Vh1 + p.A1 * xv, p.Vh2 - p.A2 * xv
    Cint, Cext = vec(p.leakage_internal), vec(p.leakage_external)
    ok = keep[:, None] & (P1 > p.P_vapour + 1e5) & (P2 > p.P_vapour + 1e5)
    if p.relief_pressure > 0:
        ok &= (P1 < p.relief_pressure) & (P2 < p.relief_pressure)
    k = 1.0 if beta else p.beta_e
    parts = []
    for sign, A, V, Q, P in ((1.0, p.A1, V1, Q1, P1), (-1.0, p.A2, V2, Q2, P2)):
        rate = sg(P, 1)
        base = sg((-sign * A * xd - Cext * (P - p.Pr)) / V)
        flow = sg(sign * Q / V)
        leaking = sg(-sign * (P1 - P2) / V)
        for i in range(na):
            r = ok[:, i]
            y = rate[r, i]
            unit = math.sqrt(np.mean(y ** 2)) if y.size else 1.0
            known = (base[r, i] + (0.0 if scale_fitted else flow[r, i])
                     + (0.0 if i in leak else Cint[i] * leaking[r, i])) / unit
            entries = {}
            if beta:
                entries["beta_e"], known = known, np.zeros_like(known)
            if scale_fitted:
                entries["flow_gain_scale"] = k * flow[r, i] / unit
            if i in leak:
                entries[leak[i].label] = k * leaking[r, i] / unit
            parts.append((y / unit, k * known, entries, blocks[r]))
    return parts


def motion_rows(c: Context, w: int) -> list:
    """The motion equation's rows (:func:`stack`'s parts), every joint."""
    sg, keep, blocks = filters(c, w)
    p, log, g = c.params, c.log, c.geo
    na = g.x.shape[1]
    vec = lambda v: np.broadcast_to(np.asarray(v, float), (na,))
    fields = {q.field for q in c.wanted}
    qd, qdd = sg(log.q, 1), sg(log.q, 2)
    xd = np.einsum("kij,kj->ki", g.J, qd)
    force = p.A1 * log.P1 - p.A2 * log.P2                          # (n, actuators)
    lhs = sg(np.einsum("kij,ki->kj", g.J, force) - np.einsum("kij,kj->ki", g.Mc, qdd) - coriolis(g.dMc, qd)
             - g.Gc)
    load = sg(np.einsum("kij,kj->ki", g.ML, qdd) + coriolis(g.dML, qd) + g.GL)
    seal = np.tanh(xd / p.coulomb_velocity)
    fcol = [sg(g.J[:, i, :] * seal[:, i, None]) for i in range(na)]     # joint torques per unit Fc_i
    vcol = [sg(g.J[:, i, :] * xd[:, i, None]) for i in range(na)]       # per unit b_i
    fc = {q.index: q for q in c.wanted if q.field == "coulomb_friction"}
    vis = {q.index: q for q in c.wanted if q.field == "viscous_friction"}
    Fc0, b0 = vec(p.coulomb_friction), vec(c.viscous)
    known_all = (0.0 if "payload" in fields else c.payload) * load
    for i in range(na):
        known_all = known_all + (0.0 if i in fc else Fc0[i]) * fcol[i] + (0.0 if i in vis else b0[i]) * vcol[i]
    parts = []
    for j in range(na):
        y = lhs[keep, j]
        unit = math.sqrt(np.mean(y ** 2)) or 1.0
        entries = {q.label: fcol[i][keep, j] / unit for i, q in fc.items()}
        entries.update({q.label: vcol[i][keep, j] / unit for i, q in vis.items()})
        if "payload" in fields:
            entries["payload"] = load[keep, j] / unit
        parts.append((y / unit, known_all[keep, j] / unit, entries, blocks[keep]))
    return parts
