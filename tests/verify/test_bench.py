"""``hydroarc bench --laws`` and ``--peers``: the laws' cost per sample, timed interleaved, and the plants at their
own settings, scored against a converged solution."""

from __future__ import annotations

import numpy as np
import pytest

from hydroarc_mj.run.build import run_case
from hydroarc_mj.verify import bench, peer_settings


def test_the_laws_are_timed_round_by_round_on_their_own_runs():
    runs = {c: run_case("no_load", c, duration=0.05) for c in ("pid", "independent")}
    t = bench.law_times(runs, 3)
    assert set(t) == set(runs)
    for v in t.values():
        assert 0.0 < v["best"] <= v["median"]


def test_the_laws_block_is_refused_where_no_page_has_its_markers(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "README.md").write_text("<!-- hydroarc:scheme-bench begin -->\n<!-- hydroarc:scheme-bench end -->\n")
    with pytest.raises(ValueError, match="block 'law-bench'"):
        bench.main(["--laws", "--docs", str(tmp_path)])
    block = "<!-- hydroarc:law-bench begin -->\nold\n<!-- hydroarc:law-bench end -->\n"
    (tmp_path / "README.md").write_text(block)
    bench.write_section(tmp_path, bench.LAW_BLOCK, ["control laws alone", "  pid 2.00 (2.10)"])
    text = (tmp_path / "README.md").read_text()
    assert "old" not in text and "  pid 2.00 (2.10)\n```" in text and "cores" in text


def test_a_peer_run_is_scored_against_the_amplitude_of_the_motion():
    q_ref = np.array([[0.0, 1.0, 2.0], [0.1, 1.0, 2.4], [0.2, 1.0, 2.2]])   # amplitudes 0.2, 0, 0.4
    q = q_ref + np.array([[0.0, 0.0, 0.0], [0.0, 0.002, 0.0], [0.001, 0.0, 0.0]])
    assert peer_settings.q_error(q, q_ref) == pytest.approx(0.002 / 0.4)
    assert peer_settings.q_error(q[:2], q_ref) == np.inf           # stopped early
    q[2, 0] = np.nan
    assert peer_settings.q_error(q, q_ref) == np.inf
    rows = [dict(error=1e-4, rtf=10.0), dict(error=1e-3, rtf=50.0), dict(error=4e-4, rtf=20.0)]
    assert peer_settings.best(rows)["rtf"] == 20.0                  # the fastest within 0.05 %
    assert peer_settings.best(rows[1:2]) is None


def test_the_plants_are_replayed_against_the_ode_and_its_own_setting_scores_zero():
    """Over the first 0.8 s (measured: hydroarc's RK4 at 1 ms 6.2e-9 of the motion off the ODE, Euler at
    0.125 ms 6.2e-4, a first-order step 1e5 times further off): RK4 within 100x its measured error, Euler more
    than 100x RK4's; the ODE run at the reference setting is the reference itself."""
    result = peer_settings.measure(duration=0.8, mujoco_settings=(("rk4", 1e-3), ("euler", 1.25e-4)),
                                   scipy_settings=(("DOP853", peer_settings.REFERENCE_RTOL),), exudyn_settings=())
    rk4, euler, ode = result["rows"]
    assert (rk4["plant"], rk4["setting"], ode["setting"]) == ("hydroarc", "rk4 1 ms", "DOP853 rtol 1e-10")
    assert 0.0 < rk4["error"] < 6.2e-7 and euler["error"] > 100 * rk4["error"] and ode["error"] == 0.0
    lines = peer_settings.report(result)
    assert lines[-3].split()[:4] == ["hydroarc", "rk4", "1", "ms"]     # the best of hydroarc's runs
    assert lines[-1].startswith("  hydroarc's default, euler 0.125 ms")
