"""The closed-valve hydraulic spring's total energy, for the tests of the plant's integration (Euler in
tests/arm/test_hydraulics.py, RK4 in tests/verify/test_rk4.py)."""

from __future__ import annotations

import mujoco
import numpy as np


def energy_run(arm, params, duration, sample=0.01):
    """Total energy (J) every ``sample`` s with u = 0: kinetic + gravity (MuJoCo) + both chambers.

    Chamber energy for constant bulk modulus, from the volume: P(V) = P0 - beta ln(V/V0),
    U = -int_{V0}^{V} P dV' = -P0 (V - V0) + beta (V ln(V/V0) - V + V0).
    """
    m, d, ids = arm.model, arm.data, arm.ids
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    q0 = np.array([0.0, 0.0, -1.57])
    arm.reset(q0)
    # off equilibrium: chamber pressures 0.5-1 MPa away from those that hold the arm
    arm.reset(q0, P1=arm.P1 + np.array([1e6, -1e6, 1e6]), P2=arm.P2 + np.array([-0.5e6, 0.5e6, 0.5e6]))
    b = params.beta_e
    x0 = arm.x
    V01, V02 = params.Vh1 + params.A1 * x0, params.Vh2 - params.A2 * x0
    P01, P02 = arm.P1, arm.P2
    U = lambda V, V0, P0: -P0 * (V - V0) + b * (V * np.log(V / V0) - V + V0)
    sub = int(round(sample / arm.timestep))
    E = []
    for k in range(int(round(duration / sample)) + 1):
        if k:
            arm.step((0.0, 0.0, 0.0), sub)
        mujoco.mj_forward(m, d)  # energy and tendon lengths of the current state (mj_step leaves them one step old)
        x = d.ten_length[ids.tendons] - arm.dynamics.chain.L0
        V1, V2 = params.Vh1 + params.A1 * x, params.Vh2 - params.A2 * x
        E.append(d.energy[0] + d.energy[1] + U(V1, V01, P01).sum() + U(V2, V02, P02).sum())
    return np.array(E)
