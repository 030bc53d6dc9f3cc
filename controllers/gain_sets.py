"""The committed gain sets of the built-in controllers: ``controllers/tuned_gains.toml`` for the paper arm
(machine "arm"), ``controllers/tuned_gains.<machine>.toml`` for any other machine.

"paper" is each controller's constructor defaults; "tuned" is what ``hydroarc tune`` found for it on that
machine (the file records the command, trial budget, seed and objective beside the gains). A controller
without an entry in its machine's file, or a machine without a file, has the "paper" set only.
"""

from __future__ import annotations

import functools
import re
import tomllib
from importlib import resources

TUNED_FILE = "tuned_gains.toml"
DEFAULT_MACHINE = "arm"   # the paper arm, whose file is TUNED_FILE
MACHINE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")   # a shipped machine's name (a user's is its MJCF's path)


def tuned_file(machine: str = DEFAULT_MACHINE) -> str:
    """The file name of a machine's tuned gains: TUNED_FILE for the paper arm, tuned_gains.<machine>.toml else."""
    if not isinstance(machine, str) or not MACHINE_NAME.fullmatch(machine):
        raise ValueError(f"a machine name must be letters, digits, '_', '-' or '.'; got {machine!r}")
    return TUNED_FILE if machine == DEFAULT_MACHINE else f"tuned_gains.{machine}.toml"


def tuned_records(machine: str = DEFAULT_MACHINE) -> dict:
    """Every controller's tuning record of the machine's file, by registry name (empty if the file is absent;
    read once per process)."""
    return _records(tuned_file(machine))


@functools.cache
def _records(name: str) -> dict:
    path = resources.files(__package__).joinpath(name)
    if not path.is_file():
        return {}
    with path.open("rb") as f:
        data = tomllib.load(f)
    for ctrl, record in data.items():
        if not isinstance(record, dict) or not isinstance(record.get("gains"), dict):
            raise ValueError(f"{name}: [{ctrl}] must hold a [{ctrl}.gains] table")
    return data


def committed_gain_sets(name: str, machine: str = DEFAULT_MACHINE) -> dict[str, dict]:
    """{"paper": {}, "tuned": options} for controller ``name`` on ``machine`` ("tuned" only where the
    machine's file has it). A machine named by its MJCF's path (a user's own, even one whose file is called
    like a shipped one) has the "paper" set only."""
    sets = {"paper": {}}
    if not MACHINE_NAME.fullmatch(machine):
        return sets
    record = tuned_records(machine).get(name)
    if record is not None:
        sets["tuned"] = dict(record["gains"])
    return sets


class CommittedGains:
    """Mixin of the built-in controllers: their gain sets are the committed ones of the machine."""

    @classmethod
    def gain_sets(cls, machine: str = DEFAULT_MACHINE) -> dict[str, dict]:
        return committed_gain_sets(cls.name, machine)
