"""Controllers for the hydraulic arm, behind one interface (:class:`controllers.base.Controller`).

A small registry (dm_control habit) maps the names the scripts accept (``--controller``) to
factories ``make(nominal, reference, dt, **options)``.
"""

from __future__ import annotations

from .base import Controller, Measurement, NominalModel

_REGISTRY: dict = {}


def register(name: str):
    def deco(factory):
        _REGISTRY[name] = factory
        return factory

    return deco


def _load_builtin() -> None:
    from . import independent, observer, overparam, pid  # noqa: F401  (they register themselves)


def names() -> list[str]:
    _load_builtin()
    return list(_REGISTRY)


def make_controller(name: str, nominal: NominalModel, reference, dt: float, **options) -> Controller:
    _load_builtin()
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; choose one of {sorted(_REGISTRY)}") from None
    return factory(nominal, reference, dt, **options)


__all__ = ["Controller", "Measurement", "NominalModel", "make_controller", "names", "register"]
