"""The plant's convergence checks as printable tables (``hydroarc crosscheck``, ``hydroarc convergence``)."""

from __future__ import annotations

import time

import numpy as np

from hydroarc_mj.arm.params import JOINT_NAMES
from hydroarc_mj.experiments.executor import Executor
from hydroarc_mj.run.result import ERROR_KEY

CONVERGENCE_KEYS = (ERROR_KEY, "rms_e")


def crosscheck_table(steps) -> str:
    """How far the MuJoCo plant is from the scipy reference ODE for each plant step (open loop,
    :func:`hydroarc_mj.verify.scipy_peer.crosscheck`), with the ratio to the next step (2 for first order)."""
    from hydroarc_mj.verify.scipy_peer import crosscheck

    t0 = time.perf_counter()
    ref, rows = crosscheck(tuple(steps))
    t_ode = time.perf_counter() - t0 - sum(r.wall_s for r in rows)
    amp = np.max(np.abs(ref.q - ref.q[0]), axis=0)
    lines = [f"reference ODE: DOP853 rtol 1e-10, {ref.nfev} RHS evaluations, {t_ode:.2f} s (incl. model builds)",
             "motion amplitude [rad]: " + ", ".join(f"{n} {a:.3f}" for n, a in zip(JOINT_NAMES, amp))]
    head = (["step [s]"] + [f"q {n} [%amp]" for n in JOINT_NAMES]
            + ["qd max [%]", "P [%Ps]", "ratio q", "ratio P", "MuJoCo [s]"])
    lines += [" | ".join(head), " | ".join("---" for _ in head)]
    prev = None
    for r in rows:
        ratio_q = "" if prev is None else f"{np.max(prev.q_rel) / np.max(r.q_rel):.3f}"
        ratio_P = "" if prev is None else f"{prev.P_rel / r.P_rel:.3f}"
        cells = ([f"{r.timestep:.4g}"] + [f"{100 * e:.4f}" for e in r.q_rel]
                 + [f"{100 * np.max(r.qd_rel):.4f}", f"{100 * r.P_rel:.4f}", ratio_q, ratio_P, f"{r.wall_s:.2f}"])
        lines.append(" | ".join(cells))
        prev = r
    return "\n".join(lines)


def _convergence_run(job):
    from hydroarc_mj.run.build import run_case

    case, controller, h = job
    return job, run_case(case, controller, gains="paper", plant_dt=h).metrics()


def convergence_table(cases, controllers, steps, jobs: int = 1) -> str:
    """The largest relative change over the joints of max|e| after settling and RMS e between
    consecutive plant steps, for each case and controller (the default step's justification)."""
    from hydroarc_mj.run.warmup import warm_up

    warm_up(controllers)
    work = [(c, k, h) for c in cases for k in controllers for h in steps]
    with Executor("serial" if jobs == 1 else "local", workers=jobs) as executor:
        res = dict(executor.map(_convergence_run, work))
    pairs = list(zip(steps, steps[1:]))
    lines = ["largest relative change over the joints when the step is halved (max|e| after settling / RMS e)",
             "case      controller   " + "  ".join(f"{a:.3g}->{b:.3g} s" for a, b in pairs)]
    worst = {}
    for c in cases:
        for k in controllers:
            cells = []
            for a, b in pairs:
                ch = [np.max(np.abs(np.array(res[c, k, b][key]) / np.array(res[c, k, a][key]) - 1))
                      for key in CONVERGENCE_KEYS]
                worst[a, b] = max(worst.get((a, b), 0.0), *ch)
                cells.append(f"{100 * ch[0]:5.1f}% / {100 * ch[1]:5.1f}%")
            lines.append(f"{c:9s} {k:12s} " + "   ".join(cells))
    lines += [f"worst change {a:.3g} -> {b:.3g} s: {100 * w:.1f}%" for (a, b), w in worst.items()]
    return "\n".join(lines)
