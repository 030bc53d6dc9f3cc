"""Sweeps: the sweep file's schema, its expansion into runs, a sweep on a Dask LocalCluster, resume, runs that
fail, and a real ``dask scheduler`` with two ``dask worker`` processes, one killed mid-sweep."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from hydroarc_mj import cli
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import Controller
from hydroarc_mj.experiments import sweep as sweep_module
from hydroarc_mj.experiments.sweep import (
    JOURNAL,
    TABLE,
    RunTable,
    SweepRefused,
    load_sweep,
    read_table,
    run_sweep,
    sweep_from_dict,
    table_schema,
)
from hydroarc_mj.experiments.sweep import run_task as real_run_task
from hydroarc_mj.run.result import ERROR_KEY
from hydroarc_mj.run.scenario import ScenarioError

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, RERUN_ANALYTICS="0")

SMALL = """
controllers = ["pid", "observer"]

[base]
duration = 0.6

[grid]
"plant.payload" = [0, 30]

[monte_carlo]
samples = 3
seed = 1
"plant.params.beta_e" = { uniform = [1.8e8, 3.6e8] }
"plant.params.coulomb_friction" = { scale_lognormal = 0.5 }
"sensors.noise.q" = { uniform = [0, 1e-4] }
"""


def write(folder: Path, text: str, name: str = "sweep.toml") -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(text))
    return path


# ----------------------------------------------------------------------------- the sweep file
BAD = [
    ('grids = {}\n', 'grids: unknown key; allowed here'),
    ('controllers = ["pid"]\n[grid]\n"plant.paylod" = [1.0]\n',
     'grid."plant.paylod" = 1.0: plant.paylod: unknown key; allowed here: machine, payload, timestep, integrator, '
     'params'),
    ('controllers = ["pid"]\n[grid]\n"plant.payload" = [0, -5]\n',
     'grid."plant.payload" = -5: plant.payload: must be in [0, 100000] kg; got -5'),
    ('controllers = ["pid"]\n[grid]\n"plant.payload" = []\n', 'grid."plant.payload": must have at least one value'),
    ('controllers = ["pid", "nope"]\n', "controller 'nope': controller.name: unknown controller 'nope'"),
    ('controllers = ["pid"]\n[monte_carlo]\nsamples = 50\n"plant.payload" = { normal = [10.0, 20.0] }\n',
     'monte_carlo."plant.payload" = -'),
    ('controllers = ["pid"]\n[monte_carlo]\n"plant.payload" = { uniform = [30.0, 10.0] }\n',
     'monte_carlo."plant.payload".uniform: must be [lo, hi] with lo <= hi; got [30.0, 10.0]'),
    ('controllers = ["pid"]\n[monte_carlo]\n"plant.payload" = { uniform = [0, 1], normal = [0, 1] }\n',
     'monte_carlo."plant.payload": give exactly one distribution of'),
    ('controllers = ["pid"]\n[monte_carlo]\nsamples = 0\n', "monte_carlo.samples: must be an integer >= 1; got 0"),
    ('controllers = ["pid"]\n[grid]\n"controller.name" = ["pid"]\n', 'grid."controller.name": cannot be varied'),
    ('base = "missing.toml"\ncontrollers = ["pid"]\n', "base: no such file"),
    ('[base]\nduration = 0.6\n', "controllers: required: the base scenario names no controller"),
    ('controllers = ["pid"]\n[base.plant]\npayload = -1.0\n', "base.plant.payload: must be in [0, 100000] kg; got -1"),
    ('controllers = ["observer", "pid"]\n[gains.pid]\nK2 = [1.0, 2.0, 3.0]\n',
     "gains.pid: controller.gains.K2: controller 'pid': unknown option(s) ['K2']"),
]


@pytest.mark.parametrize("body, expected", BAD, ids=[f"{i}" for i in range(len(BAD))])
def test_bad_sweep_exits_2_naming_file_and_key(tmp_path, capsys, body, expected):
    path = write(tmp_path, body)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out), "--serial", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"hydroarc sweep: {path}: "), err
    assert expected in err, err
    assert not out.exists(), "nothing is written on bad input"


def test_expansion_pairs_the_draws_and_keeps_them_stable(tmp_path):
    sweep = load_sweep(write(tmp_path, SMALL))
    assert len(sweep.runs) == 12 and len({r.run_id for r in sweep.runs}) == 12
    assert sweep.controllers == ["pid", "observer"]
    assert list(sweep.input_columns) == ["plant.payload", "plant.params.beta_e",
                                         "plant.params.coulomb_friction:scale", "sensors.noise.q", "sample", "seed"]
    by = {(r.controller, r.inputs["plant.payload"], r.inputs["sample"]): r for r in sweep.runs}
    for i in range(3):   # sample i: the same draws for every controller and grid point
        draws = {json.dumps({k: v for k, v in r.inputs.items() if k != "plant.payload"}, sort_keys=True)
                 for (c, p, s), r in by.items() if s == i}
        assert len(draws) == 1
    r = by["observer", 30, 2]
    sc = json.loads(r.scenario_json)
    assert sc["plant"]["payload"] == 30.0 and sc["seed"] == 2 and sc["controller"]["name"] == "observer"
    assert sc["plant"]["params"]["beta_e"] == r.inputs["plant.params.beta_e"]
    assert sc["plant"]["params"]["coulomb_friction"] == pytest.approx([50.0 * r.inputs[
        "plant.params.coulomb_friction:scale"]] * 3)
    assert sc["sensors"]["noise"] == {"q": r.inputs["sensors.noise.q"], "qd": 0.0, "P": 0.0}
    assert 1.8e8 <= r.inputs["plant.params.beta_e"] <= 3.6e8
    # more samples keep the first draws; another key leaves the others' draws alone
    more = load_sweep(write(tmp_path, SMALL.replace("samples = 3", "samples = 5").replace(
        '"sensors.noise.q"', '"sensors.noise.P" = { uniform = [0, 1e4] }\n"sensors.noise.q"'), "more.toml"))
    for a in sweep.runs:
        b = next(b for b in more.runs if b.controller == a.controller and b.inputs["sample"] == a.inputs["sample"]
                 and b.inputs["plant.payload"] == a.inputs["plant.payload"])
        assert all(b.inputs[k] == v for k, v in a.inputs.items())


def test_table_writes_each_run_id_once(tmp_path):
    schema = table_schema({"plant.payload": "float"})
    table = RunTable(tmp_path, schema).open()
    row = {name: None for name in schema.names} | {"run_id": "a", "status": "ok"}
    assert table.add(dict(row)) and not table.add(dict(row)) and table.add(row | {"run_id": "b"})
    table.close()
    assert [r["run_id"] for r in read_table(tmp_path)] == ["a", "b"]
    assert not (tmp_path / JOURNAL).exists()


def test_memory_report_survives_a_worker_that_just_died():
    """Right after a worker dies the client still lists it and client.run raises; the report gives up, the
    sweep goes on (this stopped a sweep once, when a progress checkpoint fell right after a kill)."""
    from distributed.comm import CommClosedError

    class Client:
        def run(self, fn):
            raise CommClosedError("in <TCP (closed) Scheduler Broadcast>")

    assert sweep_module.workers_memory(Client()) is None


# ----------------------------------------------------------------------------- a sweep on a LocalCluster
@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    """The 12-run sweep (2 controllers x 2 payloads x 3 Monte Carlo draws, 0.6 s each) on a LocalCluster of
    2 workers, and the same runs one after another in this process."""
    folder = tmp_path_factory.mktemp("sweep")
    path = write(folder, SMALL)
    report = run_sweep(path, folder / "dask", workers=2, progress=False)
    serial = run_sweep(path, folder / "serial", serial=True, progress=False)
    return path, report, serial


def test_sweep_on_a_local_cluster_writes_the_table(small_sweep):
    path, report, serial = small_sweep
    out = report.out
    assert report.computed == 12 and report.failed == 0 and report.diverged == 0
    assert report.info["threads"] == 2
    names = {p.name for p in out.iterdir()}
    assert {TABLE, "sweep.toml", "summary.md", "error_vs_inputs.png", "error_box.png"} <= names
    assert JOURNAL not in names and "arrays" not in names
    rows = read_table(out)
    assert sorted(r["run_id"] for r in rows) == sorted(r.run_id for r in report.sweep.runs)
    assert {(r["controller"], r["plant.payload"], r["sample"]) for r in rows} == {
        (c, p, s) for c in ("pid", "observer") for p in (0, 30) for s in range(3)}
    assert all(r["status"] == "ok" and r["error"] == "" and r["diverged"] == "" for r in rows)
    assert all(r["samples"] == 601 and np.isfinite(r[ERROR_KEY]) for r in rows)
    assert {r["worker"] for r in rows} <= set(report.info["workers_memory"]) and len({r["worker"] for r in rows}) == 2
    obs = [r for r in rows if r["controller"] == "observer"]
    assert all(np.isfinite(r["payload_estimate"]) for r in obs)
    assert all(np.isnan(r["payload_estimate"]) for r in rows if r["controller"] == "pid")
    assert all(0 <= r["saturation_share_boom"] <= 1 for r in rows)
    # the same runs in one process give the same numbers (a run does not depend on where it ran)
    seq = {r["run_id"]: r for r in read_table(serial.out)}
    for r in rows:
        s = seq[r["run_id"]]
        for key in r:
            if key not in ("wall_time_s", "task_time_s", "task_cpu_s", "worker"):
                assert r[key] == s[key] or (r[key] != r[key] and s[key] != s[key]), key
    md = (out / "summary.md").read_text()
    assert "12 runs = 2 controllers x 2 grid points x 3 samples" in md and "scheduling overhead per run" in md
    for png in ("error_vs_inputs.png", "error_box.png"):
        assert 5e3 < (out / png).stat().st_size < 300e3


def test_a_worker_with_two_threads_runs_the_same_numbers(small_sweep, tmp_path):
    """One LocalCluster process with two threads: its runs go side by side on the threads (GIL-free compiled
    runs, stateless callbacks) and give the serial run's numbers bit for bit."""
    path, _, serial = small_sweep
    report = run_sweep(path, tmp_path / "threads", workers=1, threads_per_worker=2, progress=False)
    assert report.computed == 12 and report.failed == 0 and report.info["threads"] == 2
    seq = {r["run_id"]: r for r in read_table(serial.out)}
    rows = read_table(report.out)
    assert len({r["worker"] for r in rows}) == 1
    for r in rows:
        for key in (ERROR_KEY + "_swing", ERROR_KEY + "_boom", ERROR_KEY + "_stick", "payload_estimate"):
            s = seq[r["run_id"]][key]
            assert r[key] == s or (r[key] != r[key] and s != s), key


def test_resolved_sweep_reruns_to_nothing_and_resume_recomputes_only_what_is_missing(small_sweep, tmp_path,
                                                                                       monkeypatch):
    path, report, serial = small_sweep
    out = serial.out
    ran = []   # the runs actually computed (not merely the rows the table accepted)
    monkeypatch.setattr(sweep_module, "run_task", lambda task: ran.append(task[0].scenario.plant.payload)
                        or real_run_task(task))
    again = run_sweep(out / "sweep.toml", out, serial=True, progress=False)
    assert again.computed == 0 and again.reused == 12 and ran == []
    # delete 4 rows: only those are run again
    table = pq.read_table(out / TABLE)
    gone = set(table["run_id"].to_pylist()[3:7])
    keep = [i for i, rid in enumerate(table["run_id"].to_pylist()) if rid not in gone]
    pq.write_table(table.take(keep), out / TABLE)
    before = {r["run_id"]: r["task_time_s"] for r in read_table(out)}
    resumed = run_sweep(path, out, serial=True, progress=False)
    assert resumed.computed == 4 and resumed.reused == 8 and len(ran) == 4
    rows = read_table(out)
    assert len(rows) == 12 and len({r["run_id"] for r in rows}) == 12
    assert {r["run_id"] for r in rows if before.get(r["run_id"]) != r["task_time_s"]} == gone
    # a sweep killed outright leaves its journal: what it lists is kept, the rest computed
    rows = read_table(out)
    (out / TABLE).unlink()
    lines = [json.dumps(r) for r in rows[:5]] + [json.dumps(rows[5])[:40]]   # the last line cut short by the kill
    (out / JOURNAL).write_text("\n".join(lines) + "\n")
    recovered = run_sweep(path, out, serial=True, progress=False)
    assert recovered.computed == 7 and recovered.reused == 5 and len(ran) == 4 + 7
    assert sorted(r["run_id"] for r in read_table(out)) == sorted(r["run_id"] for r in rows)
    # a folder holding another sweep's table is refused, untouched
    other = write(tmp_path, SMALL.replace('"sensors.noise.q" = { uniform = [0, 1e-4] }', ""), "other.toml")
    mtime = (out / TABLE).stat().st_mtime_ns
    assert cli.main(["sweep", str(other), "--out", str(out), "--serial", "--no-progress"]) == 2
    assert (out / TABLE).stat().st_mtime_ns == mtime


class _Broken(Controller):
    """mode 'nan': an invalid command after 0.1 s (diverges); mode 'raise': raises after 0.1 s."""

    theta_names = ()

    def __init__(self, nominal, dt, mode="nan"):
        super().__init__(nominal, dt)
        self.mode = mode
        self.name = "test_sweep_broken"

    def reset(self, t, meas):
        pass

    def update(self, t, meas):
        if t >= 0.1:
            if self.mode == "raise":
                raise RuntimeError("broken on purpose")
            return np.full(3, np.nan)
        return np.zeros(3)


registry.register("test_sweep_broken", _Broken)


def test_runs_that_diverge_or_raise_are_rows(tmp_path, capsys):
    path = write(tmp_path, """
        controllers = ["test_sweep_broken", "pid"]
        [base]
        duration = 0.3
        [gains.test_sweep_broken]
        mode = "raise"
        [grid]
        "plant.payload" = [0, 10]
        """)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out), "--serial", "--no-progress", "--keep-arrays"]) == 1
    rows = {(r["controller"], r["plant.payload"]): r for r in read_table(out)}
    assert len(rows) == 4
    bad = rows["test_sweep_broken", 0]
    assert bad["status"] == "error" and bad["error"].startswith("RuntimeError: broken on purpose")
    assert np.isnan(bad[ERROR_KEY]) and rows["pid", 10]["status"] == "ok"
    assert sorted(p.stem for p in (out / "arrays").glob("*.npz")) == sorted(
        r["run_id"] for r in rows.values() if r["status"] == "ok")
    assert "RuntimeError: broken on purpose" in (out / "summary.md").read_text()
    capsys.readouterr()
    path.write_text(path.read_text().replace('mode = "raise"', 'mode = "nan"'))
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "nan"), "--serial", "--no-progress"]) == 0
    diverged = [r for r in read_table(tmp_path / "nan") if r["controller"] == "test_sweep_broken"]
    assert diverged and all(r["status"] == "invalid_command" and "invalid command" in r["diverged"]
                            and r["samples"] == 100 and r["error_type"] == "InvalidCommand"
                            and r["stopped_at_s"] == 0.1 for r in diverged)


# ----------------------------------------------------------------------------- a real cluster, a worker killed
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask(*args, log: Path):
    exe = Path(sys.executable).parent / "dask"
    with open(log, "w") as f:
        return subprocess.Popen([str(exe), *args], stdout=f, stderr=subprocess.STDOUT, env=ENV, start_new_session=True)


@pytest.fixture
def real_cluster(tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes (no nanny: a killed worker stays dead) on
    127.0.0.1; every process is ended by its pid afterwards, whatever happened."""
    from distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = {"scheduler": _dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
                                log=tmp_path / "scheduler.log")}
    try:
        for name in ("w1", "w2"):
            procs[name] = _dask("worker", address, "--nworkers", "1", "--nthreads", "1", "--no-nanny",
                                "--no-dashboard", "--host", "127.0.0.1", "--name", name,
                                log=tmp_path / f"{name}.log")
        client = Client(address, timeout="60s")
        try:
            client.wait_for_workers(2, timeout=120)
            yield address, procs, client
        finally:
            client.close()
    finally:
        # workers first, then the scheduler (a worker whose scheduler is gone lingers, trying to reconnect)
        for name in ("w1", "w2", "scheduler"):
            proc = procs.get(name)
            if proc is None:
                continue
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)


@pytest.mark.slow
def test_sweep_through_a_scheduler_survives_a_killed_worker(real_cluster, tmp_path):
    address, procs, client = real_cluster
    # 16 runs of about a second each (pid, the motion 4 times: 17.5 s simulated)
    path = write(tmp_path, """
        controllers = ["pid"]
        [base.motion]
        cycles = 4
        [grid]
        "plant.payload" = [0, 5, 10, 15, 20, 25, 30, 35]
        "disturbance.torque" = [[0.0, 0.0, 0.0], [10.0, -20.0, 5.0]]
        """)
    out = tmp_path / "out"
    sweep = subprocess.Popen([sys.executable, "-m", "hydroarc_mj.cli", "sweep", str(path), "--out", str(out),
                              "--scheduler", address, "--no-progress"], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        info = client.scheduler_info()["workers"]
        w1 = next(a for a, w in info.items() if w["name"] == "w1")
        assert client.run(os.getpid, workers=[w1]) == {w1: procs["w1"].pid}
        # wait until w1 has finished a run and has just started another (so it is surely still running it
        # when the kill arrives), then kill it
        killed_during, deadline = None, time.monotonic() + 240
        while time.monotonic() < deadline and sweep.poll() is None:
            journal = out / JOURNAL
            done_by_w1 = journal.exists() and any(json.loads(line)["worker"] == w1
                                                  for line in journal.read_text().splitlines() if line.endswith("}"))
            running = client.run(lambda dask_worker: {k: time.time() - dask_worker.state.tasks[k].start_time
                                                      for k in dask_worker.active_keys if k in dask_worker.state.tasks},
                                 workers=[w1]).get(w1, {}) if done_by_w1 else {}
            fresh = [k for k, age in running.items() if age < 0.3]
            if fresh:
                os.kill(procs["w1"].pid, signal.SIGKILL)
                killed_during = fresh[0]
                break
            time.sleep(0.02)
        assert killed_during is not None, "w1 was never caught running a task"
        stdout, stderr = sweep.communicate(timeout=300)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
    assert sweep.returncode == 0, stderr[-3000:]
    assert procs["w1"].wait(timeout=10) == -signal.SIGKILL
    rows = read_table(out)
    ids = [r["run_id"] for r in rows]
    assert len(ids) == 16 and len(set(ids)) == 16, "each run exactly once"
    assert sorted(ids) == sorted(r.run_id for r in load_sweep(path).runs)
    assert all(r["status"] == "ok" for r in rows)
    # the run w1 was computing when it died was computed again, by the worker that was left
    lost = next(r for r in rows if f"hydroarc-run-{r['run_id']}" == killed_during)
    assert lost["worker"] != w1
    assert {r["worker"] for r in rows} == {w1, next(a for a, w in info.items() if w["name"] == "w2")}
    assert "16 runs: 16 computed now" in stdout


def test_robustness_study_pins_the_belief_and_writes_the_tuned_gains_into_each_run():
    """scenarios/studies/robustness.toml: 1000 runs; the controllers believe the base arm's beta_e and
    friction whatever the draw, and each run's scenario carries its controller's resolved gain set."""
    from hydroarc_controllers.gain_sets import tuned_records
    from hydroarc_mj.arm.assets import SCENARIO_DIR
    from hydroarc_mj.arm.params import default_params

    sw = load_sweep(SCENARIO_DIR / "studies" / "robustness.toml")
    assert len(sw.runs) == 1000 and sw.controllers == registry.builtin_names()
    base = default_params()
    betas = set()
    for spec in sw.runs[:50]:
        sc = json.loads(spec.scenario_json)
        assert sc["controller"]["nominal"] == {"beta_e": base.beta_e, "coulomb_friction": list(base.coulomb_friction)}
        assert sc["controller"]["gain_set"] == "tuned"
        assert sc["controller"]["gains"] == tuned_records()[spec.controller]["gains"]
        betas.add(sc["plant"]["params"]["beta_e"])
        assert 1.8e8 <= sc["plant"]["params"]["beta_e"] <= 3.6e8 and 0 <= sc["plant"]["payload"] <= 60
    assert len(betas) == 10   # 10 draws in the first 50 runs (5 controllers each)
    with pytest.raises(ScenarioError, match="believe_base: 'nope' is not an arm parameter"):
        sweep_from_dict({"base": {"controller": {"name": "pid"}}, "believe_base": ["nope"]})


def test_a_sweep_writes_its_error_table_into_the_docs_and_refuses_docs_without_markers(small_sweep, tmp_path):
    path, _, serial = small_sweep
    root = tmp_path / "checkout"
    (root / "docs").mkdir(parents=True)
    name = f"sweep-{path.stem}"
    block = f"<!-- hydroarc:{name} begin -->\nold\n<!-- hydroarc:{name} end -->\n"
    (root / "docs" / "page.md").write_text("before\n" + block)
    again = run_sweep(path, serial.out, serial=True, progress=False, docs=root)   # computes nothing: all in the table
    assert again.computed == 0 and again.info["docs_written"] == [str(root / "docs" / "page.md")]
    text = (root / "docs" / "page.md").read_text()
    table = text.split("-->\n", 1)[1].split("<!--", 1)[0]
    assert table == (serial.out / "summary.md").read_text().split("mrad]\n\n", 1)[1].split("\n\n", 1)[0] + "\n"
    assert table.count("\n") == 4 and "| observer | 6 |" in table and "| pid | 6 |" in table
    with pytest.raises(SweepRefused, match=f"has the markers of block '{name}'"):
        run_sweep(path, tmp_path / "elsewhere", serial=True, progress=False, docs=tmp_path)
    assert not (tmp_path / "elsewhere").exists()
