"""Sweeps: many scenario runs (a grid and seeded Monte Carlo draws) on Dask, streamed into one table.

A sweep file names a base scenario, the controllers, a grid (every combination) and Monte Carlo
draws (``samples`` per grid point, the same draws for every controller and grid point)::

    base = "boom-heavy.toml"                 # a scenario file (relative to this file), or an inline [base] table
    controllers = ["observer", "overparam", "independent"]   # default: the base's controller

    [gains.independent]                      # gains of a controller other than the base's (optional)
    k1 = 150.0

    [grid]                                   # every combination; any scenario key path
    "plant.payload" = [0, 15, 30, 45, 60]

    [monte_carlo]                            # plus random draws, seeded: samples per grid point
    samples = 200
    seed = 1
    "plant.params.beta_e" = { uniform = [1.8e8, 3.6e8] }
    "plant.params.coulomb_friction" = { scale_lognormal = 0.5 }   # the base value times exp(N(0, 0.5^2))
    "sensors.noise.q" = { uniform = [0, 1e-4] }

Distributions: ``uniform = [lo, hi]``, ``normal = [mean, std]``, ``scale_uniform = [lo, hi]`` and
``scale_lognormal = sigma`` (factors on the base value; a list is scaled as a whole), ``choice =
[a, b, ...]``. Each key path draws from its own stream (seed, path), so adding a key or more samples
leaves the other draws as they were. Monte Carlo sample i reads its sensor noise with seed
``base.seed + i``. The base's own controller keeps the base's gains; every other one its defaults
or its ``[gains.NAME]`` table.

Each run is the resolved scenario (:mod:`hydroarc_mj.run.scenario`), keyed by its
:meth:`~hydroarc_mj.run.scenario.Scenario.run_id`. :func:`run_sweep` validates every run before
anything is written, runs the missing ones through :func:`run_task` (one run per task: on an
embedded Dask ``LocalCluster``, an existing cluster, or in this process) and streams each result as
one row into ``runs.parquet`` (:class:`RunTable`: appended row groups, a journal line per row, each
id once). Rerunning a sweep into the same folder computes only the runs missing from its table.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import resource
import sys
import time
import zlib
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from hydroarc_mj.arm.params import JOINT_NAMES
from hydroarc_mj.experiments.executor import Executor, ExecutorError, run_safely
from hydroarc_mj.reports.docs_tables import check_block, write_block
from hydroarc_mj.reports.sweep_report import STOPPED, error_table, write_report
from hydroarc_mj.run.result import ERROR_KEY, PAYLOAD_KEY, SATURATION_KEY, TV_KEY, Failure
from hydroarc_mj.run.scenario import (
    Number,
    Scenario,
    ScenarioError,
    StrictTable,
    controller_options,
    error_from_validation,
    format_path,
    get_path,
    plain,
    read_toml,
    scenario_from_dict,
    split_path,
    to_toml_data,
)

TABLE = "runs.parquet"
JOURNAL = "runs.journal.jsonl"   # one line per finished run while a sweep runs; folded into the table at its end
PARTIAL = ".runs.parquet.partial"
ARRAYS = "arrays"
RESOLVED = "sweep.toml"
RETRIES = 1            # a task that raises outside the run (the run's own errors are rows) is tried once more
FLUSH_ROWS = 16        # rows per parquet row group


class SweepRefused(ValueError):
    """The output folder holds something this sweep must not mix with."""


# ------------------------------------------------------------------------------------------- the sweep file
Pair = Annotated[list[Number], Field(min_length=2, max_length=2)]


class Distribution(StrictTable):
    uniform: Pair | None = None
    normal: Pair | None = None
    scale_uniform: Pair | None = None
    scale_lognormal: Number | None = None
    choice: Annotated[list[Any], Field(min_length=1)] | None = None

    @model_validator(mode="after")
    def _one(self):
        given = [k for k in type(self).model_fields if getattr(self, k) is not None]
        if len(given) != 1:
            raise ScenarioError((), f"give exactly one distribution of {list(type(self).model_fields)}; got {given}")
        kind = given[0]
        v = getattr(self, kind)
        if kind in ("uniform", "scale_uniform") and not v[0] <= v[1]:
            raise ScenarioError((kind,), f"must be [lo, hi] with lo <= hi; got {v}")
        if kind == "normal" and not v[1] >= 0:
            raise ScenarioError((kind,), f"must be [mean, std] with std >= 0; got {v}")
        if kind == "scale_lognormal" and not v >= 0:
            raise ScenarioError((kind,), f"must be a sigma >= 0; got {v}")
        return self

    @property
    def kind(self) -> str:
        return next(k for k in type(self).model_fields if getattr(self, k) is not None)

    @property
    def scales(self) -> bool:
        return self.kind.startswith("scale_")

    def draw(self, rng: np.random.Generator, n: int) -> list:
        kind, v = self.kind, getattr(self, self.kind)
        if kind in ("uniform", "scale_uniform"):
            values = rng.uniform(v[0], v[1], n)
        elif kind == "normal":
            values = rng.normal(v[0], v[1], n)
        elif kind == "scale_lognormal":
            values = np.exp(rng.normal(0.0, v, n))
        else:
            return [v[i] for i in rng.integers(0, len(v), n)]
        return [float(x) for x in values]


class MonteCarlo(StrictTable):
    samples: int = 1
    seed: int = 0
    draws: dict[str, Distribution] = {}

    @model_validator(mode="before")
    @classmethod
    def _paths_are_draws(cls, data):
        if isinstance(data, dict):
            data = dict(data)
            draws = {k: data.pop(k) for k in list(data) if k not in ("samples", "seed")}
            data["draws"] = draws
        return data

    @field_validator("samples")
    @classmethod
    def _samples(cls, v):
        if v < 1:
            raise ScenarioError((), f"must be an integer >= 1; got {v}")
        return v

    @field_validator("seed")
    @classmethod
    def _seed(cls, v):
        if v < 0:
            raise ScenarioError((), f"must be an integer >= 0; got {v}")
        return v


class SweepFile(StrictTable):
    base: str | dict[str, Any] | None = None
    controllers: Annotated[list[str], Field(min_length=1)] | None = None
    gains: dict[str, dict[str, Any]] = {}
    # ArmParams fields the controllers believe at the base arm's value whatever a draw makes the true arm
    believe_base: list[str] = []
    grid: dict[str, Annotated[list[Any], Field(min_length=1)]] = {}
    monte_carlo: MonteCarlo | None = None

    @model_validator(mode="after")
    def _paths(self):
        for table, paths in (("grid", self.grid), ("monte_carlo", self.monte_carlo.draws if self.monte_carlo else {})):
            for path in paths:
                try:
                    parts = split_path(path)
                except ScenarioError as exc:
                    raise exc.located(prefix=(table, path)) from None
                if parts[:1] in (("name",), ("description",)) or parts[:2] == ("controller", "name"):
                    raise ScenarioError((table, path), "cannot be varied (the controllers: the controllers list)")
        both = set(self.grid) & set(self.monte_carlo.draws if self.monte_carlo else {})
        if both:
            raise ScenarioError(("monte_carlo", sorted(both)[0]), "is also in [grid]: vary a key in one of them")
        return self


@dataclasses.dataclass(frozen=True)
class SweepRun:
    """One run of a sweep: its id, controller, the varied inputs (column -> value) and the resolved scenario
    (validated once, when the sweep was expanded)."""

    run_id: str
    controller: str
    inputs: dict
    scenario: Scenario

    @property
    def scenario_json(self) -> str:
        """The resolved scenario as the table stores it."""
        return json.dumps(self.scenario.to_dict())


@dataclasses.dataclass
class Sweep:
    """A validated sweep: the resolved base, the definition, and every run (each id once)."""

    source: Path | None
    base: Scenario
    definition: SweepFile
    controllers: list
    runs: list
    input_columns: dict   # column -> kind ("float", "int", "bool", "str", "list", "json")
    duplicates: int = 0

    @property
    def joints(self) -> tuple[str, ...]:
        """The joints of the base scenario's machine (the per-joint columns of the table)."""
        return self.base.machine().joints

    def resolved(self) -> dict:
        """The sweep with the base scenario in full (TOML data): rerunning it computes the same runs."""
        d = self.definition
        out: dict = {"controllers": list(self.controllers), "base": to_toml_data(self.base.to_dict())}
        if d.gains:
            out["gains"] = d.gains
        if d.believe_base:
            out["believe_base"] = list(d.believe_base)
        if d.grid:
            out["grid"] = d.grid
        if d.monte_carlo is not None:
            mc = {"samples": d.monte_carlo.samples, "seed": d.monte_carlo.seed}
            mc.update({k: v.model_dump(exclude_none=True) for k, v in d.monte_carlo.draws.items()})
            out["monte_carlo"] = mc
        return out


def load_sweep(path, machine: str | None = None) -> Sweep:
    """Read and expand a sweep file (``machine``: in place of its base's plant.machine); ScenarioError
    (naming the file and key path) on bad input."""
    path = Path(path)
    return sweep_from_dict(read_toml(path), source=path, machine=machine)


def sweep_from_dict(data: dict, source=None, machine: str | None = None) -> Sweep:
    from hydroarc_mj.run.scenario import load_scenario, machine_path

    try:
        definition = SweepFile.model_validate(data)
    except ValidationError as exc:
        err = error_from_validation(exc, source)
        raise ScenarioError(tuple(p for p in err.path if p != "draws"), err.message, source) from None
    except ScenarioError as exc:
        raise exc.located(source) from None
    folder = Path(source).parent if source is not None else Path.cwd()
    if definition.base is None:
        base = scenario_from_dict({"name": Path(source).stem if source else "sweep"}, source=source)
    elif isinstance(definition.base, str):
        base_path = folder / definition.base
        try:
            base = load_scenario(base_path)
        except ScenarioError as exc:
            if exc.source == base_path and exc.message == "no such file":
                raise ScenarioError(("base",), f"no such file: {base_path}", source) from None
            raise
    else:
        data = dict(definition.base)
        data.setdefault("name", Path(source).stem if source else "sweep")
        plant = data.get("plant")
        if isinstance(plant, dict) and isinstance(plant.get("machine"), str):
            data["plant"] = {**plant, "machine": machine_path(plant["machine"], folder)}
        try:
            base = scenario_from_dict(data)
        except ScenarioError as exc:
            raise exc.located(source, prefix=("base",)) from None
    if machine is not None:
        try:
            base = base.override({"plant.machine": machine_path(machine, Path.cwd())})
        except ScenarioError as exc:
            raise ScenarioError(("--machine",) + exc.path, exc.message, source) from None
    return expand(definition, base, source)


def _column_kind(values) -> str:
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return "float"
    if all(isinstance(v, str) for v in values):
        return "str"
    if all(isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
           for v in values):
        return "list"
    return "json"


def _column_value(kind: str, value):
    if kind == "float":
        return float(value)
    if kind == "list":
        return [float(x) for x in value]
    if kind == "json":
        return json.dumps(value)
    return value


def _draw_stream(seed: int, path: str) -> np.random.Generator:
    # one stream per (seed, key path): adding a key or samples leaves the other draws unchanged
    return np.random.default_rng([seed, zlib.crc32(path.encode())])


def _base_value(base: Scenario, path: str):
    data = base.to_dict()
    try:
        return get_path(data, path)
    except (KeyError, IndexError, TypeError):
        pass
    parts = split_path(path)
    if parts[:2] in (("plant", "params"), ("controller", "nominal")) and len(parts) >= 3:
        params = base.plant_params() if parts[0] == "plant" else base.nominal_params()
        value = getattr(params, parts[2], None)
        value = value.tolist() if isinstance(value, np.ndarray) else value
        return value if len(parts) == 3 else get_path({"v": value}, ("v",) + parts[3:])
    raise ScenarioError(("monte_carlo", path), "a scale_* distribution needs a base value at this key path; the base "
                                               "has none")


def _scaled(value, factor: float):
    if isinstance(value, list):
        return [_scaled(v, factor) for v in value]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value) * factor
    raise ValueError(f"cannot scale {value!r}")


def expand(definition: SweepFile, base: Scenario, source=None) -> Sweep:
    """Every run of the sweep (controllers x grid combinations x samples), each validated."""
    controllers = list(dict.fromkeys(definition.controllers or ([base.controller.name] if base.controller.name
                                                                else [])))
    if not controllers:
        raise ScenarioError(("controllers",), "required: the base scenario names no controller", source)
    for name in definition.gains:
        if name not in controllers:
            raise ScenarioError(("gains", name), f"is not one of the sweep's controllers {controllers}", source)
    grid_paths = list(definition.grid)
    mc = definition.monte_carlo
    samples = mc.samples if mc is not None else 1
    draws, columns = {}, {}
    for path in grid_paths:
        columns[path] = _column_kind(definition.grid[path])
    if mc is not None:
        for path, dist in mc.draws.items():
            values = dist.draw(_draw_stream(mc.seed, path), samples)
            if dist.scales:
                try:
                    start = _base_value(base, path)
                    values = [(f, _scaled(start, f)) for f in values]
                except ValueError as exc:
                    raise ScenarioError(("monte_carlo", path), str(exc), source) from None
                columns[f"{path}:scale"] = "float"
            else:
                values = [(v, v) for v in values]
                columns[path] = "float" if dist.kind != "choice" else _column_kind(dist.choice)
            draws[path] = (dist, values)
        columns["sample"] = "int"
        columns["seed"] = "int"
    base_data = base.to_dict()
    base_params = base.plant_params()
    believed = {}
    for name in definition.believe_base:
        if not hasattr(base_params, name) or name.startswith("_"):
            raise ScenarioError(("believe_base",), f"{name!r} is not an arm parameter (an ArmParams field)", source)
        believed[f"controller.nominal.{name}"] = plain(getattr(base_params, name))
    # each controller's gain set resolved once, its gains written out: a run's id changes with its gains
    ctrl_gains = {}
    for ctrl in controllers:
        given = definition.gains.get(ctrl, base.controller.gains if ctrl == base.controller.name else {})
        try:
            gain_set, options = controller_options(ctrl, base.controller.gain_set, dict(given))
            ctrl_gains[ctrl] = {"controller.gain_set": gain_set, "controller.gains": options}
        except ValueError:   # an unknown controller or gain set: the scenario's own check names it below
            ctrl_gains[ctrl] = {"controller.gains": dict(given)}
    runs, seen, duplicates = [], set(), 0
    combos = list(itertools.product(*(definition.grid[p] for p in grid_paths)))
    for combo in combos:
        for i in range(samples):
            for ctrl in controllers:
                changes = {"controller.name": ctrl, **ctrl_gains[ctrl]}
                inputs = {}
                for path, value in zip(grid_paths, combo):
                    changes[path] = value
                    inputs[path] = value
                changes.update(believed)
                if mc is not None:
                    for path, (dist, values) in draws.items():
                        shown, value = values[i]
                        changes[path] = value
                        inputs[f"{path}:scale" if dist.scales else path] = shown
                    changes["seed"] = base.seed + i
                    inputs["sample"] = i
                    inputs["seed"] = base.seed + i
                try:
                    scenario = scenario_from_dict(base_data, changes)
                except ScenarioError as exc:
                    raise _blame(exc, changes, inputs, grid_paths, list(draws), ctrl, definition, source) from None
                run_id = scenario.run_id()
                if run_id in seen:
                    duplicates += 1
                    continue
                seen.add(run_id)
                inputs = {k: _column_value(columns[k], v) for k, v in inputs.items()}
                runs.append(SweepRun(run_id, ctrl, inputs, scenario))
    return Sweep(Path(source) if source is not None else None, base, definition, controllers, runs, columns,
                 duplicates)


def _blame(exc: ScenarioError, changes: dict, inputs: dict, grid_paths, draw_paths, ctrl, definition,
           source) -> ScenarioError:
    """A resolved run is invalid: name the sweep key that made it so, and the scenario's message."""
    bad = format_path(exc.path)
    for path in list(grid_paths) + list(draw_paths):
        if not (bad == path or bad.startswith(path + ".") or bad.startswith(path + "[")):
            continue
        table = "grid" if path in grid_paths else "monte_carlo"
        where = f"{format_path((table, path))} = {json.dumps(changes[path])}"
        if table == "monte_carlo":
            where += f" (sample {inputs['sample']})"
        return ScenarioError((), f"{where}: {exc.text()}", source)
    if exc.path[:2] == ("controller", "gains") and ctrl in definition.gains:
        return ScenarioError(("gains", ctrl), exc.text(), source)
    return ScenarioError((), f"controller {ctrl!r}: {exc.text()}", source)


# ------------------------------------------------------------------------------------------- one run
def metric_columns(m: dict) -> dict:
    """RunResult.metrics() as flat table columns (per joint: <metric>_<joint>; ERROR_KEY alone: max over joints)."""
    out = {}
    late = m[ERROR_KEY]
    joints = m.get("joints") or JOINT_NAMES
    out[ERROR_KEY] = float(np.max(late)) if not np.all(np.isnan(late)) else math.nan
    for key in (ERROR_KEY, "rms_e", TV_KEY, SATURATION_KEY):
        values = m.get(key) or [math.nan] * len(joints)
        for joint, v in zip(joints, values):
            out[f"{key}_{joint}"] = float(v)
    out["cavitation_samples"] = int(m["cavitation_samples"])
    out[PAYLOAD_KEY] = math.nan if m.get(PAYLOAD_KEY) is None else float(m[PAYLOAD_KEY])
    out["samples"] = int(m["samples"])
    out["wall_time_s"] = float(m["wall_time_s"])
    out["diverged"] = m["diverged"] or ""
    return out


def metric_column_names(joints: tuple[str, ...] = JOINT_NAMES) -> list[str]:
    """The metric columns of a sweep's table for a machine with these joints."""
    return ([ERROR_KEY] + [f"{k}_{j}" for k in (ERROR_KEY, "rms_e", TV_KEY, SATURATION_KEY) for j in joints]
            + ["cavitation_samples", PAYLOAD_KEY, "samples", "wall_time_s", "diverged"])


METRIC_COLUMNS = metric_column_names()   # the paper arm's


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"pid {os.getpid()}"


def failure_columns(failure: Failure | None) -> dict:
    """The table's columns of a run's :class:`~hydroarc_mj.run.result.Failure` (empty for a run that
    ran to the end): status "ok" | "diverged" | "invalid_command" | "error", the error text, its type
    and the simulated time where the run stopped."""
    if failure is None:
        return {"status": "ok", "error": "", "error_type": "", "stopped_at_s": math.nan}
    text = failure.text + (f"\n{failure.detail}" if failure.detail else "")
    return {"status": failure.kind, "error": text, "error_type": failure.error_type,
            "stopped_at_s": math.nan if failure.t is None else float(failure.t)}


def run_task(task: tuple) -> dict:
    """One run of a sweep where it is scheduled, ``task`` = (SweepRun, arrays folder or None): the run's
    metrics and failure as table columns; only the row travels back. Never raises: an error is a row
    with its text. With an arrays folder the run's arrays go to ``<folder>/<run_id>.npz`` here (written
    whole or not at all), not back through the scheduler."""
    run, arrays_dir = task
    t0, cpu0 = time.perf_counter(), time.thread_time()
    result = run_safely(run.scenario)
    row: dict = (metric_columns(result.metrics()) if result.failure is None or result.t.size
                 else empty_metrics(run.scenario.machine().joints))
    failure = result.failure
    if arrays_dir is not None and result.t.size:
        try:
            folder = Path(arrays_dir)
            folder.mkdir(parents=True, exist_ok=True)
            tmp = folder / f".{run.run_id}.{os.getpid()}.npz"
            np.savez_compressed(tmp, **result.arrays())
            os.replace(tmp, folder / f"{run.run_id}.npz")
        except Exception as exc:   # the row keeps its metrics; the failure says why the arrays are missing
            failure = Failure.from_exception(exc)
    row.update(failure_columns(failure))
    row["task_time_s"] = time.perf_counter() - t0
    # CPU time of the thread that ran it: below task_time_s when the worker had to share its core
    row["task_cpu_s"] = time.thread_time() - cpu0
    row["worker"] = _worker_name()
    return row


def empty_metrics(joints: tuple[str, ...] = JOINT_NAMES) -> dict:
    """The metric columns of a run that produced nothing."""
    row = {k: math.nan for k in metric_column_names(joints)}
    row.update(cavitation_samples=0, samples=0, diverged="")
    return row


def lost_task_row(exc: BaseException, joints: tuple[str, ...] = JOINT_NAMES) -> dict:
    """The row of a task the executor itself lost (e.g. its worker was killed more often than allowed)."""
    return empty_metrics(joints) | failure_columns(Failure.from_exception(exc, with_traceback=False)) | {
        "task_time_s": math.nan, "task_cpu_s": math.nan, "worker": ""}


# ------------------------------------------------------------------------------------------- the table
def table_schema(input_columns: dict, joints: tuple[str, ...] = JOINT_NAMES):
    import pyarrow as pa

    kinds = {"float": pa.float64(), "int": pa.int64(), "bool": pa.bool_(), "str": pa.string(),
             "list": pa.list_(pa.float64()), "json": pa.string()}
    fields = [pa.field("run_id", pa.string()), pa.field("controller", pa.string())]
    fields += [pa.field(name, kinds[kind]) for name, kind in input_columns.items()]
    fields.append(pa.field("status", pa.string()))
    for name in metric_column_names(joints):
        kind = pa.string() if name == "diverged" else pa.int64() if name in ("cavitation_samples", "samples") \
            else pa.float64()
        fields.append(pa.field(name, kind))
    fields += [pa.field("error", pa.string()), pa.field("error_type", pa.string()),
               pa.field("stopped_at_s", pa.float64()), pa.field("task_time_s", pa.float64()),
               pa.field("task_cpu_s", pa.float64()), pa.field("worker", pa.string()), pa.field("scenario", pa.string())]
    return pa.schema(fields)


class RunTable:
    """``runs.parquet``, streamed: rows go into row groups of a new file as results arrive (and one journal
    line each, so a sweep killed outright loses nothing it finished); :meth:`close` folds the earlier
    table in and renames the new file into place. Each run id is written once: a second result for an
    id (a retried task) is dropped."""

    def __init__(self, out: Path, schema, flush_rows: int = FLUSH_ROWS):
        self.out, self.schema, self.flush_rows = Path(out), schema, flush_rows
        self.path, self.partial, self.journal = self.out / TABLE, self.out / PARTIAL, self.out / JOURNAL
        self.ids: set = set()
        self._buffer: list = []
        self._writer = None
        self._journal = None
        self.carried = 0

    @staticmethod
    def check(out: Path, schema) -> None:
        """SweepRefused if ``out`` holds a table of another sweep (other columns)."""
        import pyarrow.parquet as pq

        path = Path(out) / TABLE
        if path.exists():
            try:
                old = pq.read_schema(path)
            except Exception as exc:
                raise SweepRefused(f"{path} is not a readable table ({exc}); move it away to start over") from None
            if old.names != schema.names or old.types != schema.types:
                diff = sorted(set(old.names) ^ set(schema.names)) or [
                    n for n in schema.names if old.field(n).type != schema.field(n).type]
                raise SweepRefused(f"{path} holds runs of another sweep (columns differ: {diff}); sweep into "
                                   f"another folder, or move the table away to start over")

    @staticmethod
    def finished_ids(out: Path) -> set:
        """The run ids already in ``out``'s table and journal (read only)."""
        import pyarrow.parquet as pq

        out = Path(out)
        ids = set(pq.read_table(out / TABLE, columns=["run_id"])["run_id"].to_pylist()) if (out / TABLE).exists() \
            else set()
        if (out / JOURNAL).exists():
            for line in (out / JOURNAL).read_text().splitlines():
                try:
                    ids.add(json.loads(line)["run_id"])
                except (json.JSONDecodeError, KeyError, TypeError):
                    continue
        return ids

    def open(self) -> RunTable:
        import pyarrow.parquet as pq

        self.check(self.out, self.schema)
        self._writer = pq.ParquetWriter(self.partial, self.schema)
        if self.path.exists():
            for batch in pq.ParquetFile(self.path).iter_batches(batch_size=1024):
                self._take(batch.to_pylist(), journal=False)
        if self.journal.exists():   # a sweep that was killed before it could fold its journal in
            rows = []
            for line in self.journal.read_text().splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:   # a line cut short by the kill
                    continue
                if isinstance(row, dict) and set(row) == set(self.schema.names):
                    rows.append(row)
            self._take(rows, journal=False)
        self.carried = len(self.ids)
        self._flush()
        # the journal now restarts from what the new file holds (it is folded in by close)
        self._journal = open(self.journal, "a")
        return self

    def _take(self, rows, journal: bool) -> int:
        n = 0
        for row in rows:
            if row["run_id"] in self.ids:
                continue
            self.ids.add(row["run_id"])
            self._buffer.append(row)
            n += 1
            if journal:
                self._journal.write(json.dumps(row) + "\n")
                self._journal.flush()
        if len(self._buffer) >= self.flush_rows:
            self._flush()
        return n

    def add(self, row: dict) -> bool:
        """Append one row; False if its run id is already in the table."""
        return self._take([row], journal=True) == 1

    def _flush(self) -> None:
        import pyarrow as pa

        if self._buffer:
            self._writer.write_table(pa.Table.from_pylist(self._buffer, schema=self.schema))
            self._buffer = []

    def close(self) -> None:
        if self._writer is None:
            return
        self._flush()
        self._writer.close()
        self._writer = None
        os.replace(self.partial, self.path)
        if self._journal is not None:
            self._journal.close()
        self.journal.unlink(missing_ok=True)


def read_table(out) -> list[dict]:
    import pyarrow.parquet as pq

    return pq.read_table(Path(out) / TABLE).to_pylist()


# ------------------------------------------------------------------------------------------- running
@dataclasses.dataclass
class SweepReport:
    out: Path
    sweep: Sweep
    computed: int = 0          # runs computed in this session
    reused: int = 0            # runs of this sweep found in the table already
    failed: int = 0            # rows with an error (this sweep's)
    diverged: int = 0
    info: dict = dataclasses.field(default_factory=dict)
    figures: list = dataclasses.field(default_factory=list)


def _rss_mb() -> float:
    import psutil

    return psutil.Process().memory_info().rss / 2 ** 20


def _peak_rss_mb() -> float:
    # ru_maxrss is in KiB on Linux
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _worker_memory() -> dict:
    return {"rss_mb": _rss_mb(), "peak_rss_mb": _peak_rss_mb(), "cpu_s": _cpu_s()}


def check_output(out: Path, schema) -> None:
    if out.exists() and not out.is_dir():
        raise SweepRefused(f"--out {out} exists and is not a folder")
    RunTable.check(out, schema)


def run_sweep(sweep: Sweep | str | Path, out, scheduler: str | None = None, workers: int | None = None,
              keep_arrays: bool = False, serial: bool = False, progress: bool = True,
              threads_per_worker: int = 1, docs=None) -> SweepReport:
    """Run the sweep's missing runs into ``out`` (see the module docstring); write the summary and figures.

    ``workers`` x ``threads_per_worker``: the embedded LocalCluster's processes and the threads of each. A
    run of a built-in controller is one GIL-free compiled call, and the hydraulic callbacks keep no
    state, so a worker's threads run runs side by side (what a cluster's multi-core workers do too).
    ``docs``: a checkout's root folder, whose README.md and docs/*.md get the sweep's error table in the
    block ``sweep-<sweep file stem>`` (:mod:`hydroarc_mj.reports.docs_tables`).
    """

    sweep = load_sweep(sweep) if isinstance(sweep, (str, Path)) else sweep
    block = f"sweep-{sweep.source.stem if sweep.source else sweep.base.name}"
    if docs is not None:
        try:
            check_block(docs, block)
        except ValueError as exc:
            raise SweepRefused(str(exc)) from None
    out = Path(out)
    schema = table_schema(sweep.input_columns, sweep.joints)
    check_output(out, schema)   # refuses before anything is written
    t0 = time.perf_counter()
    done = RunTable.finished_ids(out)
    todo = [r for r in sweep.runs if r.run_id not in done]
    # the cluster first: a scheduler that cannot be reached leaves the folder as it was
    executor = Executor.choose(serial or not todo, scheduler, workers, threads_per_worker)
    try:
        executor.__enter__()
    except ExecutorError as exc:
        raise SweepFailed(str(exc)) from None
    try:
        out.mkdir(parents=True, exist_ok=True)
        import tomli_w

        header = (f"# The resolved sweep ({len(sweep.runs)} runs): the base scenario in full. Running this file "
                  f"into this folder again computes nothing.\n")
        (out / RESOLVED).write_text(header + tomli_w.dumps(sweep.resolved()))
        table = RunTable(out, schema).open()
        wanted = {r.run_id for r in sweep.runs}
        reused = len(wanted & table.ids)
        todo = [r for r in sweep.runs if r.run_id not in table.ids]
        arrays_dir = str((out / ARRAYS).resolve()) if keep_arrays else None
        info = {"runs": len(sweep.runs), "to_compute": len(todo), "reused": reused, "duplicates": sweep.duplicates,
                "scheduler": executor.describe(), "rss_mb": [], "start_rss_mb": _rss_mb()}
        if executor.start_s is not None:
            info["cluster_start_s"] = executor.start_s
        counts = {"failed": 0, "diverged": 0, "computed": 0}
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc="sweep", unit="run", disable=not progress or not todo, file=sys.stderr)
        checkpoints = {max(1, round(len(todo) * k / 10)) for k in range(1, 11)}
        task_s = cpu_s = 0.0
        t_run = time.perf_counter()
        try:
            for (run, _), row in executor.stream(run_task, [(r, arrays_dir) for r in todo],
                                                 key=lambda task: f"hydroarc-run-{task[0].run_id}", retries=RETRIES):
                if isinstance(row, BaseException):
                    # the cluster gave up on it (e.g. KilledWorker: it took down more workers than allowed)
                    row = lost_task_row(row, sweep.joints)
                else:
                    task_s += row["task_time_s"]
                    cpu_s += row["task_cpu_s"]
                full = {"run_id": run.run_id, "controller": run.controller, **run.inputs, **row,
                        "scenario": run.scenario_json}
                if not table.add(full):
                    continue
                counts["computed"] += 1
                counts["failed"] += row["status"] == "error"
                counts["diverged"] += row["status"] in STOPPED
                bar.update()
                bar.set_postfix_str(f"failed {counts['failed']}, diverged {counts['diverged']}")
                if counts["computed"] in checkpoints:
                    memory = workers_memory(executor)
                    info["rss_mb"].append((counts["computed"], round(_rss_mb(), 1),
                                           None if memory is None else {w: m["rss_mb"] for w, m in memory.items()}))
        finally:
            bar.close()
            table.close()
        info.update(run_s=time.perf_counter() - t_run, task_s=task_s, cpu_s=cpu_s, threads=executor.slots,
                    workers_memory=workers_memory(executor) or {})
    finally:
        executor.close()
    info["wall_s"] = time.perf_counter() - t0
    info["peak_rss_mb"] = _peak_rss_mb()
    info["process_cpu_s"] = _cpu_s()   # this process: the client and, with a LocalCluster, the scheduler
    report = SweepReport(out, sweep, computed=counts["computed"], reused=reused, info=info)
    rows = read_table(out)
    write_report(report, rows)
    if docs is not None:
        wanted = {r.run_id for r in sweep.runs}
        report.info["docs_written"] = [str(p) for p in write_block(
            docs, block, error_table([r for r in rows if r["run_id"] in wanted], sweep.controllers))]
    return report


class SweepFailed(RuntimeError):
    """The sweep could not run (e.g. its scheduler cannot be reached)."""


def workers_memory(executor: Executor) -> dict | None:
    """RSS, peak RSS and CPU time of every worker now, or None if a worker cannot answer (one that has
    just died is still listed until the scheduler notices): the numbers are a report, never worth
    stopping a sweep for."""
    try:
        return {w: {k: round(v, 1) for k, v in m.items()} for w, m in executor.run_on_workers(_worker_memory).items()}
    except Exception:
        return None
