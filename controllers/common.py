"""Pieces shared by the controllers: the machine's joints (names, per-joint defaults, what the laws
require of the machine), gain checks, projection, the load-flow inversion (eq. 23) and the
compressibility flow. Pure functions on arrays, compiled with numba.

Machines of any number n of joints. The laws take n from the nominal model once (``nominal.n_joints``)
and their arrays are sized by it; the compiled functions read n from their arguments' shapes. The
defaults of the built-in controllers are the paper arm's per-joint numbers (swing, boom, stick); on a
machine of n != 3 joints each per-joint default is :func:`per_joint_default`: n copies of the median of
the paper arm's three values (the paper's gains are for its three joints; the median is the middle
joint's scale, and no joint's number is singled out).
"""

from __future__ import annotations

import functools
import re

import numpy as np
from numba import njit

from hydroarc_mj.arm.hydraulics import signed_root
from hydroarc_mj.arm.params import JOINT_NAMES

from .valve_step import valve_space


def joint_names(nominal) -> tuple[str, ...]:
    """The machine's joint names: ``nominal.joint_names`` where it names every joint, else the paper arm's
    (swing, boom, stick) for 3 joints, else "joint 1", "joint 2", ..."""
    n = nominal.n_joints
    names = tuple(getattr(nominal, "joint_names", ()) or ())
    if len(names) == n:
        return names
    if n == len(JOINT_NAMES):
        return JOINT_NAMES
    return tuple(f"joint {i + 1}" for i in range(n))


def name_token(joint: str) -> str:
    """A joint name as it appears in an estimate's name (``T_swing``; "joint 1" -> ``T_joint_1``)."""
    return re.sub(r"\W", "_", joint)


def per_joint_default(paper, n: int) -> tuple:
    """A per-joint default of the paper arm (one number per joint, swing, boom, stick) on a machine of n
    joints: itself for n = 3, else n copies of the median of its three numbers."""
    paper = tuple(float(v) for v in paper)
    if n == len(paper):
        return paper
    return (float(np.median(paper)),) * n


def joint_space(space: dict, n: int) -> dict:
    """A search space (option -> :class:`~hydroarc_mj.control.controller.Gain`) of the paper arm on n joints:
    each per-joint Gain (size 3) of size n, a per-entry range sized by :func:`per_joint_default`; the
    others as they are (a controller sizes its 1 + n and 2 n entries itself)."""
    out = {}
    for option, g in space.items():
        if g.size == 3:
            low = per_joint_default(g.low, n) if isinstance(g.low, tuple) else g.low
            high = per_joint_default(g.high, n) if isinstance(g.high, tuple) else g.high
            g = g._replace(low=low, high=high, size=n)
        out[option] = g
    return out


def require_joint_actuators(nominal, controller: str) -> None:
    """ValueError naming the controller, the actuator and the joint unless actuator i moves with joint i
    alone (dx/dq diagonal): the laws invert each actuator's force and flow on its own joint (P_Ld =
    tau_d / (dx/dq)_ii, the valve inversion per actuator). Checked at the middle of the joint range and
    at two other poses inside it."""
    lo, hi = np.asarray(nominal.joint_range, float).T
    names = joint_names(nominal)
    for s in (0.5, 0.2, 0.8):
        q = lo + s * (hi - lo)
        dx = np.asarray(nominal.dynamics.dxdq_full(q), float)
        n = q.shape[0]
        if dx.shape != (n, n):
            raise ValueError(f"controller {controller!r} needs one actuator per joint; dx/dq has shape {dx.shape} "
                             f"for the {n} joints ({', '.join(names)})")
        for i in range(n):
            for j in range(n):
                if i != j and abs(dx[i, j]) > 1e-12 * max(abs(dx[i, i]), 1e-300):
                    raise ValueError(f"controller {controller!r} needs actuator {i + 1} to move with joint "
                                     f"{names[i]!r} alone; its dx/dq on joint {names[j]!r} is {dx[i, j]:.3g}")


def _inertia_and_capacity(nominal, home) -> tuple[np.ndarray, np.ndarray]:
    """Per joint at pose ``home``: M_ii with no payload [kg m^2] and the torque its actuator gives with the
    supply across its bore side, |dx/dq| A1 Ps [N m]."""
    M = np.diag(nominal.dynamics.mass_matrix(home, 0.0))
    capacity = np.abs(nominal.dynamics.dxdq(home)) * nominal.hydraulics.A1 * nominal.hydraulics.Ps
    return M, capacity


@functools.lru_cache(maxsize=1)
def arm_reference() -> tuple[float, float]:
    """The paper arm's medians over its joints of M_ii (27.9 kg m^2) and of the actuator torque |dx/dq| A1 Ps
    (2.81e3 N m) at its rest pose: what its per-joint defaults and search ranges were set for."""
    from hydroarc_mj.arm.machine import load_machine
    from hydroarc_mj.control.controller import nominal_model

    M, capacity = _inertia_and_capacity(nominal_model(machine="arm"), np.array(load_machine("arm").home))
    return float(np.median(M)), float(np.median(capacity))


def inertia_scale(nominal):
    """(n,) the factor for a gain in units of torque (a z2 feedback [N m s/rad], a T_n adaptation rate) on a
    machine other than the paper arm (None on the arm: its gains are its own): per joint the smaller of M_ii
    over the arm's median and the actuator's torque |dx/dq| A1 Ps over the arm's median, at the rest pose. The
    first keeps each loop's rate K2 / M_ii at the arm's; the second keeps what the gains ask of the actuator
    (sensor noise times the gain, against the torque it has) at the arm's share where a joint is heavy for
    its drive (the excavator's swing: 5.8e3 by inertia, 25 by torque)."""
    if nominal.machine == "arm" or nominal.dynamics is None:
        return None
    from hydroarc_mj.arm.machine import load_machine

    M, capacity = _inertia_and_capacity(nominal, np.array(load_machine(nominal.machine).home))
    M_ref, capacity_ref = arm_reference()
    return np.minimum(M / M_ref, capacity / capacity_ref)


class JointOptions:
    """Mixin of the built-in controllers: the machine's joints and per-joint options sized by them.

    :meth:`init_joints` reads n (``self.n``) and the joint names (``self.joints``) from the nominal model and
    checks what the law needs of the machine. A per-joint option left at its default (``defaults``: option
    name -> the paper arm's value, the very object in the constructor's signature) on a machine of
    n != 3 joints is :func:`per_joint_default` of it; a 1 + n vector (``theta_options``: [the payload's
    entry, one per joint]) keeps its first entry and sizes the rest so. A value the user gives is taken
    as it is: of the wrong length, a ValueError naming the option, the length and the joints.
    """

    #: the constructor's per-joint defaults (the paper arm's), by option name
    defaults: dict = {}
    #: the options that are 1 + n vectors [m_L's entry, one per joint]
    theta_options: tuple = ()
    #: per-joint options in units of torque, scaled by :func:`inertia_scale` on another machine (defaults and
    #: search ranges); for a 1 + n option of ``theta_options`` its joint entries are scaled, for a 2 n one both
    #: halves
    inertia_scaled: tuple = ()

    def init_joints(self, nominal, analytic: bool = True) -> None:
        """n and the joint names; with ``analytic`` (a law on the analytic rigid-body model) the machine must
        be a serial chain, and actuator i must move with joint i alone (:func:`require_joint_actuators`)."""
        if analytic:
            nominal.require_serial_chain(self.name)
        require_joint_actuators(nominal, self.name)
        self.n = nominal.n_joints
        self.joints = joint_names(nominal)
        self.scale = inertia_scale(nominal) if analytic else None

    @classmethod
    def paper_default(cls, option: str, n: int, scale=None):
        """The default of a per-joint (or 1 + n) option on a machine of n joints (the constructor's own for
        n = 3), or None where the option is not one of ``defaults``: what a tuner on another machine
        starts from in place of the signature's 3-joint default. ``scale`` (:func:`inertia_scale`) multiplies
        the options of ``inertia_scaled``."""
        paper = cls.defaults.get(option)
        if paper is None or (n == 3 and scale is None):
            return paper
        theta = option in cls.theta_options
        joint = per_joint_default(paper[1:] if theta else paper, n)
        if scale is not None and option in cls.inertia_scaled:
            joint = tuple(float(v * s) for v, s in zip(joint, scale))
        return ((float(paper[0]),) + joint) if theta else joint

    @classmethod
    def paper_default_for(cls, option: str, nominal):
        """:meth:`paper_default` on the machine of a nominal model."""
        return cls.paper_default(option, nominal.n_joints, inertia_scale(nominal))

    @classmethod
    def machine_space(cls, space: dict, nominal) -> dict:
        """A search space sized for n joints with the ranges of ``inertia_scaled`` scaled by the machine's
        :func:`inertia_scale` (as it is on the paper arm), and, for a valve-aware law told of a valve, the valve
        step's options (:func:`~controllers.valve_step.valve_space`)."""
        if getattr(cls, "valve_aware", False):
            space = valve_space(space, nominal)
        scale = inertia_scale(nominal)
        if scale is None:
            return space
        out = dict(space)
        for option in cls.inertia_scaled:
            g = out.get(option)
            if g is None:
                continue
            n = len(scale)
            factor = {n: scale, n + 1: np.r_[1.0, scale], 2 * n: np.r_[scale, scale]}[g.size]
            lo = np.broadcast_to(np.asarray(g.low, float), (g.size,)) * factor
            hi = np.broadcast_to(np.asarray(g.high, float), (g.size,)) * factor
            out[option] = g._replace(low=tuple(lo.tolist()), high=tuple(hi.tolist()))
        return out

    def sized(self, option, value):
        """``value`` itself, or, where it is the constructor's default (the very object), that default on
        this machine (:meth:`paper_default`)."""
        paper = self.defaults.get(option)
        if paper is None or value is not paper:
            return value
        return self.paper_default(option, self.n, getattr(self, "scale", None))

    def joint_gain(self, option, value, allow_negative=False):
        """A per-joint option as (n,) floats (>= 0 unless ``allow_negative``), or a ValueError naming it, n and
        the joints."""
        return gain(option, self.sized(option, value), (self.n,), allow_negative=allow_negative,
                    labels=self.joints)

    def joint_numbers(self, option, value, positive=True):
        """A per-joint option given as one number or one per joint (:func:`per_joint`)."""
        return per_joint(option, self.sized(option, value), self.joints, positive)

    def theta_gain(self, option, value, labels, allow_negative=False):
        """A 1 + n option (``labels``: its entries' names) as floats, or a ValueError naming it."""
        return gain(option, self.sized(option, value), (self.n + 1,), allow_negative=allow_negative, labels=labels)


def gain(name: str, value, shape: tuple, allow_negative: bool = False, labels: tuple = ()):
    """A controller gain as a float array of the given shape, or a ValueError naming it (and, where
    ``labels`` names the entries, e.g. the joints, what each entry is)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"controller option {name} must be numbers of shape {shape}; got {value!r}") from None
    if arr.shape != shape:
        what = f" (entries: {', '.join(labels)})" if labels else ""
        raise ValueError(f"controller option {name} must have shape {shape}; got shape {arr.shape}{what}")
    if not np.all(np.isfinite(arr)) or (not allow_negative and np.any(arr < 0)):
        rng = "finite" if allow_negative else "finite and >= 0"
        raise ValueError(f"controller option {name} must be {rng}; got {arr.tolist()}")
    return arr if shape else float(arr)


def choice(name: str, value, allowed: tuple):
    """``value`` if it is one of ``allowed``, or a ValueError naming the option and what it may be."""
    if value not in allowed:
        raise ValueError(f"controller option {name} must be one of {allowed}; got {value!r}")
    return value


def per_joint(name, value, joints=JOINT_NAMES, positive=True):
    """One number or one per joint (``joints``: their names) as a float array of len(joints), > 0 (or
    >= 0), or a ValueError naming the option, the number of entries expected and the joints."""
    n = len(joints)
    try:
        arr = np.asarray(value, float)
    except (TypeError, ValueError):
        arr = np.full(0, np.nan)
    if arr.shape == ():
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or (positive and np.any(arr <= 0)) or np.any(arr < 0):
        lim = "> 0" if positive else ">= 0"
        raise ValueError(f"controller option {name} must be one number or {n} finite numbers {lim} "
                         f"({', '.join(joints)}); got {value!r}")
    return arr


def triplet(name, value, positive=True):
    """One number or 3 (swing, boom, stick) as a float array of 3 (:func:`per_joint` on the paper arm)."""
    return per_joint(name, value, JOINT_NAMES, positive)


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
    holds the nominal hydraulic numbers (:class:`~hydroarc_mj.control.controller.NominalHydraulics`):
    V1 = Vh1 + swept A1 x, V2 = Vh2 - swept A2 x (swept 1 for a cylinder, 0 for a motor's fixed volumes).
    The pressure-drop roots use the plant's smoothed root and a floor at sqrt(dP_laminar), so the
    inversion stays finite when a chamber reaches Ps or Pr (there the valve cannot help anyway).
    """
    n = QLd.shape[0]
    u = np.empty(n)
    A1, A2, Vh1, Vh2, kq1, kq2, sw = hyd.A1, hyd.A2, hyd.Vh1, hyd.Vh2, hyd.kq1, hyd.kq2, hyd.swept
    Ps, Pr, dp_lam = hyd.Ps, hyd.Pr, hyd.dP_laminar
    floor = np.sqrt(dp_lam)
    for i in range(n):
        V1 = Vh1[i] + sw[i] * A1[i] * x[i]     # (swept A1) x: exactly A1 x for a cylinder
        V2 = Vh2[i] - sw[i] * A2[i] * x[i]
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
    """(A1^2 V1^-1 + A2^2 V2^-1) xdot: the load flow that the piston motion absorbs (eq. 21); V1, V2 as in
    :func:`valve_command`."""
    n = x.shape[0]
    out = np.empty(n)
    A1, A2, Vh1, Vh2, sw = hyd.A1, hyd.A2, hyd.Vh1, hyd.Vh2, hyd.swept
    for i in range(n):
        V1 = Vh1[i] + sw[i] * A1[i] * x[i]
        V2 = Vh2[i] - sw[i] * A2[i] * x[i]
        out[i] = (A1[i] * A1[i] / V1 + A2[i] * A2[i] / V2) * xd[i]
    return out

