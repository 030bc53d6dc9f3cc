"""The committed gain sets of the built-in controllers: ``controllers/tuned_gains.toml``.

"paper" is each controller's constructor defaults; "tuned" is what ``hydroarc tune`` found for it
(the file records the command, trial budget, seed and objective beside the gains). A controller
without an entry in the file has the "paper" set only.
"""

from __future__ import annotations

import functools
import tomllib
from importlib import resources

TUNED_FILE = "tuned_gains.toml"


@functools.lru_cache(maxsize=1)
def tuned_records() -> dict:
    """Every controller's tuning record of the file, by registry name (empty if the file is absent)."""
    path = resources.files(__package__).joinpath(TUNED_FILE)
    if not path.is_file():
        return {}
    with path.open("rb") as f:
        data = tomllib.load(f)
    for name, record in data.items():
        if not isinstance(record, dict) or not isinstance(record.get("gains"), dict):
            raise ValueError(f"{TUNED_FILE}: [{name}] must hold a [{name}.gains] table")
    return data


def committed_gain_sets(name: str) -> dict[str, dict]:
    """{"paper": {}, "tuned": options} for controller ``name`` ("tuned" only where the file has it)."""
    sets = {"paper": {}}
    record = tuned_records().get(name)
    if record is not None:
        sets["tuned"] = dict(record["gains"])
    return sets


class CommittedGains:
    """Mixin of the built-in controllers: their gain sets are the committed ones."""

    @classmethod
    def gain_sets(cls) -> dict[str, dict]:
        return committed_gain_sets(cls.name)
