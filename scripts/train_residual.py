#!/usr/bin/env python
"""Learn a residual policy over the PID on the paper arm, and compare the PID with and without it on the
paper's cases and the held-out scenarios (hydroarc_mj.experiments.residual).

    python scripts/train_residual.py --out results/residual --docs

The same as ``hydroarc train-residual``; ``--help`` lists the options. The default budget, 30 generations
of 9 episodes (270 episodes of 4.9 s simulated), takes a minute or two on 2 cores.
"""

import sys

from hydroarc_mj.cli import main

if __name__ == "__main__":
    sys.exit(main(["train-residual", *sys.argv[1:]]))
