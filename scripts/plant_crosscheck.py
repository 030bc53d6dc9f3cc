"""Print how far the MuJoCo plant is from the scipy reference ODE, for shrinking plant steps.

    PYTHONPATH=. python scripts/plant_crosscheck.py [--steps 2.5e-4 1.25e-4 6.25e-5]

Open loop under the cross-check valve commands (hydroarc_mj.reference_ode.crosscheck_command),
payload 20 kg, 2 s, Coulomb friction off (the ODE cannot model it), tendon damping on.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hydroarc_mj.params import JOINT_NAMES
from hydroarc_mj.reference_ode import crosscheck
from hydroarc_mj.simulation import PLANT_DT


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=float, nargs="+", default=[PLANT_DT, PLANT_DT / 2, PLANT_DT / 4],
                    help="plant steps to try [s]; each must divide 1 ms")
    args = ap.parse_args()
    t0 = time.perf_counter()
    ref, rows = crosscheck(tuple(args.steps))
    t_ode = time.perf_counter() - t0 - sum(r.wall_s for r in rows)
    amp = np.max(np.abs(ref.q - ref.q[0]), axis=0)
    print(f"reference ODE: DOP853 rtol 1e-10, {ref.nfev} RHS evaluations, {t_ode:.2f} s (incl. model builds)")
    print("motion amplitude [rad]: " + ", ".join(f"{n} {a:.3f}" for n, a in zip(JOINT_NAMES, amp)))
    head = ["step [s]"] + [f"q {n} [%amp]" for n in JOINT_NAMES] + ["qd max [%]", "P [%Ps]", "ratio q", "ratio P", "MuJoCo [s]"]
    print(" | ".join(head))
    print(" | ".join("---" for _ in head))
    prev = None
    for r in rows:
        ratio_q = "" if prev is None else f"{np.max(prev.q_rel) / np.max(r.q_rel):.3f}"
        ratio_P = "" if prev is None else f"{prev.P_rel / r.P_rel:.3f}"
        cells = ([f"{r.timestep:.4g}"] + [f"{100 * e:.4f}" for e in r.q_rel] +
                 [f"{100 * np.max(r.qd_rel):.4f}", f"{100 * r.P_rel:.4f}", ratio_q, ratio_P, f"{r.wall_s:.2f}"])
        print(" | ".join(cells))
        prev = r


if __name__ == "__main__":
    main()
