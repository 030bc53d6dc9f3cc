"""Fresh runs against the saved reference runs (tests/verify/data/regression_runs.npz, written by
scripts/make_regression_runs.py; regenerate it there, on purpose, when a change is meant to move the
numbers).

Tolerances, from measurements (perturbing beta_e by 1e-13 relative, a round-off sized change, and
the flow gains kq1 by 1 %; both enter plant and controllers):

* open-loop plant: round-off moved q, qd, P, force by <= 5e-13 of (|value| + range); the 1 % kq1
  change by >= 4.9e-3. Tolerance: 1e-9 of (|value| + range).
* closed loops: round-off moved every controller's arrays by <= 1.9e-12 of their range (overparam
  compared up to OVERPARAM_T_MAX only, see below); the 1 % kq1 change by >= 1.1e-2 (mostly in u:
  the controllers' valve inversion uses the same kq, so q moves by only 1e-8..4e-7 of its range).
  Tolerance: 1e-6 of the range.
* the overparametrizing ARC amplifies round-off exponentially after ~0.85 s (a 1e-15 change of
  beta_e grew to 7e-2 of theta_hat's range by 1.5 s, e-folding in ~20 ms), so it is compared only
  up to OVERPARAM_T_MAX = 0.75 s, where the 1e-13 perturbation moved it by 1e-12.

The reference was saved with the previous, pure-Python callbacks; the native ones reproduce it
bit for bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hydroarc_mj.control import registry
from hydroarc_mj.verify import regression

REGRESSION_FILE = Path(__file__).resolve().parent / "data" / "regression_runs.npz"
CONTROLLERS = registry.builtin_names()
# the plant runs' saved times are the plant's accumulated clock (d.time); the loop logs the sample times
# k h, which differ from it by round-off only
TIME_ATOL = 1e-12  # [s]

PLANT_RTOL = 1e-9
CLOSED_RTOL = 1e-6
OVERPARAM_T_MAX = 0.75  # [s]


@pytest.fixture(scope="module")
def reference():
    return regression.load(REGRESSION_FILE)


def deviation(new: dict, ref: dict, t_max: float = np.inf, value_weight: float = 0.0) -> dict:
    """array name -> max |new - ref| / (value_weight |ref| + range of ref), per column, over t <= t_max."""
    keep = ref["t"] <= t_max + 1e-12
    out = {}
    for name, r in ref.items():
        v = np.asarray(new[name])
        assert v.shape == r.shape, (name, v.shape, r.shape)
        if name == "t" or r.size == 0:
            continue
        r, v = r[keep], v[keep]
        scale = value_weight * np.abs(r) + np.ptp(r, axis=0)
        scale = np.where(scale > 0, scale, 1.0)
        out[name] = float(np.max(np.abs(v - r) / scale))
    return out


def check(dev: dict, tol: float, what: str) -> None:
    bad = {k: v for k, v in dev.items() if not v <= tol}
    assert not bad, f"{what}: deviation / range above {tol}: {bad}"


def test_reference_file_is_small_and_complete(reference):
    assert REGRESSION_FILE.stat().st_size < 1 << 20
    runs = {f"plant/{p:g}" for p in regression.PLANT_PAYLOADS} | {f"closed/{c}" for c in CONTROLLERS}
    assert runs <= set(reference)
    from hydroarc_mj.arm.model import build_model

    assert float(reference["_meta"]["timestep"]) == build_model().opt.timestep, \
        "the plant step changed: regenerate the reference (scripts/make_regression_runs.py)"


@pytest.mark.parametrize("payload", regression.PLANT_PAYLOADS)
def test_plant_matches_reference(reference, payload):
    ref = reference[f"plant/{payload:g}"]
    new = regression.plant_run(payload)
    np.testing.assert_allclose(new["t"], ref["t"], rtol=0, atol=TIME_ATOL)
    new["t"] = ref["t"]
    check(deviation(new, ref, value_weight=1.0), PLANT_RTOL, f"plant, payload {payload} kg")


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_closed_loop_matches_reference(reference, controller):
    ref = reference[f"closed/{controller}"]
    new = regression.closed_run(controller)
    np.testing.assert_array_equal(new["t"], ref["t"])
    t_max = OVERPARAM_T_MAX if controller == "overparam" else np.inf
    check(deviation(new, ref, t_max=t_max), CLOSED_RTOL, f"{controller} closed loop")


def test_tolerances_catch_a_one_percent_flow_gain_change(reference, params):
    """The comparison is sharp enough: kq1 * 1.01 fails it by orders of magnitude."""
    changed = params.replace(kq1=np.asarray(params.kq1) * 1.01)
    plant = deviation(regression.plant_run(0.0, changed), reference["plant/0"], value_weight=1.0)
    assert max(plant.values()) > 1e3 * PLANT_RTOL, plant
    closed = deviation(regression.closed_run("pid", changed), reference["closed/pid"])
    assert max(closed.values()) > 1e3 * CLOSED_RTOL, closed
    early = deviation(regression.closed_run("overparam", changed), reference["closed/overparam"],
                      t_max=OVERPARAM_T_MAX)
    assert max(early.values()) > 1e2 * CLOSED_RTOL, early
