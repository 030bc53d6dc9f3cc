#!/usr/bin/env python
"""Save the regression reference runs to tests/verify/data/regression_runs.npz (hydroarc_mj.verify.regression).

Regenerate only on purpose, when a change to the plant or a controller is meant to change the
numbers; tests/verify/test_regression.py compares fresh runs with this file.

    python scripts/make_regression_runs.py [--out tests/verify/data/regression_runs.npz]
    python scripts/make_regression_runs.py --only closed/observer   # remake one run, keep the rest bit for bit
"""

import argparse
import subprocess
from pathlib import Path

from hydroarc_mj.control import registry
from hydroarc_mj.verify import regression

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "tests" / "verify" / "data" / "regression_runs.npz"


def git_revision() -> str:
    try:
        rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain"], capture_output=True,
                               text=True).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--controllers", nargs="+", default=registry.names())
    ap.add_argument("--only", nargs="+", metavar="RUN",
                    help="remake only these runs (closed/<controller>, plant/<payload>) in the existing file")
    args = ap.parse_args()
    if args.only:
        flat = regression.update(args.out, args.only, git_revision())
    else:
        flat = regression.save(args.out, args.controllers, git_revision())
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} KiB, {len(flat)} arrays)")
