"""Fitting a machine's parameters to a log (``hydroarc identify``): output error over short windows.

The log (:mod:`hydroarc_mj.run.machine_log`) is split in time: the first part is fitted, the last
(``holdout``, a fraction) is kept for validation. The fitted part is cut into windows of ``window`` seconds.
Each window is simulated on the machine with the candidate parameters, from the state the log holds at its
start (q, and qd, P1, P2 where logged; else at rest, with the pressures that hold the machine there), under
the logged valve commands held sample by sample; the residuals are the simulated readings against the logged
ones, each signal divided by its weight (:data:`WEIGHTS`: q [rad], qd [rad/s], P [Pa]). Windows keep the
open-loop drift short, so that a window's error measures the model, not the integration of earlier errors;
they run in parallel on the one executor. ``scipy.optimize.least_squares`` (trust-region reflective, bounds,
finite-difference Jacobian) minimises the sum of squares over every window, positive parameters on a log scale.

Confidence: at the optimum, with J the Jacobian in the fitted coordinates, the covariance is the
cluster-robust sandwich with the windows as clusters, (J^T J)^-1 (sum over windows of J_w^T r_w r_w^T J_w)
(J^T J)^-1 times G / (G - 1) for G windows: the residuals within a window are correlated (an error carries
into the samples after it), those of different windows much less. The standard error and the 95 % interval
(+-1.96 standard errors, on the log scale for the positive parameters) follow; with a handful of windows
they are rough, and a bias the windows share (a starting state read with noise) is not in them. A
parameter whose relative standard error exceeds :data:`POORLY_EXCITED` (or whose column of J is zero) is
named in a warning: the log does not excite it (a linear parameter's error is taken against the larger of its
value and its fitted unit, so that a value near zero, such as no payload, is not named for being small).

Validation: the held-out part is simulated in windows the same way, with the fitted and with the
starting parameters, and the RMS error per joint is reported for both.

Not done here: an equation-error first stage (regressing the pressure and motion equations on the logged
derivatives, which is linear in several of the parameters); the fit starts from the machine's file instead.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from hydroarc_mj.arm.machine import Machine, load_machine
from hydroarc_mj.arm.model import ModelIds
from hydroarc_mj.arm.params import ArmParams
from hydroarc_mj.arm.plant import HydraulicArm, SimulationDiverged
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
WEIGHTS = {"q": 1e-4, "qd": 1e-2, "P": 1e5}     # each signal's residual divided by this [rad, rad/s, Pa]
POORLY_EXCITED = 0.5                             # relative standard error above which a parameter is named
DIVERGED_RESIDUAL = 1e3                          # the residual of every sample of a window whose run diverged
START_AVERAGE = 5                                # samples either side averaged for a window's starting state


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One fitted number: a field (and its actuator, for a per-actuator field)."""

    field: str
    index: int | None
    label: str
    start: float
    log: bool
    scale: float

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
            out.append(Parameter(name, i if per_actuator else None, label, float(v), positive, scale))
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


def start_state(log: MachineLog, k: int) -> dict:
    """The state a window starts from at sample k: q as logged, and qd, P1, P2 (where logged) averaged over
    the samples k - START_AVERAGE .. k + START_AVERAGE, so that one sample's sensor noise does not set the
    window's whole course (a velocity error integrates into every later angle)."""
    a, b = max(k - START_AVERAGE, 0), min(k + START_AVERAGE + 1, log.t.size)
    mean = lambda f: None if getattr(log, f) is None else getattr(log, f)[a:b].mean(axis=0)
    return dict(q=log.q[k], P1=mean("P1"), P2=mean("P2"), qd=mean("qd"))


def simulate_window(arm: HydraulicArm, log: MachineLog, w: Window, n_sub: int) -> dict[str, np.ndarray]:
    """The readings (q, and qd, P1, P2 where the log has them) simulated over a window, samples k0 + 1 .. k1."""
    k0 = w.k0
    arm.reset(**start_state(log, k0))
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


def window_residuals(arm: HydraulicArm, log: MachineLog, w: Window, n_sub: int) -> np.ndarray:
    """(simulated - logged) / weight over a window, every signal the log has, flattened."""
    try:
        sim = simulate_window(arm, log, w, n_sub)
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
        self.executor = executor
        self.evaluations = 0

    def arm(self, values) -> HydraulicArm:
        params, payload = apply(values, self.plist, self.params, self.payload, self.viscous)
        return HydraulicArm(payload=payload, params=params, machine=self.machine)

    def residuals_of(self, values, which: list[Window]) -> np.ndarray:
        def one(chunk):
            arm = self.arm(values)
            return np.concatenate([window_residuals(arm, self.log, w, self.n_sub) for w in chunk])
        workers = getattr(self.executor, "workers", None) or 1
        chunks = [which[i::workers] for i in range(min(workers, len(which)))]
        self.evaluations += 1
        if self.executor is None or len(chunks) == 1:
            return one(which)
        return np.concatenate(self.executor.map(one, chunks))

    def residuals(self, x) -> np.ndarray:
        return self.residuals_of([p.from_x(v) for p, v in zip(self.plist, x)], self.fit_windows)

    @property
    def window_sizes(self) -> list[int]:
        """The residuals of each fitted window, in the order :meth:`residuals` returns them."""
        signals = sum(getattr(self.log, f) is not None for f in ("q", "qd", "P1", "P2"))
        workers = getattr(self.executor, "workers", None) or 1
        order = [w for i in range(min(workers, len(self.fit_windows))) for w in self.fit_windows[i::workers]]
        if self.executor is None:
            order = self.fit_windows
        return [(w.k1 - w.k0) * len(self.log.joints) * signals for w in order]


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

    def params(self) -> tuple[ArmParams, float]:
        """(the machine's parameters, payload) with the fitted values."""
        p = self.problem
        return apply(self.values, p.plist, p.params, p.payload, p.viscous)


def identify(log: MachineLog, machine, fit, window: float = 1.0, holdout: float = 0.25, executor=None) -> Fit:
    """Fit the fields ``fit`` of ``machine`` to ``log`` (module docstring)."""
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    prob = Problem(log, machine, fit, window, holdout, executor)
    x0 = np.array([p.to_x(p.start) for p in prob.plist])
    lower = np.array([-np.inf if p.log else 0.0 for p in prob.plist])
    # stop when a step changes the cost by less than 1e-8 of itself or the numbers by less than 1e-6 of
    # themselves: far below what the intervals resolve
    sol = least_squares(prob.residuals, x0, bounds=(lower, np.inf), x_scale="jac", diff_step=1e-3, xtol=1e-6,
                        ftol=1e-8, max_nfev=200)
    values = [p.from_x(v) for p, v in zip(prob.plist, sol.x)]
    k = len(sol.x)
    J, r = sol.jac, sol.fun
    cols = np.linalg.norm(J, axis=0)
    bread = np.linalg.pinv(J.T @ J)
    # windows as clusters: the residuals within a window are correlated (an error carries into the samples
    # after it), those of different windows are not; the sandwich (J^T J)^-1 (sum_w J_w^T r_w r_w^T J_w)
    # (J^T J)^-1 with the small-sample factor G / (G - 1)
    meat = np.zeros((k, k))
    offset = 0
    for size in prob.window_sizes:
        g = J[offset:offset + size].T @ r[offset:offset + size]
        meat += np.outer(g, g)
        offset += size
    groups = len(prob.window_sizes)
    cov = bread @ meat @ bread * (groups / max(groups - 1, 1))
    rows, warnings = [], []
    for i, p in enumerate(prob.plist):
        se_x = math.sqrt(max(cov[i, i], 0.0)) if np.isfinite(cov[i, i]) else math.inf
        if p.log:
            value, se = values[i], values[i] * se_x
            low, high = math.exp(sol.x[i] - 1.96 * se_x), math.exp(sol.x[i] + 1.96 * se_x)
            relative = se_x
        else:
            value, se = values[i], se_x * p.scale
            low, high = value - 1.96 * se, value + 1.96 * se
            # against the value, or against the parameter's unit where the value is near zero (a payload of
            # 0.08 +- 0.4 kg is identified: the log says there is none)
            relative = se / max(abs(value), p.scale)
        rows.append(dict(label=p.label, field=p.field, unit=FITTABLE[p.field][2], start=p.start, value=value,
                         std_error=se, low=low, high=high, relative=relative))
        if cols[i] == 0.0 or not relative <= POORLY_EXCITED:
            warnings.append(f"{p.label}: the log does not excite it (relative standard error "
                            f"{'inf' if not math.isfinite(relative) else f'{relative:.0%}'}); its value is not "
                            "identified")
    validation = {}
    for label, vals in (("fitted", values), ("start", [p.start for p in prob.plist])):
        arm = prob.arm(vals)
        for w in prob.check_windows:
            sim = simulate_window(arm, log, w, prob.n_sub)["q"]
            err = sim - log.q[w.k0 + 1:w.k1 + 1]
            validation.setdefault(label, []).append(err)
    rms = {label: np.sqrt(np.mean(np.vstack(errs) ** 2, axis=0)) for label, errs in validation.items()}
    table = {j: {"fitted": float(rms["fitted"][i]), "start": float(rms["start"][i])}
             for i, j in enumerate(log.joints)}
    return Fit(rows, warnings, table, float(sol.cost), prob.evaluations, time.perf_counter() - t0, prob, values)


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


def report(fit: Fit) -> str:
    """The fit as Markdown: the parameters with their intervals, the warnings, the held-out validation."""
    lines = ["# hydroarc identify", "", f"Log: `{fit.problem.log.source}`; machine: {fit.problem.machine.label()}; "
             f"{len(fit.problem.fit_windows)} fitted and {len(fit.problem.check_windows)} held-out windows; "
             f"{fit.evaluations} evaluations, {fit.wall_s:.1f} s.", "",
             "| parameter | unit | start | fitted | standard error | 95 % interval |", "|---|---|---|---|---|---|"]
    for r in fit.parameters:
        lines.append(f"| {r['label']} | {r['unit']} | {r['start']:.4g} | {r['value']:.4g} | {r['std_error']:.2g} | "
                     f"{r['low']:.4g} .. {r['high']:.4g} |")
    lines += ["", "Warnings: " + ("none" if not fit.warnings else ""), *[f"- {w}" for w in fit.warnings], "",
              "## Held out: RMS error of q, simulated against logged [mrad]", "",
              "| joint | fitted | start |", "|---|---|---|"]
    for j, v in fit.validation.items():
        lines.append(f"| {j} | {1e3 * v['fitted']:.4g} | {1e3 * v['start']:.4g} |")
    return "\n".join(lines) + "\n"


def figure(fit: Fit, path) -> Path:
    """The held-out part: logged q against simulated (fitted parameters), per joint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prob, log = fit.problem, fit.problem.log
    arm = prob.arm(fit.values)
    n = len(log.joints)
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.8 * n), sharex=True, squeeze=False)
    for w in prob.check_windows:
        sim = simulate_window(arm, log, w, prob.n_sub)["q"]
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


def run_identify(log_path, machine, fit, out, window: float = 1.0, holdout: float = 0.25, executor=None) -> Fit:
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
    result = identify(log, m, fit, window, holdout, executor)
    out.mkdir(parents=True, exist_ok=True)
    (out / "identified.toml").write_text(identified_toml(result))
    (out / "report.md").write_text(report(result))
    (out / "identify.json").write_text(json.dumps(strict_json(dict(
        log=str(log_path), machine=m.label(), fit=list(fit), window_s=window, holdout=holdout,
        parameters=result.parameters, warnings=result.warnings, validation_rms_rad=result.validation,
        cost=result.cost, evaluations=result.evaluations, wall_s=result.wall_s)), indent=1))
    figure(result, out / "validation.png")
    return result
