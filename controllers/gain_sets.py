"""The committed gain sets of the built-in controllers: ``controllers/tuned_gains.toml`` for the paper arm
(machine "arm"), ``controllers/tuned_gains.<machine>.toml`` for any other machine, and likewise
``tuned_valve_gains[.<machine>].toml``.

"paper" is each controller's constructor defaults; "tuned" is what ``hydroarc tune`` found for it on that
machine (the file records the command, trial budget, seed and objective beside the gains); "tuned_valve" is the
same protocol with a real valve in the training plant (the record names the plant parameters it trained on). A
controller without an entry in a set's file, or a machine without the file, does not have that set.
"""

from __future__ import annotations

import functools
import re
import tomllib
from importlib import resources

from hydroarc_mj.control.registry import GAIN_SETS

#: the committed gain sets beyond "paper" (the names a run can take: GAIN_SETS), and the stem of each one's file
TUNED_SETS = {g: f"{g}_gains" for g in GAIN_SETS if g != "paper"}
TUNED_FILE = "tuned_gains.toml"
DEFAULT_MACHINE = "arm"   # the paper arm, whose file is TUNED_FILE
MACHINE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")   # a shipped machine's name (a user's is its MJCF's path)


def tuned_file(machine: str = DEFAULT_MACHINE, gain_set: str = "tuned") -> str:
    """The file name of a machine's gain set: <stem>.toml for the paper arm, <stem>.<machine>.toml else."""
    if not isinstance(machine, str) or not MACHINE_NAME.fullmatch(machine):
        raise ValueError(f"a machine name must be letters, digits, '_', '-' or '.'; got {machine!r}")
    if gain_set not in TUNED_SETS:
        raise ValueError(f"a committed gain set is one of {list(TUNED_SETS)}; got {gain_set!r}")
    stem = TUNED_SETS[gain_set]
    return f"{stem}.toml" if machine == DEFAULT_MACHINE else f"{stem}.{machine}.toml"


def tuned_records(machine: str = DEFAULT_MACHINE, gain_set: str = "tuned") -> dict:
    """Every controller's tuning record of the machine's file of ``gain_set``, by registry name (empty if the
    file is absent; read once per process)."""
    return _records(tuned_file(machine, gain_set))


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
    """{"paper": {}, "tuned": options, "tuned_valve": options} for controller ``name`` on ``machine`` (each
    tuned set only where the machine's file of it has the controller). A machine named by its MJCF's path (a
    user's own, even one whose file is called like a shipped one) has the "paper" set only."""
    sets = {"paper": {}}
    if not MACHINE_NAME.fullmatch(machine):
        return sets
    for gain_set in TUNED_SETS:
        record = tuned_records(machine, gain_set).get(name)
        if record is not None:
            sets[gain_set] = dict(record["gains"])
    return sets


class CommittedGains:
    """Mixin of the built-in controllers: their gain sets are the committed ones of the machine."""

    @classmethod
    def gain_sets(cls, machine: str = DEFAULT_MACHINE) -> dict[str, dict]:
        return committed_gain_sets(cls.name, machine)
