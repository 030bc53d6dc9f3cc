"""Save the regression reference runs to ``tests/data/reference_runs.npz`` (issue 5).

Regenerate only on purpose, when a change to the plant or a controller is meant to change the
numbers; ``tests/test_regression.py`` compares fresh runs with this file.

    PYTHONPATH=. python scripts/make_reference_run.py

Two kinds of run:

* ``plant/<payload>``: the open-loop plant (``HydraulicArm``) for :data:`PLANT_STEPS` steps of the
  fixed valve sequence :func:`plant_command`, for each payload in :data:`PLANT_PAYLOADS`; every
  :data:`PLANT_DECIMATION`-th step is stored (t, q, qd, P1, P2, cylinder force);
* ``closed/<controller>``: ``run_case("no_load", controller, duration=CLOSED_DURATION)``, every
  :data:`CLOSED_DECIMATION`-th controller sample (t, q, qd, u, P1, P2, theta_hat).

Keys are ``<run>/<array>`` with ``/`` spelled ``__`` (npz keys are file names).
"""

from __future__ import annotations

import argparse
import subprocess
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "tests" / "data" / "reference_runs.npz"

CONTROLLERS = ("observer", "overparam", "independent", "pid")
CLOSED_CASE = "no_load"
CLOSED_DURATION = 1.5      # [s]
CLOSED_DECIMATION = 5      # keep every 5th 1 kHz sample: 301 of 1501 (the file stays < 1 MB)
PLANT_STEPS = 2000
PLANT_PAYLOADS = (0.0, 30.0)  # [kg]
PLANT_DECIMATION = 4
PLANT_ARRAYS = ("t", "q", "qd", "P1", "P2", "force")
CLOSED_ARRAYS = ("t", "q", "qd", "u", "P1", "P2", "theta_hat")


def plant_command(k: int) -> np.ndarray:
    """Valve command [V] at plant step k: slow sines of 1-2 V, a different frequency per joint,
    with a sign flip of the stick at step 1000 (a jump, so the valve switches edges)."""
    s = k * 2.5e-4
    u = np.array([1.5 * np.sin(2 * np.pi * 1.3 * s), 2.0 * np.sin(2 * np.pi * 0.9 * s + 0.4),
                  -1.2 * np.cos(2 * np.pi * 1.7 * s)])
    if k >= 1000:
        u[2] = -u[2]
    return u


def plant_run(payload: float, params=None) -> dict:
    from hydroarc_mj.plant import HydraulicArm

    arm = HydraulicArm(payload=payload, params=params)
    arm.reset()
    rows = {k: [] for k in PLANT_ARRAYS}

    def record():
        rows["t"].append(arm.t)
        rows["q"].append(arm.q)
        rows["qd"].append(arm.qd)
        rows["P1"].append(arm.P1)
        rows["P2"].append(arm.P2)
        rows["force"].append(arm.cylinder_force)

    record()
    for k in range(PLANT_STEPS):
        arm.step(plant_command(k))
        if (k + 1) % PLANT_DECIMATION == 0:
            record()
    return {k: np.array(v) for k, v in rows.items()}


def closed_run(controller: str, params=None) -> dict:
    from hydroarc_mj.simulation import run_case

    res = run_case(CLOSED_CASE, controller, duration=CLOSED_DURATION, params=params)
    if res.diverged:
        raise RuntimeError(f"{controller}: {res.diverged}")
    return {k: np.asarray(getattr(res, k))[::CLOSED_DECIMATION] for k in CLOSED_ARRAYS}


def all_runs(params=None) -> dict:
    """run name -> {array name -> array} (params: an ArmParams for both plant and controllers)."""
    runs = {f"plant/{p:g}": plant_run(p, params) for p in PLANT_PAYLOADS}
    runs.update({f"closed/{c}": closed_run(c, params) for c in CONTROLLERS})
    return runs


def flatten(runs: dict) -> dict:
    return {f"{run}/{name}".replace("/", "__"): arr for run, arrays in runs.items() for name, arr in arrays.items()}


def load(path=DEFAULT_OUT) -> dict:
    """The saved file back as run name -> {array name -> array} (and '_meta')."""
    out: dict = {}
    with np.load(path) as z:
        for key in z.files:
            run, _, name = key.replace("__", "/").rpartition("/")
            out.setdefault(run, {})[name] = z[key]
    return out


def git_revision() -> str:
    try:
        rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain"], capture_output=True,
                               text=True).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args()
    import mujoco

    flat = flatten(all_runs())
    flat["_meta__revision"] = np.array(git_revision())
    flat["_meta__mujoco"] = np.array(mujoco.__version__)
    from hydroarc_mj.model import build_model

    flat["_meta__timestep"] = np.array(build_model().opt.timestep)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **flat)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} KiB, {len(flat)} arrays)")


if __name__ == "__main__":
    main()
