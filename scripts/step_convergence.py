"""How the study's tracking-error metrics change when the plant step is halved (the default step's test).

    PYTHONPATH=. python scripts/step_convergence.py [--cases no_load load noise] [--steps 2.5e-4 1.25e-4 6.25e-5]

For each controller and case, runs the full reference motion at each plant step and prints the largest
relative change of max|e| after 0.5 s and RMS e (over the joints) between consecutive steps. The default
step of mjcf/arm.xml is chosen so that halving it changes every metric by less than 5%.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from hydroarc_mj.model import DEFAULT_TIMESTEP  # noqa: E402

KEYS = ("max_abs_e_after_0.5s", "rms_e")


def _run(job):
    from hydroarc_mj.simulation import run_case

    case, controller, h = job
    return job, run_case(case, controller, plant_dt=h).metrics()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=["no_load", "load", "noise"])
    ap.add_argument("--controllers", nargs="+", default=["independent", "observer", "overparam", "pid"])
    ap.add_argument("--steps", type=float, nargs="+", default=[2 * DEFAULT_TIMESTEP, DEFAULT_TIMESTEP,
                                                                 DEFAULT_TIMESTEP / 2])
    args = ap.parse_args()
    from hydroarc_mj.simulation import warm_up

    warm_up(args.controllers)
    jobs = [(c, k, h) for c in args.cases for k in args.controllers for h in args.steps]
    with ProcessPoolExecutor(max_workers=2) as pool:
        res = dict(pool.map(_run, jobs))
    print("largest relative change over the joints when the step is halved (max|e| after 0.5 s / RMS e)")
    print("case      controller   " + "  ".join(f"{a:.3g}->{b:.3g} s" for a, b in zip(args.steps, args.steps[1:])))
    worst = {}
    for c in args.cases:
        for k in args.controllers:
            cells = []
            for a, b in zip(args.steps, args.steps[1:]):
                ch = [np.max(np.abs(np.array(res[c, k, b][key]) / np.array(res[c, k, a][key]) - 1)) for key in KEYS]
                worst[a, b] = max(worst.get((a, b), 0.0), *ch)
                cells.append(f"{100 * ch[0]:5.1f}% / {100 * ch[1]:5.1f}%")
            print(f"{c:9s} {k:12s} " + "   ".join(cells))
    for (a, b), w in worst.items():
        print(f"worst change {a:.3g} -> {b:.3g} s: {100 * w:.1f}%")


if __name__ == "__main__":
    main()
