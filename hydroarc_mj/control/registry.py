"""Controllers by name: the entry-point group ``hydroarc.controllers`` (how pytest finds its plugins).

A package offers a controller by declaring, in its pyproject.toml::

    [project.entry-points."hydroarc.controllers"]
    my_arc = "my_package.my_module:MyController"

where ``MyController(nominal, dt, **options)`` builds a :class:`~hydroarc_mj.control.controller.Controller`
(a class or any factory with that signature). The built-in controllers register there like anyone
else. :func:`register` adds one at run time, in this process only (a notebook, a test); worker
processes see the entry points only.
"""

from __future__ import annotations

import inspect
from importlib.metadata import entry_points
from typing import TYPE_CHECKING

if TYPE_CHECKING:   # the contract (and with it MuJoCo and numba) is imported when a controller is built
    from hydroarc_mj.control.controller import Controller, NominalModel

ENTRY_POINT_GROUP = "hydroarc.controllers"
GAIN_SETS = ("paper", "tuned", "tuned_valve")   # the gain sets a run can name; None picks "tuned" where it has it
DISTRIBUTION = "hydroarc"   # the package whose own entry points are the built-in controllers

_runtime: dict = {}
_loaded: dict = {}


def _entry_points() -> dict:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def register(name: str, factory=None):
    """Register ``factory(nominal, dt, **options)`` under ``name`` in this process (usable as a decorator)."""
    if not name or not isinstance(name, str):
        raise ValueError(f"a controller name must be a non-empty string; got {name!r}")

    def add(f):
        _runtime[name] = f
        return f

    return add if factory is None else add(factory)


def names() -> list[str]:
    """Every controller name: the entry points (sorted) and then those registered at run time."""
    eps = sorted(_entry_points())
    return eps + [n for n in _runtime if n not in eps]


def builtin_names() -> list[str]:
    """The controllers hydroarc itself declares (sorted): what its study, tests and references cover.

    >>> builtin_names()
    ['backstepping', 'independent', 'observer', 'overparam', 'pid']
    """
    return sorted(n for n, ep in _entry_points().items() if ep.dist is not None and ep.dist.name == DISTRIBUTION)


def factory(name: str):
    """The factory registered as ``name`` (loading its entry point), or a ValueError listing the names."""
    if name in _runtime:
        return _runtime[name]
    if name not in _loaded:
        ep = _entry_points().get(name)
        if ep is None:
            known = names()
            hint = "" if known else " (none found: is hydroarc installed? pip install -e .)"
            raise ValueError(f"unknown controller {name!r}; registered controllers: {known}{hint}")
        try:
            _loaded[name] = ep.load()
        except Exception as exc:
            raise ValueError(f"controller {name!r}: its entry point {ep.value!r} failed to load: "
                             f"{type(exc).__name__}: {exc}") from exc
    return _loaded[name]


def option_names(name: str) -> tuple[str, ...] | None:
    """The keyword options controller ``name`` accepts, or None if its factory takes any (``**options``)."""
    params = list(inspect.signature(factory(name)).parameters.values())[2:]  # after (nominal, dt)
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return None
    return tuple(p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))


def make_controller(name: str, nominal: NominalModel, dt: float, **options) -> Controller:
    """Build controller ``name``; an option it does not take is a ValueError naming it and the allowed ones."""
    make = factory(name)
    allowed = option_names(name)
    unknown = sorted(set(options) - set(allowed)) if allowed is not None else []
    if unknown:
        raise ValueError(f"controller {name!r}: unknown option(s) {unknown}; its options are {list(allowed)}")
    from hydroarc_mj.control.controller import Controller

    ctrl = make(nominal, dt, **options)
    if not isinstance(ctrl, Controller):
        raise ValueError(f"controller {name!r}: its factory returned a {type(ctrl).__name__}, not a Controller")
    return ctrl


def gain_sets(name: str, machine: str = "arm") -> dict[str, dict]:
    """Controller ``name``'s gain sets on ``machine`` (set name -> options); "paper" (its defaults) at least.
    A controller's ``gain_sets`` may take the machine's name (its sets differ per machine) or nothing."""
    sets = getattr(factory(name), "gain_sets", None)
    found = {}
    if callable(sets):
        takes_machine = "machine" in inspect.signature(sets).parameters
        found = dict(sets(machine=machine) if takes_machine else sets())
    found.setdefault("paper", {})
    return found


def resolve_gain_set(name: str, gain_set: str | None, machine: str = "arm") -> tuple[str, dict]:
    """(set name, options) of ``gain_set`` for controller ``name`` on ``machine``; None: "tuned" where it
    has one, else "paper". A set it does not have is a ValueError listing those it has."""
    sets = gain_sets(name, machine)
    if gain_set is None:
        gain_set = "tuned" if "tuned" in sets else "paper"
    if gain_set not in sets:
        known = [g for g in GAIN_SETS if g in sets] + sorted(set(sets) - set(GAIN_SETS))
        raise ValueError(f"controller {name!r} has no gain set {gain_set!r}; it has {known}")
    return gain_set, dict(sets[gain_set])


def label(name: str) -> str:
    """The controller's display label (its class's ``label``, else the name)."""
    return getattr(factory(name), "label", "") or name
