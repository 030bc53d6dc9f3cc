"""MuJoCo callbacks that integrate the chamber pressures inside ``mj_step``.

MuJoCo's ``mjcb_act_dyn`` / ``mjcb_act_bias`` are process-global. The callbacks installed here are
native code (numba ``cfunc``, see :mod:`hydroarc_mj.arm.native`): a Python callback costs ~20 us per
plant step for three cylinders, several times the rigid-body step itself. They hold no state of
their own: every number they use is read from the ``mjModel`` / ``mjData`` they are called with
(the packed hydraulic parameters live in each cylinder's ``actuator_user`` row, layout
:class:`~hydroarc_mj.arm.hydraulics.CylinderParam`), so two arms with different payloads or parameters in
one process cannot cross-talk. Actuators not tagged as hydroarc cylinders (a user row starting with
``TAG``, and the number of activations the row implies) are left alone: zero activation rate, zero
bias force.

What the callbacks compute, per cylinder i (activations :class:`~hydroarc_mj.arm.hydraulics.CylinderAct`:
chamber pressures P1, P2, the cavitation volume, and the spool states if the valve has a spool):

* ``act_dyn`` writes their rates into ``d->act_dot`` itself (MuJoCo ignores the return value when
  actdim > 1): dP1/dt, dP2/dt of the paper's model (:func:`hydraulics.paper_rates`, the arithmetic of
  :func:`hydraulics.pressure_rates`) or, with any optional plant effect on, of
  :func:`hydraulics.cylinder_rates` after the delay line, the spool's exact one-step transition and the
  deadband; the flow the cavitation floor discards; the spool rates;
* ``act_bias`` returns the rod force ``A1 P1 - A2 P2`` at the *next-step* pressures
  ``act + h act_dot``, less the seal friction. MuJoCo has already filled act_dot for this forward
  pass. Using the pressures at the end of the step (a semi-implicit Euler for the
  pressure-velocity pair) keeps the closed-valve hydraulic spring from gaining energy; the force
  from ``act`` alone makes it unstable under Euler. Under MuJoCo's RK4 (the packed ``force_lead`` 0), which
  integrates the activations with the rest, the force is taken at the current pressures and the spool
  follows its continuous rates (docs/plant.md, "Integrators").

:func:`suspended` removes whatever act_dyn/act_bias callbacks are installed and puts them back
afterwards. ``hydroarc_mj.arm.model.build_model`` compiles inside :func:`for_compile`: a *Python* callback
(someone else's, or a test oracle) breaks model compilation while installed (the compiler's internal
forward passes hand it a model the bindings do not know: ValueError), so anything but hydroarc's own
callbacks is suspended there. Ours stay installed: during a compile they meet a model whose
parameters are not written yet and return zeros (the tag check), and a run on another thread,
stepping its own arm meanwhile, keeps its hydraulics (the callbacks are process-global).

The native callbacks compile on first use (~2 s), and load from numba's disk cache after that.
"""

from __future__ import annotations

import contextlib
import threading

import mujoco

from hydroarc_mj.arm import native

_lock = threading.RLock()
_compiled = None  # (cfunc act_dyn, cfunc act_bias), kept alive here: MuJoCo holds raw pointers


def compiled():
    """The native (act_dyn, act_bias) numba cfuncs, measuring the struct layout and compiling on
    first call."""
    global _compiled
    with _lock:
        if _compiled is None:
            _compiled = native.compile_callbacks(native.find_layout())
        return _compiled


def __getattr__(name):
    # act_dyn / act_bias: the ctypes function objects that are installed (what
    # mujoco.get_mjcb_act_dyn() returns while they are), compiled on first access.
    if name == "act_dyn":
        return compiled()[0].ctypes
    if name == "act_bias":
        return compiled()[1].ctypes
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def install() -> None:
    """Install the hydraulic callbacks (idempotent)."""
    dyn, bias = compiled()
    with _lock:
        mujoco.set_mjcb_act_dyn(dyn.ctypes)
        mujoco.set_mjcb_act_bias(bias.ctypes)


def installed() -> bool:
    """True if the hydraulic callbacks are the ones installed now."""
    if _compiled is None:
        return False
    dyn, bias = _compiled
    return mujoco.get_mjcb_act_dyn() is dyn.ctypes and mujoco.get_mjcb_act_bias() is bias.ctypes


@contextlib.contextmanager
def for_compile():
    """What a model compile needs: any act_dyn/act_bias callbacks other than hydroarc's own suspended
    for the duration (:func:`suspended`); hydroarc's native ones are left installed.

    Ours are safe during a compile (native code, and a model without the cylinder tag gets zeros from
    them), and leaving them in place is what lets a model be built on one thread while another
    thread's run steps its own arm: suspending them would take the hydraulics out of that run's steps.
    """
    if installed():
        yield
        return
    with suspended():
        yield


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
