"""MuJoCo callbacks that integrate the chamber pressures inside ``mj_step``.

MuJoCo's ``mjcb_act_dyn`` / ``mjcb_act_bias`` are process-global. These callbacks hold no state of
their own: every number they use is read from the ``MjModel`` they are called with (the packed
hydraulic parameters live in ``actuator_dynprm`` / ``actuator_biasprm``), so two arms with different
payloads or parameters in one process cannot cross-talk. Actuators not tagged as hydroarc cylinders
are left alone.

Python callbacks break model compilation while installed, so :func:`suspended` removes them around
every compile (``hydroarc_mj.model.build_model`` uses it) and puts back whatever was there.
"""

from __future__ import annotations

import contextlib
import threading

import mujoco
import numpy as np

from .hydraulics import BIAS, TAG, cylinder_force, pressure_rates, seal_friction

_lock = threading.Lock()
_installed = False


def act_dyn(m, d, i):
    """Writes dP1/dt, dP2/dt of cylinder i into d.act_dot (actdim = 2: the return is ignored)."""
    b = m.actuator_biasprm[i]
    if b[9] != TAG:
        return 0.0
    p = m.actuator_dynprm[i]
    adr = m.actuator_actadr[i]
    act = d.act
    dP1, dP2 = pressure_rates(d.ctrl[i], act[adr], act[adr + 1], d.actuator_length[i] - p[9],
                              d.actuator_velocity[i], p[0], p[1], p[2], p[3], p[4], p[5], p[6],
                              p[7], p[8], b[2], b[3], b[4])
    d.act_dot[adr] = dP1
    d.act_dot[adr + 1] = dP2
    return 0.0


def act_bias(m, d, i):
    """Cylinder force A1 P1 - A2 P2 from the next-step pressures act + h act_dot, less seal friction.

    MuJoCo has already filled act_dot for this forward pass. Using the pressures at the end of the
    step (a semi-implicit Euler for the pressure-velocity pair) keeps the closed-valve hydraulic
    spring from gaining energy; the force from ``act`` alone makes it unstable under Euler.
    """
    b = m.actuator_biasprm[i]
    if b[9] != TAG:
        return 0.0
    adr = m.actuator_actadr[i]
    h = m.opt.timestep
    act = d.act
    act_dot = d.act_dot
    return (cylinder_force(act[adr] + h * act_dot[adr], act[adr + 1] + h * act_dot[adr + 1], b[0], b[1])
            - seal_friction(d.actuator_velocity[i], b[5], b[6]))


def install() -> None:
    """Install the hydraulic callbacks (idempotent)."""
    global _installed
    with _lock:
        mujoco.set_mjcb_act_dyn(act_dyn)
        mujoco.set_mjcb_act_bias(act_bias)
        _installed = True


def uninstall() -> None:
    global _installed
    with _lock:
        mujoco.set_mjcb_act_dyn(None)
        mujoco.set_mjcb_act_bias(None)
        _installed = False


def installed() -> bool:
    return mujoco.get_mjcb_act_dyn() is not None


@contextlib.contextmanager
def suspended():
    """Remove any act_dyn/act_bias callbacks for the duration (e.g. a model compile)."""
    with _lock:
        dyn, bias = mujoco.get_mjcb_act_dyn(), mujoco.get_mjcb_act_bias()
        mujoco.set_mjcb_act_dyn(None)
        mujoco.set_mjcb_act_bias(None)
        try:
            yield
        finally:
            mujoco.set_mjcb_act_dyn(dyn)
            mujoco.set_mjcb_act_bias(bias)
