"""Collection rules for the doctest run over the package (pytest's testpaths include hydroarc_mj)."""

import importlib.util

# the EXUDYN peer of the benchmark needs exudyn, an optional extra (pip install -e ".[bench]")
collect_ignore = [] if importlib.util.find_spec("exudyn") else ["hydroarc_mj/verify/exudyn_peer.py"]
