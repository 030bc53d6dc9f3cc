"""The plant's convergence checks as printable tables (``hydroarc crosscheck``, ``hydroarc convergence``,
``hydroarc integrators``)."""

from __future__ import annotations

import time

import numpy as np

from hydroarc_mj.arm.params import JOINT_NAMES
from hydroarc_mj.experiments.executor import Executor
from hydroarc_mj.run.result import ERROR_KEY

CONVERGENCE_KEYS = (ERROR_KEY, "rms_e")


def crosscheck_table(steps, integrator: str = "euler", hold: float | None = None) -> str:
    """How far the MuJoCo plant is from the scipy reference ODE for each plant step (open loop,
    :func:`hydroarc_mj.verify.scipy_peer.crosscheck`), with the ratio to the next step (2 for first order)."""
    from hydroarc_mj.verify.scipy_peer import crosscheck

    t0 = time.perf_counter()
    ref, rows = crosscheck(tuple(steps), integrator=integrator, hold=hold)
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


def metric_change(m: dict, ref: dict, key: str) -> tuple[float, int]:
    """The largest relative change over the joints of metric ``key`` of run metrics ``m`` against ``ref``, and
    its joint."""
    rel = np.abs(np.array(m[key]) / np.array(ref[key]) - 1)
    j = int(np.argmax(rel))
    return float(rel[j]), j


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
                ch = [metric_change(res[c, k, b], res[c, k, a], key)[0] for key in CONVERGENCE_KEYS]
                worst[a, b] = max(worst.get((a, b), 0.0), *ch)
                cells.append(f"{100 * ch[0]:5.1f}% / {100 * ch[1]:5.1f}%")
            lines.append(f"{c:9s} {k:12s} " + "   ".join(cells))
    lines += [f"worst change {a:.3g} -> {b:.3g} s: {100 * w:.1f}%" for (a, b), w in worst.items()]
    return "\n".join(lines)


#: the (integrator, plant step) pairs of the integrator table, and the reference its metric changes are taken against
SCHEMES = (("euler", 1.25e-4), ("euler", 2.5e-4), ("euler", 5e-4), ("euler", 1e-3),
           ("rk4", 2.5e-4), ("rk4", 5e-4), ("rk4", 1e-3))
REFERENCE = ("rk4", 1.25e-4)
TODAY = ("euler", 1.25e-4)
INTEGRATOR_BLOCK = "integrator-table"
INTEGRATOR_STUDY_BLOCK = "integrator-study"
HOLD = 1e-3          # [s] the crosscheck's command held over the controller's sample


def _scheme_run(job):
    from hydroarc_mj.run.build import case_scenario, run_scenario
    from hydroarc_mj.run.cases import get_case

    case, controller, gains, scheme, h, machine = job
    sc = case_scenario(get_case(case, machine), controller, gains=gains).override(
        {"plant.timestep": h, "plant.integrator": scheme})
    r = run_scenario(sc)
    return job, (r.metrics(), r.wall_time, bool(r.diverged))


def integrator_blocks(machine: str) -> tuple[str, str]:
    """The documentation blocks of a machine's integrator tables (the paper arm's, or prefixed by the machine)."""
    from hydroarc_mj.run.cases import PAPER_MACHINE

    prefix = "" if machine == PAPER_MACHINE else f"{machine}-"
    return prefix + INTEGRATOR_BLOCK, prefix + INTEGRATOR_STUDY_BLOCK


def integrator_table(jobs: int = 1, schemes=SCHEMES, machine: str = "arm") -> tuple[str, str, dict]:
    """The plant's integrators side by side: per (integrator, step) the open-loop error against the scipy ODE
    (the command held over 1 ms samples in both, so that it is the integration's error alone) and, over the
    study (every case, controller and gain set), the largest relative change of a tracking-error metric (max|e|
    after 0.5 s and RMS e, every joint) against RK4 at 0.125 ms and against Euler at 0.125 ms; the Markdown
    table, the study's max|e| after 0.5 s run by run at Euler 0.125 ms, RK4 1 ms and RK4 0.125 ms, and the
    numbers."""
    from hydroarc_mj.control import registry
    from hydroarc_mj.run.cases import PAPER_MACHINE, machine_cases
    from hydroarc_mj.run.warmup import warm_up
    from hydroarc_mj.verify.scipy_peer import crosscheck

    controllers = registry.names()
    cases = machine_cases(machine)
    settings = list(dict.fromkeys([TODAY, *schemes, REFERENCE]))
    cross = {}
    if machine == PAPER_MACHINE:     # the scipy peer is the paper arm's
        for scheme in dict.fromkeys(s for s, _ in settings):
            steps = tuple(h for s, h in settings if s == scheme)
            _, rows = crosscheck(steps, integrator=scheme, hold=HOLD)
            cross.update({(scheme, r.timestep): r for r in rows})
    warm_up(controllers)
    # the study's gain sets as the study resolves them (a controller without a tuned set on a machine runs its own)
    keys = list(dict.fromkeys((c, k, registry.resolve_gain_set(k, None if g == "tuned" else g, machine)[0])
                              for c in cases for k in controllers for g in ("tuned", "paper")))
    work = [(*key, s, h, machine) for key in keys for s, h in settings]
    with Executor("serial" if jobs == 1 else "local", workers=jobs) as executor:
        res = dict(executor.map(_scheme_run, work))
    runs = {(s, h): {key: res[(*key, s, h, machine)] for key in keys} for s, h in settings}

    def change(a, b):
        """The largest relative change of a metric of setting a against setting b, where it is, and the median
        over the runs of each run's largest change."""
        worst, where, per_run = 0.0, "", []
        for key, (m, _, _) in runs[a].items():
            ref = runs[b][key][0]
            run_worst = 0.0
            for name in CONVERGENCE_KEYS:
                rel, j = metric_change(m, ref, name)
                run_worst = max(run_worst, rel)
                if rel > worst:
                    worst = rel
                    where = (f"{key[0]}, {key[1]} ({key[2]}), {name} of joint {j}: {1e3 * m[name][j]:.4g} against "
                             f"{1e3 * ref[name][j]:.4g} mrad")
            per_run.append(run_worst)
        return worst, where, float(np.median(per_run))

    numbers = {}
    n_runs = len(runs[TODAY])
    lines = ["| integrator | step [ms] | q error vs scipy [% of motion] | P error [% of Ps] | study metrics vs RK4 "
             f"0.125 ms: largest (median run) | vs Euler 0.125 ms | diverged | wall [s], {n_runs} runs |",
             "|---|---|---|---|---|---|---|---|"]
    for s, h in settings:
        r = cross.get((s, h))
        (vs_ref, where_ref, med_ref), (vs_today, where_today, med_today) = change((s, h), REFERENCE), \
            change((s, h), TODAY)
        wall = sum(w for _, w, _ in runs[s, h].values())
        diverged = sum(d for _, _, d in runs[s, h].values())
        numbers[f"{s} {h:g}"] = dict(q_rel=None if r is None else float(np.max(r.q_rel)),
                                     P_rel=None if r is None else r.P_rel, vs_reference=vs_ref,
                                     vs_euler_0125=vs_today, median_vs_reference=med_ref,
                                     median_vs_euler_0125=med_today, wall_s=wall, diverged=diverged, worst=where_ref,
                                     worst_vs_euler=where_today)
        q_cell, P_cell = ("n/a", "n/a") if r is None else (f"{100 * np.max(r.q_rel):.2g}", f"{100 * r.P_rel:.2g}")
        lines.append(f"| {s} | {1e3 * h:g} | {q_cell} | {P_cell} | {100 * vs_ref:.1f} % ({100 * med_ref:.2g} %) | "
                     f"{100 * vs_today:.1f} % ({100 * med_today:.2g} %) | {diverged} | {wall:.1f} |")
    lines.append("")
    for s, h in settings:
        if (s, h) != REFERENCE:
            lines.append(f"- {s} {1e3 * h:g} ms, largest change against {REFERENCE[0]} {1e3 * REFERENCE[1]:g} ms: "
                         f"{numbers[f'{s} {h:g}']['worst']}")
    study = [f"| case | controller | gains | max\\|e\\| after 0.5 s [mrad], {TODAY[0]} {1e3 * TODAY[1]:g} ms | "
             f"rk4 1 ms | {REFERENCE[0]} {1e3 * REFERENCE[1]:g} ms |", "|---|---|---|---|---|---|"]
    fmt = lambda m: " / ".join(f"{1e3 * v:.4g}" for v in m[ERROR_KEY])
    for (c, k, g) in runs[TODAY]:
        study.append(f"| {c} | {k} | {g} | {fmt(runs[TODAY][c, k, g][0])} | {fmt(runs['rk4', 1e-3][c, k, g][0])} | "
                     f"{fmt(runs[REFERENCE][c, k, g][0])} |")
    return "\n".join(lines) + "\n", "\n".join(study) + "\n", numbers
