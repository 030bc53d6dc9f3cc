"""One tuning protocol for every controller: ``hydroarc tune --controller NAME --trials N --out DIR``.

Each controller's gains are searched with Optuna's TPE sampler (seeded, trials one after another, so
that a seed and a budget give one result), over the ranges the controller states
(:attr:`~hydroarc_mj.control.controller.Controller.search_space`, log scale where a range spans decades), with
the same trial budget, objective and constraints for all. The first trial is the controller's paper
gains (clipped into the ranges), so the history shows where tuning started; ``--start`` adds trials right
after it from other gain sets or scenario files (a feasible start, such as the "tuned" set of a law told of a
valve, bounds what the tuning ends with).

A trial is :data:`RUNS_PER_TRIAL` closed-loop runs (and, with ``--hold``, the held runs), in parallel on Dask
(an embedded LocalCluster or a scheduler's address): the training scenarios (the paper's three cases) on the
nominal arm and on a perturbed arm (beta_e x :data:`PERTURBED_BETA`, every flow gain x :data:`PERTURBED_KQ`;
the controller is not told).

* Objective: the geometric mean over joints and training cases of max|e| after the settling time
  (0.5 s), on the nominal arm [rad].
* Constraints (each a number <= 0 when met; a trial that violates one is infeasible):
  ``valve_tv``: the largest valve total variation per second in the noise case, per joint, over
  :data:`TV_LIMIT`, minus 1; ``saturation``: the largest share of samples at the +-u_max limit over
  every nominal run, minus :data:`SATURATION_LIMIT`; ``robustness``: the largest ratio of perturbed to
  nominal max|e| after the settling time (per case and joint) over :data:`ROBUST_RATIO`, minus 1;
  ``diverged``: the number of runs that diverged or failed.

Two options for a plant the protocol's first search cannot cover alone (a real valve, whose feasible gains sit in
a small part of the ranges, docs/valves.md):

* ``hold`` (``--hold SET``): the trial also runs the training cases' nominal runs on the machine's own plant
  (without the ``plant`` fields, the controller told nothing beyond its cases), and the constraint ``hold`` keeps
  their objective within :data:`HOLD_RATIO` of gain set SET's there: gains for a slow valve that keep (most of)
  what SET does with an ideal one.
* ``narrow`` (``--narrow FRACTION``): the search ranges narrowed to the box the starts span (each entry on its
  sampling scale: log where the range is log), widened on each side by FRACTION of the entry's whole range and
  clipped into it; a search between known points (a feasible one and a better infeasible one) that the full box,
  sampled from the start, does not reach in the budget. The paper gains stay the first trial, outside the box
  where they lie there.

* ``fixed`` (``--fix OPTION=VALUE``): controller options outside the search space held at VALUE in every trial
  (the paper gains' too), such as a design variant (``betas=from_theta`` of the overparametrizing ARC); the
  record's gains hold them, so the gain set is the design that was tuned.

What a tuning writes: ``DIR/history.csv`` (every trial: objective, constraints, gains),
``DIR/history.png`` (best feasible objective against trial), ``DIR/<name>.toml`` (the record to
commit: command, budget, seed, objective, constraints, gains, and the ``plant`` fields it trained with where
``--plant`` gave any; ``--update FILE`` merges it into a gain file such as ``controllers/tuned_gains.toml``, or
``controllers/tuned_valve_gains.toml`` for the "tuned_valve" set, tuned with ``--plant valve_bandwidth_hz=80
valve_damping=0.7``).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import sys
import time
import tomllib
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from hydroarc_mj.arm.machine import load_machine
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import Gain, nominal_model, told_valve
from hydroarc_mj.experiments.executor import run_safely
from hydroarc_mj.run.cases import PAPER_CASES, PAPER_MACHINE, get_case, machine_cases
from hydroarc_mj.run.result import ERROR_KEY, SATURATION_KEY, TV_KEY, geometric_mean

TRAINING_CASES = PAPER_CASES          # the scenarios tuning sees; scenarios/heldout/ it never does
NOISE_CASE = "noise"                  # where the valve's total variation is limited
TV_LIMIT = 1000.0                     # [V/s] per joint, in the noise case
SATURATION_LIMIT = 0.01               # share of samples at +-u_max, any run
PERTURBED_BETA = 0.7                  # beta_e 30 % lower than nominal ...
PERTURBED_KQ = 1.15                   # ... and the flow gains 15 % higher, the controller not told
ROBUST_RATIO = 3.0                    # perturbed max|e| within this factor of the nominal run's
RUNS_PER_TRIAL = 2 * len(TRAINING_CASES)
CONSTRAINTS = ("valve_tv", "saturation", "robustness", "diverged")
INFEASIBLE_OBJECTIVE = 1.0            # [rad] the objective of a trial whose runs diverged or failed
MIN_NARROW = 1e-3                     # the narrowest --narrow: a tenth of a percent of each range on each side
HOLD_RATIO = 1.2                      # a held set's objective on the machine's own plant may grow by this factor
HELD = "held"                         # the runs of the hold constraint: (case, HELD)


class Hold(NamedTuple):
    """The hold constraint of a tuning: gain set ``gain_set``'s objective on the machine's own plant,
    ``reference`` [rad], which a trial's may exceed by at most ``ratio``."""

    gain_set: str
    reference: float
    ratio: float = HOLD_RATIO


class TuningError(ValueError):
    """Bad input to a tuning (an unknown controller, one without a search space, a bad budget)."""


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One set of gains evaluated on the training scenarios."""

    objective: float                      # [rad] geometric mean of max|e| after 0.5 s
    constraints: dict                     # name -> value (<= 0: met)
    metrics: dict                         # (case, "nominal" | "perturbed" | HELD) -> RunResult.metrics()

    @property
    def feasible(self) -> bool:
        return all(v <= 0.0 for v in self.constraints.values())


# ------------------------------------------------------------------------------------------- search space
def search_space(name: str, machine: str = PAPER_MACHINE, nominal: dict | None = None) -> dict[str, Gain]:
    """Controller ``name``'s search space on ``machine`` (its ``search_space_for`` the machine's nominal
    model, told of the valve fields of ``nominal``, else its ``search_space``), or a TuningError when it states
    none."""
    told = told_valve(nominal or {})
    try:
        factory = registry.factory(name)
        sized = getattr(factory, "search_space_for", None)
        if (machine != PAPER_MACHINE or told) and callable(sized):
            space = dict(sized(nominal_model(machine=machine, valve=told)) or {})
        else:
            space = dict(getattr(factory, "search_space", {}) or {})
    except ValueError as exc:
        raise TuningError(str(exc)) from None
    if not space:
        raise TuningError(f"controller {name!r} states no search_space: nothing to tune")
    return space


def _entries(space: dict[str, Gain]):
    """(option, index, Optuna name, low, high) of every entry of a search space (``k1`` for a scalar,
    ``K2[0]``.. per entry of a vector); an entry with low == high is held there."""
    for opt, g in space.items():
        lo = np.broadcast_to(np.asarray(g.low, float), (g.size,)).tolist()
        hi = np.broadcast_to(np.asarray(g.high, float), (g.size,)).tolist()
        for i in range(g.size):
            yield opt, i, opt if g.size == 1 else f"{opt}[{i}]", lo[i], hi[i]


def parameter_names(space: dict[str, Gain]) -> list[str]:
    """Optuna's parameter names: ``k1`` for a scalar, ``K2[0]``.. per searched entry (held ones left out)."""
    return [key for _, _, key, lo, hi in _entries(space) if lo != hi]


def options_from_params(space: dict[str, Gain], params: dict) -> dict:
    """Controller options from Optuna's parameters (held entries at their value)."""
    vals: dict = {}
    for opt, _, key, lo, hi in _entries(space):
        vals.setdefault(opt, []).append(float(lo if lo == hi else params[key]))
    return {opt: v[0] if space[opt].size == 1 else v for opt, v in vals.items()}


def params_of_options(space: dict[str, Gain], options: dict, fallback: dict) -> dict:
    """Optuna parameters of controller options (each entry clipped into its range; an option the dict lacks
    from ``fallback``, the parameters of the paper gains)."""
    out = {}
    for opt, i, key, lo, hi in _entries(space):
        if lo == hi:
            continue
        if opt in options:
            value = np.broadcast_to(np.asarray(options[opt], float), (space[opt].size,))[i]
            out[key] = float(np.clip(value, lo, hi))
        else:
            out[key] = fallback[key]
    return out


def start_options(name: str, source: str, machine: str = PAPER_MACHINE) -> dict:
    """The options of a tuning's start ``source``: a gain set of controller ``name`` on ``machine`` ("tuned",
    "tuned_valve", ...) or a scenario file (``*.toml``) whose controller is ``name`` (its gain set with its
    ``controller.gains`` over it); a TuningError names a set or file it cannot take."""
    from hydroarc_mj.run.scenario import ScenarioError, controller_options, load_scenario

    if not source.endswith(".toml"):
        try:
            return registry.resolve_gain_set(name, source, machine)[1]
        except ValueError as exc:
            raise TuningError(f"--start {source!r}: {exc} (or give a scenario file, *.toml)") from None
    try:
        scenario = load_scenario(source)
    except (ScenarioError, OSError) as exc:
        raise TuningError(f"--start {source!r}: {exc}") from None
    c = scenario.controller
    if c.name != name:
        raise TuningError(f"--start {source!r}: its controller.name is {c.name!r}, not {name!r}")
    return controller_options(name, c.gain_set, c.gains, load_machine(machine).label())[1]


def start_params(name: str, space: dict[str, Gain], starts, paper: dict, machine: str = PAPER_MACHINE) -> list[dict]:
    """Optuna parameters of each start source (:func:`start_options`, then :func:`params_of_options` with the
    paper gains' parameters ``paper`` for what a source lacks)."""
    return [params_of_options(space, start_options(name, source, machine), paper) for source in starts]


def default_params_of(name: str, space: dict[str, Gain], machine: str = PAPER_MACHINE) -> dict:
    """The controller's paper gains as Optuna parameters, clipped into the search ranges (on a machine
    whose joints are not the paper arm's three, the defaults the controller takes for it: its
    ``paper_default_for(option, nominal)`` where it offers one, else its constructor's)."""
    import inspect

    factory = registry.factory(name)
    sig = inspect.signature(factory)
    given = {opt: sig.parameters[opt].default for opt in space}
    per_machine = getattr(factory, "paper_default_for", None)
    if machine != PAPER_MACHINE and callable(per_machine):
        nominal = nominal_model(machine=machine)
        given.update({opt: v for opt in space if (v := per_machine(opt, nominal)) is not None})
    defaults = {opt: np.broadcast_to(np.asarray(given[opt], float), (g.size,)) for opt, g in space.items()}
    return {key: float(np.clip(defaults[opt][i], lo, hi)) for opt, i, key, lo, hi in _entries(space) if lo != hi}


def paper_options(name: str, space: dict[str, Gain], machine: str = PAPER_MACHINE) -> dict:
    """The controller's options at its first trial (the paper gains clipped into the ranges)."""
    return options_from_params(space, default_params_of(name, space, machine))


def narrowed_space(space: dict[str, Gain], points: list[dict], fraction: float) -> dict[str, Gain]:
    """``space`` narrowed to the box that ``points`` (Optuna parameters, as :func:`params_of_options` gives)
    span: per searched entry, on its sampling scale (log where the range is log), from the points' least to
    their largest value, widened on each side by ``fraction`` of the entry's range and clipped into it.
    ``fraction`` in [:data:`MIN_NARROW`, 1] (1: the whole range again); held entries stay held, and each box
    holds every point (its edges are taken no closer to the points than the points themselves)."""
    if not (isinstance(fraction, (int, float)) and MIN_NARROW <= fraction <= 1.0):
        raise TuningError(f"--narrow must be a fraction of each range in [{MIN_NARROW:g}, 1]; got {fraction!r}")
    if not points:
        raise TuningError("--narrow needs at least one --start: the box is the one the starts span")
    lows: dict = {opt: [] for opt in space}
    highs: dict = {opt: [] for opt in space}
    for opt, _, key, lo, hi in _entries(space):
        if lo != hi:
            to = math.log if space[opt].log else float
            back = math.exp if space[opt].log else float
            least, largest = min(p[key] for p in points), max(p[key] for p in points)
            pad = fraction * (to(hi) - to(lo))
            # exp(log v) need not be v: the edges never pass the points they were widened from
            lo = max(lo, min(least, back(to(least) - pad)))
            hi = min(hi, max(largest, back(to(largest) + pad)))
        lows[opt].append(lo)
        highs[opt].append(hi)
    return {opt: g._replace(low=tuple(lows[opt]), high=tuple(highs[opt])) for opt, g in space.items()}


def _suggest(trial, space: dict[str, Gain]) -> dict:
    for opt, _, key, lo, hi in _entries(space):
        if lo != hi:
            trial.suggest_float(key, lo, hi, log=space[opt].log)
    return options_from_params(space, trial.params)


# ------------------------------------------------------------------------------------------- evaluation
def training_scenarios(name: str, options: dict, machine: str = PAPER_MACHINE, plant: dict | None = None,
                       nominal: dict | None = None) -> list[tuple[tuple[str, str], object]]:
    """((case, "nominal" | "perturbed"), Scenario) of every run of a trial: the machine's training cases
    (the paper arm's three; another shipped machine's no_load, load and noise), their true plant with the
    ArmParams fields ``plant`` in place (a real valve, say; the controller's model is the true plant but for
    what the case's ``controller.nominal`` says, as in any scenario) and the fields ``nominal`` in the
    controller's ``controller.nominal`` (what it is told: the valve, for a valve-aware design)."""
    base = load_machine(machine).params()
    perturbed_plant = {"beta_e": base.beta_e * PERTURBED_BETA,
                       "kq1": (np.asarray(base.kq1) * PERTURBED_KQ).tolist(),
                       "kq2": (np.asarray(base.kq2) * PERTURBED_KQ).tolist()}
    believed = {"beta_e": base.beta_e, "kq1": list(base.kq1), "kq2": list(base.kq2)}
    out = []
    told = dict(nominal or {})
    for case in training_cases(machine):
        scenario = get_case(case, machine).override({"controller.name": name, "controller.gain_set": "paper",
                                                    "controller.gains": options})
        if plant:
            scenario = scenario.override({"plant.params": {**scenario.plant.params, **plant}})
        if told:
            scenario = scenario.override({"controller.nominal": {**scenario.controller.nominal, **told}})
        out.append(((case, "nominal"), scenario))
        perturbed = scenario.override({"plant.params": {**scenario.plant.params, **perturbed_plant},
                                       "controller.nominal": {**scenario.controller.nominal, **believed}})
        out.append(((case, "perturbed"), perturbed))
    return out


def training_cases(machine: str = PAPER_MACHINE) -> tuple[str, ...]:
    """The cases tuning sees on a machine: the paper's three (no_load, load, noise), which every shipped
    machine has (a TuningError names what it lacks)."""
    have = machine_cases(machine)
    missing = [c for c in TRAINING_CASES if c not in have]
    if missing:
        raise TuningError(f"machine {machine!r} has no training case(s) {missing} (scenarios/{machine}/<case>.toml)")
    return TRAINING_CASES


def run_metrics(scenario) -> dict:
    """One run's metrics (where it is scheduled: only the metrics travel back); a run that raises gives
    the metrics of :meth:`RunResult.failed <hydroarc_mj.run.result.RunResult.failed>` (an infeasible trial,
    never a crashed tuning)."""
    return run_safely(scenario).metrics()


def map_runs(scenarios: list, executor=None) -> list:
    """:func:`run_metrics` of every scenario, in order, on ``executor`` (an
    :class:`~hydroarc_mj.experiments.executor.Executor`; None: here, one after another)."""
    if executor is None:
        return [run_metrics(s) for s in scenarios]
    return executor.map(run_metrics, scenarios)


def _bad(m: dict) -> bool:
    return bool(m.get("failed") or m.get("diverged")) or not np.all(np.isfinite(m.get(ERROR_KEY, [math.nan])))


def objective_of(runs: list) -> float:
    """The objective of a trial's runs (their metrics): the geometric mean of every joint's max|e| after the
    settling time, or :data:`INFEASIBLE_OBJECTIVE` where one diverged or failed."""
    if any(_bad(m) for m in runs):
        return INFEASIBLE_OBJECTIVE
    return geometric_mean(np.concatenate([np.asarray(m[ERROR_KEY], float) for m in runs]))


def score(metrics: dict, hold: Hold | None = None) -> Evaluation:
    """Objective and constraints from the metrics of a trial's runs (see the module docstring); with ``hold``,
    the constraint ``hold`` from its runs ``(case, HELD)``."""
    diverged = sum(_bad(m) for m in metrics.values())
    nominal = [metrics[(c, "nominal")] for c in TRAINING_CASES]
    objective = objective_of(nominal)
    noise = metrics[(NOISE_CASE, "nominal")]
    tv = max(noise.get(TV_KEY) or [math.inf]) if not _bad(noise) else math.inf
    sat = max((max(m.get(SATURATION_KEY) or [0.0]) if not _bad(m) else 1.0) for m in nominal)
    ratios = []
    for c in TRAINING_CASES:
        m0, m1 = metrics[(c, "nominal")], metrics[(c, "perturbed")]
        if _bad(m0) or _bad(m1):
            ratios.append(math.inf)
        else:
            ratios.append(float(np.max(np.asarray(m1[ERROR_KEY]) / np.maximum(np.asarray(m0[ERROR_KEY]), 1e-12))))
    big = 1e6   # a violated constraint's value when its runs diverged (Optuna wants finite numbers)
    constraints = {"valve_tv": min(tv / TV_LIMIT - 1.0, big), "saturation": sat - SATURATION_LIMIT,
                   "robustness": min(max(ratios) / ROBUST_RATIO - 1.0, big), "diverged": float(diverged)}
    if hold is not None:
        held = objective_of([metrics[(c, HELD)] for c in TRAINING_CASES])
        constraints["hold"] = min(held / (hold.ratio * hold.reference) - 1.0, big)
    return Evaluation(objective, constraints, metrics)


def held_scenarios(name: str, options: dict, machine: str = PAPER_MACHINE) -> list[tuple[tuple[str, str], object]]:
    """((case, HELD), Scenario) of the hold constraint's runs: the training cases' nominal runs on the
    machine's own plant, the controller told nothing beyond its cases."""
    return [((case, HELD), s) for (case, kind), s in training_scenarios(name, options, machine) if kind == "nominal"]


def held_objective(name: str, options: dict, executor=None, machine: str = PAPER_MACHINE) -> float:
    """The objective of controller ``name`` with ``options`` on the hold constraint's runs."""
    runs = held_scenarios(name, options, machine)
    return objective_of(map_runs([s for _, s in runs], executor))


def hold_of(name: str, gain_set: str, executor=None, machine: str = PAPER_MACHINE) -> Hold:
    """The hold constraint of gain set ``gain_set`` (its objective on the machine's own plant, run on
    ``executor`` or here); a TuningError names a set the controller lacks or one that fails there (no reference
    to hold to)."""
    try:
        options = registry.resolve_gain_set(name, gain_set, machine)[1]
    except ValueError as exc:
        raise TuningError(f"--hold {gain_set!r}: {exc}") from None
    reference = held_objective(name, options, executor, machine)
    if reference >= INFEASIBLE_OBJECTIVE:
        raise TuningError(f"--hold {gain_set!r}: {name}'s {gain_set} gains diverge or fail on the machine's own "
                          "plant; there is no objective to hold")
    return Hold(gain_set, reference)


def evaluate(name: str, options: dict, executor=None, machine: str = PAPER_MACHINE,
             plant: dict | None = None, nominal: dict | None = None, hold: Hold | None = None) -> Evaluation:
    """Controller ``name`` with ``options`` on the training scenarios (on ``executor``, or here), and, with
    ``hold``, on the hold constraint's runs."""
    runs = training_scenarios(name, options, machine, plant, nominal)
    if hold is not None:
        runs += held_scenarios(name, options, machine)
    results = map_runs([s for _, s in runs], executor)
    return score({key: m for (key, _), m in zip(runs, results)}, hold)


# ------------------------------------------------------------------------------------------- tuning
@dataclasses.dataclass
class TuningReport:
    name: str
    out: Path
    best: dict | None                 # the record written (None: no feasible trial)
    history: list                     # per trial: number, objective, feasible, constraints, options
    wall_s: float
    files: list


def checked_space(name: str, machine: str = PAPER_MACHINE, plant: dict | None = None,
                  nominal: dict | None = None, starts: tuple[str, ...] = (), narrow: float | None = None,
                  hold: str | None = None, fixed: dict | None = None) -> dict[str, Gain]:
    """The controller's search space on ``machine`` (narrowed to the starts' box by ``narrow``), after checking
    that the machine has the training cases, that the training scenarios take ``plant``, ``nominal``, the
    ``fixed`` options (none of them searched) and every start, and that the controller has the gain set ``hold``
    (a TuningError or a ScenarioError naming what is wrong)."""
    training_cases(machine)
    space = search_space(name, machine, nominal)
    searched = sorted(set(fixed or {}) & set(space))
    if searched:
        raise TuningError(f"--fix {', '.join(searched)}: searched by the tuning of {name!r}; --fix holds the "
                          f"options outside its search space {sorted(space)}")
    paper = default_params_of(name, space, machine)
    started = start_params(name, space, starts, paper, machine)
    for params in [paper, *started]:
        training_scenarios(name, {**(fixed or {}), **options_from_params(space, params)}, machine, plant, nominal)
    if hold is not None:
        try:
            registry.resolve_gain_set(name, hold, machine)
        except ValueError as exc:
            raise TuningError(f"--hold {hold!r}: {exc}") from None
    return space if narrow is None else narrowed_space(space, started, narrow)


def tune(name: str, trials: int, out, seed: int = 0, executor=None, command: str | None = None,
         progress: bool = True, machine: str = PAPER_MACHINE, plant: dict | None = None,
         nominal: dict | None = None, starts: tuple[str, ...] = (), narrow: float | None = None,
         hold: str | None = None, fixed: dict | None = None) -> TuningReport:
    """Tune controller ``name`` with ``trials`` trials (see the module docstring) on a shipped ``machine``'s
    training cases, their true plant with the ArmParams fields ``plant`` in place; ``executor`` where each
    trial's runs go (an :class:`~hydroarc_mj.experiments.executor.Executor`; None: in this process). A bad
    ``plant`` field is a ScenarioError naming it, before any trial. ``nominal``: fields of the controller's
    ``controller.nominal`` in every training run (what it is told, e.g. the valve for a valve-aware design).
    ``starts``: sources of :func:`start_options` evaluated right after the paper gains (trials 2, 3, ..., each
    clipped into the ranges, an option a source lacks at the paper gains'): a tuning that starts from a feasible
    point, such as the "tuned" set told of a valve, cannot end worse than it. ``narrow``: the ranges narrowed to
    the starts' box (:func:`narrowed_space`); ``hold``: a gain set whose objective on the machine's own plant the
    trials keep within :data:`HOLD_RATIO` (the constraint ``hold``, module docstring); ``fixed``: controller
    options outside the search space held in every trial and written with the gains."""
    import optuna

    plant = dict(plant or {})
    nominal = dict(nominal or {})
    fixed = dict(fixed or {})
    space = checked_space(name, machine, plant, nominal, tuple(starts), narrow, hold, fixed)
    if not (isinstance(trials, int) and trials >= 1):
        raise TuningError(f"trials must be an integer >= 1; got {trials!r}")
    held = None if hold is None else hold_of(name, hold, executor, machine)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True)   # constraints: Trial.set_constraint
    study = optuna.create_study(direction="minimize", sampler=sampler, study_name=f"hydroarc-{name}")
    full = search_space(name, machine, nominal)
    paper = default_params_of(name, full, machine)
    for params in [paper, *start_params(name, full, starts, paper, machine)]:
        study.enqueue_trial(params)
    history = []
    t0 = time.perf_counter()
    for k in range(trials):
        trial = study.ask()
        with warnings.catch_warnings():   # the paper gains outside a narrowed box: evaluated where they are
            warnings.filterwarnings("ignore", message="Fixed parameter .* is out of range", category=UserWarning)
            options = {**fixed, **_suggest(trial, space)}
        ev = evaluate(name, options, executor, machine, plant, nominal, held)
        for key in ev.constraints:
            trial.set_constraint(key, ev.constraints[key])
        study.tell(trial, ev.objective)
        history.append(dict(number=k, objective=ev.objective, feasible=ev.feasible, constraints=ev.constraints,
                            options=options))
        if progress:
            best = min((h["objective"] for h in history if h["feasible"]), default=math.nan)
            print(f"tune {name}: trial {k + 1}/{trials} objective {ev.objective * 1e3:.4g} mrad"
                  f"{'' if ev.feasible else ' (infeasible)'}; best feasible {best * 1e3:.4g} mrad",
                  file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    feasible = [h for h in history if h["feasible"]]
    best = None
    files = [write_history(history, out / "history.csv"), history_figure(name, history, out / "history.png")]
    if feasible:
        b = min(feasible, key=lambda h: h["objective"])
        best = {"command": command or f"hydroarc tune --controller {name} --trials {trials} --seed {seed}"
                                      + ("" if machine == PAPER_MACHINE else f" --machine {machine}"),
                "trials": trials, "seed": seed, "sampler": "optuna TPESampler(multivariate=True)",
                "optuna": optuna.__version__, "best_trial": b["number"], "objective": b["objective"],
                "objective_paper": history[0]["objective"], "paper_feasible": history[0]["feasible"],
                "wall_s": round(wall, 1), "constraints": b["constraints"], "gains": b["options"]}
        if machine != PAPER_MACHINE:
            best = {"machine": machine, **best}
        if plant:
            best["plant"] = plant      # what the training plant had beyond its cases (the record reproduces with it)
        if nominal:
            best["nominal"] = nominal  # what the controller was told beyond its cases
        if starts:
            best["starts"] = list(starts)   # the trials after the paper gains' (best_trial may be one of them)
            best["start_gains"] = start_gains(starts, history)
        if fixed:
            best["fixed"] = fixed           # the options held in every trial (also in the gains)
        if narrow is not None:
            best["narrow"] = narrow         # the ranges were the starts' box, widened by this fraction
        if held is not None:
            best["hold"] = held._asdict()   # the set whose objective on the machine's own plant was held
        files.append(write_record(name, best, out / f"{name}.toml"))
    return TuningReport(name, out, best, history, wall, files)


def start_gains(starts, history: list) -> dict:
    """{source: the gains its trial ran} for each start of a tuning (trials 1, 2, ...: clipped into the ranges, an
    option the source lacks at the paper gains'), from its history: what a gain set named as a start was when the
    tuning ran, kept in the record after the set itself has changed."""
    return {source: history[k]["options"] for k, source in enumerate(starts, 1) if k < len(history)}


def write_history(history: list, path: Path) -> Path:
    import csv

    names = list(history[0]["constraints"]) if history else list(CONSTRAINTS)   # CONSTRAINTS, and hold if held
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trial", "objective_rad", "feasible", *names, "gains"])
        for h in history:
            w.writerow([h["number"], repr(h["objective"]), h["feasible"],
                        *(repr(h["constraints"][c]) for c in names), json.dumps(h["options"])])
    return path


def history_figure(name: str, history: list, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6), constrained_layout=True)
    n = np.array([h["number"] for h in history]) + 1
    obj = np.array([h["objective"] for h in history]) * 1e3
    ok = np.array([h["feasible"] for h in history])
    ax.semilogy(n[ok], obj[ok], "o", ms=3, color="C0", label="feasible trial")
    ax.semilogy(n[~ok], obj[~ok], "x", ms=3, color="C3", alpha=0.5, label="infeasible trial")
    best = np.minimum.accumulate(np.where(ok, obj, np.inf))
    ax.step(n[np.isfinite(best)], best[np.isfinite(best)], where="post", color="k", label="best feasible")
    ax.set(xlabel="trial", ylabel="objective [mrad]",
           title=f"{name}: geometric mean of max|e| after 0.5 s (trial 1: paper gains)")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def read_history(path) -> list:
    """A history.csv back as the list :func:`tune` made."""
    import csv

    with Path(path).open(newline="") as fh:
        rows = csv.DictReader(fh)
        names = [c for c in rows.fieldnames or () if c not in ("trial", "objective_rad", "feasible", "gains")]
        return [dict(number=int(r["trial"]), objective=float(r["objective_rad"]), feasible=r["feasible"] == "True",
                     constraints={c: float(r[c]) for c in names}, options=json.loads(r["gains"]))
                for r in rows]


def histories_figure(histories: dict, path) -> Path:
    """Best feasible objective against trial for several controllers (name -> history) in one figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.0, 3.8), constrained_layout=True)
    for i, (name, history) in enumerate(histories.items()):
        n = np.array([h["number"] for h in history]) + 1
        obj = np.array([h["objective"] if h["feasible"] else np.inf for h in history]) * 1e3
        best = np.minimum.accumulate(obj)
        ok = np.isfinite(best)
        ax.step(n[ok], best[ok], where="post", color=f"C{i}", label=name)
        if history[0]["feasible"]:
            ax.plot(1, history[0]["objective"] * 1e3, "o", color=f"C{i}")
    ax.set_yscale("log")
    ax.set(xlabel="trial", ylabel="best feasible objective [mrad]",
           title="tuning: geometric mean of max|e| after 0.5 s, training cases (dot: paper gains, where feasible)")
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def write_record(name: str, record: dict, path: Path) -> Path:
    import tomli_w

    path.write_text(tomli_w.dumps({name: record}))
    return path


def merge_record(name: str, record: dict, gain_file: Path) -> Path:
    """Put ``record`` as ``[name]`` into ``gain_file`` (the others kept, the file's header comment kept)."""
    import tomli_w

    gain_file = Path(gain_file)
    text = gain_file.read_text() if gain_file.exists() else ""
    header = "".join(line + "\n" for line in itertools.takewhile(lambda t: t.startswith("#"), text.splitlines()))
    data = tomllib.loads(text) if text else {}
    data[name] = record
    gain_file.write_text(header + ("\n" if header else "") + tomli_w.dumps(dict(sorted(data.items()))))
    return gain_file


__all__ = ["CONSTRAINTS", "HELD", "HOLD_RATIO", "MIN_NARROW", "Evaluation", "Hold", "TRAINING_CASES", "TuningError",
           "evaluate", "hold_of", "narrowed_space", "objective_of", "score", "search_space", "tune"]
