#!/usr/bin/env python
"""One closed-loop run: a controller on a study case, saved as ``<case>-<controller>.npz/.json``.

    python scripts/run_scenario.py --case load --controller observer --out results/
    python scripts/run_scenario.py --case noise --controller overparam --out results/ --duration 2 --seed 3

The same run from Python is ``hydroarc_mj.simulation.run_case("load", "observer")``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import controllers  # noqa: E402
from hydroarc_mj.cases import CASES  # noqa: E402
from hydroarc_mj.simulation import run_case  # noqa: E402


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"duration must be a number of seconds > 0; got {text!r}") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"duration must be a finite number of seconds > 0; got {text!r}")
    return v


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--case", required=True, choices=list(CASES), help="study case")
    p.add_argument("--controller", required=True, choices=controllers.names(), help="controller")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--duration", type=positive_float, default=None,
                   help="simulated time [s] (default: the whole reference motion)")
    p.add_argument("--seed", type=int, default=0, help="seed of the measurement noise (noise case)")
    p.add_argument("--record", action="store_true", help="also write the rerun recording <case>-<controller>.rrd")
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    result = run_case(args.case, args.controller, duration=args.duration, seed=args.seed)
    npz, js = result.save(args.out)
    written = [npz, js]
    if args.record:
        from hydroarc_mj.recording import record_run

        written.append(record_run(result, args.out / f"{result.case}-{result.controller}.rrd"))
    print(json.dumps(result.metrics(), indent=2))
    for path in written:
        print(f"wrote {path}", file=sys.stderr)
    if result.diverged:
        print(f"run diverged: {result.diverged}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
