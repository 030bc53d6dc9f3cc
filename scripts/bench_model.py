"""Time the analytic-model hot path and check its outputs against a saved reference (issue 5).

The coordinated ARC controllers evaluate ``hydroarc_mj.dynamics`` several times per sample, in
float and in complex arithmetic (complex-step derivatives), so this times each function for both
dtypes: median over repeats of the mean time per call over ~20 random states, after a warm-up
call (numba compiles on first use).

    PYTHONPATH=. python scripts/bench_model.py --save   # before a change: reference outputs + timings
    PYTHONPATH=. python scripts/bench_model.py          # after: speed-up and max relative difference

The reference (``--ref``, default /tmp/model_ref.npz) holds every output at every state and the
baseline timings. The machine is shared, so the minimum over repeats is printed beside the median.
A call from Python pays numba's dispatch (typing and unboxing the 15-array ``Chain`` named tuple,
~2 us here) on top of the work; ``--in-numba`` also times the model functions called from a numba
loop, which is how the controllers' own numba code calls them. The difference is max|a - b| / max|b|
per output array, with the real and the imaginary parts compared separately (the imaginary part of
a complex-step evaluation is ~1e-30 of the real part, so a complex norm would hide any error in it).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
from numba import njit

from controllers import arc_core, observer, overparam
from hydroarc_mj import dynamics
from hydroarc_mj.simulation import nominal_model

N_STATES = 20
SEED = 5
# gains fixed here (not imported) so that the reference does not move when the controllers' gains do
K1 = 200.0
K2 = np.array([310.0, 250.0, 240.0])
KS2 = np.array([1500.0, 1500.0, 800.0])
KO = np.array([5500.0, 6000.0, 3500.0])
DT = 1e-3
Q_LO = np.array([-0.785, -0.35, -2.27])   # joint ranges of mjcf/arm.xml
Q_HI = np.array([0.785, 0.7, -0.87])


def random_states(n=N_STATES, seed=SEED):
    """Per state: float q, qd, th, r0, r1, r2, directions for the rate, P_L, theta_bar, ydr, and the
    complex perturbations used to evaluate the model off the real axis."""
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(n):
        q = rng.uniform(Q_LO, Q_HI)
        s = dict(q=q, qd=rng.standard_normal(3), th=np.concatenate([[rng.uniform(0, 60)], rng.uniform(-200, 200, 3)]),
                 r0=q + 0.01 * rng.standard_normal(3), r1=rng.standard_normal(3), r2=5 * rng.standard_normal(3),
                 dq=rng.standard_normal(3), dqd=10 * rng.standard_normal(3), dth=rng.standard_normal(4),
                 dr0=rng.standard_normal(3), dr1=rng.standard_normal(3), dr2=rng.standard_normal(3),
                 P_L=rng.uniform(-2e4, 2e4, 3), ydr=rng.standard_normal(3))
        s["theta_bar"] = s["th"] + rng.standard_normal(4)
        # a finite imaginary part (not 1e-30) exercises every complex product, imag*imag included
        s["qc"] = q + 0.05j * rng.standard_normal(3)
        s["qdc"] = s["qd"] + 0.05j * rng.standard_normal(3)
        s["thc"] = s["th"] + 0.05j * rng.standard_normal(4)
        states.append(s)
    return states


def cases(chain):
    """name -> (function of one state returning a tuple of arrays)."""
    c = {
        "mass_matrix_terms/float": lambda s: dynamics.mass_matrix_terms(chain, s["q"]),
        "mass_matrix_terms/complex": lambda s: dynamics.mass_matrix_terms(chain, s["qc"]),
        "coriolis_terms/float": lambda s: dynamics.coriolis_terms(chain, s["q"], s["qd"]),
        "coriolis_terms/complex": lambda s: dynamics.coriolis_terms(chain, s["qc"], s["qdc"]),
        "gravity_terms/float": lambda s: dynamics.gravity_terms(chain, s["q"]),
        "gravity_terms/complex": lambda s: dynamics.gravity_terms(chain, s["qc"]),
        "cylinder_geometry/float": lambda s: dynamics.cylinder_geometry(chain, s["q"]),
        "cylinder_geometry/complex": lambda s: dynamics.cylinder_geometry(chain, s["qc"]),
        "mass_matrix_derivatives/float": lambda s: dynamics.mass_matrix_derivatives(chain, s["q"]),
        "mass_matrix_derivatives/complex": lambda s: dynamics.mass_matrix_derivatives(chain, s["qc"]),
        "virtual_control/float": lambda s: (arc_core.virtual_control(
            chain, s["q"], s["qd"], s["th"], s["r0"], s["r1"], s["r2"], K1, K2, KS2),),
        "virtual_control/complex": lambda s: (arc_core.virtual_control(
            chain, s["qc"], s["qdc"], s["thc"], s["r0"] + 0j, s["r1"] + 0j, s["r2"] + 0j, K1, K2, KS2),),
        "virtual_control_rate/float": lambda s: arc_core.virtual_control_rate(
            chain, s["q"], s["qd"], s["th"], s["r0"], s["r1"], s["r2"], s["dq"], s["dqd"], s["dth"],
            s["dr0"], s["dr1"], s["dr2"], K1, K2, KS2),
        "step1_regressor/float": lambda s: arc_core.step1_regressor(
            chain, s["q"], s["qd"], s["r0"], s["r1"], s["r2"], K1),
        "observer_accel/float": lambda s: observer.observer_accel(
            chain, s["q"], s["qd"], s["ydr"], s["P_L"], s["theta_bar"], KO, DT),
        "adjugate_model/float": lambda s: overparam.adjugate_model(chain, s["q"], s["qd"]),
    }
    if hasattr(dynamics, "rigid_body_terms"):  # the fused evaluation (new in issue 5)
        c["rigid_body_terms/float"] = lambda s: dynamics.rigid_body_terms(chain, s["q"], s["qd"])
        c["rigid_body_terms/complex"] = lambda s: dynamics.rigid_body_terms(chain, s["qc"], s["qdc"])
    return c


def time_case(fn, states, repeats):
    """(median, min) over repeats of the mean seconds per call over all states."""
    for s in states:
        fn(s)
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for s in states:
            fn(s)
        per_call.append((time.perf_counter() - t0) / len(states))
    return statistics.median(per_call), min(per_call)


@njit
def _loop_q(fn, chain, Q, n):
    acc = 0.0
    for _ in range(n):
        for i in range(Q.shape[0]):
            acc += fn(chain, Q[i])[0].ravel()[0].real  # keeps the call from being optimised away
    return acc


@njit
def _loop_qqd(fn, chain, Q, Qd, n):
    acc = 0.0
    for _ in range(n):
        for i in range(Q.shape[0]):
            acc += fn(chain, Q[i], Qd[i])[0].ravel()[0].real
    return acc


def in_numba_cases(chain, states):
    """name -> function of n running n sweeps over the states inside numba."""
    Qf = np.array([s["q"] for s in states])
    Qdf = np.array([s["qd"] for s in states])
    Qc = np.array([s["qc"] for s in states])
    Qdc = np.array([s["qdc"] for s in states])
    c = {}
    for name in ("mass_matrix_terms", "gravity_terms", "cylinder_geometry", "mass_matrix_derivatives"):
        fn = getattr(dynamics, name)
        c[f"{name}/float"] = lambda n, fn=fn: _loop_q(fn, chain, Qf, n)
        c[f"{name}/complex"] = lambda n, fn=fn: _loop_q(fn, chain, Qc, n)
    for name in ("coriolis_terms", "rigid_body_terms"):
        if hasattr(dynamics, name):
            fn = getattr(dynamics, name)
            c[f"{name}/float"] = lambda n, fn=fn: _loop_qqd(fn, chain, Qf, Qdf, n)
            c[f"{name}/complex"] = lambda n, fn=fn: _loop_qqd(fn, chain, Qc, Qdc, n)
    return c


def time_in_numba(run, n_states, repeats, sweeps=50):
    run(1)
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(sweeps)
        per_call.append((time.perf_counter() - t0) / (sweeps * n_states))
    return statistics.median(per_call), min(per_call)


def rel_diff(a, b):
    """max |a - b| / max |b|, real and imaginary parts separately (0 where both are exactly 0)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return np.inf
    worst = 0.0
    for part in (np.real, np.imag):
        pa, pb = part(a), part(b)
        scale = np.max(np.abs(pb)) if pb.size else 0.0
        err = np.max(np.abs(pa - pb)) if pb.size else 0.0
        if scale == 0.0:
            worst = max(worst, 0.0 if err == 0.0 else np.inf)
        else:
            worst = max(worst, err / scale)
    return worst


def _report(out, ref, name, key, t, with_diff):
    """One table row; stores the timings (and, with_diff, compares the outputs) under key."""
    out[f"time__{key}"] = np.array(t)
    if ref is not None and f"time__{key}" in ref:
        t0 = ref[f"time__{key}"]
        times = f"{t0[0] * 1e6:8.2f} {t0[1] * 1e6:7.2f} {t[0] * 1e6:8.2f} {t[1] * 1e6:7.2f} {t0[1] / t[1]:7.1f}x"
        diff = ""
        if with_diff:
            diff = f"{max(rel_diff(out[k], ref[k]) for k in out if k.startswith(f'out__{key}__')):12.2e}"
    else:
        times, diff = f"{'':8s} {'':7s} {t[0] * 1e6:8.2f} {t[1] * 1e6:7.2f} {'':8s}", ""
    print(f"{name:34s} {times} {diff}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--save", action="store_true", help="write the reference outputs and timings")
    ap.add_argument("--ref", type=Path, default=Path("/tmp/model_ref.npz"))
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--only", default="", help="substring filter on the case names")
    ap.add_argument("--in-numba", action="store_true", help="also time the model functions inside numba")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        raise ValueError(f"--repeats must be >= 1; got {args.repeats}")

    chain = nominal_model().dynamics.chain
    states = random_states()
    ref = None if args.save or not args.ref.exists() else dict(np.load(args.ref))
    out = {}
    print(f"{'[us per call]':34s} {'before':>8s} {'(min)':>7s} {'now':>8s} {'(min)':>7s} {'min/min':>8s}"
          f" {'max rel diff':>12s}")
    print("called from Python:")
    for name, fn in cases(chain).items():
        if args.only not in name:
            continue
        key = name.replace("/", "__")
        for i, s in enumerate(states):
            for k, arr in enumerate(fn(s)):
                out[f"out__{key}__{i}__{k}"] = np.asarray(arr)
        _report(out, ref, name, key, time_case(fn, states, args.repeats), True)
    if args.in_numba:
        print("called from numba:")
        for name, run in in_numba_cases(chain, states).items():
            if args.only in name:
                _report(out, ref, name, "numba__" + name.replace("/", "__"),
                        time_in_numba(run, len(states), args.repeats), False)
    if ref is None:
        np.savez(args.ref, **out)
        print(f"reference saved to {args.ref}")


if __name__ == "__main__":
    main()
