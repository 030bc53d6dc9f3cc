"""Pieces shared by the controllers: gain checks, projection, the load-flow inversion (eq. 23) and the
compressibility flow. Pure functions on arrays, compiled with numba."""

from __future__ import annotations

import numpy as np
from numba import njit

from hydroarc_mj.arm.hydraulics import signed_root


def gain(name: str, value, shape: tuple, allow_negative: bool = False):
    """A controller gain as a float array of the given shape, or a ValueError naming it."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"controller option {name} must be numbers of shape {shape}; got {value!r}") from None
    if arr.shape != shape:
        raise ValueError(f"controller option {name} must have shape {shape}; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or (not allow_negative and np.any(arr < 0)):
        rng = "finite" if allow_negative else "finite and >= 0"
        raise ValueError(f"controller option {name} must be {rng}; got {arr.tolist()}")
    return arr if shape else float(arr)


def choice(name: str, value, allowed: tuple):
    """``value`` if it is one of ``allowed``, or a ValueError naming the option and what it may be."""
    if value not in allowed:
        raise ValueError(f"controller option {name} must be one of {allowed}; got {value!r}")
    return value


def triplet(name, value, positive=True):
    """One number or 3 (swing, boom, stick) as a float array of 3, > 0 (or >= 0), or a ValueError naming it."""
    arr = np.asarray(value, float)
    if arr.shape == ():
        arr = np.full(3, float(arr))
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or (positive and np.any(arr <= 0)) or np.any(arr < 0):
        lim = "> 0" if positive else ">= 0"
        raise ValueError(f"controller option {name} must be one number or 3 finite numbers {lim} "
                         f"(swing, boom, stick); got {value!r}")
    return arr


@njit(cache=True)
def copy_into(dst, src):
    """dst[:] = src for 1-D arrays of one length, as a loop: numba's slice assignment compiles an error
    path that formats the shapes into its message, seconds of compile time for a copy."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@njit(cache=True)
def project_rate(theta, rate, lo, hi):
    """Yao & Tomizuka's discontinuous projection, per component: no update past a bound."""
    out = rate.copy()
    for i in range(theta.shape[0]):
        if (theta[i] >= hi[i] and rate[i] > 0.0) or (theta[i] <= lo[i] and rate[i] < 0.0):
            out[i] = 0.0
    return out


@njit(cache=True)
def integrate_projected(theta, rate, lo, hi, dt):
    """One forward-Euler step of the projected adaptation law, kept inside [lo, hi]."""
    r = project_rate(theta, rate, lo, hi)
    out = theta + dt * r
    for i in range(out.shape[0]):
        if out[i] > hi[i]:
            out[i] = hi[i]
        elif out[i] < lo[i]:
            out[i] = lo[i]
    return out


@njit(cache=True)
def valve_command(QLd, P1, P2, x, hyd, u_max):
    """Back the valve command out of the desired load flow Q_Ld (eq. 23), saturated at +-u_max.

    Q_L = [A1 V1^-1 kq1 g3 + A2 V2^-1 kq2 g4] u with g3, g4 chosen by sign(Q_Ld) (eqs. 6, 20); ``hyd``
    holds the nominal hydraulic numbers (:class:`~hydroarc_mj.control.controller.NominalHydraulics`).
    The pressure-drop roots use the plant's smoothed root and a floor at sqrt(dP_laminar), so the
    inversion stays finite when a chamber reaches Ps or Pr (there the valve cannot help anyway).
    """
    n = QLd.shape[0]
    u = np.empty(n)
    A1, A2, Vh1, Vh2, kq1, kq2 = hyd.A1, hyd.A2, hyd.Vh1, hyd.Vh2, hyd.kq1, hyd.kq2
    Ps, Pr, dp_lam = hyd.Ps, hyd.Pr, hyd.dP_laminar
    floor = np.sqrt(dp_lam)
    for i in range(n):
        V1 = Vh1[i] + A1[i] * x[i]
        V2 = Vh2[i] - A2[i] * x[i]
        if QLd[i] >= 0.0:
            g3 = signed_root(Ps - P1[i], dp_lam)
            g4 = signed_root(P2[i] - Pr, dp_lam)
        else:
            g3 = signed_root(P1[i] - Pr, dp_lam)
            g4 = signed_root(Ps - P2[i], dp_lam)
        g3 = max(g3, floor)
        g4 = max(g4, floor)
        gain = A1[i] / V1 * kq1[i] * g3 + A2[i] / V2 * kq2[i] * g4
        ui = QLd[i] / gain
        u[i] = min(max(ui, -u_max), u_max)
    return u


@njit(cache=True)
def compressibility_flow(x, xd, hyd):
    """(A1^2 V1^-1 + A2^2 V2^-1) xdot: the load flow that the piston motion absorbs (eq. 21)."""
    n = x.shape[0]
    out = np.empty(n)
    A1, A2, Vh1, Vh2 = hyd.A1, hyd.A2, hyd.Vh1, hyd.Vh2
    for i in range(n):
        V1 = Vh1[i] + A1[i] * x[i]
        V2 = Vh2[i] - A2[i] * x[i]
        out[i] = (A1[i] * A1[i] / V1 + A2[i] * A2[i] / V2) * xd[i]
    return out

