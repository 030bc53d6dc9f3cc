"""A machine's log: one row per controller sample, what the valves were told and what the sensors read.

Columns (docs/experiments.md, "Logs"): ``t`` [s], and per joint (the machine's joint names, from its MJCF)
``u_<joint>`` [V], ``q_<joint>`` [rad], ``qd_<joint>`` [rad/s], ``P1_<joint>``, ``P2_<joint>`` [Pa]. A run writes
all of them (:func:`write_log`, ``hydroarc run --out`` as ``<stem>.parquet``), the readings noise included,
as the controller read them; a log from a real machine or another simulator needs only ``t``, ``u_*`` and
``q_*``, and velocities and pressures count where it has them for every joint. :func:`read_log` reads Parquet
or CSV (the same columns) and checks it: a bad log is a :class:`LogError` naming the file, the column and
the row, before anything uses it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

LOG_FIELDS = ("u", "q", "qd", "P1", "P2")      # the per-joint columns, <field>_<joint>
REQUIRED_FIELDS = ("u", "q")
FIELD_UNITS = {"t": "s", "u": "V", "q": "rad", "qd": "rad/s", "P1": "Pa", "P2": "Pa"}
LOG_SUFFIXES = (".parquet", ".csv")


class LogError(ValueError):
    """A bad log: the file, and the column and row where it is bad."""


@dataclasses.dataclass(frozen=True)
class MachineLog:
    """A log as arrays: t (N,) and per field (N, n) in the order of ``joints``; qd, P1, P2 None where absent."""

    t: np.ndarray
    u: np.ndarray
    q: np.ndarray
    joints: tuple[str, ...]
    qd: np.ndarray | None = None
    P1: np.ndarray | None = None
    P2: np.ndarray | None = None
    source: str = ""

    @property
    def fields(self) -> tuple[str, ...]:
        """The per-joint fields the log has."""
        return tuple(f for f in LOG_FIELDS if getattr(self, f) is not None)


def column(field: str, joint: str) -> str:
    return f"{field}_{joint}"


def log_columns(result) -> dict[str, np.ndarray]:
    """The log's columns of a run (:class:`~hydroarc_mj.run.result.RunResult`): the applied command and what the
    sensors read."""
    readings = {"u": result.u, "q": result.q_meas, "qd": result.qd_meas, "P1": result.P1_meas, "P2": result.P2_meas}
    cols = {"t": np.asarray(result.t, float)}
    for field in LOG_FIELDS:
        for j, joint in enumerate(result.joints):
            cols[column(field, joint)] = np.asarray(readings[field][:, j], float)
    return cols


def write_log(result, path) -> Path:
    """Write a run's log (:func:`log_columns`) as Parquet (a ``.csv`` path: as CSV)."""
    import pyarrow as pa

    path = Path(path)
    table = pa.table(log_columns(result))
    if path.suffix == ".csv":
        import pyarrow.csv as pacsv

        pacsv.write_csv(table, path)
    else:
        import pyarrow.parquet as pq

        pq.write_table(table, path)
    return path


def _read_table(path: Path):
    import pyarrow as pa

    if path.suffix not in LOG_SUFFIXES:
        raise LogError(f"{path}: a log is a .parquet or .csv file")
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    try:
        if path.suffix == ".csv":
            import pyarrow.csv as pacsv

            return pacsv.read_csv(path)
        import pyarrow.parquet as pq

        return pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise LogError(f"{path}: not a readable {path.suffix[1:]} file ({exc})") from None


def _row_text(path: Path, k: int) -> str:
    return f"row {k}" + (f" (line {k + 2} of the file)" if path.suffix == ".csv" else "")


def read_log(path, joints: tuple[str, ...], min_rows: int = 2) -> MachineLog:
    """Read and check a log of a machine with these ``joints`` (a LogError naming the file, the column and the
    row: a missing or unknown column, a value that is not a finite number, time not increasing, fewer than
    ``min_rows`` rows)."""
    path = Path(path)
    table = _read_table(path)
    names = list(table.column_names)
    joints = tuple(joints)
    for name in names:
        field, _, joint = name.partition("_")
        if field in LOG_FIELDS and joint and joint not in joints:
            raise LogError(f"{path}: column {name!r}: {joint!r} is not a joint of the machine (its joints: "
                           f"{', '.join(joints)})")
    needed = ["t"] + [column(f, j) for f in REQUIRED_FIELDS for j in joints]
    for name in needed:
        if name not in names:
            raise LogError(f"{path}: column {name!r} is missing (a log needs t, and u_<joint> [V] and q_<joint> "
                           f"[rad] for every joint: {', '.join(joints)})")
    present = [f for f in LOG_FIELDS if any(column(f, j) in names for j in joints)]
    for field in present:
        for j in joints:
            if column(field, j) not in names:
                raise LogError(f"{path}: column {column(field, j)!r} is missing: a log has {field}_<joint> for every "
                               f"joint or for none")
    if table.num_rows < min_rows:
        raise LogError(f"{path}: {table.num_rows} rows; a log needs at least {min_rows}")
    arrays = {}
    for name in ["t"] + [column(f, j) for f in present for j in joints]:
        try:
            values = np.asarray(table.column(name).to_numpy(zero_copy_only=False), dtype=float)
        except (TypeError, ValueError):
            raise LogError(f"{path}: column {name!r} is not numeric ({table.schema.field(name).type})") from None
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise LogError(f"{path}: column {name!r}, {_row_text(path, int(bad[0]))}: {values[bad[0]]} is not a "
                           f"finite number")
        arrays[name] = values
    t = arrays["t"]
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise LogError(f"{path}: column 't', {_row_text(path, k)}: time {t[k]} s does not increase (the row "
                       f"before: {t[k - 1]} s)")
    stacked = {f: np.column_stack([arrays[column(f, j)] for j in joints]) for f in present}
    return MachineLog(t=t, joints=joints, source=str(path), **stacked)
