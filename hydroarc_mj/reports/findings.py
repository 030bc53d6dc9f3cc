"""The paper's findings (docs/reference-arm.md section 8) checked against a study's metrics.

Pure functions of ``metrics[case][controller]`` (the dicts of :meth:`RunResult.metrics`). Each finding
is a dict ``{id, case, claim, measured, reproduced, runs}``; a finding is evaluated only when all the
runs it compares are present, so a study of a subset of cases/controllers gets the subset of findings.

Criteria (the paper gives figures, not numbers; the thresholds below are ours):

- tracking error is the maximum |e| after the first ``SETTLE_TIME`` = 0.5 s (``ERROR_KEY``), which leaves
  out the start-up transient of the observers and adaptation;
- "an order of magnitude smaller": at least ``ORDER_FACTOR`` (5x) smaller on every joint (paper ~10x);
- "same error level as case 1": at most ``ROBUSTNESS_FACTOR`` (2x) the case-1 error on every joint;
- "better tracking" of A than B: the geometric mean over joints of err_A / err_B is below 1 (joints have
  different scales; the geometric mean weighs them alike);
- "the load estimate converges": the final m_L estimate within ``PAYLOAD_TOLERANCE`` (10%) of the true load;
- "noisier valve input": the swing valve's total variation per second (the paper shows the swing input,
  Fig. 14) is larger.

A run that diverged makes every finding that uses it not reproduced.
"""

from __future__ import annotations

import math

from hydroarc_mj.arm.params import JOINT_NAMES
from hydroarc_mj.run.cases import CASES
from hydroarc_mj.run.result import ERROR_KEY, SETTLE_TIME, TV_KEY, geometric_mean

ORDER_FACTOR = 5.0
ROBUSTNESS_FACTOR = 2.0
PAYLOAD_TOLERANCE = 0.10
PAYLOAD_PARAM = "m_L"
SWING = JOINT_NAMES.index("swing")

# the paper's three designs by their registry names (its figures compare these)
INDEPENDENT, OBSERVER, OVERPARAM = "independent", "observer", "overparam"
COORDINATED = (OBSERVER, OVERPARAM)
PAPER_ARCS = (INDEPENDENT, OBSERVER, OVERPARAM)


def _get(metrics: dict, case: str, controller: str):
    return metrics.get(case, {}).get(controller)


def _err(m: dict) -> list[float]:
    return [float("nan") if v is None else float(v) for v in m[ERROR_KEY]]


def _ratios(num: list[float], den: list[float]) -> list[float]:
    return [a / b if b > 0 else float("nan") for a, b in zip(num, den)]


def _per_joint(values: list[float]) -> dict:
    return dict(zip(JOINT_NAMES, values))


def _finding(fid: str, case: str, claim: str, runs: list, measured: dict, ok: bool, metrics: dict) -> dict:
    diverged = {f"{c}-{k}": metrics[c][k]["diverged"] for c, k in runs if metrics[c][k].get("diverged")}
    if diverged:
        measured = dict(measured, diverged=diverged)
    return dict(id=fid, case=case, claim=claim, measured=measured, reproduced=bool(ok) and not diverged,
                runs=[f"{c}-{k}" for c, k in runs])


def coordinated_vs_independent(metrics: dict, controller: str, case: str = "no_load") -> dict | None:
    """Case 1: a coordinated ARC's error at least ORDER_FACTOR smaller than the independent ARC's."""
    m, ref = _get(metrics, case, controller), _get(metrics, case, INDEPENDENT)
    if m is None or ref is None:
        return None
    factors = _ratios(_err(ref), _err(m))
    return _finding(
        f"{case}:{controller}_vs_independent", case,
        f"{controller} ARC max|e| after {SETTLE_TIME:g} s is >= {ORDER_FACTOR:g}x smaller than the independent ARC's "
        f"on every joint (paper: about 10x)",
        [(case, controller), (case, INDEPENDENT)],
        {"error_" + controller: _per_joint(_err(m)), "error_independent": _per_joint(_err(ref)),
         "factor_independent_over_" + controller: _per_joint(factors)},
        all(f >= ORDER_FACTOR for f in factors), metrics)


def better_tracking(metrics: dict, case: str, better: str, worse: str, claim: str) -> dict | None:
    """``better``'s errors smaller than ``worse``'s in geometric mean over the joints."""
    a, b = _get(metrics, case, better), _get(metrics, case, worse)
    if a is None or b is None:
        return None
    ratios = _ratios(_err(a), _err(b))
    g = geometric_mean(ratios)
    return _finding(
        f"{case}:{better}_tracks_better_than_{worse}", case,
        f"{claim} (geometric mean over joints of max|e| after {SETTLE_TIME:g} s, {better} / {worse}, below 1)",
        [(case, better), (case, worse)],
        {"error_" + better: _per_joint(_err(a)), "error_" + worse: _per_joint(_err(b)),
         f"ratio_{better}_over_{worse}": _per_joint(ratios), "geometric_mean_ratio": g},
        g < 1.0, metrics)


def load_robustness(metrics: dict, controller: str, case: str = "load", base: str = "no_load") -> dict | None:
    """Case 2: with the unknown load, error at most ROBUSTNESS_FACTOR times the no-load error."""
    m, ref = _get(metrics, case, controller), _get(metrics, base, controller)
    if m is None or ref is None:
        return None
    growth = _ratios(_err(m), _err(ref))
    return _finding(
        f"{case}:{controller}_performance_robustness", case,
        f"{controller} ARC with the unknown {CASES[case].plant.payload:g} kg load keeps max|e| after {SETTLE_TIME:g} s "
        f"within "
        f"{ROBUSTNESS_FACTOR:g}x of its no-load value on every joint",
        [(case, controller), (base, controller)],
        {"error_load": _per_joint(_err(m)), "error_no_load": _per_joint(_err(ref)),
         "ratio_load_over_no_load": _per_joint(growth)},
        all(r <= ROBUSTNESS_FACTOR for r in growth), metrics)


def payload_estimate(metrics: dict, controller: str, converges: bool, case: str = "load",
                     payload_estimates: dict | None = None, true_payload: float | None = None) -> dict | None:
    """Case 2: the final m_L estimate within (converges) or outside (not converges) the tolerance."""
    m = _get(metrics, case, controller)
    if m is None:
        return None
    true_payload = CASES[case].plant.payload if true_payload is None else float(true_payload)
    if payload_estimates is not None and controller in payload_estimates:
        est = payload_estimates[controller]
    else:
        est = (m.get("theta_final") or {}).get(PAYLOAD_PARAM)
    est = float("nan") if est is None else float(est)
    rel = abs(est - true_payload) / true_payload if true_payload > 0 else float("nan")
    within = rel <= PAYLOAD_TOLERANCE
    verb = "converges to" if converges else "does not converge to"
    return _finding(
        f"{case}:{controller}_payload_estimate_{'converges' if converges else 'does_not_converge'}", case,
        f"{controller} ARC's load estimate {PAYLOAD_PARAM} {verb} the true {true_payload:g} kg "
        f"(final estimate {'within' if converges else 'off by more than'} {PAYLOAD_TOLERANCE:.0%})",
        [(case, controller)],
        {"final_estimate_kg": est, "true_kg": true_payload, "relative_error": rel},
        within if converges else (math.isfinite(rel) and not within), metrics)


def noisier_valve(metrics: dict, case: str = "noise", noisier: str = OBSERVER, quieter: str = OVERPARAM) -> dict | None:
    """Case 3: the observer-based ARC's swing valve input varies more than the overparametrizing one's."""
    a, b = _get(metrics, case, noisier), _get(metrics, case, quieter)
    if a is None or b is None:
        return None
    tv_a, tv_b = [float(v) for v in a[TV_KEY]], [float(v) for v in b[TV_KEY]]
    return _finding(
        f"{case}:{noisier}_valve_noisier_than_{quieter}", case,
        f"with sensor noise, {noisier} ARC's swing valve input is noisier (total variation per second) "
        f"than {quieter} ARC's",
        [(case, noisier), (case, quieter)],
        {f"u_tv_per_s_{noisier}": _per_joint(tv_a), f"u_tv_per_s_{quieter}": _per_joint(tv_b),
         "swing_ratio": tv_a[SWING] / tv_b[SWING] if tv_b[SWING] > 0 else float("nan")},
        tv_a[SWING] > tv_b[SWING], metrics)


def paper_findings(metrics: dict, payload_estimates: dict | None = None) -> list[dict]:
    """Every finding of the paper that the selected runs allow, in the paper's order.

    ``payload_estimates`` (controller -> final m_L estimate in the load case) overrides the
    ``theta_final`` of the metrics where given.
    """
    out = [
        coordinated_vs_independent(metrics, OBSERVER),
        coordinated_vs_independent(metrics, OVERPARAM),
        better_tracking(metrics, "no_load", OVERPARAM, OBSERVER,
                        "no load: overparametrizing ARC tracks slightly better than observer-based ARC"),
        load_robustness(metrics, OBSERVER),
        load_robustness(metrics, OVERPARAM),
        better_tracking(metrics, "load", OVERPARAM, OBSERVER,
                        "with load: overparametrizing ARC tracks slightly better than observer-based ARC"),
        payload_estimate(metrics, OBSERVER, converges=True, payload_estimates=payload_estimates),
        payload_estimate(metrics, OVERPARAM, converges=False, payload_estimates=payload_estimates),
        noisier_valve(metrics),
        better_tracking(metrics, "noise", OVERPARAM, OBSERVER,
                        "with sensor noise: observer-based ARC tracks worse than overparametrizing ARC"),
    ]
    return [f for f in out if f is not None]
