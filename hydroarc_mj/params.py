"""The arm's hydraulic parameters (one source of truth: ``arm_params.toml``).

Rigid-body numbers come from ``mjcf/arm.xml``; everything hydraulic comes from the TOML file
beside this module. :class:`ArmParams` is the validated, immutable view of those numbers that the
plant, the analytic model and the controllers' nominal models are all built from.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np

PARAM_FILE = Path(__file__).with_name("arm_params.toml")
N_JOINTS = 3
JOINT_NAMES = ("swing", "boom", "stick")

_PER_CYLINDER = ("A1", "A2", "Vh1", "Vh2", "kq1", "kq2")
_POSITIVE_SCALARS = ("beta_e", "u_max", "dP_laminar", "stroke_margin", "coulomb_velocity")


def _as_triplet(name: str, value) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"ArmParams.{name} must be {N_JOINTS} numbers (swing, boom, stick); got {value!r}") from None
    if arr.shape == ():
        arr = np.full(N_JOINTS, float(arr))
    if arr.shape != (N_JOINTS,):
        raise ValueError(f"ArmParams.{name} must have {N_JOINTS} values (swing, boom, stick); got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"ArmParams.{name} must be finite; got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclasses.dataclass(frozen=True, eq=False)
class ArmParams:
    """Hydraulic parameters of the three cylinders and their valves (SI units, gauge pressures).

    Per-cylinder fields are arrays of 3, ordered (swing, boom, stick). ``coulomb_friction`` [N] and
    ``viscous_friction`` [N s/m] default to ``None``, meaning "as in the MJCF" (tendon
    ``frictionloss`` and ``damping``); give 3 values to override them. The Coulomb level is applied
    as a smooth law Fc tanh(xd / coulomb_velocity) (see ``hydraulics.seal_friction``).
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
    coulomb_friction: np.ndarray | None = None
    viscous_friction: np.ndarray | None = None

    def __post_init__(self):
        for name in _PER_CYLINDER:
            arr = _as_triplet(name, getattr(self, name))
            if np.any(arr <= 0):
                raise ValueError(f"ArmParams.{name} must be > 0 for every cylinder; got {arr.tolist()}")
            object.__setattr__(self, name, arr)
        for name in ("Ps", "Pr", "beta_e", "u_max", "P_vapour", "dP_laminar", "stroke_margin", "coulomb_velocity"):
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
            if value is not None:
                arr = _as_triplet(name, value)
                if np.any(arr < 0):
                    raise ValueError(f"ArmParams.{name} must be >= 0; got {arr.tolist()}")
                object.__setattr__(self, name, arr)

    @classmethod
    def from_file(cls, path: str | Path = PARAM_FILE, **overrides) -> "ArmParams":
        """Read the parameter file; keyword arguments override single fields."""
        with open(path, "rb") as f:
            raw = tomllib.load(f)
        flat = {}
        for section in raw.values():
            flat.update(section)
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(flat) - fields
        if unknown:
            raise ValueError(f"{path}: unknown parameter(s) {sorted(unknown)}")
        flat.update(overrides)
        return cls(**flat)

    def replace(self, **changes) -> "ArmParams":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


def default_params() -> ArmParams:
    return ArmParams.from_file()
