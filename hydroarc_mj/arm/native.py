"""The hydraulic actuator callbacks as native (numba ``cfunc``) MuJoCo callbacks of type ``mjfAct``.

``mjfAct`` is ``mjtNum (*)(const mjModel* m, const mjData* d, int id)``: MuJoCo hands the callback
raw struct pointers, so the compiled code reads the fields it needs itself. The structs' layout
differs between MuJoCo versions and is not exposed to Python, so :func:`find_layout` measures each
pointer field's byte offset when the callbacks are first compiled, by scanning the struct memory of probe models for the
address of the array the Python binding exposes (``m.actuator_user.ctypes.data`` and so on), and the
offset of the size ``nuser_actuator`` (the row length of ``actuator_user``) by its value. The offsets
are then compiled into the callbacks as constants.

Scanning rules (what makes this robust rather than lucky):

* MuJoCo lays out the arrays of one buffer in the order of the struct's pointer fields, and a
  zero-size array gets the address of the next array. A field's address can therefore also appear
  in the zero-size fields right before it, never after it: the matches must form one run of
  consecutive 8-byte words, and the field is the last word of the run.
* Two probe models with different sizes (and different empty arrays) must give the same offset.
* All offsets must be distinct, ``opt.timestep`` (and ``mjData.time``) must be the one double that
  follows two different values written into the probe model (data), and ``nuser_actuator`` the one
  64-bit word of the model's sizes that holds the two probes' different values.

Anything else raises :class:`LayoutError` (from ``callbacks.install``), naming the field: a MuJoCo whose layout breaks
these rules needs this module looked at, not a silent guess.

The equations are not here: the callbacks call :func:`hydraulics.paper_rates` (the paper's model,
the same arithmetic as :func:`hydraulics.pressure_rates`) or, with any optional plant effect on,
:func:`hydraulics.spool_step` and :func:`hydraulics.cylinder_rates`, and
:func:`hydraulics.cylinder_force` and :func:`hydraulics.seal_friction`: the same numba functions
the scipy reference ODE uses. A delayed valve command is read through MuJoCo's own ``mj_readCtrl``
(called from the compiled code through its address in the loaded MuJoCo library).

Caching: the callback bodies (``act_dyn_at`` / ``act_bias_at``) are numba-cached and take the
layout as an argument; the two-line ``cfunc`` wrappers bind the measured layout as a constant and
are cached too, keyed by that constant (numba keys a closure's cache entry by the values it closes
over), so a cache can never carry offsets from another MuJoCo build. As everywhere numba's cache is
used, a change to ``hydraulics.py`` alone is not noticed by the cache of the functions here that call
it (numba checks the defining file only): clear ``__pycache__/*.nbi`` after editing the equations.
"""

from __future__ import annotations

import ctypes
import glob
import os
import threading
from typing import NamedTuple

import mujoco
import numpy as np
from llvmlite import binding as llvm
from llvmlite import ir
from numba import carray, cfunc, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from hydroarc_mj.arm.hydraulics import (
    N_CYLINDER_PARAMS,
    TAG,
    CylinderAct,
    CylinderParam,
    cylinder_force,
    cylinder_rates,
    paper_rates,
    saturate,
    seal_friction,
    spool_coefficients,
    spool_rates,
    spool_step,
    valve_opening,
)

WORD = 8  # bytes in a pointer field (64-bit MuJoCo only: the scan reads 8-byte words)


class LayoutError(RuntimeError):
    """The MuJoCo struct layout could not be measured unambiguously."""


class Layout(NamedTuple):
    """Byte offsets of the fields the callbacks read, in mjModel (m_*) and mjData (d_*)."""

    m_actadr: int
    m_actnum: int
    m_outadr: int
    m_user: int
    m_nuser: int     # nuser_actuator (mjtSize): doubles per actuator_user row
    m_timestep: int
    d_act: int
    d_act_dot: int
    d_ctrl: int
    d_length: int
    d_velocity: int
    d_time: int      # mjData.time (a double)


MODEL_FIELDS = dict(m_actadr="actuator_actadr", m_actnum="actuator_actnum", m_outadr="actuator_outadr",
                    m_user="actuator_user")
DATA_FIELDS = dict(d_act="act", d_act_dot="act_dot", d_ctrl="ctrl", d_length="actuator_length",
                   d_velocity="actuator_velocity")

# Two probes with different counts everywhere near the fields read (actuators with and without
# activations, joint and tendon transmissions), so that different arrays are empty in each, and
# different actuator_user row lengths (values that appear nowhere else among the sizes).
_NUSER_PROBES = (37, 53)
_PROBE_A = """
<mujoco><size nuser_actuator="37"/><worldbody><body><joint name="j" type="slide"/><geom size=".1"/></body></worldbody>
<actuator><general joint="j" dyntype="user" actdim="2" biastype="user"/>
<general joint="j" dyntype="user" actdim="2" biastype="user"/></actuator></mujoco>
"""
_PROBE_B = """
<mujoco><size nuser_actuator="53"/><worldbody>
  <site name="s0" pos="0 0 1"/>
  <body name="a" pos="0 0 1"><joint name="ja" axis="0 1 0"/><geom type="capsule" size=".1" fromto="0 0 0 1 0 0"/>
    <site name="s1" pos="1 0 0"/>
    <body name="b" pos="1 0 0"><joint name="jb" axis="0 1 0"/><geom type="capsule" size=".1" fromto="0 0 0 1 0 0"/>
      <site name="s2" pos="1 0 0"/></body></body></worldbody>
<tendon><spatial name="t"><site site="s0"/><site site="s1"/></spatial>
  <spatial name="u"><site site="s1"/><site site="s2"/></spatial></tendon>
<actuator><motor joint="ja"/>
  <general name="t" tendon="t" dyntype="user" actdim="2" biastype="user"/>
  <general joint="jb" dyntype="filter" dynprm="0.1"/>
  <general tendon="u" dyntype="user" actdim="2" biastype="user"/></actuator>
<sensor><jointpos joint="ja"/><actuatorfrc actuator="t"/></sensor>
<keyframe><key qpos="0.1 0.2"/></keyframe></mujoco>
"""


# ----------------------------------------------------------------------------- measuring the layout
def _scan(address: int, targets: dict, limit: int = 1 << 22) -> dict:
    """name -> byte offsets of the 8-byte words equal to targets[name], from ``address`` on.

    Reads forward in 512-byte chunks only as far as needed: until each target has been seen and a
    different word follows its last match (the end of its run), so the scan stays inside the struct
    (the fields looked for are never its last ones).
    """
    words = np.empty(0, np.uint64)
    want = {k: np.uint64(v) for k, v in targets.items()}
    chunk = 512
    while words.size * WORD < limit:
        new = np.frombuffer(ctypes.string_at(address + words.size * WORD, chunk), np.uint64)
        words = np.concatenate([words, new])
        done = True
        for v in want.values():
            hits = np.flatnonzero(words == v)
            if hits.size == 0 or hits[-1] >= words.size - 1:
                done = False
                break
        if done:
            return {k: np.flatnonzero(words == v) * WORD for k, v in want.items()}
    missing = [k for k, v in want.items() if not np.any(words == v)]
    raise LayoutError(f"struct fields {missing} not found within {limit} bytes of the struct")


def _last_of_run(name: str, offsets: np.ndarray) -> int:
    if offsets.size == 0:
        raise LayoutError(f"field {name}: its address does not appear in the struct")
    if np.any(np.diff(offsets) != WORD):
        raise LayoutError(f"field {name}: its address appears at non-adjacent offsets {offsets.tolist()}")
    return int(offsets[-1])


def _double_offset(obj, get, set_, name: str, limit: int = 1 << 16) -> int:
    """Offset of a double field of a struct: the only double that follows two written values."""
    found = []
    old = get()
    try:
        for value in (0.00123456789012345, 0.00987654321098765):
            set_(value)
            bits = np.float64(value).view(np.uint64)
            hits = _scan(obj._address, {name: int(bits)}, limit=limit)[name]
            if hits.size != 1:
                raise LayoutError(f"{name}: value {value} found at {hits.tolist()} in the struct")
            found.append(int(hits[0]))
    finally:
        set_(old)
    if found[0] != found[1]:
        raise LayoutError(f"{name}: offsets {found} differ between two written values")
    return found[0]


def _timestep_offset(m: mujoco.MjModel) -> int:
    """Offset of opt.timestep in the model struct."""
    return _double_offset(m, lambda: m.opt.timestep, lambda v: setattr(m.opt, "timestep", v), "opt.timestep")


def _time_offset(d: mujoco.MjData) -> int:
    """Offset of time in the data struct (after the solver statistics, ~160 kB in MuJoCo 4)."""
    return _double_offset(d, lambda: d.time, lambda v: setattr(d, "time", v), "time", limit=1 << 22)


_SIZES_BYTES = 4096  # the model struct's sizes (mjtSize words) lie within its first bytes


def _size_offsets(m: mujoco.MjModel, value: int) -> set:
    """Offsets of the 64-bit words equal to ``value`` among the first _SIZES_BYTES of the model struct."""
    words = np.frombuffer(ctypes.string_at(m._address, _SIZES_BYTES), np.int64)
    return set((np.flatnonzero(words == value) * WORD).tolist())


def _probe_layout(xml: str, nuser: int) -> tuple[dict, set]:
    """(offsets of the pointer fields and opt.timestep, candidate offsets of nuser_actuator)."""
    m = mujoco.MjModel.from_xml_string(xml)
    if m.nuser_actuator != nuser:
        raise LayoutError(f"probe model has nuser_actuator {m.nuser_actuator}, expected {nuser}")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    offs = {}
    hits = _scan(m._address, {k: getattr(m, f).ctypes.data for k, f in MODEL_FIELDS.items()})
    offs.update({k: _last_of_run(MODEL_FIELDS[k], v) for k, v in hits.items()})
    hits = _scan(d._address, {k: getattr(d, f).ctypes.data for k, f in DATA_FIELDS.items()})
    offs.update({k: _last_of_run(DATA_FIELDS[k], v) for k, v in hits.items()})
    offs["m_timestep"] = _timestep_offset(m)
    offs["d_time"] = _time_offset(d)
    return offs, _size_offsets(m, nuser)


def find_layout() -> Layout:
    """Measure the field offsets on both probe models and check that they agree (see module doc)."""
    if ctypes.sizeof(ctypes.c_void_p) != WORD:
        raise LayoutError("the native callbacks need a 64-bit process")
    (a, nuser_a), (b, nuser_b) = (_probe_layout(x, n) for x, n in zip((_PROBE_A, _PROBE_B), _NUSER_PROBES))
    if a != b:
        diff = {k: (a[k], b[k]) for k in a if a[k] != b[k]}
        raise LayoutError(f"field offsets differ between the probe models: {diff}")
    nuser = nuser_a & nuser_b
    if len(nuser) != 1:
        raise LayoutError(f"nuser_actuator: candidate offsets {sorted(nuser_a)} and {sorted(nuser_b)} in the "
                          f"probe models do not single out one word")
    lay = Layout(m_nuser=nuser.pop(), **a)
    model_offs = [lay.m_actadr, lay.m_actnum, lay.m_outadr, lay.m_user, lay.m_nuser, lay.m_timestep]
    data_offs = [lay.d_act, lay.d_act_dot, lay.d_ctrl, lay.d_length, lay.d_velocity, lay.d_time]
    if len(set(model_offs)) != len(model_offs) or len(set(data_offs)) != len(data_offs):
        raise LayoutError(f"two fields measured at the same offset: {lay}")
    return lay


# ----------------------------------------------------------------------------- raw memory in numba
@intrinsic
def _address_of(typingctx, ptr):
    """A void* as an int64 address."""
    sig = types.int64(ptr)

    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], ir.IntType(64))

    return sig, codegen


@intrinsic
def _load_f64(typingctx, addr):
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.load(builder.inttoptr(args[0], ir.DoubleType().as_pointer()))

    return sig, codegen


@intrinsic
def _load_i64(typingctx, addr):
    sig = types.int64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.load(builder.inttoptr(args[0], ir.IntType(64).as_pointer()))

    return sig, codegen


@intrinsic
def _load_i32(typingctx, addr):
    """An int field (C int is 32 bits on every platform MuJoCo supports), widened to int64."""
    sig = types.int64(types.int64)

    def codegen(context, builder, signature, args):
        v = builder.load(builder.inttoptr(args[0], ir.IntType(32).as_pointer()))
        return builder.sext(v, ir.IntType(64))

    return sig, codegen


@intrinsic
def _store_f64(typingctx, addr, value):
    sig = types.none(types.int64, types.float64)

    def codegen(context, builder, signature, args):
        builder.store(args[1], builder.inttoptr(args[0], ir.DoubleType().as_pointer()))
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _double_ptr(typingctx, addr):
    """An int64 address as a double* (for numba.carray)."""
    sig = types.CPointer(types.float64)(types.int64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], ir.DoubleType().as_pointer())

    return sig, codegen


_VOIDP = ir.IntType(8).as_pointer()


@intrinsic
def call_model_data(typingctx, fn, m, d):
    """Call the C function ``void fn(const mjModel* m, mjData* d)`` at address fn (all three int64).

    The function address arrives at run time, never as a compiled-in constant, so a caller stays
    cacheable on disk (numba refuses to cache code that embeds a ctypes pointer).
    """
    sig = types.none(types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_VOIDP, _VOIDP])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], _VOIDP), builder.inttoptr(args[2], _VOIDP)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _call_read_ctrl(typingctx, m, d, i, time, result):
    """``mj_readCtrl(m, d, i, time, result, 0)``; returns the int64 address it returns (0 when it
    interpolated into result; never for interp 0 = zero-order hold).

    The function is MuJoCo's own, declared by name and resolved when the compiled code is loaded
    (:func:`_link_mujoco` makes the library's symbols visible to numba's JIT), so no process-specific
    address is compiled in and the code caches on disk.
    """
    sig = types.int64(types.int64, types.int64, types.int64, types.float64, types.int64)

    def codegen(context, builder, signature, args):
        m_, d_, i_, t_, res_ = args
        dp = ir.DoubleType().as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(dp, [_VOIDP, _VOIDP, i32, ir.DoubleType(), dp, i32])
        f = cgutils.get_or_insert_function(builder.module, fnty, "mj_readCtrl")
        ptr = builder.call(f, [builder.inttoptr(m_, _VOIDP), builder.inttoptr(d_, _VOIDP), builder.trunc(i_, i32), t_,
                               builder.inttoptr(res_, dp), ir.Constant(i32, 0)])
        return builder.ptrtoint(ptr, ir.IntType(64))

    return sig, codegen


@njit(cache=True)
def _f64(ptr, k):
    return _load_f64(ptr + 8 * k)


@njit(cache=True)
def _row(base, field_offset, k):
    """Address of element k of the mjtNum array whose pointer field is at base + field_offset."""
    return _load_i64(base + field_offset) + 8 * k


@njit(cache=True)
def _int_at(base, field_offset, k):
    return _load_i32(_load_i64(base + field_offset) + 4 * k)


@njit(cache=True)
def _cylinder_row(m, i, lay):
    """Address of actuator i's packed parameter row (CylinderParam), or 0 if i is no hydroarc cylinder.

    A cylinder has an actuator_user row of at least N_CYLINDER_PARAMS doubles that starts with the tag,
    and the number of activations its row implies (``n_act``: P1, P2, V_cav and its spool states).
    """
    nuser = _load_i64(m + lay.m_nuser)
    if nuser < N_CYLINDER_PARAMS:
        return 0
    row = _row(m, lay.m_user, i * nuser)
    if _f64(row, CylinderParam.TAG) != TAG or _int_at(m, lay.m_actnum, i) != _f64(row, CylinderParam.n_act):
        return 0
    return row


@njit(cache=True)
def act_dyn_at(m, d, i, lay):
    """mjcb_act_dyn on raw addresses: writes the activation rates of cylinder i into d->act_dot
    (layout :class:`CylinderAct`): dP1/dt, dP2/dt, the discarded cavitation flow, the spool's.

    actdim > 1, so MuJoCo ignores the return value; other actuators are left alone (return 0). A
    delayed valve command is read through MuJoCo's mj_readCtrl.
    """
    p = _cylinder_row(m, i, lay)
    if p == 0:
        return 0.0
    P = CylinderParam
    A = CylinderAct
    prm = carray(_double_ptr(p), N_CYLINDER_PARAMS)
    adr = _int_at(m, lay.m_actadr, i)
    out = _int_at(m, lay.m_outadr, i)  # MuJoCo 4: length/velocity are per force output
    act = _row(d, lay.d_act, adr)
    act_dot = _row(d, lay.d_act_dot, adr)
    h = _load_f64(m + lay.m_timestep)
    x = (_f64(_row(d, lay.d_length, out), 0) - prm[P.L0]) * prm[P.swept]   # a motor's volumes are fixed
    xd = _f64(_row(d, lay.d_velocity, out), 0)
    P1 = _f64(act, A.P1)
    P2 = _f64(act, A.P2)
    if prm[P.extended] == 0.0:
        # the paper's model: the same arithmetic as before the optional effects existed
        dP1, dP2, q_cav = paper_rates(prm, _f64(_row(d, lay.d_ctrl, 0), i), P1, P2, x, xd, h * prm[P.force_lead])
    else:
        if prm[P.valve_delay] > 0.0:
            # the command MuJoCo's delay line holds for now (its act_dot slot as the scratch result)
            scratch = act_dot + 8 * A.V_cav
            ptr = _call_read_ctrl(m, d, i, _load_f64(d + lay.d_time), scratch)
            u = _load_f64(ptr if ptr != 0 else scratch)
        else:
            u = _f64(_row(d, lay.d_ctrl, 0), i)
        u_max = prm[P.u_max]
        u = saturate(u, u_max)
        order = prm[P.spool_order]
        if order > 0.0 and prm[P.force_lead] == 0.0:
            # RK4: the spool's continuous rates, integrated by MuJoCo with the rest (the exact transition
            # holds for one explicit step only); the flow uses the spool's position now
            xv = _f64(act, A.spool)
            zv = _f64(act, A.spool_rate) if order == 2.0 else 0.0
            dx, dz = spool_rates(int(order), prm[P.spool_omega], prm[P.spool_damping], xv, zv, u)
            _store_f64(act_dot + 8 * A.spool, dx)
            if order == 2.0:
                _store_f64(act_dot + 8 * A.spool_rate, dz)
            valve = saturate(xv, u_max)
        elif order > 0.0:
            if h == prm[P.spool_h]:
                a11, a12, a21, a22, b1, b2 = (prm[P.spool_a11], prm[P.spool_a12], prm[P.spool_a21],
                                              prm[P.spool_a22], prm[P.spool_b1], prm[P.spool_b2])
            else:  # the step was changed after the model was built
                a11, a12, a21, a22, b1, b2 = spool_coefficients(int(order), prm[P.spool_omega],
                                                                prm[P.spool_damping], h)
            xv = _f64(act, A.spool)
            zv = _f64(act, A.spool_rate) if order == 2.0 else 0.0
            xn, zn = spool_step(int(order), xv, zv, u, a11, a12, a21, a22, b1, b2, u_max)
            # Euler (act + h act_dot) lands on the exact transition; the flow of this step uses the
            # spool position at its end (a fast spool then is the ideal valve, not one step late)
            _store_f64(act_dot + 8 * A.spool, (xn - xv) / h)
            if order == 2.0:
                _store_f64(act_dot + 8 * A.spool_rate, (zn - zv) / h)
            valve = xn
        else:
            valve = u
        dP1, dP2, q_cav = cylinder_rates(prm, valve_opening(valve, prm[P.valve_deadband]), P1, P2, x, xd,
                                         h * prm[P.force_lead])
    _store_f64(act_dot + 8 * A.P1, dP1)
    _store_f64(act_dot + 8 * A.P2, dP2)
    _store_f64(act_dot + 8 * A.V_cav, q_cav)
    return 0.0


@njit(cache=True)
def act_bias_at(m, d, i, lay):
    """mjcb_act_bias on raw addresses: A1 P1 - A2 P2 at the next-step pressures act + h act_dot,
    less the seal friction (see hydroarc_mj.arm.callbacks for why the next-step pressures)."""
    p = _cylinder_row(m, i, lay)
    if p == 0:
        return 0.0
    P = CylinderParam
    adr = _int_at(m, lay.m_actadr, i)
    out = _int_at(m, lay.m_outadr, i)
    h = _load_f64(m + lay.m_timestep) * _f64(p, P.force_lead)
    act = _row(d, lay.d_act, adr)
    act_dot = _row(d, lay.d_act_dot, adr)
    P1 = _f64(act, CylinderAct.P1) + h * _f64(act_dot, CylinderAct.P1)
    P2 = _f64(act, CylinderAct.P2) + h * _f64(act_dot, CylinderAct.P2)
    return (cylinder_force(P1, P2, _f64(p, P.A1), _f64(p, P.A2))
            - seal_friction(_f64(_row(d, lay.d_velocity, out), 0), _f64(p, P.coulomb),
                            _f64(p, P.coulomb_velocity)))


MJF_ACT = types.float64(types.voidptr, types.voidptr, types.intc)


def compile_callbacks(layout: Layout):
    """(act_dyn, act_bias) numba cfuncs for this layout; install their ``.ctypes``."""
    lay = layout

    # Cached on disk: numba keys a closure's cache entry by the values it closes over, so the layout
    # measured here is part of the key and a cache written for another MuJoCo build is not reused.
    @cfunc(MJF_ACT, nopython=True, cache=True)
    def act_dyn(m, d, i):
        return act_dyn_at(_address_of(m), _address_of(d), i, lay)

    @cfunc(MJF_ACT, nopython=True, cache=True)
    def act_bias(m, d, i):
        return act_bias_at(_address_of(m), _address_of(d), i, lay)

    return act_dyn, act_bias


_library = None


def mujoco_library() -> ctypes.CDLL:
    """The MuJoCo shared library the Python bindings use (the ``libmujoco.so.*`` in the mujoco package).

    Loading it again by its path returns the instance already loaded by the bindings (the dynamic
    loader keeps one copy per library), so its global callback pointers are the ones
    ``mujoco.set_mjcb_act_dyn`` writes: :func:`function_address` callers check that.
    """
    global _library
    if _library is None:
        folder = os.path.dirname(mujoco.__file__)
        found = sorted(p for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll")
                       for p in glob.glob(os.path.join(folder, pattern)))
        if not found:
            raise LayoutError(f"no MuJoCo shared library in {folder}")
        _library = ctypes.CDLL(found[0])
    return _library


def _link_mujoco() -> None:
    """Make the MuJoCo library's symbols visible to numba's JIT (compiled code calls ``mj_readCtrl`` by
    name). Done once, when this module is imported: before any callback compiles or loads from the cache."""
    llvm.load_library_permanently(mujoco_library()._name)


def function_address(name: str) -> int:
    """Address of MuJoCo's C function ``name`` (e.g. ``mj_step``), for :func:`call_model_data`."""
    return int(ctypes.cast(getattr(mujoco_library(), name), ctypes.c_void_p).value)


def global_pointer(name: str) -> int:
    """The value of a global pointer variable of the MuJoCo library (e.g. ``mjcb_act_dyn``), 0 if NULL."""
    return int(ctypes.c_void_p.in_dll(mujoco_library(), name).value or 0)


_link_mujoco()

class TimersOff:
    """MuJoCo's per-stage timer callback ``mjcb_time`` unset while inside (thread-safe, nestable; one
    instance per process, :func:`timers_off`).

    The Python bindings install a clock as ``mjcb_time`` so that ``d.timer`` fills; ``mj_step`` then
    reads the clock around each of its stages, which costs about a quarter of this arm's step
    (measured by ``hydroarc bench``). The timers only measure: nothing in a step depends on them, and
    nothing in hydroarc reads them. The compiled loop runs inside this; the first user to enter
    saves the callback, the last to leave puts it back. Entering and leaving cost about a microsecond
    (an environment does it every step).
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._users = 0
        self._saved = None
        self._var = None

    def __enter__(self):
        with self._lock:
            if self._var is None:
                self._var = ctypes.c_void_p.in_dll(mujoco_library(), "mjcb_time")
            if self._users == 0:
                self._saved = self._var.value
                self._var.value = None
            self._users += 1
        return self

    def __exit__(self, *exc):
        with self._lock:
            self._users -= 1
            if self._users == 0:
                self._var.value = self._saved
        return False


TIMERS_OFF = TimersOff()


def timers_off() -> TimersOff:
    """The process's :class:`TimersOff`: ``with timers_off(): ...`` runs without MuJoCo's stage timers."""
    return TIMERS_OFF


def call(cb, m: mujoco.MjModel, d: mujoco.MjData, i: int) -> float:
    """Call a compiled callback on a model and data from Python (what MuJoCo does; for tests)."""
    return cb.ctypes(ctypes.c_void_p(m._address), ctypes.c_void_p(d._address), int(i))
