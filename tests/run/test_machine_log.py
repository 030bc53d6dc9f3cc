"""The machine log: a run's command and sensor readings as Parquet or CSV, read back exactly, and every bad
log named by its column and row."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from hydroarc_mj.run.build import run_case
from hydroarc_mj.run.cases import get_case
from hydroarc_mj.run.machine_log import LOG_FIELDS, LogError, log_columns, read_log, write_log

ARM = ("swing", "boom", "stick")


@pytest.fixture(scope="module")
def noisy():
    return run_case("noise", "pid", duration=0.2)


def test_the_log_is_the_command_and_what_the_sensors_read(noisy):
    cols = log_columns(noisy)
    assert list(cols) == ["t"] + [f"{f}_{j}" for f in LOG_FIELDS for j in ARM]
    assert np.array_equal(cols["q_boom"], noisy.q_meas[:, 1]) and np.array_equal(cols["u_stick"], noisy.u[:, 2])
    # the readings are the truth plus the scenario's noise (std from scenarios/paper/noise.toml)
    noise = get_case("noise").sensors.noise
    for field, truth, std in (("qd", noisy.qd, noise.qd), ("P1", noisy.P1, noise.P), ("P2", noisy.P2, noise.P)):
        err = np.column_stack([cols[f"{field}_{j}"] for j in ARM]) - truth
        assert 0.7 * std < err.std() < 1.3 * std, field
    clean = run_case("no_load", "pid", duration=0.2)
    assert np.array_equal(clean.qd_meas, clean.qd) and np.array_equal(clean.P2_meas, clean.P2)


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_a_written_log_reads_back_exactly(noisy, tmp_path, suffix):
    log = read_log(write_log(noisy, tmp_path / f"run{suffix}"), ARM)
    assert log.fields == LOG_FIELDS and log.joints == ARM
    assert np.array_equal(log.t, noisy.t) and np.array_equal(log.q, noisy.q_meas)
    assert np.array_equal(log.P1, noisy.P1_meas) and np.array_equal(log.u, noisy.u)


def test_a_real_machines_log_needs_only_t_u_and_q(noisy, tmp_path):
    cols = {k: v for k, v in log_columns(noisy).items() if k == "t" or k[0] in "uq" and not k.startswith("qd")}
    pacsv.write_csv(pa.table(cols), tmp_path / "real.csv")
    log = read_log(tmp_path / "real.csv", ARM)
    assert log.fields == ("u", "q") and log.qd is None and log.P1 is None


def bad_log(noisy, tmp_path, change, suffix=".csv"):
    cols = {k: v.copy() for k, v in log_columns(noisy).items()}
    change(cols)
    path = tmp_path / f"bad{suffix}"
    table = pa.table(cols)
    (pacsv.write_csv if suffix == ".csv" else pq.write_table)(table, path)
    return path


def set_value(name, k, value):
    def change(cols):
        cols[name][k] = value
    return change


@pytest.mark.parametrize(("change", "match"), [
    (lambda c: c.pop("q_boom"), "column 'q_boom' is missing"),
    (lambda c: c.pop("t"), "column 't' is missing"),
    (lambda c: c.pop("P1_stick"), "column 'P1_stick' is missing: a log has P1_<joint> for every joint or for none"),
    (lambda c: c.update(q_elbow=c["q_boom"]), "column 'q_elbow': 'elbow' is not a joint of the machine"),
    (set_value("t", 50, 0.01), r"column 't', row 50 \(line 52 of the file\): time 0.01 s does not increase"),
    (set_value("P2_swing", 7, np.nan), r"column 'P2_swing', row 7 \(line 9 of the file\): nan is not a finite"),
    (set_value("u_boom", 3, np.inf), r"column 'u_boom', row 3 .*inf is not a finite number"),
])
def test_a_bad_log_is_named_by_column_and_row(noisy, tmp_path, change, match):
    with pytest.raises(LogError, match=match):
        read_log(bad_log(noisy, tmp_path, change), ARM)


def test_other_bad_logs(noisy, tmp_path):
    with pytest.raises(LogError, match="no such file"):
        read_log(tmp_path / "none.parquet", ARM)
    with pytest.raises(LogError, match="a .parquet or .csv file"):
        read_log(tmp_path / "log.txt", ARM)
    short = bad_log(noisy, tmp_path, lambda c: None, ".parquet")
    with pytest.raises(LogError, match="201 rows; a log needs at least 500"):
        read_log(short, ARM, min_rows=500)
    header = ",".join(["t"] + [f"{f}_{j}" for f in ("u", "q") for j in ARM])
    (tmp_path / "text.csv").write_text(f"{header}\n0.0,abc,0,0,0,0,0\n0.001,0,0,0,0,0,0\n")
    with pytest.raises(LogError, match="column 'u_swing' is not numeric"):
        read_log(tmp_path / "text.csv", ARM)
    with pytest.raises(LogError, match=r"row 2: time"):     # a Parquet log's rows are counted from 0, no lines
        read_log(bad_log(noisy, tmp_path, set_value("t", 2, 0.0), ".parquet"), ARM)


def test_the_excavators_log_has_its_joints(tmp_path):
    r = run_case(get_case("noise", "excavator"), "pid", duration=0.05)
    log = read_log(write_log(r, tmp_path / "x.parquet"), ("swing", "boom", "arm", "bucket"))
    assert log.q.shape == (51, 4) and np.array_equal(log.qd, r.qd_meas)
    with pytest.raises(LogError, match="'arm' is not a joint of the machine"):
        read_log(tmp_path / "x.parquet", ARM)


def test_hydroarc_run_writes_the_log(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "hydroarc_mj.cli", "run", "noise", "--controller", "pid",
                           "--duration", "0.1", "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    log = read_log(tmp_path / "noise-pid.parquet", ARM)
    metrics = json.loads((tmp_path / "noise-pid.json").read_text())
    assert log.t.size == metrics["samples"] == 101
