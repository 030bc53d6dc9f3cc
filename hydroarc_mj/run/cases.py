"""The paper's three cases (docs/reference-arm.md section 5): the scenario files ``scenarios/paper/<name>.toml``.

The files are the one description of each case (the study, ``run_case`` and ``hydroarc run`` read
them); they leave the controller out, which whoever runs a case names. ``CASES`` maps each name, in
the paper's order, to its validated :class:`~hydroarc_mj.run.scenario.Scenario`. A case's file is read
and validated the first time the case is asked for (validating compiles the arm's model): importing
this module reads nothing.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING

from hydroarc_mj.arm.assets import SCENARIO_DIR

if TYPE_CHECKING:   # the schema (pydantic, and through it the compiled model) is imported when a case is read
    from hydroarc_mj.run.scenario import Scenario

__all__ = ["CASES", "PAPER_CASES", "PAPER_DIR", "get_case", "paper_case_file"]

PAPER_CASES = ("no_load", "load", "noise")   # the paper's cases 1, 2, 3
PAPER_DIR = SCENARIO_DIR / "paper"


def paper_case_file(name: str):
    if name not in PAPER_CASES:
        raise ValueError(f"unknown case {name!r}; choose one of {list(PAPER_CASES)}")
    return PAPER_DIR / f"{name}.toml"


@functools.cache
def get_case(name: str) -> Scenario:
    """The paper case's scenario (no controller named yet): ``get_case("load").with_controller("observer")``."""
    if not isinstance(name, str) or name not in PAPER_CASES:
        raise ValueError(f"unknown case {name!r}; choose one of {list(PAPER_CASES)}")
    from hydroarc_mj.run.scenario import load_scenario

    return load_scenario(paper_case_file(name))


class PaperCases(Mapping):
    """The paper cases by name, in the paper's order; each scenario read when first looked up."""

    def __getitem__(self, name: str) -> Scenario:
        if name not in PAPER_CASES:
            raise KeyError(name)
        return get_case(name)

    def __iter__(self) -> Iterator[str]:
        return iter(PAPER_CASES)

    def __len__(self) -> int:
        return len(PAPER_CASES)

    def __repr__(self) -> str:
        return f"PaperCases({list(PAPER_CASES)})"


CASES: Mapping[str, Scenario] = PaperCases()
