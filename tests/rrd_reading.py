"""Reading a Rerun recording back in the tests, with rerun's own reader (tests/ is on sys.path: pytest rootdir)."""

from __future__ import annotations

import numpy as np
from rerun.chunk import RrdReader


def rrd_chunks(path) -> dict:
    """entity path -> (static chunks, temporal chunks) of a recording."""
    out = {}
    for ch in RrdReader(path).stream().to_chunks():
        static, temporal = out.setdefault(ch.entity_path.lstrip("/"), ([], []))
        (static if ch.is_static else temporal).append(ch)
    return out


def column(chunk_list, name):
    """A component column of the temporal chunks, concatenated and ordered by time: (time [ns], values)."""
    times, values = [], []
    for ch in chunk_list:
        rb = ch.to_record_batch()
        times.append(rb.column("time").cast("int64").to_numpy())
        values.extend(rb.column(name).to_pylist())
    t = np.concatenate(times)
    order = np.argsort(t, kind="stable")
    return t[order], [values[i] for i in order]
