"""The controller interface: what a user implements to run a new controller on the plant.

A controller is built once per run by a factory ``make(nominal, reference, dt)`` and then called at
the controller rate with what the sensors read. It never sees the plant's payload, friction or noise:
``nominal`` holds the analytic model built from the same MJCF and parameter file as the plant, with
the payload left as an argument.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hydroarc_mj.dynamics import ArmDynamics
from hydroarc_mj.params import ArmParams


class Measurement(NamedTuple):
    """What the controller reads at one sample (SI units, possibly noisy)."""

    q: np.ndarray    # joint angles [rad]
    qd: np.ndarray   # joint velocities [rad/s]
    P1: np.ndarray   # bore-side chamber pressures [Pa]
    P2: np.ndarray   # rod-side chamber pressures [Pa]


@dataclass(frozen=True)
class NominalModel:
    """The controller's model of the arm: analytic dynamics and nominal hydraulic parameters."""

    dynamics: ArmDynamics
    params: ArmParams


class Controller(abc.ABC):
    """Base class. Subclasses set ``name`` and ``theta_names`` and implement reset/update."""

    name: str = "controller"
    #: names of the entries of :attr:`theta_hat` (empty for a non-adaptive controller)
    theta_names: tuple[str, ...] = ()

    def __init__(self, nominal: NominalModel, reference, dt: float):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"controller period dt must be > 0 s; got {dt}")
        self.nominal = nominal
        self.reference = reference
        self.dt = float(dt)

    @abc.abstractmethod
    def reset(self, t: float, meas: Measurement) -> None:
        """Initialise internal states (observers, estimates) at the first sample."""

    @abc.abstractmethod
    def update(self, t: float, meas: Measurement) -> np.ndarray:
        """Valve command u (3,) [V] to hold until the next sample."""

    @property
    def theta_hat(self) -> np.ndarray:
        """Current parameter estimates (same order as theta_names)."""
        return np.zeros(0)

    @property
    def theta_bounds(self) -> np.ndarray:
        """(k, 2) lower/upper bounds of the estimates (for checks and plots)."""
        return np.zeros((0, 2))
