"""The regression reference runs: made on purpose (``scripts/make_regression_runs.py``), compared by the tests.

Two kinds of run, both through the one closed loop (:func:`hydroarc_mj.run.simulate.simulate`):

* ``plant/<payload>``: the open-loop plant for :data:`PLANT_STEPS` steps of the fixed valve sequence
  :func:`plant_command` (an :class:`~hydroarc_mj.control.controller.OpenLoop` at the plant step), for each
  payload in :data:`PLANT_PAYLOADS`; every :data:`PLANT_DECIMATION`-th step is kept (t, q, qd, P1,
  P2, cylinder force);
* ``closed/<controller>``: ``run_case("no_load", controller, gains="paper", duration=CLOSED_DURATION)``, every
  :data:`CLOSED_DECIMATION`-th controller sample (t, q, qd, u, P1, P2, theta_hat).

Keys are ``<run>/<array>`` with ``/`` spelled ``__`` (npz keys are file names).
"""

from __future__ import annotations

import numpy as np

CLOSED_CASE = "no_load"
CLOSED_DURATION = 1.5      # [s]
CLOSED_DECIMATION = 5      # keep every 5th 1 kHz sample: 301 of 1501 (the file stays < 1 MB)
PLANT_STEPS = 2000
PLANT_PAYLOADS = (0.0, 30.0)  # [kg]
PLANT_DECIMATION = 4
CLOSED_ARRAYS = ("t", "q", "qd", "u", "P1", "P2", "theta_hat")
PLANT_COMMAND_DT = 2.5e-4  # [s] time scale of the command sequence (fixed: independent of the plant step)


def plant_command(k: int) -> np.ndarray:
    """Valve command [V] at plant step k: slow sines of 1-2 V, a different frequency per joint,
    with a sign flip of the stick at step 1000 (a jump, so the valve switches edges)."""
    s = k * PLANT_COMMAND_DT
    u = np.array([1.5 * np.sin(2 * np.pi * 1.3 * s), 2.0 * np.sin(2 * np.pi * 0.9 * s + 0.4),
                  -1.2 * np.cos(2 * np.pi * 1.7 * s)])
    if k >= 1000:
        u[2] = -u[2]
    return u


def plant_run(payload: float, params=None) -> dict:
    """The open-loop plant run for one payload (arrays PLANT_ARRAYS, every PLANT_DECIMATION-th step)."""
    from hydroarc_mj.arm.model import HOME_POSE
    from hydroarc_mj.arm.plant import HydraulicArm
    from hydroarc_mj.control.controller import OpenLoop
    from hydroarc_mj.run.motion import Hold
    from hydroarc_mj.run.simulate import simulate

    arm = HydraulicArm(payload=payload, params=params)
    h = arm.timestep
    run = simulate(arm, OpenLoop(lambda t: plant_command(int(round(t / h))), h), Hold(HOME_POSE, PLANT_STEPS * h),
                   control_dt=h)
    if run.diverged:
        raise RuntimeError(f"plant run, payload {payload} kg: {run.diverged}")
    keep = slice(None, None, PLANT_DECIMATION)
    return dict(t=run.t[keep], q=run.q[keep], qd=run.qd[keep], P1=run.P1[keep], P2=run.P2[keep], force=run.F[keep])


def closed_run(controller: str, params=None) -> dict:
    from hydroarc_mj.run.build import run_case

    res = run_case(CLOSED_CASE, controller, gains="paper", duration=CLOSED_DURATION, params=params)
    if res.diverged:
        raise RuntimeError(f"{controller}: {res.diverged}")
    return {k: np.asarray(getattr(res, k))[::CLOSED_DECIMATION] for k in CLOSED_ARRAYS}


def all_runs(controllers, params=None) -> dict:
    """run name -> {array name -> array} (params: an ArmParams for both plant and controllers)."""
    runs = {f"plant/{p:g}": plant_run(p, params) for p in PLANT_PAYLOADS}
    runs.update({f"closed/{c}": closed_run(c, params) for c in controllers})
    return runs


def flatten(runs: dict) -> dict:
    return {f"{run}/{name}".replace("/", "__"): arr for run, arrays in runs.items() for name, arr in arrays.items()}


def load(path) -> dict:
    """A saved file back as run name -> {array name -> array} (and '_meta')."""
    out: dict = {}
    with np.load(path) as z:
        for key in z.files:
            run, _, name = key.replace("__", "/").rpartition("/")
            out.setdefault(run, {})[name] = z[key]
    return out


def update(path, runs, revision: str = "unknown", params=None) -> dict:
    """Remake only the named runs (``closed/<controller>``, ``plant/<payload>``) in the saved file at ``path``,
    keeping every other array bit for bit; the revision meta records which runs were remade, and by what.

    A change meant to move one controller's numbers regenerates that controller's run alone, so that the
    others keep the arrays they were checked against."""
    from pathlib import Path

    path = Path(path)
    with np.load(path) as z:
        flat = {k: z[k] for k in z.files}
    fresh = {}
    for run in runs:
        kind, _, name = run.partition("/")
        if kind == "closed":
            fresh[run] = closed_run(name, params)
        elif kind == "plant":
            fresh[run] = plant_run(float(name), params)
        else:
            raise ValueError(f"unknown reference run {run!r}: expected closed/<controller> or plant/<payload>")
    prefixes = tuple(r.replace("/", "__") + "__" for r in runs)
    flat = {k: v for k, v in flat.items() if not k.startswith(prefixes)}
    flat.update(flatten(fresh))
    flat["_meta__revision"] = np.array(f"{flat['_meta__revision']}; {', '.join(runs)} remade at {revision}")
    np.savez_compressed(path, **flat)
    return flat


def save(path, controllers, revision: str = "unknown") -> dict:
    """Make every run and write them with their provenance (revision, MuJoCo version, plant step)."""
    from pathlib import Path

    import mujoco

    from hydroarc_mj.arm.model import DEFAULT_TIMESTEP

    flat = flatten(all_runs(controllers))
    flat["_meta__revision"] = np.array(revision)
    flat["_meta__mujoco"] = np.array(mujoco.__version__)
    flat["_meta__timestep"] = np.array(DEFAULT_TIMESTEP)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **flat)
    return flat
