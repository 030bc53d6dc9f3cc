"""A machine's hydraulics file: the TOML beside its MJCF, with the same stem (``mjcf/arm.xml`` +
``mjcf/arm.toml``), keyed by actuator name.

The MJCF holds the rigid body (masses, inertias, pins, joint ranges, the cylinders' viscous friction
as tendon damping) and the rest pose; the TOML holds everything hydraulic::

    [fluid]                        # the oil, for the whole machine
    beta_e = 2.7148e8              # effective bulk modulus [Pa]
    [supply]
    Ps = 6.9e6                     # supply pressure [Pa]
    [valves]                       # every valve, unless an actuator says otherwise
    u_max = 10.0                   # command saturation [V] (one for the machine)
    kq1 = 3.59e-8                  # flow gains [m^3/(s sqrt(Pa) V)] (per actuator)
    [seals]
    coulomb_friction = 50.0        # [N] (per actuator)
    [plant_effects]                # optional effects, off by default
    [cylinders.boom_cyl]           # one table per cylinder actuator of the MJCF (a `general` of class
    A1 = 2.0268e-3                 # "cylinder"), with its areas and dead volumes, and any per-actuator
    A2 = 1.0688e-3                 # field of the sections above in place of their default
    Vh1 = 5.2125e-4
    Vh2 = 8.7237e-4

:data:`FIELDS` says, for every field, its section, unit, whether an actuator may set its own value,
and its range; a bad file is a :class:`HydraulicsFileError` naming the file, the actuator and the
field (``arm.toml: cylinders.boom_cyl.A1: must be > 0 m^2; got -0.002``). :func:`read_hydraulics`
returns the values as :class:`~hydroarc_mj.arm.params.ArmParams` fields, per-actuator ones as lists in
the order of the MJCF's cylinder actuators.
"""

from __future__ import annotations

import math
import re
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

ACTUATOR_CLASS = "cylinder"   # the MJCF class of a hydraulic cylinder's actuator


class Field(NamedTuple):
    section: str        # the table it lives in (its machine-wide value or per-actuator default)
    unit: str
    per_actuator: bool  # an actuator's own table may set it
    low: float | None = None      # allowed range (None: unbounded on that side)
    low_open: bool = False        # the lower bound itself is not allowed
    high: float | None = None
    high_open: bool = False       # the upper bound itself is not allowed
    kind: type = float
    also: str = ""      # what it must satisfy beside the others (checked by ArmParams)


#: every field of a hydraulics file (the ArmParams fields, each with its section, unit and range)
FIELDS: dict[str, Field] = {
    # per cylinder, in its own table only
    "A1": Field("cylinders", "m^2", True, 0.0, True),
    "A2": Field("cylinders", "m^2", True, 0.0, True),
    "Vh1": Field("cylinders", "m^3", True, 0.0, True),
    "Vh2": Field("cylinders", "m^3", True, 0.0, True),
    # the oil and the supply
    "beta_e": Field("fluid", "Pa", False, 0.0, True),
    "P_vapour": Field("fluid", "Pa", False, None, False, 0.0, also="< Pr"),
    "dP_laminar": Field("fluid", "Pa", False, 0.0, True),
    "Ps": Field("supply", "Pa", False, also="> Pr"),
    "Pr": Field("supply", "Pa", False),
    # the valves
    "u_max": Field("valves", "V", False, 0.0, True),
    "kq1": Field("valves", "m^3/(s sqrt(Pa) V)", True, 0.0, True),
    "kq2": Field("valves", "m^3/(s sqrt(Pa) V)", True, 0.0, True),
    # the seals and the stroke
    "coulomb_friction": Field("seals", "N", True, 0.0),
    "viscous_friction": Field("seals", "N s/m", True, 0.0),
    "coulomb_velocity": Field("seals", "m/s", False, 0.0, True),
    "stroke_margin": Field("seals", "m", False, 0.0, True),
    # optional plant effects (docs/plant.md): off by default
    "valve_bandwidth_hz": Field("plant_effects", "Hz", False, 0.0),
    "valve_damping": Field("plant_effects", "1", False, 0.0, True),
    "valve_model": Field("plant_effects", "", False, kind=str, also='"second_order" or "first_order"'),
    "valve_deadband": Field("plant_effects", "V", False, 0.0, also="< u_max"),
    "valve_delay": Field("plant_effects", "s", False, 0.0, also="a whole number of plant steps"),
    "leakage_internal": Field("plant_effects", "m^3/(s Pa)", True, 0.0),
    "leakage_external": Field("plant_effects", "m^3/(s Pa)", True, 0.0),
    "relief_pressure": Field("plant_effects", "Pa", False, 0.0, also="0 (no relief valve) or > Pr"),
    "relief_gain": Field("plant_effects", "m^3/(s Pa)", False, 0.0, True, also="inf: an ideal relief valve"),
    "air_fraction": Field("plant_effects", "1", False, 0.0, False, 1.0, True),
}
SECTIONS = tuple(dict.fromkeys(f.section for f in FIELDS.values()))


def bounds(name: str) -> str:
    """Field ``name``'s range as the messages state it (``> 0 m^2``; empty where it has none)."""
    f = FIELDS[name]
    unit = f" {f.unit}" if f.unit and f.unit != "1" else ""
    lo = "" if f.low is None else f"{'>' if f.low_open else '>='} {f.low:g}{unit}"
    hi = "" if f.high is None else f"{'<' if f.high_open else '<='} {f.high:g}{unit}"
    return " and ".join(s for s in (lo, hi) if s)


def allowed(name: str) -> str:
    """What field ``name`` may hold, as the documentation states it: its range and any other rule."""
    return "; ".join(s for s in (bounds(name), FIELDS[name].also) if s) or "any"


def fields_table() -> str:
    """Every field as a Markdown table (docs/machines.md holds it; a test keeps the two equal)."""
    rows = ["| field | table | unit | per actuator | allowed |", "|---|---|---|---|---|"]
    rows += [f"| `{n}` | `[{f.section}]` | {f.unit or '-'} | {'yes' if f.per_actuator else 'no'} | {allowed(n)} |"
             for n, f in FIELDS.items()]
    return "\n".join(rows) + "\n"


class HydraulicsFileError(ValueError):
    """A bad hydraulics file: the file, the key path in it and what is allowed."""


def hydraulics_file(mjcf: Path) -> Path:
    """The hydraulics file of a machine: the TOML with the MJCF's stem beside it."""
    return Path(mjcf).with_suffix(".toml")


def cylinder_actuators(mjcf: Path) -> list[str]:
    """The names of the MJCF's cylinder actuators (``general`` of class "cylinder"), in the model's order."""
    root = ET.parse(mjcf).getroot()
    return [a.get("name") for a in root.iter("general") if a.get("class") == ACTUATOR_CLASS and a.get("name")]


def _error(path: Path, where: str, message: str) -> HydraulicsFileError:
    return HydraulicsFileError(f"{path.name}: {where}: {message}")


def _checked(path: Path, where: str, name: str, value):
    """``value`` of field ``name`` after its unit's range check (a HydraulicsFileError naming ``where``)."""
    f = FIELDS[name]
    if f.kind is str:
        if not isinstance(value, str):
            raise _error(path, where, f"must be a string; got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _error(path, where, f"must be a number [{f.unit}]; got {value!r}")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and name != "relief_gain"):
        raise _error(path, where, f"must be a finite number; got {value}")
    too_low = f.low is not None and (value <= f.low if f.low_open else value < f.low)
    too_high = f.high is not None and (value >= f.high if f.high_open else value > f.high)
    if too_low or too_high:
        raise _error(path, where, f"must be {bounds(name)}; got {value:g}")
    return value


def read_hydraulics(path: Path, actuators: list[str]) -> dict:
    """The ArmParams fields from hydraulics file ``path`` for a machine whose cylinder actuators are
    ``actuators`` (in the model's order): machine-wide fields as values, per-actuator fields as lists."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise HydraulicsFileError(f"{path}: no such file (a machine's hydraulics file is the TOML with its "
                                  f"MJCF's stem beside it)") from None
    except tomllib.TOMLDecodeError as exc:
        raise HydraulicsFileError(f"{path.name}: not valid TOML: {exc}") from None
    unknown = sorted(set(raw) - set(SECTIONS))
    if unknown:
        raise _error(path, unknown[0], f"unknown table; the tables are {list(SECTIONS)}")
    values: dict = {}
    for section in SECTIONS:
        if section == "cylinders":
            continue
        table = raw.get(section, {})
        if not isinstance(table, dict):
            raise _error(path, section, "must be a table")
        for name, value in table.items():
            f = FIELDS.get(name)
            if f is None or f.section != section:
                here = [n for n, g in FIELDS.items() if g.section == section]
                hint = f" (it belongs in [{f.section}])" if f is not None else ""
                raise _error(path, f"{section}.{name}", f"unknown field{hint}; the fields of [{section}] are {here}")
            values[name] = _checked(path, f"{section}.{name}", name, value)
    cylinders = raw.get("cylinders", {})
    if not isinstance(cylinders, dict):
        raise _error(path, "cylinders", "must hold one table per cylinder actuator")
    extra = sorted(set(cylinders) - set(actuators))
    if extra:
        raise _error(path, f"cylinders.{extra[0]}", f"no cylinder actuator of that name in the MJCF; its cylinder "
                                                   f"actuators are {actuators}")
    per: dict[str, list] = {}
    for act in actuators:
        table = cylinders.get(act)
        if not isinstance(table, dict):
            raise _error(path, f"cylinders.{act}", "missing: every cylinder actuator of the MJCF needs its table "
                                                   "(A1, A2, Vh1, Vh2 at least)")
        for name in table:
            f = FIELDS.get(name)
            where = f"cylinders.{act}.{name}"
            if f is None:
                raise _error(path, where, f"unknown field; an actuator may set "
                                          f"{[n for n, g in FIELDS.items() if g.per_actuator]}")
            if not f.per_actuator:
                raise _error(path, where, f"is one value for the whole machine: set it in [{f.section}]")
        for name, f in FIELDS.items():
            if not f.per_actuator:
                continue
            if name in table:
                per.setdefault(name, []).append(_checked(path, f"cylinders.{act}.{name}", name, table[name]))
            elif name in values:
                per.setdefault(name, []).append(values[name])
            elif f.section == "cylinders":
                raise _error(path, f"cylinders.{act}.{name}", f"missing [{f.unit}]")
    for name, v in per.items():
        if len(v) != len(actuators):   # a default for some actuators only cannot happen; kept as a guard
            raise _error(path, name, "must be given for every actuator or none")
        values[name] = v
    return values


def located(exc: ValueError, path: Path) -> HydraulicsFileError:
    """An ArmParams check that fails on a file's values (``ArmParams.Ps must be > Pr ...``) as an error
    naming the file and the field's table."""
    text = str(exc)
    m = re.match(r"ArmParams\.(\w+)\s+(.*)", text, re.S)
    if m and m.group(1) in FIELDS:
        return _error(Path(path), f"{FIELDS[m.group(1)].section}.{m.group(1)}", m.group(2))
    return HydraulicsFileError(f"{Path(path).name}: {text}")
