"""The paper's three cases (docs/reference-arm.md section 5): the scenario files ``scenarios/paper/<name>.toml``;
and the cases of every other shipped machine, ``scenarios/<machine>/<name>.toml`` (:func:`machine_cases`).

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

from hydroarc_mj.arm.assets import MJCF_DIR, SCENARIO_DIR

if TYPE_CHECKING:   # the schema (pydantic, and through it the compiled model) is imported when a case is read
    from hydroarc_mj.run.scenario import Scenario

__all__ = ["CASES", "PAPER_CASES", "PAPER_DIR", "case_dir", "case_machines", "get_case", "machine_cases",
           "paper_case_file"]

PAPER_CASES = ("no_load", "load", "noise")   # the paper's cases 1, 2, 3
PAPER_DIR = SCENARIO_DIR / "paper"
PAPER_MACHINE = "arm"


def case_dir(machine: str = PAPER_MACHINE):
    """The folder of a shipped machine's cases: ``scenarios/paper`` for the paper arm, else ``scenarios/<machine>``."""
    if machine == PAPER_MACHINE:
        return PAPER_DIR
    folder = SCENARIO_DIR / str(machine)
    if not folder.is_dir() or "/" in str(machine):
        raise ValueError(f"machine {machine!r} has no cases (a shipped machine's are scenarios/<machine>/*.toml; "
                         f"run a machine of your own with scenario files naming it: plant.machine)")
    return folder


def case_machines() -> tuple[str, ...]:
    """The shipped machines that have cases: the paper arm, and each ``scenarios/<machine>/`` with a
    ``mjcf/<machine>.xml`` (read from the folders: nothing is compiled)."""
    others = sorted(d.name for d in SCENARIO_DIR.iterdir() if d.is_dir() and (MJCF_DIR / f"{d.name}.xml").is_file())
    return (PAPER_MACHINE, *[m for m in others if m != PAPER_MACHINE])


@functools.cache
def machine_cases(machine: str = PAPER_MACHINE) -> tuple[str, ...]:
    """The names of a shipped machine's cases, in order: the paper's three for the arm; for another machine
    no_load, load and noise first where it has them, then the rest by name."""
    if machine == PAPER_MACHINE:
        return PAPER_CASES
    names = sorted(p.stem for p in case_dir(machine).glob("*.toml"))
    return tuple([n for n in PAPER_CASES if n in names] + [n for n in names if n not in PAPER_CASES])


def paper_case_file(name: str, machine: str = PAPER_MACHINE):
    known = machine_cases(machine)
    if name not in known:
        raise ValueError(f"unknown case {name!r}; choose one of {list(known)}")
    return case_dir(machine) / f"{name}.toml"


@functools.cache
def get_case(name: str, machine: str = PAPER_MACHINE) -> Scenario:
    """A case's scenario (no controller named yet): ``get_case("load").with_controller("observer")``, the
    paper's; ``get_case("load", "excavator")`` the excavator's."""
    known = machine_cases(machine)
    if not isinstance(name, str) or name not in known:
        raise ValueError(f"unknown case {name!r}; choose one of {list(known)}")
    from hydroarc_mj.run.scenario import load_scenario

    return load_scenario(paper_case_file(name, machine))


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
