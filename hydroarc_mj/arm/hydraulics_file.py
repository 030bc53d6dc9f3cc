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
    [motors.swing_motor]           # one table per rotary motor (a `general` of class "motor" on a hinge)
    displacement = 2.4e-5          # [m^3/rad] of the motor shaft; the gear is the actuator's MJCF gear
    Vh1 = 2.0e-3                   # its fixed chamber (and line) volumes [m^3]
    Vh2 = 2.0e-3

:data:`FIELDS` says, for every field, its section, unit, whether an actuator may set its own value,
and its range; a bad file is a :class:`HydraulicsFileError` naming the file, the actuator and the
field (``arm.toml: cylinders.boom_cyl.A1: must be > 0 m^2; got -0.002``). :func:`read_hydraulics`
returns the values as :class:`~hydroarc_mj.arm.params.ArmParams` fields, per-actuator ones as lists in
the order of the MJCF's hydraulic actuators (a motor's displacement as its A1 and A2: its torque at the
shaft is displacement (P1 - P2), its chambers' volumes are fixed), and their kinds.
"""

from __future__ import annotations

import math
import re
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

ACTUATOR_CLASS = "cylinder"   # the MJCF class of a hydraulic cylinder's actuator
MOTOR_CLASS = "motor"         # the MJCF class of a rotary hydraulic motor's actuator
#: the kinds of hydraulic actuator, each the MJCF class of its actuator and its table in the file
KINDS = {ACTUATOR_CLASS: "cylinders", MOTOR_CLASS: "motors"}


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
    # per cylinder or motor, in its own table only
    "A1": Field("cylinders", "m^2", True, 0.0, True),
    "A2": Field("cylinders", "m^2", True, 0.0, True),
    "displacement": Field("motors", "m^3/rad", True, 0.0, True),
    "Vh1": Field("cylinders", "m^3", True, 0.0, True, also="also in a motor's table: its fixed volume"),
    "Vh2": Field("cylinders", "m^3", True, 0.0, True, also="also in a motor's table: its fixed volume"),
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
    "coulomb_friction": Field("seals", "N", True, 0.0, also="N m at a motor's shaft"),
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
#: the bounds the adaptive controllers project their estimates into (table [bounds]; what a designer knows of the
#: machine, not hydraulics): name -> (unit, the paper arm's value, the default where a file gives none)
BOUNDS = {"payload_max": ("kg", 60.0), "disturbance_max": ("N m", 200.0), "coulomb_max": ("N", 1000.0),
          "viscous_max": ("N s/m", 1.0e4)}
SECTIONS = tuple(dict.fromkeys(f.section for f in FIELDS.values())) + ("bounds",)
#: what each kind's own table must give
OWN_FIELDS = {"cylinders": ("A1", "A2", "Vh1", "Vh2"), "motors": ("displacement", "Vh1", "Vh2")}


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


def hydraulic_actuators(mjcf: Path) -> list[tuple[str, str]]:
    """(name, kind) of the MJCF's hydraulic actuators (``general`` of class "cylinder" or "motor"), in
    the model's order."""
    root = ET.parse(mjcf).getroot()
    return [(a.get("name"), a.get("class")) for a in root.iter("general")
            if a.get("class") in KINDS and a.get("name")]


def cylinder_actuators(mjcf: Path) -> list[str]:
    """The names of the MJCF's cylinder actuators (``general`` of class "cylinder"), in the model's order."""
    return [name for name, kind in hydraulic_actuators(mjcf) if kind == ACTUATOR_CLASS]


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


def read_hydraulics(path: Path, actuators: list) -> dict:
    """The ArmParams fields from hydraulics file ``path`` for a machine whose hydraulic actuators are
    ``actuators`` (in the model's order; names of cylinders, or (name, kind) pairs): machine-wide fields
    as values, per-actuator fields as lists, and ``kinds`` (the kind of each actuator)."""
    path = Path(path)
    actuators = [(a, ACTUATOR_CLASS) if isinstance(a, str) else tuple(a) for a in actuators]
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
        if section in OWN_FIELDS or section == "bounds":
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
    tables = {}
    for section, kind in ((t, k) for k, t in KINDS.items()):
        given = raw.get(section, {})
        if not isinstance(given, dict):
            raise _error(path, section, f"must hold one table per {kind} actuator")
        mine = [name for name, k in actuators if k == kind]
        extra = sorted(set(given) - set(mine))
        if extra:
            raise _error(path, f"{section}.{extra[0]}", f"no {kind} actuator of that name in the MJCF; its {kind} "
                                                       f"actuators are {mine}")
        tables[section] = given
    per: dict[str, list] = {}
    own_names = {n for names in OWN_FIELDS.values() for n in names}
    for act, kind in actuators:
        section = KINDS[kind]
        table = tables[section].get(act)
        if not isinstance(table, dict):
            raise _error(path, f"{section}.{act}", f"missing: every {kind} actuator of the MJCF needs its table "
                                                   f"({', '.join(OWN_FIELDS[section])} at least)")
        for name in table:
            f = FIELDS.get(name)
            where = f"{section}.{act}.{name}"
            if f is None or (name in own_names and name not in OWN_FIELDS[section]):
                may = [n for n, g in FIELDS.items() if g.per_actuator and (n not in own_names
                                                                           or n in OWN_FIELDS[section])]
                raise _error(path, where, f"unknown field; a {kind} may set {may}")
            if not f.per_actuator:
                raise _error(path, where, f"is one value for the whole machine: set it in [{f.section}]")
        for name in OWN_FIELDS[section]:
            if name not in table:
                raise _error(path, f"{section}.{act}.{name}", f"missing [{FIELDS[name].unit}]")
        own = {n: _checked(path, f"{section}.{act}.{n}", n, table[n]) for n in OWN_FIELDS[section]}
        if section == "motors":   # the shaft's torque D (P1 - P2) and flow D omega: A1 = A2 = D
            own["A1"] = own["A2"] = own.pop("displacement")
        for name, f in FIELDS.items():
            if not f.per_actuator or name == "displacement":
                continue
            if name in own:
                per.setdefault(name, []).append(own[name])
            elif name in table:
                per.setdefault(name, []).append(_checked(path, f"{section}.{act}.{name}", name, table[name]))
            elif name in values:
                per.setdefault(name, []).append(values[name])
    for name, v in per.items():
        if len(v) != len(actuators):   # a default for some actuators only cannot happen; kept as a guard
            raise _error(path, name, "must be given for every actuator or none")
        values[name] = v
    values["kinds"] = tuple(kind for _, kind in actuators)
    return values


def read_bounds(path: Path) -> dict:
    """The ``[bounds]`` table of a hydraulics file: each of :data:`BOUNDS` (> 0; the paper arm's value where
    the file gives none), or a HydraulicsFileError naming the field."""
    path = Path(path)
    with open(path, "rb") as fh:
        table = tomllib.load(fh).get("bounds", {})
    if not isinstance(table, dict):
        raise _error(path, "bounds", "must be a table")
    unknown = sorted(set(table) - set(BOUNDS))
    if unknown:
        raise _error(path, f"bounds.{unknown[0]}", f"unknown field; the fields of [bounds] are {list(BOUNDS)}")
    out = {}
    for name, (unit, default) in BOUNDS.items():
        v = table.get(name, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not v > 0:
            raise _error(path, f"bounds.{name}", f"must be a finite number > 0 {unit}; got {v!r}")
        out[name] = float(v)
    return out


def located(exc: ValueError, path: Path) -> HydraulicsFileError:
    """An ArmParams check that fails on a file's values (``ArmParams.Ps must be > Pr ...``) as an error
    naming the file and the field's table."""
    text = str(exc)
    m = re.match(r"ArmParams\.(\w+)\s+(.*)", text, re.S)
    if m and m.group(1) in FIELDS:
        return _error(Path(path), f"{FIELDS[m.group(1)].section}.{m.group(1)}", m.group(2))
    return HydraulicsFileError(f"{Path(path).name}: {text}")
