"""The arm's hydraulic parameters (one source of truth: the machine's hydraulics file, ``mjcf/arm.toml``).

Rigid-body numbers (and the cylinders' viscous friction, MuJoCo's tendon damping) come from
``mjcf/arm.xml``; everything hydraulic comes from the TOML file with the same stem beside it
(:mod:`hydroarc_mj.arm.hydraulics_file`: tables keyed by actuator name). :class:`ArmParams` is the
validated, immutable view of those numbers that the plant, the analytic model and the controllers'
nominal models are all built from.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from hydroarc_mj.arm.assets import ARM_XML
from hydroarc_mj.arm.hydraulics_file import (
    ACTUATOR_CLASS,
    FIELDS,
    KINDS,
    hydraulic_actuators,
    hydraulics_file,
    located,
    read_hydraulics,
)

PARAM_FILE = hydraulics_file(ARM_XML)   # mjcf/arm.toml
#: the paper arm's joints (its MJCF's; another machine's come from its own: Machine.joints)
N_JOINTS = 3
JOINT_NAMES = ("swing", "boom", "stick")

_PER_CYLINDER = ("A1", "A2", "Vh1", "Vh2", "kq1", "kq2")
_SCALARS = ("Ps", "Pr", "beta_e", "u_max", "P_vapour", "dP_laminar", "stroke_margin", "coulomb_velocity")
_POSITIVE_SCALARS = ("beta_e", "u_max", "dP_laminar", "stroke_margin", "coulomb_velocity")
# optional plant effects (docs/reference-arm.md, "Optional plant effects"); each default is "off"
_EFFECT_SCALARS = ("valve_bandwidth_hz", "valve_damping", "valve_deadband", "valve_delay", "relief_pressure",
                   "air_fraction")
_EFFECT_PER_CYLINDER = ("leakage_internal", "leakage_external")
VALVE_MODELS = ("second_order", "first_order")
PLANT_EFFECT_FIELDS = ("valve_bandwidth_hz", "valve_damping", "valve_model", "valve_deadband", "valve_delay",
                       "leakage_internal", "leakage_external", "relief_pressure", "relief_gain", "air_fraction")
P_ATM = 101325.0  # [Pa] atmospheric pressure (absolute) of the entrained-air law (as hydraulics.P_ATM)


def _per_actuator(name: str, value, n: int) -> np.ndarray:
    """``value`` as a read-only (n,) float array (a scalar: the same for every actuator)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"ArmParams.{name} must be {n} numbers (one per actuator); got {value!r}") from None
    if arr.shape == ():
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"ArmParams.{name} must have {n} values (one per actuator); got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"ArmParams.{name} must be finite; got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclasses.dataclass(frozen=True, eq=False)
class ArmParams:
    """Hydraulic parameters of a machine's actuators and their valves (SI units, gauge pressures).

    Per-actuator fields are arrays of n, in the order of the MJCF's hydraulic actuators (the paper arm:
    swing, boom, stick); ``kinds`` says which is a cylinder and which a rotary motor (default: every one a
    cylinder). A motor's A1 = A2 is its displacement [m^3/rad], Vh1 and Vh2 its fixed chamber volumes, its
    friction levels act at its shaft [N m]. ``coulomb_friction`` [N] is the
    seal friction level, applied as the smooth law Fc tanh(xd / coulomb_velocity) (see
    ``hydraulics.seal_friction``). ``viscous_friction`` [N s/m] defaults to ``None``, meaning "as in
    the MJCF" (tendon ``damping``); give one value per cylinder to override it.

    The optional plant effects (defaults: off, the paper's model) are the fields from
    ``valve_bandwidth_hz`` on: servo-valve spool dynamics (``valve_bandwidth_hz`` [Hz], 0 = ideal
    valve; ``valve_damping``; ``valve_model`` "second_order" or "first_order"), spool overlap
    ``valve_deadband`` [V], transport delay ``valve_delay`` [s] (a whole number of plant steps,
    checked when the model is built), leakage across the piston ``leakage_internal`` and from each
    chamber to tank ``leakage_external`` [m^3/(s Pa)], port relief valves ``relief_pressure`` [Pa]
    (0 = none) with ``relief_gain`` [m^3/(s Pa)] (``inf``: ideal), entrained air ``air_fraction``
    (volume fraction at atmospheric pressure).
    """

    A1: np.ndarray
    A2: np.ndarray
    Vh1: np.ndarray
    Vh2: np.ndarray
    kq1: np.ndarray
    kq2: np.ndarray
    Ps: float
    Pr: float
    beta_e: float
    u_max: float
    P_vapour: float
    dP_laminar: float
    stroke_margin: float
    coulomb_velocity: float
    coulomb_friction: np.ndarray
    viscous_friction: np.ndarray | None = None
    valve_bandwidth_hz: float = 0.0
    valve_damping: float = 0.7
    valve_model: str = "second_order"
    valve_deadband: float = 0.0
    valve_delay: float = 0.0
    leakage_internal: np.ndarray = 0.0
    leakage_external: np.ndarray = 0.0
    relief_pressure: float = 0.0
    relief_gain: float = 1.0e-9
    air_fraction: float = 0.0
    kinds: tuple[str, ...] | None = None

    def __post_init__(self):
        if self.kinds is None:   # every actuator a cylinder, as many as A1 has values
            try:
                n = np.asarray(self.A1, dtype=float).size
            except (TypeError, ValueError):
                raise ValueError(f"ArmParams.A1 must be numbers (one per actuator); got {self.A1!r}") from None
            kinds = (ACTUATOR_CLASS,) * n
        else:
            kinds = tuple(self.kinds)
        if not kinds or any(k not in KINDS for k in kinds):
            raise ValueError(f"ArmParams.kinds must be one of {list(KINDS)} per actuator; got {self.kinds!r}")
        object.__setattr__(self, "kinds", kinds)
        for name in _PER_CYLINDER:
            arr = self._per_actuator(name, getattr(self, name))
            if np.any(arr <= 0):
                raise ValueError(f"ArmParams.{name} must be > 0 for every cylinder; got {arr.tolist()}")
            object.__setattr__(self, name, arr)
        for name in _SCALARS:
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"ArmParams.{name} must be a number; got {value!r}") from None
            if not math.isfinite(value):
                raise ValueError(f"ArmParams.{name} must be finite; got {value}")
            object.__setattr__(self, name, value)
        for name in _POSITIVE_SCALARS:
            if getattr(self, name) <= 0:
                raise ValueError(f"ArmParams.{name} must be > 0; got {getattr(self, name)}")
        if not self.Ps > self.Pr:
            raise ValueError(f"ArmParams.Ps must be > Pr (supply above tank); got Ps={self.Ps}, Pr={self.Pr}")
        if not self.P_vapour < self.Pr:
            raise ValueError(f"ArmParams.P_vapour must be < Pr={self.Pr}; got {self.P_vapour}")
        for name in ("coulomb_friction", "viscous_friction"):
            value = getattr(self, name)
            if value is None and name == "coulomb_friction":
                raise ValueError(f"ArmParams.coulomb_friction must be {self.n} levels >= 0 [N]; got None")
            if value is not None:
                arr = self._per_actuator(name, value)
                if np.any(arr < 0):
                    raise ValueError(f"ArmParams.{name} must be >= 0; got {arr.tolist()}")
                object.__setattr__(self, name, arr)
        self._check_effects()

    @property
    def n(self) -> int:
        """The number of hydraulic actuators (one per joint)."""
        return len(self.kinds)

    @property
    def swept(self) -> np.ndarray:
        """(n,) 1.0 for a cylinder (V1 = Vh1 + A1 x), 0.0 for a motor (fixed volumes)."""
        return np.array([1.0 if k == ACTUATOR_CLASS else 0.0 for k in self.kinds])

    def _per_actuator(self, name: str, value) -> np.ndarray:
        return _per_actuator(name, value, len(self.kinds))

    def _check_effects(self) -> None:
        """Validate the optional plant effects (those that need the plant step: model.build_model)."""
        for name in _EFFECT_SCALARS:
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"ArmParams.{name} must be a number; got {value!r}") from None
            if not math.isfinite(value):
                raise ValueError(f"ArmParams.{name} must be finite; got {value}")
            object.__setattr__(self, name, value)
        for name in _EFFECT_PER_CYLINDER:
            arr = self._per_actuator(name, getattr(self, name))
            if np.any(arr < 0):
                raise ValueError(f"ArmParams.{name} must be >= 0 [m^3/(s Pa)] for every cylinder; got {arr.tolist()}")
            object.__setattr__(self, name, arr)
        if self.valve_bandwidth_hz < 0:
            raise ValueError(f"ArmParams.valve_bandwidth_hz must be >= 0 Hz (0: ideal valve); "
                             f"got {self.valve_bandwidth_hz}")
        if not self.valve_damping > 0:
            raise ValueError(f"ArmParams.valve_damping must be > 0; got {self.valve_damping}")
        if self.valve_model not in VALVE_MODELS:
            raise ValueError(f"ArmParams.valve_model must be one of {list(VALVE_MODELS)}; got {self.valve_model!r}")
        if not 0 <= self.valve_deadband < self.u_max:
            raise ValueError(f"ArmParams.valve_deadband must be in [0, u_max = {self.u_max}) V; "
                             f"got {self.valve_deadband}")
        if self.valve_delay < 0:
            raise ValueError(f"ArmParams.valve_delay must be >= 0 s; got {self.valve_delay}")
        if self.relief_pressure != 0 and not self.relief_pressure > self.Pr:
            raise ValueError(f"ArmParams.relief_pressure must be 0 (no relief valve) or > Pr = {self.Pr} Pa; "
                             f"got {self.relief_pressure}")
        try:
            gain = float(self.relief_gain)
        except (TypeError, ValueError):
            raise ValueError(f"ArmParams.relief_gain must be a number; got {self.relief_gain!r}") from None
        if not gain > 0:  # nan fails too; inf is the ideal relief valve
            raise ValueError(f"ArmParams.relief_gain must be > 0 m^3/(s Pa) (inf: ideal relief valve); got {gain}")
        object.__setattr__(self, "relief_gain", gain)
        if not 0 <= self.air_fraction < 1:
            raise ValueError(f"ArmParams.air_fraction must be in [0, 1); got {self.air_fraction}")
        if self.air_fraction > 0 and not self.P_vapour > -P_ATM:
            raise ValueError(f"ArmParams.P_vapour must be > -{P_ATM} Pa (above absolute zero) with entrained air "
                             f"(the isothermal air law needs p > 0); got {self.P_vapour}")
        if self.P_vapour > 0:
            raise ValueError(f"ArmParams.P_vapour must be <= 0 Pa gauge (the cavitation-volume activation shares "
                             f"the chamber pressures' activation range [P_vapour, ...]); got {self.P_vapour}")
        if self.valve_bandwidth_hz > 0 and not self.P_vapour < -3 * self.u_max:
            raise ValueError(f"ArmParams.P_vapour must be < -3 u_max = {-3 * self.u_max} with spool dynamics (the "
                             f"spool activations, in volts, share the pressures' activation range "
                             f"[P_vapour, ...]); got {self.P_vapour}")

    @classmethod
    def from_file(cls, path: str | Path = PARAM_FILE, **overrides) -> ArmParams:
        """Read a machine's hydraulics file (:mod:`~hydroarc_mj.arm.hydraulics_file`; its hydraulic
        actuators are those of the MJCF with the same stem beside it, else of the paper arm's);
        keyword arguments override single fields."""
        path = Path(path)
        mjcf = path.with_suffix(".xml")
        flat = read_hydraulics(path, hydraulic_actuators(mjcf if mjcf.is_file() else ARM_XML))
        _check_names(overrides, "ArmParams.from_file: unknown parameter(s)")
        flat.update(overrides)
        missing = sorted(set(required_field_names()) - set(flat))
        if missing:
            raise ValueError(f"{path.name}: missing field(s) "
                             f"{[f'{FIELDS[n].section}.{n}' if n in FIELDS else n for n in missing]}")
        try:
            return cls(**flat)
        except ValueError as exc:
            if overrides:
                raise
            raise located(exc, path) from None

    def replace(self, **changes) -> ArmParams:
        """A copy with some fields changed (validated again)."""
        _check_names(changes, "ArmParams.replace: unknown parameter(s)")
        return dataclasses.replace(self, **changes)

    def without_plant_effects(self) -> ArmParams:
        """A copy with every optional plant effect off (the paper's model, what the controllers assume)."""
        defaults = {f.name: f.default for f in dataclasses.fields(self) if f.name in PLANT_EFFECT_FIELDS}
        return dataclasses.replace(self, **defaults)

    def as_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else list(v) if isinstance(v, tuple) else v
        return out


def field_names() -> tuple[str, ...]:
    """The names of the ArmParams fields, in order."""
    return tuple(f.name for f in dataclasses.fields(ArmParams))


def required_field_names() -> tuple[str, ...]:
    """The fields a parameter file must give (the others have defaults: off, or as in the MJCF)."""
    return tuple(f.name for f in dataclasses.fields(ArmParams)
                 if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING)


def _check_names(given: dict, what: str) -> None:
    unknown = sorted(set(given) - set(field_names()))
    if unknown:
        raise ValueError(f"{what} {unknown}; the fields are {list(field_names())}")


def default_params() -> ArmParams:
    return ArmParams.from_file()
