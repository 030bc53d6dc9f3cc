"""Pieces shared by the ARC controllers: projection, the load-flow inversion (eq. 23), hydraulic
nominal quantities. Pure functions on arrays, compiled with numba."""

from __future__ import annotations

import numpy as np
from numba import njit

from hydroarc_mj.hydraulics import signed_root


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


class HydraulicNominal:
    """Nominal hydraulic numbers of the controllers, packed into arrays once (from ArmParams)."""

    def __init__(self, params):
        self.A1 = np.array(params.A1, float)
        self.A2 = np.array(params.A2, float)
        self.Vh1 = np.array(params.Vh1, float)
        self.Vh2 = np.array(params.Vh2, float)
        self.kq1 = np.array(params.kq1, float)
        self.kq2 = np.array(params.kq2, float)
        self.beta_e = float(params.beta_e)
        self.Ps = float(params.Ps)
        self.Pr = float(params.Pr)
        self.dP_laminar = float(params.dP_laminar)
        self.u_max = float(params.u_max)

    def args(self):
        return (self.A1, self.A2, self.Vh1, self.Vh2, self.kq1, self.kq2, self.beta_e, self.Ps,
                self.Pr, self.dP_laminar, self.u_max)


@njit(cache=True)
def volumes(x, A1, A2, Vh1, Vh2):
    return Vh1 + A1 * x, Vh2 - A2 * x


@njit(cache=True)
def valve_command(QLd, P1, P2, x, A1, A2, Vh1, Vh2, kq1, kq2, beta_e, Ps, Pr, dp_lam, u_max):
    """Back the valve command out of the desired load flow Q_Ld (eq. 23), saturated at +-u_max.

    Q_L = [A1 V1^-1 kq1 g3 + A2 V2^-1 kq2 g4] u with g3, g4 chosen by sign(Q_Ld) (eqs. 6, 20).
    The pressure-drop roots use the plant's smoothed root and a floor at sqrt(dP_laminar), so the
    inversion stays finite when a chamber reaches Ps or Pr (there the valve cannot help anyway).
    """
    n = QLd.shape[0]
    u = np.empty(n)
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
def compressibility_flow(x, xd, A1, A2, Vh1, Vh2):
    """(A1^2 V1^-1 + A2^2 V2^-1) xdot: the load flow that the piston motion absorbs (eq. 21)."""
    n = x.shape[0]
    out = np.empty(n)
    for i in range(n):
        V1 = Vh1[i] + A1[i] * x[i]
        V2 = Vh2[i] - A2[i] * x[i]
        out[i] = (A1[i] * A1[i] / V1 + A2[i] * A2[i] / V2) * xd[i]
    return out
