"""Scenario files: one closed-loop run described as data, validated, and run by :func:`run_scenario`.

A scenario (TOML) says which arm, which motion, what the sensors add, what pushes on the arm from
outside and which controller runs it; every field is optional (the defaults are the paper's case 1)::

    name = "boom-heavy"            # file stem of the outputs (default: the file's stem)
    duration = 6.0                 # s; default: the motion's length
    seed = 3                       # sensor-noise seed

    [plant]                        # the true arm
    payload = 15.0                 # kg
    timestep = 1.25e-4             # s
    params = { beta_e = 2.0e8, coulomb_friction = [100, 100, 100] }   # any ArmParams field

    [motion]                       # the reference motion: any ReferenceMotion field
    q_goal = [-0.4, 0.5, -1.1]
    cycles = 2

    [sensors]
    noise = { q = 2e-5, qd = 2e-3, P = 5e3 }   # std of what the controller reads; absent = exact

    [disturbance]
    torque = [20.0, -50.0, 30.0]   # constant external joint torque, N m

    [controller]
    name = "observer"              # any registered controller, plugins included
    rate = 1000.0                  # Hz
    gain_set = "paper"             # "tuned" (the default where the controller has one) or "paper"
    gains = { K2 = [620, 500, 480] }   # single options over the gain set
    nominal = { beta_e = 2.7148e8 }   # what the controller believes, where it differs from the true arm
                                      # (of the plant effects, only the valve's spool is told: nominal_valve)

A run needs a controller name; a file may leave it out when whoever runs it names one (``hydroarc run
FILE --controller NAME``, the study, a sweep's ``controllers``). The lists of things are not retyped
here: ``plant.params`` and ``controller.nominal`` take the fields of
:class:`~hydroarc_mj.arm.params.ArmParams`, ``[motion]`` those of
:class:`~hydroarc_mj.run.motion.ReferenceMotion`, ``controller.name`` a name of the registry, and
``controller.gain_set`` one of the controller's gain sets (:func:`~hydroarc_mj.control.registry.gain_sets`),
``controller.gains`` whatever that controller accepts (checked by building it); each value is
checked by the class it feeds. A motion is checked against the joint ranges of the compiled model.

Bad input is a :class:`ScenarioError` (a ValueError) naming the source, the key path and what is
allowed, e.g. ``boom-heavy.toml: plant.params.beta_e: must be > 0; got -1.0``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import re
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, field_validator, model_validator

from hydroarc_mj.arm.assets import DEFAULT_TIMESTEP, MAX_TIMESTEP
from hydroarc_mj.arm.machine import DEFAULT_MACHINE, Machine, load_machine, shipped
from hydroarc_mj.arm.model import DEFAULT_INTEGRATOR, INTEGRATORS, MAX_PAYLOAD
from hydroarc_mj.arm.params import ArmParams, field_names
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import told_valve
from hydroarc_mj.run.motion import ReferenceMotion
from hydroarc_mj.run.simulate import CONTROL_DT, substeps

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,99}$")



# ------------------------------------------------------------------------------------------- errors
class ScenarioError(ValueError):
    """Bad input: ``source`` (a file, or None), the key ``path`` in it (a tuple) and what is wrong."""

    def __init__(self, path=(), message: str = "", source=None):
        self.path = tuple(path or ())
        self.message = message
        self.source = source
        super().__init__(self.text())

    def text(self) -> str:
        parts = [str(self.source)] if self.source is not None else []
        if self.path:
            parts.append(format_path(self.path))
        return ": ".join(parts + [self.message])

    def located(self, source=None, prefix=()) -> ScenarioError:
        """The same error below ``prefix`` in ``source``."""
        return ScenarioError(tuple(prefix) + self.path, self.message, self.source if source is None else source)


def format_path(path) -> str:
    """('plant', 'params', 'beta_e') -> 'plant.params.beta_e'; list indices as [i], odd keys quoted."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        elif re.fullmatch(r"[A-Za-z0-9_-]+", str(part)):
            out += ("." if out else "") + str(part)
        else:
            out += ("." if out else "") + json.dumps(str(part))
    return out


def split_path(path: str) -> tuple:
    """'motion.q_goal.1' -> ('motion', 'q_goal', 1): the dotted key paths of overrides and sweeps."""
    if not isinstance(path, str) or not path or any(not p for p in path.split(".")):
        raise ScenarioError((), f"{path!r} is not a key path (dotted names, e.g. plant.params.beta_e)")
    return tuple(int(p) if p.isdigit() else p for p in path.split("."))


# ------------------------------------------------------------------------------------------- schema
Number = Annotated[float, Field(allow_inf_nan=False)]
PerJoint = Annotated[list[Number], Field(min_length=1)]   # one value per joint of the scenario's machine


class StrictTable(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


def plain(value):
    """Python data as TOML/JSON has it: tuples and arrays as lists, numpy scalars as Python numbers."""
    if isinstance(value, BaseModel):
        return value
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def _check_param_names(values: dict, what: str) -> dict:
    known = field_names()
    for key, value in values.items():
        if key not in known:
            raise ScenarioError((key,), f"unknown {what}; the ArmParams fields are {list(known)}")
        if isinstance(value, bool) and "bool" not in str(ArmParams.__dataclass_fields__[key].type):
            raise ScenarioError((key,), f"must be a number or a list of numbers, not {str(value).lower()}")
    return values


class PlantTable(StrictTable):
    machine: str = DEFAULT_MACHINE   # a shipped machine's name, or the path of a machine's MJCF
    payload: Number = 0.0
    timestep: Number = DEFAULT_TIMESTEP
    integrator: str = DEFAULT_INTEGRATOR   # hydroarc_mj.arm.model.INTEGRATORS
    params: dict[str, Any] = {}

    @field_validator("machine")
    @classmethod
    def _machine(cls, v):
        try:
            load_machine(v)
        except ValueError as exc:
            raise ScenarioError((), str(exc)) from None
        return v

    @field_validator("payload")
    @classmethod
    def _payload(cls, v):
        if not 0.0 <= v <= MAX_PAYLOAD:
            raise ScenarioError((), f"must be in [0, {MAX_PAYLOAD:g}] kg; got {v:g}")
        return v

    @field_validator("timestep")
    @classmethod
    def _timestep(cls, v):
        if not 0.0 < v <= MAX_TIMESTEP:
            raise ScenarioError((), f"must be in (0, {MAX_TIMESTEP:g}] s; got {v:g}")
        return v

    @field_validator("integrator")
    @classmethod
    def _integrator(cls, v):
        if v not in INTEGRATORS:
            raise ScenarioError((), f"must be one of {', '.join(INTEGRATORS)}; got {v!r}")
        return v

    @field_validator("params")
    @classmethod
    def _params(cls, v):
        return _check_param_names(v, "parameter")


def _motion_table():
    """The [motion] table: the fields of ReferenceMotion with its defaults (triples as lists)."""
    hints = typing.get_type_hints(ReferenceMotion)
    fields = {}
    for f in dataclasses.fields(ReferenceMotion):
        kind = hints.get(f.name)
        ann = PerJoint if kind is tuple else Number if kind is float else int if kind is int else Any
        fields[f.name] = (ann, list(f.default) if isinstance(f.default, tuple) else f.default)
    return create_model("MotionTable", __base__=StrictTable, **fields)


MotionTable = _motion_table()


class SensorNoise(StrictTable):
    """Zero-mean Gaussian noise on what the controller reads (never on the plant): standard deviations
    of q [rad], qd [rad/s] and P1, P2 [Pa]; 0 is an exact sensor."""

    q: Number = 0.0    # [rad]
    qd: Number = 0.0   # [rad/s]
    P: Number = 0.0    # [Pa]

    @field_validator("q", "qd", "P")
    @classmethod
    def _std(cls, v):
        if v < 0:
            raise ScenarioError((), f"must be a standard deviation >= 0; got {v:g}")
        return v


class SensorsTable(StrictTable):
    noise: SensorNoise | None = None


class DisturbanceTable(StrictTable):
    torque: PerJoint | None = None   # [N m] per joint; None: none


class ControllerTable(StrictTable):
    name: str | None = None
    rate: Number = 1.0 / CONTROL_DT   # [Hz]
    gain_set: str | None = None       # None: "tuned" where the controller has it, else "paper"
    gains: dict[str, Any] = {}
    nominal: dict[str, Any] = {}

    @field_validator("rate")
    @classmethod
    def _rate(cls, v):
        if not v > 0:
            raise ScenarioError((), f"must be > 0 Hz; got {v:g}")
        return v

    @field_validator("nominal")
    @classmethod
    def _nominal(cls, v):
        return _check_param_names(v, "parameter")


class Scenario(StrictTable):
    """One closed-loop run, validated (see the module docstring). Build it with :func:`load_scenario`,
    :func:`scenario_from_dict` or :meth:`override` for messages that name the key path."""

    name: str = "custom"
    description: str = ""
    duration: Number | None = None   # [s]; None: the motion's length
    seed: int = 0
    plant: PlantTable = PlantTable()
    motion: MotionTable = MotionTable()
    sensors: SensorsTable = SensorsTable()
    disturbance: DisturbanceTable = DisturbanceTable()
    controller: ControllerTable = ControllerTable()

    @model_validator(mode="before")
    @classmethod
    def _as_plain_data(cls, data):
        return plain(data)

    @field_validator("name")
    @classmethod
    def _name(cls, v):
        if not _NAME.fullmatch(v):
            raise ScenarioError((), f"must be a file stem (letters, digits, '_', '-', '.', '+'; at most 100); "
                                    f"got {v!r}")
        return v

    @field_validator("duration")
    @classmethod
    def _duration(cls, v):
        if v is not None and not v > 0:
            raise ScenarioError((), f"must be > 0 s; got {v:g}")
        return v

    @field_validator("seed")
    @classmethod
    def _seed(cls, v):
        if v < 0:
            raise ScenarioError((), f"must be an integer >= 0; got {v}")
        return v

    @model_validator(mode="after")
    def _check(self):
        # the values each class checks, with the key path they came from; stored as those classes
        # normalised them (an int as a float, a scalar as three values), so equal runs read alike
        machine = self.machine()
        true = _build_params(machine.params(), self.plant.params, ("plant", "params"), machine.joints)
        nominal = _build_params(true, self.controller.nominal, ("controller", "nominal"), machine.joints)
        for table, key, params in ((self.plant, "params", true), (self.controller, "nominal", nominal)):
            given = getattr(table, key)
            if given:   # (an empty table may be the shared default instance: left alone)
                object.__setattr__(table, key, _normalised(params, given))
        joints = machine.joints
        for key in ("q_start", "q_goal"):
            if len(getattr(self.motion, key)) != machine.n:
                raise ScenarioError(("motion", key), f"must have {machine.n} angles [rad], one per joint of machine "
                                                     f"{machine.label()} ({', '.join(joints)}); got "
                                                     f"{len(getattr(self.motion, key))}")
        torque = self.disturbance.torque
        if torque is not None and len(torque) != machine.n:
            raise ScenarioError(("disturbance", "torque"), f"must have {machine.n} values [N m] ({', '.join(joints)}); "
                                                           f"got {len(torque)}")
        try:
            motion = self.reference_motion()
            motion.check_within(machine.joint_range, joints)
        except ValueError as exc:
            raise _from_class_error(exc, "ReferenceMotion", ("motion",)) from None
        try:
            substeps(self.control_dt, self.plant.timestep)
        except ValueError:
            raise ScenarioError(("controller", "rate"),
                                f"the controller period 1/rate = {self.control_dt:g} s must be a whole multiple of "
                                f"plant.timestep = {self.plant.timestep:g} s; got rate {self.controller.rate:g} Hz"
                                ) from None
        if self.controller.name is not None:
            try:
                registry.factory(self.controller.name)
            except ValueError as exc:
                raise ScenarioError(("controller", "name"), str(exc)) from None
            try:
                registry.resolve_gain_set(self.controller.name, self.controller.gain_set, machine.label())
            except ValueError as exc:
                raise ScenarioError(("controller", "gain_set"), str(exc)) from None
            problem = _gains_problem(self.controller.name, self.control_dt, self.controller.gain_set,
                                     json.dumps(self.controller.gains, sort_keys=True), str(machine.xml))
            if problem is not None:
                raise ScenarioError(("controller", "gains") + problem[0], problem[1])
        return self

    # --------------------------------------------------------------------------- what it builds
    @property
    def control_dt(self) -> float:
        return 1.0 / self.controller.rate

    def machine(self) -> Machine:
        """The machine it runs on (``plant.machine``)."""
        return load_machine(self.plant.machine)

    def disturbance_torque(self) -> tuple:
        """The constant joint torque [N m], one per joint (zeros where the scenario gives none)."""
        torque = self.disturbance.torque
        return tuple(torque) if torque is not None else (0.0,) * self.machine().n

    def plant_params(self) -> ArmParams:
        """The true machine: its hydraulics file with ``plant.params`` in place."""
        return self.machine().params().replace(**self.plant.params)

    def nominal_params(self) -> ArmParams:
        """What the controller believes: the true arm with ``controller.nominal`` in place."""
        return self.plant_params().replace(**self.controller.nominal)

    def nominal_valve(self) -> dict:
        """The valve the controller is told of: the spool fields ``controller.nominal`` gives (none: the
        ideal valve, whatever the plant's; :data:`~hydroarc_mj.control.controller.NOMINAL_VALVE_FIELDS`)."""
        return told_valve(self.controller.nominal)

    def reference_motion(self) -> ReferenceMotion:
        values = self.motion.model_dump()
        return ReferenceMotion(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})

    def noise_model(self) -> SensorNoise | None:
        return self.sensors.noise

    # --------------------------------------------------------------------------- as data
    def to_dict(self) -> dict:
        return self.model_dump()

    def override(self, changes: dict, source=None) -> Scenario:
        """A copy with ``{"plant.payload": 30.0, "sensors.noise.q": 1e-4, ...}`` in place (validated)."""
        return scenario_from_dict(self.to_dict(), changes, source=source)

    def with_controller(self, name: str) -> Scenario:
        return self.override({"controller.name": name})

    def canonical_json(self) -> str:
        """Everything that decides the run (not its name or description), as canonical JSON. The default
        machine, the default integrator and an absent disturbance are left out, so that a paper-arm run keeps the
        id it had before scenarios named machines and integrators."""
        data = self.model_dump(exclude={"name", "description"})
        if data["plant"]["machine"] == DEFAULT_MACHINE:
            del data["plant"]["machine"]
        if data["plant"]["integrator"] == DEFAULT_INTEGRATOR:
            del data["plant"]["integrator"]
        if data["disturbance"]["torque"] is None:
            data["disturbance"]["torque"] = [0.0] * self.machine().n
        return json.dumps(data, sort_keys=True, separators=(",", ":"))

    def run_id(self) -> str:
        """A hash of :meth:`canonical_json`: two scenarios with the same id are the same run."""
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()[:16]


def _normalised(params: ArmParams, given: dict) -> dict:
    return {k: plain(getattr(params, k)) for k in given}


def _build_params(base: ArmParams, changes: dict, where: tuple, joints: tuple[str, ...]) -> ArmParams:
    try:
        return base.replace(**changes)
    except ValueError as exc:
        error = _from_class_error(exc, "ArmParams", where)
        raise ScenarioError(error.path, error.message.replace("(one per actuator)", f"({', '.join(joints)})")) from None


def _from_class_error(exc: ValueError, cls_name: str, where: tuple) -> ScenarioError:
    """'ArmParams.beta_e must be > 0; got -1' raised for the table at ``where`` -> that field's key path."""
    text = str(exc)
    m = re.match(rf"{cls_name}\.(\w+)[:\s]\s*(.*)", text, re.S)
    if m:
        return ScenarioError(where + (m.group(1),), m.group(2))
    return ScenarioError(where, text.removeprefix(f"{cls_name}: ").removeprefix(f"{cls_name}."))


@functools.lru_cache(maxsize=8)
def _default_nominal(machine: str):
    from hydroarc_mj.control.controller import nominal_model

    return nominal_model(machine=machine)


@functools.lru_cache(maxsize=256)
def _gains_problem(name: str, dt: float, gain_set: str | None, gains_json: str, machine: str):
    """None if controller ``name`` accepts these gains over its gain set on ``machine`` (its MJCF's path),
    else (key path below gains, message)."""
    gains = json.loads(gains_json)
    try:
        nominal = _default_nominal(machine)
        registry.make_controller(name, nominal, dt,
                                 **controller_options(name, gain_set, gains, load_machine(machine).label())[1])
    except Exception as exc:   # a plugin may raise anything for a bad option; it is bad input either way
        text = str(exc) if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
        m = re.search(r"unknown option\(s\) \['([^']+)'", text) or re.search(r"option (\w+)", text)
        key = m.group(1) if m and m.group(1) in gains else next(
            (k for k in gains if re.search(rf"\b{re.escape(k)}\b", text)), None)
        return ((key,) if key else ()), text
    return None


# ------------------------------------------------------------------------------------------- reading
def _describe(err: dict) -> tuple[tuple, str]:
    """One pydantic error as (key path, message naming what is allowed)."""
    loc, kind, ctx, got = tuple(err["loc"]), err["type"], err.get("ctx") or {}, err.get("input")
    shown = json.dumps(got) if isinstance(got, (str, int, float, bool, list)) else repr(got)
    if kind == "value_error" and isinstance(ctx.get("error"), ScenarioError):
        inner = ctx["error"]
        return loc + inner.path, inner.message
    if kind == "extra_forbidden":
        return loc, f"unknown key; allowed here: {', '.join(_allowed_keys(loc[:-1]))}"
    if kind == "missing":
        return loc, "required"
    if kind in ("float_type", "float_parsing"):
        return loc, f"must be a number; got {shown}"
    if kind == "finite_number":
        return loc, f"must be a finite number; got {shown}"
    if kind in ("int_type", "int_from_float", "int_parsing"):
        return loc, f"must be an integer; got {shown}"
    if kind == "string_type":
        return loc, f"must be a string; got {shown}"
    if kind == "list_type":
        return loc, f"must be a list; got {shown}"
    if kind in ("dict_type", "model_type", "model_attributes_type"):
        return loc, f"must be a table; got {shown}"
    if kind in ("too_short", "too_long"):
        lo, hi = ctx.get("min_length"), ctx.get("max_length")
        n = ctx.get("actual_length")
        want = f"{lo} values" if lo == hi or hi is None else f"{lo} to {hi} values"
        if hi is None and lo == 1:
            want = "at least one value"
        return loc, f"must have {want}; got {n}"
    return loc, err["msg"]


def _allowed_keys(loc: tuple) -> list[str]:
    model = Scenario
    for part in loc:
        field = model.model_fields.get(part) if isinstance(part, str) else None
        inner = _model_in(field.annotation) if field is not None else None
        if inner is None:
            return []
        model = inner
    return list(model.model_fields)


def _model_in(annotation):
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _model_in(arg)
        if found is not None:
            return found
    return None


def error_from_validation(exc: ValidationError, source=None, prefix=()) -> ScenarioError:
    """The first problem of a pydantic ValidationError as one ScenarioError (the count of others noted)."""
    errors = exc.errors()
    path, message = _describe(errors[0])
    if len(errors) > 1:
        message += f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})"
    return ScenarioError(tuple(prefix) + path, message, source)


def set_path(data: dict, path, value) -> None:
    """Set ``data[a][b]... = value`` for the key path 'a.b...' (or a tuple), making tables on the way."""
    parts = split_path(path) if isinstance(path, str) else tuple(path)
    node = data
    for i, part in enumerate(parts[:-1]):
        nxt = node[part] if isinstance(node, list) and isinstance(part, int) and part < len(node) else (
            node.get(part) if isinstance(node, dict) else None)
        if nxt is None:
            if not isinstance(node, dict):
                raise ScenarioError(parts[:i + 1], "cannot set a key below a value that is not a table")
            nxt = node[part] = {}
        elif not isinstance(nxt, (dict, list)):
            raise ScenarioError(parts[:i + 1], f"is a value ({json.dumps(plain(nxt))}), not a table: cannot set "
                                               f"{format_path(parts)}")
        node = nxt
    last = parts[-1]
    if isinstance(node, list):
        if not (isinstance(last, int) and last < len(node)):
            raise ScenarioError(parts, f"index out of range (the list has {len(node)} values)")
        node[last] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ScenarioError(parts[:-1], "is not a table")


def get_path(data: dict, path):
    """The value at a key path of plain scenario data (KeyError if absent)."""
    node = data
    for part in split_path(path) if isinstance(path, str) else path:
        if node is None:
            raise KeyError(path)
        node = node[part]
    return node


def scenario_from_dict(data: dict, overrides: dict | None = None, source=None) -> Scenario:
    """A validated Scenario from plain data (a parsed TOML file) with ``overrides`` (key path -> value)."""
    if not isinstance(data, dict):
        raise ScenarioError((), f"a scenario must be a table; got {type(data).__name__}", source)
    data = plain(data)
    for path, value in (overrides or {}).items():
        try:
            set_path(data, path, plain(value))
        except ScenarioError as exc:
            raise exc.located(source) from None
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise error_from_validation(exc, source) from None
    except ScenarioError as exc:
        raise exc.located(source) from None


def read_toml(path) -> dict:
    """A TOML file as data; ScenarioError (naming the file) if it is missing or not TOML."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ScenarioError((), "no such file", path) from None
    except IsADirectoryError:
        raise ScenarioError((), "is a folder, not a scenario file", path) from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError((), f"not valid TOML: {exc}", path) from None
    except UnicodeDecodeError as exc:
        raise ScenarioError((), f"not a text file: {exc}", path) from None


def load_scenario(path, overrides: dict | None = None) -> Scenario:
    """Read a scenario file (its name defaults to the file's stem) with ``overrides`` in place."""
    path = Path(path)
    data = read_toml(path)
    data.setdefault("name", path.stem)
    plant = data.get("plant")
    if isinstance(plant, dict) and isinstance(plant.get("machine"), str):
        plant["machine"] = machine_path(plant["machine"], path.parent)
    return scenario_from_dict(data, overrides, source=path)


def machine_path(machine: str, base: Path) -> str:
    """A scenario's ``plant.machine`` as it is stored: a shipped machine's name as it is, an MJCF path
    relative to the scenario file's folder ``base`` made absolute."""
    if machine in shipped() or Path(machine).expanduser().is_absolute():
        return machine
    return str((base / machine).resolve())


def to_toml_data(value):
    """Plain data without the None values (TOML has no null: absent means the default)."""
    if isinstance(value, dict):
        return {k: to_toml_data(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [to_toml_data(v) for v in value]
    return value


# ------------------------------------------------------------------------------------------- running
def params_changes(params: ArmParams, base: ArmParams) -> dict:
    """The fields of ``params`` that differ from ``base`` (what a scenario's params table holds)."""
    out = {}
    for name in field_names():
        a, b = getattr(params, name), getattr(base, name)
        same = (a is None and b is None) if a is None or b is None else np.array_equal(a, b)
        if not same:
            out[name] = plain(a)
    return out


def controller_options(name: str, gain_set: str | None, gains: dict, machine: str = DEFAULT_MACHINE
                       ) -> tuple[str, dict]:
    """(gain set name, options): the controller's gain set for ``machine`` with ``gains`` over it."""
    resolved, options = registry.resolve_gain_set(name, gain_set, machine)
    options.update(gains)
    return resolved, options
