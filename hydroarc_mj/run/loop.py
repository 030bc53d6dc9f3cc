"""The closed loop as one compiled function: controller law, zero-order hold, plant steps and logging.

:func:`closed_loop` is :func:`hydroarc_mj.run.simulate.simulate`'s per-sample loop written in numba, for
a MuJoCo plant (:class:`NativePlant`, the addresses and array views of one ``MjModel``/``MjData``)
and a controller that offers its law as compiled code (:class:`~hydroarc_mj.control.controller.Kernel`). It
runs without the GIL and calls MuJoCo's ``mj_step`` and ``mj_step1`` through their C entry points, so
a whole run is one call with no Python per sample, and several runs (each with its own model and
data) can run on threads at once.

It does what the Python loop does, in the same order and with the same floating-point operations,
so its results are bit-identical to the Python loop's (``tests/run/test_compiled_loop.py``). Per sample
k, at t = k * control_dt:

1. the reference q_d and its three derivatives (:func:`~hydroarc_mj.run.motion.reference_eval`);
2. the true state x = [q, qd (sensors), P1, P2 (activations)], and what the controller reads,
   x plus the seeded noise (drawn in Python before the loop, one row of 12 per sample, in the order
   of the Python loop's draws);
3. the controller's law ``u = step(*args, state, q, qd, P1, P2, ref)``; its estimates are logged by
   ``theta(state, row)``;
4. the logs (:func:`record`), the command saturated at +-u_max held in ``d->ctrl`` for n_sub plant
   steps ``mj_step``, then ``mj_step1`` so that the sensors are at the same time as the pressures;
5. the divergence check: a MuJoCo warning for a bad qacc/qpos/qvel or a non-finite qpos, qvel or act
   ends the run with what was logged so far (the Python loop raises SimulationDiverged there).

The law and its theta writer are called through function pointers (numba's first-class function
type): the loop is compiled once per law *signature* (:func:`compiled_loop`), takes the law's
compiled entry point at run time, and is cached on disk like any kernel (one cache index per law:
parallel processes compiling loops for different laws do not write to one index). The law's own
code is not linked into the loop, so compiling the loop does not optimise the law a second time.

Caveat of calling MuJoCo's C functions directly: a MuJoCo *error* (not a warning; e.g. its arena
out of memory) inside ``mj_step`` goes to MuJoCo's default handler, which prints and exits the
process, where the Python bindings would raise. Warnings (a diverging state) are handled as above.
"""

from __future__ import annotations

import threading
import types as pytypes
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, types
from numba.experimental import structref

from hydroarc_mj.arm.native import call_model_data
from hydroarc_mj.arm.plant import NativePlant, state_ok
from hydroarc_mj.run.motion import reference_eval

# rows of the per-sample log block (n, len(LOG_ROWS), joints)
# (q, qd, P1, P2: the true state; q_meas, qd_meas, P1_meas, P2_meas: what the sensors read)
LOG_ROWS = ("q", "qd", "P1", "P2", "q_des", "qd_des", "u", "q_meas", "F", "V_cav", "spool", "qd_meas", "P1_meas",
            "P2_meas")
U_ROW = LOG_ROWS.index("u")
V_CAV_ROW, SPOOL_ROW = LOG_ROWS.index("V_cav"), LOG_ROWS.index("spool")
QD_MEAS_ROW, P1_MEAS_ROW, P2_MEAS_ROW = (LOG_ROWS.index(r) for r in ("qd_meas", "P1_meas", "P2_meas"))

# what closed_loop returns as its status
OK, INVALID_COMMAND, DIVERGED = 0, 1, 2



class LoopRun(NamedTuple):
    """The run's constants."""

    n: int              # samples
    n_sub: int          # plant steps per sample
    control_dt: float   # [s]
    ref_args: tuple     # the reference's reference_eval arguments after t
    noise: np.ndarray   # (n, 12) what is added to [q, qd, P1, P2] at each sample; (0, 12): exact sensors
    pmin: float         # a chamber at or below this pressure counts as cavitating [Pa]
    u_max: float        # valve saturation [V]


class LoopLog(NamedTuple):
    """The arrays the loop fills (NaN where nothing was logged)."""

    block: np.ndarray   # (n, len(LOG_ROWS), joints)
    t: np.ndarray       # (n,)
    theta: np.ndarray   # (n, k) the controller's estimates


@njit(cache=True)
def record(k, t, x, F, q_meas, qd_meas, P1_meas, P2_meas, u, ref, block, t_log, pmin, u_max):
    """Log sample k into block (rows LOG_ROWS, u saturated at +-u_max) and t_log.

    x is the true [q, qd, P1, P2] (4n,), n = block.shape[2] joints, the *_meas what the sensors read.
    Returns -1 (nothing logged) if u is not finite, else 1 if a chamber is at or below pmin (cavitation) and
    0 if not.
    """
    nj = block.shape[2]
    for i in range(nj):
        if not np.isfinite(u[i]):
            return -1
    t_log[k] = t
    cav = 0
    for i in range(nj):
        block[k, 0, i] = x[i]
        block[k, 1, i] = x[nj + i]
        block[k, 2, i] = x[2 * nj + i]
        block[k, 3, i] = x[3 * nj + i]
        block[k, 4, i] = ref[0, i]
        block[k, 5, i] = ref[1, i]
        block[k, 6, i] = min(max(u[i], -u_max), u_max)
        block[k, 7, i] = q_meas[i]
        block[k, 8, i] = F[i]
        block[k, QD_MEAS_ROW, i] = qd_meas[i]
        block[k, P1_MEAS_ROW, i] = P1_meas[i]
        block[k, P2_MEAS_ROW, i] = P2_meas[i]
        if x[2 * nj + i] <= pmin or x[3 * nj + i] <= pmin:
            cav = 1
    return cav


@njit(cache=True)
def samples_logged(status, k, k1, n):
    """The samples logged after :func:`closed_loop` returned ``status`` and its last sample ``k`` for a segment
    that was to end at k1 of n: k1 (at most n) when it ran through, k before an invalid command at sample
    k, k + 1 when the plant diverged after sample k."""
    if status == OK:
        return min(k1, n)
    return k if status == INVALID_COMMAND else k + 1


def closed_loop(step, theta, plant, run, args, state, log, k0, k1, du):
    """Run samples k0 .. k1 - 1 of 0 .. run.n - 1 (module docstring), the command of each the law's plus
    du (n joints; zeros for the law's own run); returns (status, last sample k, cavitating samples, u).

    A run is one call for samples 0 .. n - 1, or several for consecutive segments (an environment's
    actions: :class:`hydroarc_mj.run.episode.Episode`), which give the same numbers: each sample but the
    last is followed by its plant steps. status is OK, INVALID_COMMAND (the law returned a non-finite u
    or not one per joint, or u + du is not finite: sample k is not logged; u is what it returned) or
    DIVERGED (sample k is logged, the plant state after its steps is in the MjData). The controller's
    state is advanced in place.
    """
    # every field read once, outside the loop: each attribute access of a named tuple inside it
    # would count a reference per sample
    sensordata, act_buf, ctrl, qpos, qvel = plant.sensordata, plant.act, plant.ctrl, plant.qpos, plant.qvel
    force, warning_number, warn_idx = plant.actuator_force, plant.warning_number, plant.warn_idx
    sensor_idx, act_idx, actuators = plant.sensor_idx, plant.act_idx, plant.actuators
    v_cav_idx, spool_idx = plant.v_cav_idx, plant.spool_idx
    m, d, mj_step, mj_step1 = plant.model, plant.data, plant.mj_step, plant.mj_step1
    n, n_sub, dt, ref_args, noise = run.n, run.n_sub, run.control_dt, run.ref_args, run.noise
    pmin, u_max = run.pmin, run.u_max
    block, t_log, theta_log = log.block, log.t, log.theta
    nj = actuators.shape[0]
    x = np.empty(4 * nj)
    q = np.empty(nj)
    qd = np.empty(nj)
    P1 = np.empty(nj)
    P2 = np.empty(nj)
    F = np.empty(nj)
    ref = np.empty((4, nj))
    noisy = noise.shape[0] > 0
    k_theta = theta_log.shape[1]
    status = OK
    cav = 0
    u = np.zeros(nj)
    cmd = np.empty(nj)
    k = k0
    for k in range(k0, min(k1, n)):
        t = k * dt
        reference_eval(t, *ref_args, ref)
        for i in range(2 * nj):
            x[i] = sensordata[sensor_idx[i]]
            x[2 * nj + i] = act_buf[act_idx[i]]
        if noisy:
            for i in range(nj):
                q[i] = x[i] + noise[k, i]
                qd[i] = x[nj + i] + noise[k, nj + i]
                P1[i] = x[2 * nj + i] + noise[k, 2 * nj + i]
                P2[i] = x[3 * nj + i] + noise[k, 3 * nj + i]
        else:
            for i in range(nj):
                q[i] = x[i]
                qd[i] = x[nj + i]
                P1[i] = x[2 * nj + i]
                P2[i] = x[3 * nj + i]
        u = step(*args, state, q, qd, P1, P2, ref)
        if u.shape[0] != nj:
            status = INVALID_COMMAND
            break
        for i in range(nj):
            F[i] = force[actuators[i]]
            cmd[i] = u[i] + du[i]
        flag = record(k, t, x, F, q, qd, P1, P2, cmd, ref, block, t_log, pmin, u_max)
        if flag < 0:
            status = INVALID_COMMAND
            break
        cav += flag
        for i in range(nj):
            block[k, V_CAV_ROW, i] = act_buf[v_cav_idx[i]]
        for i in range(spool_idx.shape[0]):
            block[k, SPOOL_ROW, i] = act_buf[spool_idx[i]]
        if k_theta:
            theta(state, theta_log[k])
        if k == n - 1:
            break
        for i in range(nj):
            ctrl[actuators[i]] = block[k, U_ROW, i]
        for _ in range(n_sub):
            call_model_data(mj_step, m, d)
        # mj_step evaluates the sensors before it integrates: recompute the position and velocity stages
        # so that sensordata (q, qd) is at the same time as the pressures in d->act
        call_model_data(mj_step1, m, d)
        if not state_ok(qpos, qvel, act_buf, warning_number, warn_idx):
            status = DIVERGED
            break
    return status, k, cav, u


def placeholder_plant() -> NativePlant:
    """A NativePlant of the types a real one has (views of a bare MjData of the arm, zero addresses): for
    compiling the loop ahead of a run (:func:`hydroarc_mj.run.warmup.warm_up`), never for running it."""
    import mujoco

    from hydroarc_mj.arm.model import build_model

    d = mujoco.MjData(build_model())
    i6, i3 = np.zeros(6, dtype=np.int64), np.zeros(3, dtype=np.int64)
    return NativePlant(0, 0, 0, 0, d.sensordata, d.act, d.ctrl, d.qpos, d.qvel, d.actuator_force, d.warning.number,
                       i6, i6.copy(), i3.copy(), np.zeros(0, dtype=np.int64), i3, i3.copy())


_ROW = types.Array(types.float64, 1, "C")     # q, qd, P1, P2 and a theta_log row
_REF = types.Array(types.float64, 2, "C")     # the reference sample (4, joints)
_compiled: dict = {}
_lock = threading.Lock()


def compiled_loop(kernel, plant: NativePlant, run: LoopRun, log: LoopLog):
    """:func:`closed_loop` compiled for this kernel's law (cached on disk, and per process here).

    The law ``kernel.step`` is compiled (or loaded) for its arguments, and the loop takes it and
    ``kernel.theta`` as function pointers of those exact signatures. Returns the compiled loop; call
    it as ``loop(kernel.step, kernel.theta, plant, run, kernel.args, kernel.state, log, k0, k1, du)``.
    """
    typeof = numba.typeof
    law_args = tuple(typeof(a) for a in kernel.args) + (typeof(kernel.state), _ROW, _ROW, _ROW, _ROW, _REF)
    key = (kernel.step, kernel.theta, law_args, typeof(plant), typeof(run), typeof(log))
    with _lock:
        fn = _compiled.get(key)
        if fn is None:
            kernel.step.compile(law_args)
            ret = kernel.step.overloads[law_args].signature.return_type
            kernel.theta.compile((law_args[len(kernel.args)], _ROW))
            step_t = types.FunctionType(ret(*law_args))
            theta_t = types.FunctionType(types.none(law_args[len(kernel.args)], _ROW))
            sig = (step_t, theta_t, typeof(plant), typeof(run), typeof(kernel.args), law_args[len(kernel.args)],
                   typeof(log), types.int64, types.int64, _ROW)
            fn = _compiled[key] = njit(sig, cache=True, nogil=True)(law_copy(kernel.step))
        return fn


def law_copy(step, func=None) -> pytypes.FunctionType:
    """A copy of ``func`` (default :func:`closed_loop`) named after the law: numba keeps one cache index
    per function name, and one index written by several processes at once can lose entries."""
    func = closed_loop if func is None else func
    law = getattr(step, "py_func", step)
    tag = "".join(ch if ch.isalnum() else "_" for ch in f"{law.__module__}_{law.__qualname__}")
    f = pytypes.FunctionType(func.__code__, func.__globals__, f"{func.__name__}__{tag}")
    f.__qualname__ = f.__name__
    f.__module__ = func.__module__
    f.__doc__ = func.__doc__
    return f


# ---------------------------------------------------------------------------------------------- a bound loop
# Calling the compiled loop from Python unboxes its arguments each call, and the law's two function
# pointers cost most of it (about 0.2 ms a call, numba looking up their addresses): nothing for a whole run,
# as much as ten samples for an environment's step. A BoundLoop holds the loop, the law and everything they
# take, unboxed once; advancing it by a segment is then a call of a few microseconds.

@structref.register
class BoundLoopType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class BoundLoop(structref.StructRefProxy):
    """One run's compiled loop with its law, plant, constants, arguments, state and logs (:func:`bind`)."""


BOUND_FIELDS = ("loop", "step", "theta", "plant", "run", "args", "state", "log")
structref.define_proxy(BoundLoop, BoundLoopType, list(BOUND_FIELDS))


def make_bound(loop, step, theta, plant, run, args, state, log):
    return BoundLoop(loop, step, theta, plant, run, args, state, log)


class Bound(NamedTuple):
    """A run bound to its compiled loop (``bound``: compiled code calls ``bound.loop(bound.step, ...)``,
    :func:`hydroarc_mj.envs.kernels.env_step`), and the law it runs (what :func:`law_copy` names a function
    after)."""

    bound: BoundLoop
    law: object


def bind(kernel, plant: NativePlant, run: LoopRun, log: LoopLog) -> Bound:
    """This kernel's run on ``plant`` bound once to its compiled loop (:func:`compiled_loop`), the
    constructor compiled per law signature and cached like the loop."""
    fn = compiled_loop(kernel, plant, run, log)
    (sig,) = fn.signatures
    loop_t = types.FunctionType(fn.overloads[sig].signature.return_type(*sig))
    fields = (loop_t,) + tuple(sig[:7])
    bound_t = BoundLoopType(list(zip(BOUND_FIELDS, fields)))
    key = ("bound", fields)
    with _lock:
        make = _compiled.get(key)
        if make is None:
            make = njit(bound_t(*fields), cache=True)(law_copy(kernel.step, make_bound))
            make = _compiled[key] = make.overloads[fields].entry_point
    return Bound(make(fn, kernel.step, kernel.theta, plant, run, kernel.args, kernel.state, log), kernel.step)
