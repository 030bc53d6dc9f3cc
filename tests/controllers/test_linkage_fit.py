"""The PID's and the independent ARC's closed form of a cylinder's x(q) through a linkage (the excavator's bucket
four-bar): a Chebyshev series in the joint's angle (controllers/independent.py, fit_cylinders)."""

from __future__ import annotations

import numpy as np

from hydroarc_controllers.independent import (
    CHEB_SLOPE_TOLERANCE,
    CHEB_TOLERANCE,
    MOTOR,
    PIN,
    SERIES,
    cylinder_kinematics,
    fit_cylinders,
)
from hydroarc_mj.arm.machine import load_machine
from hydroarc_mj.control.controller import NominalModel


def test_the_linkage_cylinder_takes_the_chebyshev_form():
    """The excavator's bucket cylinder is not of the pin form (L^2 affine in cos q, sin q): the fit is a Chebyshev
    series, whose x, x' and x'' match the analytic model's x, dx/dq and its central differences over the range
    (measured at most 3e-13 m, 2e-10 m/rad, 4e-8 m/rad^2: the differences' own error), and the others keep their
    forms."""
    nominal = NominalModel.from_params(machine="excavator")
    dyn = nominal.dynamics
    fit = fit_cylinders(dyn, nominal.joint_range, nominal.hydraulics.swept, nominal.joint_names)
    assert fit.linear.tolist() == [MOTOR, PIN, PIN, SERIES]
    lo, hi = nominal.joint_range[3]
    home = np.array(load_machine("excavator").home)
    h = 1e-5
    for qb in np.linspace(lo + h, hi - h, 60):
        q = np.r_[home[:3], qb]
        x, xp, xpp = cylinder_kinematics(q, fit)
        step = np.r_[0.0, 0.0, 0.0, h]
        fd2 = (dyn.dxdq(q + step)[3] - dyn.dxdq(q - step)[3]) / (2 * h)
        assert abs(x[3] - dyn.cylinder_x(q)[3]) <= CHEB_TOLERANCE
        assert abs(xp[3] - dyn.dxdq(q)[3]) <= CHEB_SLOPE_TOLERANCE
        assert abs(xpp[3] - fd2) <= 1e-6
