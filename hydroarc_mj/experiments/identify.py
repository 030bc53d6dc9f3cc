"""Fitting a machine's parameters to a log (``hydroarc identify``): equation error, refined by output error.

The log (:mod:`hydroarc_mj.run.machine_log`) is split in time: the first part is fitted, the last
(``holdout``, a fraction) is kept for validation.

Equation error (where the log has pressures; :mod:`hydroarc_mj.experiments.equation_error`): the pressure and
motion equations, linear in the bulk modulus, the flow-gain scale, the leakage, the friction and the payload,
regressed on the fitted part's signals and their filtered derivatives. Fast (a second or two), and biased by
sensor noise in its regressors; its values are where the output error starts, where they simulate the fitted
part better than the machine's file does (both are tried; the lower cost wins).

Output error: the fitted part is cut into windows of ``window`` seconds.
Each window is simulated on the machine with the candidate parameters, from the state the log holds at its
start (q; qd as the filtered derivative of q, :func:`start_velocities`; P1, P2 where logged, else the pressures
that hold the machine there), under
the logged valve commands held sample by sample; the residuals are the simulated readings against the logged
ones, each signal divided by its weight (:data:`WEIGHTS`: q [rad], qd [rad/s], P [Pa]). Windows keep the
open-loop drift short, so that a window's error measures the model, not the integration of earlier errors;
they run in parallel on the one executor. ``scipy.optimize.least_squares`` (trust-region reflective, bounds,
finite-difference Jacobian) minimises the sum of squares over every window, positive parameters on a log scale.
The valve's deadband and bandwidth enter only here.

Confidence: at the optimum, with J the Jacobian in the fitted coordinates, the covariance is the
cluster-robust sandwich with the windows as clusters, (J^T J)^-1 (sum over windows of J_w^T r_w r_w^T J_w)
(J^T J)^-1 times G / (G - 1) for G windows: the residuals within a window are correlated (an error carries
into the samples after it), those of different windows much less. The standard error and the 95 % interval
(+-1.96 standard errors, on the log scale for the positive parameters) follow; with a handful of windows
they are rough, and a bias the windows share (a starting state read with noise) is not in them. A
parameter whose relative standard error exceeds :data:`POORLY_EXCITED`, or a change of which by that share
moves the simulated readings by less than UNSEEN of their weights (RMS), is named in a warning: the log does not excite
it (a linear parameter's error is taken against the larger of its value and its fitted unit, so that a value
near zero, such as no payload, is not named for being small).
``method="equation"`` stops after the equation error: its values and its own standard errors (the same
sandwich over blocks of the regression's rows) are the result.

Validation: the held-out part is simulated in windows the same way, with the fitted and with the
starting parameters, and the RMS error per joint is reported for both.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from hydroarc_mj.arm.hydraulics_file import MOTOR_CLASS
from hydroarc_mj.arm.machine import Machine, load_machine
from hydroarc_mj.arm.model import ModelIds
from hydroarc_mj.arm.params import ArmParams
from hydroarc_mj.arm.plant import HydraulicArm, SimulationDiverged
from hydroarc_mj.experiments import equation_error
from hydroarc_mj.run.machine_log import MachineLog
from hydroarc_mj.run.simulate import substeps

#: the parameters ``--fit`` takes: name -> (per actuator, positive (fitted on a log scale, else linear and >= 0),
#: unit, the value to start from where the machine's is 0: inside the bounds, since a trust-region step from a
#: bound does not leave it; None for the payload: a tenth of the machine's payload_max)
FITTABLE = {
    "beta_e": (False, True, "Pa", None),
    "flow_gain_scale": (False, True, "", None),         # multiplies kq1 and kq2
    "coulomb_friction": (True, True, "N", 10.0),
    "viscous_friction": (True, True, "N s/m", 10.0),
    "leakage_internal": (True, False, "m^3/(s Pa)", 1e-12),
    "valve_deadband": (False, False, "V", 0.01),
    "valve_bandwidth_hz": (False, True, "Hz", 50.0),
    "payload": (False, False, "kg", None),
}
LINEAR_SCALE = {"leakage_internal": 1e-12, "valve_deadband": 0.01}   # the fitted unit of the others
MOTOR_UNITS = {"coulomb_friction": "N m", "viscous_friction": "N m s/rad"}   # at a motor's shaft
WEIGHTS = {"q": 1e-4, "qd": 1e-2, "P": 1e5}     # each signal's residual divided by this [rad, rad/s, Pa]
POORLY_EXCITED = 0.5                             # relative standard error above which a parameter is named
UNSEEN = 1e-3                                    # RMS movement [weights] below which a change is unseen
DIVERGED_RESIDUAL = 1e3                          # the residual of every sample of a window whose run diverged
START_AVERAGE = 5                                # samples either side averaged for a window's starting pressures
START_VELOCITY_S = 0.1                           # [s] the filter of q that gives a window's starting velocities
METHODS = ("both", "equation", "output")         # equation error then output error; either alone


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One fitted number: a field (and its actuator, for a per-actuator field)."""

    field: str
    index: int | None
    label: str
    start: float
    log: bool
    scale: float
    unit: str = ""

    def to_x(self, value: float) -> float:
        return math.log(value) if self.log else value / self.scale

    def from_x(self, x: float) -> float:
        return math.exp(x) if self.log else x * self.scale


def nominal_viscous(machine: Machine, params: ArmParams) -> np.ndarray:
    """The actuators' viscous friction as the model has it (the file's, else the MJCF's tendon damping, or a
    motor joint's damping over its gear squared)."""
    if params.viscous_friction is not None:
        return np.array(params.viscous_friction, float)
    m = machine.build(params)
    ids = ModelIds(m)
    out = np.zeros(ids.n)
    cyl = ~ids.motor
    out[cyl] = m.tendon_damping[ids.tendons[cyl]]
    out[ids.motor] = m.dof_damping[ids.dof[ids.motor]] / ids.gear[ids.motor] ** 2
    return out


def parameters(fit, machine: Machine, params: ArmParams, payload: float) -> list[Parameter]:
    """The fitted numbers for the field names ``fit``, each starting from the machine's value (or the field's
    start value where that is 0 and the field is positive), or a ValueError naming the field."""
    out = []
    names = machine.actuators
    for name in dict.fromkeys(fit):
        if name not in FITTABLE:
            raise ValueError(f"--fit: unknown parameter {name!r}; the fittable ones: {', '.join(FITTABLE)}")
        per_actuator, positive, _, default = FITTABLE[name]
        if name == "payload":
            values = [payload]
        elif name == "flow_gain_scale":
            values = [1.0]
        elif name == "viscous_friction":
            values = list(nominal_viscous(machine, params))
        else:
            values = list(np.atleast_1d(np.asarray(getattr(params, name), float)) * np.ones(len(names) if
                                                                                           per_actuator else 1))
        for i, v in enumerate(values):
            # a payload's fitted unit: a tenth of what the machine's adaptive laws allow (6 kg on the arm, 300 kg
            # on the excavator), so that the solver's first steps are of the machine's own size
            scale = machine.bounds()["payload_max"] / 10 if name == "payload" else LINEAR_SCALE.get(name, 1.0)
            if not v > 0:
                v = scale if default is None else default
            label = f"{name}[{names[i]}]" if per_actuator else name
            unit = FITTABLE[name][2]
            if per_actuator and params.kinds[i] == MOTOR_CLASS:
                unit = MOTOR_UNITS.get(name, unit)
            out.append(Parameter(name, i if per_actuator else None, label, float(v), positive, scale, unit))
    if not out:
        raise ValueError("--fit: name at least one parameter")
    return out


def apply(values, plist: list[Parameter], params: ArmParams, payload: float, viscous) -> tuple[ArmParams, float]:
    """(params, payload) with the fitted values in place."""
    changes: dict = {}
    for p, v in zip(plist, values):
        if p.field == "payload":
            payload = float(v)
        elif p.field == "flow_gain_scale":
            changes["kq1"] = np.asarray(params.kq1, float) * v
            changes["kq2"] = np.asarray(params.kq2, float) * v
        elif p.index is None:
            changes[p.field] = float(v)
        else:
            base = changes.get(p.field)
            if base is None:
                base = np.array(viscous if p.field == "viscous_friction" else
                                np.broadcast_to(np.asarray(getattr(params, p.field), float), (len(viscous),)), float)
            base[p.index] = v
            changes[p.field] = base
    return params.replace(**changes), payload


@dataclasses.dataclass(frozen=True)
class Window:
    """Samples k0 .. k1 of a log: simulated from sample k0's state under the commands of k0 .. k1 - 1."""

    k0: int
    k1: int


def windows(log: MachineLog, start: int, stop: int, length: int) -> list[Window]:
    """Consecutive windows of ``length`` samples covering samples start .. stop - 1."""
    edges = list(range(start, stop - 1, length)) + [stop - 1]
    return [Window(a, b) for a, b in zip(edges[:-1], edges[1:]) if b - a >= 2]


def start_velocities(log: MachineLog) -> np.ndarray:
    """(N, n) the joint velocities a window starts from: the cubic Savitzky-Golay derivative of the logged q over
    :data:`START_VELOCITY_S`, also where qd is logged. A start velocity's error integrates into every later angle
    of its window: on the excavator's noise case (5e-5 rad on q, 5e-3 rad/s on qd) the logged qd averaged over
    11 samples left beta_e at 1.30e9 (95 % interval 1.21e9 .. 1.39e9) for a truth of 1.4e9 and the bucket's
    held-out error at 0.25 mrad; from the derivative of q, 1.37e9 (1.32e9 .. 1.42e9) and 0.087 mrad (the paper
    arm's fit moved by less than its intervals)."""
    from scipy.signal import savgol_filter

    dt = float(np.median(np.diff(log.t)))
    w = min(int(round(START_VELOCITY_S / dt)) | 1, log.t.size if log.t.size % 2 else log.t.size - 1)
    if w < 5:
        return np.gradient(log.q, log.t, axis=0)
    return savgol_filter(log.q, w, 3, deriv=1, delta=dt, axis=0, mode="interp")


def start_state(log: MachineLog, k: int, qd: np.ndarray) -> dict:
    """The state a window starts from at sample k: q as logged, qd from ``qd`` (:func:`start_velocities`), and
    P1, P2 (where logged) averaged over the samples k - START_AVERAGE .. k + START_AVERAGE, so that one sample's
    sensor noise does not set the window's whole course."""
    a, b = max(k - START_AVERAGE, 0), min(k + START_AVERAGE + 1, log.t.size)
    mean = lambda f: None if getattr(log, f) is None else getattr(log, f)[a:b].mean(axis=0)
    return dict(q=log.q[k], P1=mean("P1"), P2=mean("P2"), qd=qd[k])


def simulate_window(arm: HydraulicArm, log: MachineLog, w: Window, n_sub: int, qd: np.ndarray) -> dict:
    """The readings (q, and qd, P1, P2 where the log has them) simulated over a window, samples k0 + 1 .. k1,
    from the start velocities ``qd``."""
    k0 = w.k0
    arm.reset(**start_state(log, k0, qd))
    fields = [f for f in ("q", "qd", "P1", "P2") if getattr(log, f) is not None]
    out = {f: np.empty((w.k1 - k0, arm.n)) for f in fields}
    for j, k in enumerate(range(k0, w.k1)):
        arm.step(np.ascontiguousarray(log.u[k]), n_sub)
        x = arm.sample()
        n = arm.n
        for f, sl in (("q", x[:n]), ("qd", x[n:2 * n]), ("P1", x[2 * n:3 * n]), ("P2", x[3 * n:])):
            if f in out:
                out[f][j] = sl
    return out


def window_residuals(arm: HydraulicArm, log: MachineLog, w: Window, n_sub: int, qd: np.ndarray) -> np.ndarray:
    """(simulated - logged) / weight over a window, every signal the log has, flattened."""
    try:
        sim = simulate_window(arm, log, w, n_sub, qd)
    except SimulationDiverged:
        size = (w.k1 - w.k0) * arm.n * sum(getattr(log, f) is not None for f in ("q", "qd", "P1", "P2"))
        return np.full(size, DIVERGED_RESIDUAL)
    parts = []
    for f, values in sim.items():
        logged = getattr(log, f)[w.k0 + 1:w.k1 + 1]
        parts.append(((values - logged) / WEIGHTS["P" if f.startswith("P") else f]).ravel())
    return np.concatenate(parts)


class Problem:
    """The least-squares problem of a log on a machine (module docstring)."""

    def __init__(self, log: MachineLog, machine, fit, window: float = 1.0, holdout: float = 0.25,
                 executor=None, params: ArmParams | None = None, payload: float = 0.0):
        self.machine = load_machine(machine)
        self.log = log
        self.params = self.machine.params() if params is None else params
        self.payload = float(payload)
        self.plist = parameters(fit, self.machine, self.params, self.payload)
        self.viscous = nominal_viscous(self.machine, self.params)
        dt = np.diff(log.t)
        self.control_dt = float(np.median(dt))
        if np.max(np.abs(dt - self.control_dt)) > 1e-6 * self.control_dt + 1e-9:
            k = int(np.argmax(np.abs(dt - self.control_dt))) + 1
            raise ValueError(f"{log.source}: column 't', row {k}: the samples are not evenly spaced (steps of "
                             f"{self.control_dt:g} s, this one {dt[k - 1]:g} s)")
        self.n_sub = substeps(self.control_dt, self.machine.timestep)
        if not 0 < holdout < 1:
            raise ValueError(f"holdout must be a fraction in (0, 1); got {holdout}")
        n = log.t.size
        self.split = int(round(n * (1 - holdout)))
        length = int(round(window / self.control_dt))
        if length < 2:
            raise ValueError(f"window must be at least two samples ({2 * self.control_dt:g} s); got {window} s")
        self.fit_windows = windows(log, 0, self.split, length)
        self.check_windows = windows(log, self.split, n, length)
        if len(self.fit_windows) < 1 or len(self.check_windows) < 1:
            raise ValueError(f"{log.source}: {n} samples ({log.t[-1] - log.t[0]:.3g} s) are too few for a fit and a "
                             f"validation in windows of {window:g} s (holdout {holdout:g})")
        self.start_qd = start_velocities(log)
        self.executor = executor
        self.evaluations = 0

    def arm(self, values) -> HydraulicArm:
        params, payload = apply(values, self.plist, self.params, self.payload, self.viscous)
        return HydraulicArm(payload=payload, params=params, machine=self.machine)

    def chunks(self, which: list[Window]) -> list[list[Window]]:
        """The windows as the executor's workers take them (one chunk without an executor), in the order
        :meth:`residuals_of` returns their residuals."""
        workers = getattr(self.executor, "workers", None) or 1
        if self.executor is None or min(workers, len(which)) == 1:
            return [which]
        return [which[i::workers] for i in range(min(workers, len(which)))]

    def residuals_of(self, values, which: list[Window]) -> np.ndarray:
        def one(chunk):
            arm = self.arm(values)
            return np.concatenate([window_residuals(arm, self.log, w, self.n_sub, self.start_qd) for w in chunk])
        chunks = self.chunks(which)
        self.evaluations += 1
        if len(chunks) == 1:
            return one(which)
        return np.concatenate(self.executor.map(one, chunks))

    def residuals(self, x) -> np.ndarray:
        return self.residuals_of([p.from_x(v) for p, v in zip(self.plist, x)], self.fit_windows)

    @property
    def window_sizes(self) -> list[int]:
        """The residuals of each fitted window, in the order :meth:`residuals` returns them."""
        signals = sum(getattr(self.log, f) is not None for f in ("q", "qd", "P1", "P2"))
        return [(w.k1 - w.k0) * len(self.log.joints) * signals for chunk in self.chunks(self.fit_windows)
                for w in chunk]


@dataclasses.dataclass
class Fit:
    """What :func:`identify` found."""

    parameters: list          # per fitted number: label, field, unit, start, value, std_error, low, high, relative
    warnings: list
    validation: dict          # joint -> RMS error [rad] held out, fitted and start parameters
    cost: float
    evaluations: int
    wall_s: float
    problem: Problem
    values: list
    method: str = "both"
    equation: equation_error.EquationFit | None = None
    started_from: str = "file"   # where the output error started: the machine's "file" or the "equation" error
    held_out_q: list = dataclasses.field(default_factory=list)   # per held-out window, q simulated with the fit

    def params(self) -> tuple[ArmParams, float]:
        """(the machine's parameters, payload) with the fitted values."""
        p = self.problem
        return apply(self.values, p.plist, p.params, p.payload, p.viscous)


def fitted_part(log: MachineLog, stop: int) -> MachineLog:
    """The log's samples before ``stop``."""
    cut = {f: getattr(log, f)[:stop] for f in ("t", "u", "q", "qd", "P1", "P2") if getattr(log, f) is not None}
    return dataclasses.replace(log, **cut)


def usable(p: Parameter, value: float) -> bool:
    """A start the output error can take: finite, and > 0 for a positive (log-scale) field, > 0 for a linear one
    (a trust-region step from the bound 0 does not leave it)."""
    return math.isfinite(value) and value > 0


def interval_row(p: Parameter, value: float, se_x: float, x: float) -> dict:
    """A result row from a value and its standard error in the fitted coordinate x (log scale or unit)."""
    if p.log:
        se = value * se_x
        low, high = math.exp(x - 1.96 * se_x), math.exp(x + 1.96 * se_x)
        relative = se_x
    else:
        se = se_x * p.scale
        low, high = value - 1.96 * se, value + 1.96 * se
        # against the value, or against the parameter's unit where the value is near zero (a payload of
        # 0.08 +- 0.4 kg is identified: the log says there is none)
        relative = se / max(abs(value), p.scale)
    return dict(label=p.label, field=p.field, unit=p.unit, start=p.start, value=value, std_error=se,
                low=low, high=high, relative=relative)


def excitation_warning(row: dict, moved: float | None = None) -> str | None:
    """The warning naming a parameter the log does not excite, or None: its relative standard error above
    POORLY_EXCITED, or (``moved``, output error) a change of it by POORLY_EXCITED of itself moving the simulated
    readings by less than UNSEEN of their weights, RMS over the fitted samples: on a noise-free log at rest the
    residuals and the Jacobian are both at round-off and their ratio, the standard error, says nothing (measured:
    1e-12 .. 2e-12 weights there, 0.6 .. 7 for the paper arm's well-fitted parameters)."""
    relative = row["relative"]
    if not relative <= POORLY_EXCITED:
        return (f"{row['label']}: the log does not excite it (relative standard error "
                f"{'inf' if not math.isfinite(relative) else f'{relative:.0%}'}); its value is not identified")
    if moved is not None and not moved >= UNSEEN:
        return (f"{row['label']}: the log does not excite it (a change of {POORLY_EXCITED:.0%} moves the simulated "
                f"readings by {moved:.2g} of their weights, RMS); its value is not identified")
    return None


def moved_by(p: Parameter, value: float, column: np.ndarray) -> float:
    """The RMS change of the weighted residuals for a change of a parameter by POORLY_EXCITED of itself (of its
    unit, for a linear one near zero), from its Jacobian column in the fitted coordinate."""
    dx = math.log1p(POORLY_EXCITED) if p.log else POORLY_EXCITED * max(abs(value), p.scale) / p.scale
    return float(np.linalg.norm(column) / math.sqrt(max(column.size, 1)) * dx)


def identify(log: MachineLog, machine, fit, window: float = 1.0, holdout: float = 0.25, executor=None,
             method: str = "both") -> Fit:
    """Fit the fields ``fit`` of ``machine`` to ``log`` (module docstring)."""
    from scipy.optimize import least_squares

    if method not in METHODS:
        raise ValueError(f"--method must be one of {', '.join(METHODS)}; got {method!r}")
    t0 = time.perf_counter()
    prob = Problem(log, machine, fit, window, holdout, executor)
    stage = None
    if method != "output":
        stage = equation_error.estimate(fitted_part(log, prob.split), prob.machine, prob.params, prob.payload,
                                        prob.viscous, prob.plist, prob.n_sub, prob.machine.timestep)
    if method == "equation":
        missing = [p.label for p in prob.plist if p.label not in stage.estimates]
        if missing:
            why = "the log has no pressures" if log.P1 is None or log.P2 is None else \
                "the equation error does not determine them"
            raise ValueError(f"--method equation: {', '.join(missing)}: {why}; fit them with --method both or output")
        rows, warnings, values = [], list(stage.notes), []
        for p in prob.plist:
            e = stage.estimates[p.label]
            value = e.value
            if value < 0 and not p.log:      # a non-negative field's estimate below 0: 0, inside its interval
                value = 0.0 if e.value + 1.96 * e.std_error >= 0 else value
            if p.log and not value > 0:
                raise ValueError(f"--method equation: the equation error gives {p.label} = {e.value:.4g} "
                                 f"(it must be > 0): the log does not determine it; try --method both")
            x = p.to_x(value)
            se_x = e.std_error / value if p.log else e.std_error / p.scale
            row = interval_row(p, value, se_x, x)
            rows.append(row)
            values.append(value)
            w = excitation_warning(row)
            if w:
                warnings.append(w)
        cost, started = math.nan, "equation"
    else:
        x0 = np.array([p.to_x(p.start) for p in prob.plist])
        started = "file"
        if stage is not None and stage.estimates:
            xe = np.array([p.to_x(stage.estimates[p.label].value) if p.label in stage.estimates and
                           usable(p, stage.estimates[p.label].value) else v for p, v in zip(prob.plist, x0)])
            if np.any(xe != x0) and np.sum(prob.residuals(xe) ** 2) < np.sum(prob.residuals(x0) ** 2):
                x0, started = xe, "equation"
        lower = np.array([-np.inf if p.log else 0.0 for p in prob.plist])
        # stop when a step changes the cost by less than 1e-8 of itself or the numbers by less than 1e-6 of
        # themselves: far below what the intervals resolve
        sol = least_squares(prob.residuals, x0, bounds=(lower, np.inf), x_scale="jac", diff_step=1e-3, xtol=1e-6,
                            ftol=1e-8, max_nfev=200)
        values = [p.from_x(v) for p, v in zip(prob.plist, sol.x)]
        J, r = sol.jac, sol.fun
        # windows as clusters: the residuals within a window are correlated (an error carries into the samples
        # after it), those of different windows are not
        sizes = prob.window_sizes
        cov = equation_error.sandwich(J, r, np.repeat(np.arange(len(sizes)), sizes))
        rows, warnings = [], list(stage.notes) if stage is not None else []
        for i, p in enumerate(prob.plist):
            se_x = math.sqrt(max(cov[i, i], 0.0)) if np.isfinite(cov[i, i]) else math.inf
            row = interval_row(p, values[i], se_x, sol.x[i])
            rows.append(row)
            w = excitation_warning(row, moved_by(p, values[i], J[:, i]))
            if w:
                warnings.append(w)
        cost = float(sol.cost)
    validation = {}
    compared = [("fitted", values), ("start", [p.start for p in prob.plist])]
    if method == "both" and stage is not None and all(p.label in stage.estimates for p in prob.plist):
        eq = [stage.estimates[p.label].value for p in prob.plist]
        if all(usable(p, v) or (not p.log and v == 0) for p, v in zip(prob.plist, eq)):
            compared.append(("equation", eq))
    held_out = {}
    for label, vals in compared:
        arm = prob.arm(vals)
        held_out[label] = [simulate_window(arm, log, w, prob.n_sub, prob.start_qd)["q"] for w in prob.check_windows]
        for w, sim in zip(prob.check_windows, held_out[label]):
            validation.setdefault(label, []).append(sim - log.q[w.k0 + 1:w.k1 + 1])
    rms = {label: np.sqrt(np.mean(np.vstack(errs) ** 2, axis=0)) for label, errs in validation.items()}
    table = {j: {label: float(v[i]) for label, v in rms.items()} for i, j in enumerate(log.joints)}
    return Fit(rows, warnings, table, cost, prob.evaluations, time.perf_counter() - t0, prob, values, method,
               stage, started, held_out["fitted"])


def identified_toml(fit: Fit) -> str:
    """The ``[plant]`` table of a scenario with the fitted values (``[plant.params]`` as a scenario takes it)."""
    import tomli_w

    from hydroarc_mj.run.scenario import params_changes, to_toml_data

    params, payload = fit.params()
    changes = params_changes(params, fit.problem.params)
    data = {"plant": {"machine": fit.problem.machine.label(), "params": to_toml_data(changes)}}
    if any(p.field == "payload" for p in fit.problem.plist):
        data["plant"]["payload"] = payload
    return "# fitted by hydroarc identify\n" + tomli_w.dumps(data)


def equation_summary(fit: Fit) -> str:
    """One sentence on the equation-error stage: rows, filter windows, what it left unexplained, where the output
    error started."""
    st = fit.equation
    if st is None:
        return "Equation error: not run (--method output)."
    if not st.rows:
        return "Equation error: " + ("; ".join(st.notes) or "nothing it determines was fitted or logged") + "."
    parts = [f"{name} equation {st.rows[name]} rows, filter {1e3 * st.window_s[name]:.0f} ms, "
             f"{st.unexplained[name]:.2%} unexplained" for name in st.rows]
    start = {"equation": "the output error started from its values", "file": "the output error started from the "
             "machine's file (its values simulated the windows worse)"}.get(fit.started_from, "")
    if fit.method == "equation":
        start = "the result (no output error)"
    return f"Equation error: {'; '.join(parts)}; {start}."


def report(fit: Fit) -> str:
    """The fit as Markdown: the parameters with their intervals, the warnings, the held-out validation."""
    prob = fit.problem
    how = (f"{len(prob.fit_windows)} fitted and {len(prob.check_windows)} held-out windows; {fit.evaluations} "
           f"evaluations" if fit.method != "equation" else f"{len(prob.check_windows)} held-out windows")
    est = fit.equation.estimates if fit.equation is not None else {}
    lines = ["# hydroarc identify", "", f"Log: `{prob.log.source}`; machine: {prob.machine.label()}; method "
             f"{fit.method}; {how}; {fit.wall_s:.1f} s.", "", equation_summary(fit), "",
             "| parameter | unit | start | equation error | fitted | standard error | 95 % interval |",
             "|---|---|---|---|---|---|---|"]
    for r in fit.parameters:
        e = est.get(r["label"])
        eq = "" if e is None else f"{e.value:.4g} +- {e.std_error:.2g}"
        lines.append(f"| {r['label']} | {r['unit']} | {r['start']:.4g} | {eq} | {r['value']:.4g} | "
                     f"{r['std_error']:.2g} | {r['low']:.4g} .. {r['high']:.4g} |")
    lines += ["", "Warnings: " + ("none" if not fit.warnings else ""), *[f"- {w}" for w in fit.warnings], "",
              "## Held out: RMS error of q, simulated against logged [mrad]", ""]
    models = list(next(iter(fit.validation.values())))
    names = {"fitted": "fitted", "start": "start (file)", "equation": "equation error alone"}
    lines += ["| joint | " + " | ".join(names[m] for m in models) + " |", "|---" * (len(models) + 1) + "|"]
    for j, v in fit.validation.items():
        lines.append(f"| {j} | " + " | ".join(f"{1e3 * v[m]:.4g}" for m in models) + " |")
    return "\n".join(lines) + "\n"


def figure(fit: Fit, path) -> Path:
    """The held-out part: logged q against simulated (fitted parameters), per joint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prob, log = fit.problem, fit.problem.log
    n = len(log.joints)
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.8 * n), sharex=True, squeeze=False)
    for w, sim in zip(prob.check_windows, fit.held_out_q):
        t = log.t[w.k0 + 1:w.k1 + 1]
        for j in range(n):
            ax = axes[j, 0]
            ax.plot(t, log.q[w.k0 + 1:w.k1 + 1, j], color="0.4", lw=1.0, label="logged" if w is prob.check_windows[0]
                    else None)
            ax.plot(t, sim[:, j], color="C3", lw=0.9, ls="--", label="simulated" if w is prob.check_windows[0]
                    else None)
            ax.set_ylabel(f"{log.joints[j]} [rad]", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle("held out: logged q and the fitted model's, window by window", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def run_identify(log_path, machine, fit, out, window: float = 1.0, holdout: float = 0.25, executor=None,
                 method: str = "both") -> Fit:
    """``hydroarc identify``: read and check the log, fit, and write into ``out`` identified.toml (a scenario's
    ``[plant]`` table), report.md, identify.json and validation.png. A bad log or a bad argument is a
    ValueError before anything is written."""
    import json

    from hydroarc_mj.reports.summary import strict_json
    from hydroarc_mj.run.machine_log import read_log

    m = load_machine(machine)
    log = read_log(log_path, m.joints, min_rows=4)
    parameters(fit, m, m.params(), 0.0)        # the names, checked before the fit
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: a file is there, not a folder")
    result = identify(log, m, fit, window, holdout, executor, method)
    out.mkdir(parents=True, exist_ok=True)
    (out / "identified.toml").write_text(identified_toml(result))
    (out / "report.md").write_text(report(result))
    (out / "identify.json").write_text(json.dumps(strict_json(dict(
        log=str(log_path), machine=m.label(), fit=list(fit), method=method, window_s=window, holdout=holdout,
        equation_error=None if result.equation is None else dataclasses.asdict(result.equation),
        started_from=result.started_from,
        parameters=result.parameters, warnings=result.warnings, validation_rms_rad=result.validation,
        cost=result.cost, evaluations=result.evaluations, wall_s=result.wall_s)), indent=1))
    figure(result, out / "validation.png")
    return result
