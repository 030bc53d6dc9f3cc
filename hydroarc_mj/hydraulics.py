"""Chamber-pressure dynamics of a single-rod cylinder behind a critically lapped valve.

Paper eqs. (5)-(8), with what a robust plant adds (ARM_SPEC section 3):

* orifice flow through the signed, smoothed root ``g(dP) = dP (dP^2 + dP_lam^2)^(-1/4)``: equal to
  ``sign(dP) sqrt(|dP|)`` to 2.5e-5 relative for ``|dP| >= 100 dP_lam``, linear (laminar) near zero,
  analytic everywhere (so reverse flow past Ps or below Pr is sound and dQ/dP stays finite);
* a cavitation floor: a chamber at or below ``P_vapour`` cannot lose more pressure.

These are plain scalar functions on floats, compiled with numba; the MuJoCo callback, the scipy
reference ODE and the tests all call these same functions (one implementation of each equation).
Per-cylinder parameters travel as one packed vector (see :data:`PRM`), which is also what is stored
in the compiled MuJoCo model's ``actuator_dynprm`` row.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Layout of the packed per-cylinder parameter vector (stored in MjModel.actuator_dynprm[i]; the
# remaining fields of the row are in actuator_biasprm[i], see BIAS).
PRM = dict(A1=0, A2=1, Vh1=2, Vh2=3, kq1=4, kq2=5, beta_e=6, Ps=7, Pr=8, L0=9)
# actuator_biasprm[i] layout; TAG marks an actuator as a hydroarc cylinder so the global callback
# leaves any other user-dynamics actuator in the process alone.
BIAS = dict(A1=0, A2=1, P_vapour=2, dP_laminar=3, u_max=4, coulomb=5, coulomb_velocity=6, tag=9)
TAG = 7.02e7  # arbitrary marker value ("hydroarc")
N_PRM = 15  # the packed vector: dynprm[0:10] + biasprm[2:7]


@njit(cache=True)
def signed_root(dp, dp_lam):
    """Smoothed signed square root of a pressure drop [sqrt(Pa)]."""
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
def pressure_rates(u, P1, P2, x, xd, A1, A2, Vh1, Vh2, kq1, kq2, beta_e, Ps, Pr, P_vap, dp_lam, u_max):
    """dP1/dt, dP2/dt [Pa/s] of one cylinder (eq. 5), valve command saturated at +-u_max."""
    if u > u_max:
        u = u_max
    elif u < -u_max:
        u = -u_max
    V1, V2 = chamber_volumes(x, A1, A2, Vh1, Vh2)
    Q1, Q2 = chamber_flows(u, P1, P2, kq1, kq2, Ps, Pr, dp_lam)
    dP1 = beta_e / V1 * (-A1 * xd + Q1)
    dP2 = beta_e / V2 * (A2 * xd - Q2)
    # Cavitation floor: a chamber at vapour pressure cannot be pulled lower.
    if P1 <= P_vap and dP1 < 0.0:
        dP1 = 0.0
    if P2 <= P_vap and dP2 < 0.0:
        dP2 = 0.0
    return dP1, dP2


@njit(cache=True)
def pressure_rates_packed(prm, u, P1, P2, L, Ld):
    """:func:`pressure_rates` with the packed parameter vector and tendon length/velocity."""
    x = L - prm[9]
    return pressure_rates(u, P1, P2, x, Ld, prm[0], prm[1], prm[2], prm[3], prm[4], prm[5],
                          prm[6], prm[7], prm[8], prm[10], prm[11], prm[12])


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


def pack_params(params, L0, coulomb) -> np.ndarray:
    """(3, N_PRM) packed per-cylinder vectors from an ArmParams, the x = 0 lengths L0 [m] and the
    Coulomb friction levels [N]."""
    out = np.empty((3, N_PRM))
    for i in range(3):
        out[i, :10] = (params.A1[i], params.A2[i], params.Vh1[i], params.Vh2[i], params.kq1[i],
                       params.kq2[i], params.beta_e, params.Ps, params.Pr, L0[i])
        out[i, 10:] = (params.P_vapour, params.dP_laminar, params.u_max, coulomb[i], params.coulomb_velocity)
    return out


@njit(cache=True)
def pressure_rates_all(prm, u, P1, P2, L, Ld, out1, out2):
    """Vectorised over the cylinders; writes dP1/dt, dP2/dt into out1, out2."""
    for i in range(prm.shape[0]):
        out1[i], out2[i] = pressure_rates_packed(prm[i], u[i], P1[i], P2[i], L[i], Ld[i])
