"""Eq. (5) with eqs. (6)-(8), written out anew for the tests that check the plant on its logged data
(independent of hydroarc_mj.arm.hydraulics): tests/arm/test_hydraulics.py (the paper arm) and
tests/arm/test_excavator.py (a motor among the cylinders)."""

from __future__ import annotations

import numpy as np


def pressure_rates(u, P1, P2, x, xd, p):
    """dP1/dt, dP2/dt vectorised over (time, actuator) for ArmParams p: the valve command saturated, the
    orifice flow through the smoothed root, the cavitation floor; a motor's volumes fixed (p.swept 0)."""
    u = np.clip(u, -p.u_max, p.u_max)
    g = lambda dp: dp / (dp ** 2 + p.dP_laminar ** 2) ** 0.25
    V1 = p.Vh1 + p.swept * p.A1 * x
    V2 = p.Vh2 - p.swept * p.A2 * x
    fwd = u >= 0
    Q1 = p.kq1 * u * np.where(fwd, g(p.Ps - P1), g(P1 - p.Pr))
    Q2 = p.kq2 * u * np.where(fwd, g(P2 - p.Pr), g(p.Ps - P2))
    dP1 = p.beta_e / V1 * (-p.A1 * xd + Q1)
    dP2 = p.beta_e / V2 * (p.A2 * xd - Q2)
    dP1 = np.where((P1 <= p.P_vapour) & (dP1 < 0), 0.0, dP1)
    dP2 = np.where((P2 <= p.P_vapour) & (dP2 < 0), 0.0, dP2)
    return dP1, dP2
