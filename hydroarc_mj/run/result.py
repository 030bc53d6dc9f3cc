"""The record of one closed-loop run: :class:`RunResult` (arrays at the controller rate), its metrics,
the names of the metrics that tables, findings, tuning and sweeps read (defined here once), and
:class:`Failure`, the one record of a run that stopped early, which every table writes the same way."""

from __future__ import annotations

import dataclasses
import json
import math
import traceback
from pathlib import Path

import numpy as np

from hydroarc_mj.arm.params import JOINT_NAMES

SETTLE_TIME = 0.5            # [s] the "after settling" metrics leave out the first SETTLE_TIME
ERROR_KEY = f"max_abs_e_after_{SETTLE_TIME:g}s"   # the tracking-error metric the findings use
TV_KEY = "u_total_variation_per_s"
SATURATION_KEY = "saturation_share"   # per joint: the fraction of samples with the valve command at +-u_max
PAYLOAD_KEY = "payload_estimate"      # the controller's final m_L estimate [kg] (None if it has none)


def geometric_mean(values, floor: float = 1e-12) -> float:
    """exp(mean(log v)) with v floored at ``floor`` (an error of 0 counts as ``floor``); NaN for no values
    or a non-finite one. The one geometric mean of the findings, tuning and the comparison.

    >>> round(geometric_mean([1e-3, 1e-1]), 12), round(geometric_mean([0.0, 1.0]), 18), geometric_mean([])
    (0.01, 1e-06, nan)
    """
    v = np.asarray(values, float)
    if not v.size or not np.all(np.isfinite(v)):
        return math.nan
    return float(np.exp(np.mean(np.log(np.maximum(v, floor)))))


def settled_errors(metrics: dict) -> list:
    """max|e| after the settling time per joint of a run's metrics; NaN for a run that failed or diverged."""
    n = len(metrics.get("joints") or JOINT_NAMES)
    if metrics.get("failed") or metrics.get("diverged"):
        return [math.nan] * n
    return list(metrics.get(ERROR_KEY) or [math.nan] * n)


FAILURE_KINDS = ("error", "diverged", "invalid_command")


@dataclasses.dataclass(frozen=True)
class Failure:
    """Why and where a run stopped early: ``kind`` "error" (it raised, nothing ran or only part),
    "diverged" (the plant state turned non-finite) or "invalid_command" (the controller returned a
    non-finite command or not one per joint); the error's type and message; the simulated time and the
    state (q, qd, P1, P2 per joint) where it stopped, None where it stopped before the first sample."""

    kind: str
    error_type: str
    message: str
    t: float | None = None
    state: dict | None = None
    detail: str = ""   # a traceback, for an error raised outside the loop

    def __post_init__(self):
        if self.kind not in FAILURE_KINDS:
            raise ValueError(f"Failure.kind must be one of {FAILURE_KINDS}; got {self.kind!r}")

    @classmethod
    def from_exception(cls, exc: BaseException, with_traceback: bool = True) -> Failure:
        """The record of a run that raised ``exc`` (a diverged plant's error carries its time and state)."""
        from hydroarc_mj.arm.plant import SimulationDiverged  # (MuJoCo is imported only where a run was)

        detail = "".join(traceback.format_exception(exc, limit=6)) if with_traceback else ""
        if isinstance(exc, SimulationDiverged):
            return cls("diverged", type(exc).__name__, str(exc), float(exc.t), diverged_state(exc), detail)
        return cls("error", type(exc).__name__, str(exc), None, None, detail)

    @property
    def text(self) -> str:
        """``<type>: <message>``, what a table's error column shows."""
        return f"{self.error_type}: {self.message}"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "error_type": self.error_type, "message": self.message, "t": self.t,
                "state": self.state}


def diverged_state(exc) -> dict:
    """q, qd (the joints) and P1, P2 (each cylinder's activations of that layout, :class:`CylinderAct
    <hydroarc_mj.arm.hydraulics.CylinderAct>`; every cylinder has as many) from a SimulationDiverged, as lists."""
    from hydroarc_mj.arm.hydraulics import CylinderAct

    act = np.asarray(exc.act, float)
    n = len(exc.qvel)
    per = len(act) // n if n else 0
    out = {"q": np.asarray(exc.qpos, float)[:n].tolist(), "qd": np.asarray(exc.qvel, float).tolist()}
    if per > CylinderAct.P2:
        out["P1"] = act[CylinderAct.P1::per][:n].tolist()
        out["P2"] = act[CylinderAct.P2::per][:n].tolist()
    return out


@dataclasses.dataclass
class RunResult:
    """One closed-loop run, arrays sampled at the controller rate (N samples, n joints: ``joints``)."""

    case: str
    controller: str
    t: np.ndarray
    q: np.ndarray
    q_des: np.ndarray
    qd: np.ndarray
    qd_des: np.ndarray
    u: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    F: np.ndarray           # rod forces [N] applied over the last plant step before each sample
    q_meas: np.ndarray
    theta_hat: np.ndarray
    theta_names: tuple
    payload: float
    wall_time: float = 0.0
    diverged: str | None = None
    cavitation_samples: int = 0
    theta_true: dict = dataclasses.field(default_factory=dict)
    u_max: float | None = None   # [V] the valve saturation of the run's plant (None: not known, no saturation share)
    #: (k, 2) lower/upper bounds of the estimates (the controller's theta_bounds; NaN where it gives none)
    theta_bounds: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    #: volume the cavitation floor has discarded since the start, per actuator [m^3] (N, n)
    V_cav: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    #: spool positions [V] (N, n); NaN for an ideal valve (no spool)
    spool: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    #: why the run stopped early (None: it ran to the end); ``diverged`` is its one-line text
    failure: Failure | None = None
    gain_set: str | None = None   # the controller's gain set ("paper", "tuned"; None: options given directly)
    gains: dict = dataclasses.field(default_factory=dict)   # the options the controller was built with
    #: the controller's payload excitation at the end [N m/kg] (controllers.payload_estimator.excitation;
    #: None where the controller has no payload estimator)
    payload_excitation: float | None = None
    joints: tuple = JOINT_NAMES   # the machine's joint names (the columns of the arrays)
    machine: str = "arm"          # the machine it ran on: a shipped machine's name, or its MJCF's path (load_machine)
    #: what the sensors read besides q_meas: joint velocities and chamber pressures, noise included (N, n)
    qd_meas: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    P1_meas: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    P2_meas: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))

    @classmethod
    def failed(cls, case: str, controller: str, failure: Failure | BaseException, joints: tuple = JOINT_NAMES,
               machine: str = "arm") -> RunResult:
        """A run that raised before it produced anything (``failure``, or the exception it raised):
        empty arrays and the failure."""
        if isinstance(failure, BaseException):
            failure = Failure.from_exception(failure)
        e3 = np.zeros((0, len(joints)))
        return cls(case=case, controller=controller, t=np.zeros(0), q=e3, q_des=e3, qd=e3, qd_des=e3, u=e3, P1=e3,
                   P2=e3, F=e3, q_meas=e3, qd_meas=e3, P1_meas=e3, P2_meas=e3, theta_hat=np.zeros((0, 0)),
                   theta_names=(), payload=float("nan"),
                   diverged=f"run failed: {failure.text}", failure=failure, joints=tuple(joints), machine=machine)

    @property
    def error(self) -> str | None:
        """``<type>: <message>`` of a run that raised (not of one that diverged), else None."""
        return self.failure.text if self.failure is not None and self.failure.kind == "error" else None

    @property
    def e(self) -> np.ndarray:
        return self.q - self.q_des

    def metrics(self) -> dict:
        e = self.e
        late = self.t >= SETTLE_TIME
        nj = len(self.joints)
        nan3 = np.full(nj, np.nan)
        out = {
            "case": self.case,
            "controller": self.controller,
            "machine": self.machine,
            "joints": list(self.joints),
            "max_abs_e": (np.max(np.abs(e), axis=0) if e.size else nan3).tolist(),
            "rms_e": (np.sqrt(np.mean(e ** 2, axis=0)) if e.size else nan3).tolist(),
            ERROR_KEY: (np.max(np.abs(e[late]), axis=0) if late.any() else np.full(nj, np.nan)).tolist(),
            "duration": float(self.t[-1]) if self.t.size else 0.0,
            "samples": int(self.t.size),
            "wall_time_s": self.wall_time,
            "diverged": self.diverged,
            "gain_set": self.gain_set,
            "payload_excitation": self.payload_excitation,
            "cavitation_samples": self.cavitation_samples,
            # volume the cavitation floor discarded over the run, per cylinder [m^3]
            "cavitation_volume": (self.V_cav[-1] if len(self.V_cav) else np.zeros(nj)).tolist(),
            TV_KEY: (np.sum(np.abs(np.diff(self.u, axis=0)), axis=0)
                     / max(self.t[-1] - self.t[0], 1e-12)).tolist() if self.t.size > 1 else [0.0] * nj,
        }
        out[SATURATION_KEY] = saturation_share(self.u, self.u_max)
        if self.theta_names and self.theta_hat.shape[0]:
            out["theta_final"] = dict(zip(self.theta_names, self.theta_hat[-1].tolist()))
        out[PAYLOAD_KEY] = out["theta_final"]["m_L"] if "m_L" in self.theta_names and self.t.size else None
        out["failure"] = None if self.failure is None else self.failure.to_dict()
        if self.error is not None:
            out["error"] = self.error
            out["failed"] = True
        return out

    def arrays(self) -> dict:
        return dict(t=self.t, q=self.q, q_des=self.q_des, qd=self.qd, qd_des=self.qd_des, u=self.u,
                    P1=self.P1, P2=self.P2, F=self.F, q_meas=self.q_meas, qd_meas=self.qd_meas, P1_meas=self.P1_meas,
                    P2_meas=self.P2_meas, theta_hat=self.theta_hat,
                    theta_names=np.array(self.theta_names, dtype=str), theta_bounds=self.theta_bounds,
                    V_cav=self.V_cav, spool=self.spool)

    def save(self, out_dir, stem: str | None = None) -> tuple[Path, Path]:
        """Write ``<stem>.npz`` and ``.json`` into out_dir (default stem: ``<case>-<controller>``)."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        stem = f"{self.case}-{self.controller}" if stem is None else stem
        npz, js = out_dir / f"{stem}.npz", out_dir / f"{stem}.json"
        np.savez_compressed(npz, **self.arrays())
        js.write_text(json.dumps(self.metrics(), indent=2))
        return npz, js


def saturation_share(u: np.ndarray, u_max: float | None) -> list | None:
    """Per joint, the fraction of samples whose logged command is at the saturation +-u_max (the loop logs
    the command saturated, so a saturated sample equals +-u_max exactly); None if u_max is not known."""
    if u_max is None:
        return None
    if not len(u):
        return [0.0] * (u.shape[1] if u.ndim == 2 else 3)
    return np.mean(np.abs(u) >= u_max, axis=0).tolist()
