#!/usr/bin/env python
"""Speed of the plant and the closed loops, all measured in one run (hydroarc_mj.verify.bench).

    python scripts/bench.py --quick

The same as ``hydroarc bench``; ``--help`` lists the options.
"""

import sys

from hydroarc_mj.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
