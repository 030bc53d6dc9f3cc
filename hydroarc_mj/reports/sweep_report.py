"""A sweep's summary (``summary.md``) and figures, from its table ``runs.parquet``.

Figures (matplotlib, Agg): ``error_vs_inputs.png``, the tracking error (max|e| after settling, the
largest joint's) against each varied input, one colour per controller; and ``error_box.png``, the
distribution of that error per joint and controller. Runs that diverged or raised are counted in the
summary and left out of the figures. The joints are the table's own (:func:`sweep_joints`: its columns
``<ERROR_KEY>_<joint>``), so a sweep of any machine gets its panels and columns.
"""

from __future__ import annotations

import datetime
import math
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402

from hydroarc_mj.run.result import ERROR_KEY, SETTLE_TIME  # noqa: E402

STOPPED = ("diverged", "invalid_command")   # statuses of a run that stopped early without raising

NOT_PLOTTED = ("sample", "seed")   # bookkeeping inputs, not physical ones
COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray")
FIG_DPI = 90
TREND_BINS = 8   # Monte Carlo inputs: the median line through this many bins of equal counts


def _log_axis(ax) -> None:
    """A log y axis labelled with plain numbers (0.2, 0.5, 1, 2), minor ticks labelled on short ranges."""
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    lo, hi = ax.get_ylim()
    short = hi / lo < 100   # up to two decades

    def minor(v, _):
        mantissa = round(v / 10 ** math.floor(math.log10(v) + 1e-9))
        return f"{v:g}" if short and mantissa in (2, 5) else ""

    ax.yaxis.set_minor_formatter(FuncFormatter(minor))


def sweep_joints(rows) -> list[str]:
    """The joints of a sweep's rows: those of the per-joint error columns ``<ERROR_KEY>_<joint>`` that hold a
    value in some row, in the table's column order."""
    prefix = f"{ERROR_KEY}_"
    joints: dict = {}
    for r in rows:
        for key, value in r.items():
            if key.startswith(prefix) and value is not None:
                joints.setdefault(key[len(prefix):])
    return list(joints)


def _ok(rows):
    return [r for r in rows if r["status"] == "ok" and r[ERROR_KEY] is not None and math.isfinite(r[ERROR_KEY])]


def _plotted_inputs(sweep) -> list[str]:
    return [c for c, kind in sweep.input_columns.items() if kind in ("float", "int", "bool") and c not in NOT_PLOTTED]


def error_vs_inputs(rows, sweep, path: Path) -> Path | None:
    inputs = _plotted_inputs(sweep)
    ok = _ok(rows)
    if not inputs or not ok:
        return None
    ncols = min(3, len(inputs))
    nrows = math.ceil(len(inputs) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.3 * ncols, 3.3 * nrows), squeeze=False, constrained_layout=True)
    ctrls = list(sweep.controllers)
    for ax, col in zip(axes.flat, inputs):
        values = sorted({r[col] for r in ok})
        discrete = col in sweep.definition.grid   # grid values; Monte Carlo draws are continuous
        # grid values over more than a decade, all > 0: a log axis, the controllers offset by a factor
        logx = discrete and len(values) > 2 and float(values[0]) > 0 and float(values[-1]) / float(values[0]) > 10
        span = (values[-1] - values[0]) if len(values) > 1 else 1.0
        for k, ctrl in enumerate(ctrls):
            mine = [r for r in ok if r["controller"] == ctrl]
            if not mine:
                continue
            x = np.array([float(r[col]) for r in mine])
            y = 1e3 * np.array([r[ERROR_KEY] for r in mine])
            colour = COLOURS[k % len(COLOURS)]
            # grid inputs: controllers side by side around each value, and a line through their medians
            # (on a log axis by a factor, else by a share of the span)
            offset = k - (len(ctrls) - 1) / 2
            scale, dx = (1.03 ** offset, 0.0) if logx else (1.0, offset * 0.02 * span if discrete else 0.0)
            ax.scatter(x * scale + dx, y, s=10 if len(mine) > 50 else 18, alpha=0.45 if len(mine) > 50 else 0.8,
                       color=colour, edgecolors="none", label=ctrl)
            if discrete and len(values) > 1:
                med = [np.median(y[x == v]) if np.any(x == v) else np.nan for v in values]
                ax.plot(np.array(values, float) * scale + dx, med, color=colour, lw=1.2)
            elif not discrete and len(mine) >= 4 * TREND_BINS:
                # the trend of many draws: medians of x and y in bins of equal counts
                order = np.argsort(x)
                bins = np.array_split(order, TREND_BINS)
                ax.plot([np.median(x[b]) for b in bins], [np.median(y[b]) for b in bins], color=colour, lw=1.2)
        _log_axis(ax)
        if logx:
            ax.set_xscale("log")
        ax.set_xlabel(col)
        ax.set_ylabel(f"max|e| after {SETTLE_TIME:g} s [mrad]")
        ax.grid(True, which="major", alpha=0.3)
    for ax in list(axes.flat)[len(inputs):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8, loc="best")
    n_bad = len(rows) - len(ok)
    title = (f"tracking error (largest joint) against each varied input: {len(ok)} runs"
             + (f" ({n_bad} diverged or failed, not shown)" if n_bad else ""))
    # about 11 characters of a 10 pt title per inch of figure: wrapped, it is never cut at the edges
    fig.suptitle(textwrap.fill(title, width=int(11 * fig.get_figwidth())), fontsize=10)
    fig.savefig(path, dpi=FIG_DPI)
    plt.close(fig)
    return path


def error_box(rows, sweep, path: Path) -> Path | None:
    ok = _ok(rows)
    ctrls = [c for c in sweep.controllers if any(r["controller"] == c for r in ok)]
    joints = sweep_joints(ok)
    if not ctrls or not joints:
        return None
    # three joints: 1.6 times the width of one panel's share; more or fewer joints in proportion
    width = min(4.0 + 1.1 * len(ctrls), 7.0) * 1.6 * (len(joints) / 3)
    fig, axes = plt.subplots(1, len(joints), figsize=(width, 3.4), sharey=True, constrained_layout=True,
                             squeeze=False)
    axes = axes[0]
    for ax, joint in zip(axes, joints):
        key = f"{ERROR_KEY}_{joint}"
        data = [1e3 * np.array([r[key] for r in ok if r["controller"] == c and r.get(key) is not None], dtype=float)
                for c in ctrls]
        box = ax.boxplot(data, patch_artist=True, widths=0.6, flierprops=dict(markersize=3, alpha=0.5),
                         medianprops=dict(color="black", lw=1.3))
        for patch, k in zip(box["boxes"], range(len(ctrls))):
            patch.set_facecolor(COLOURS[sweep.controllers.index(ctrls[k]) % len(COLOURS)])
            patch.set_alpha(0.6)
        ax.set_xticks(range(1, len(ctrls) + 1), [f"{c}\n(n={len(d)})" for c, d in zip(ctrls, data)], fontsize=8,
                      rotation=30, ha="right")
        _log_axis(ax)
        ax.set_title(joint, fontsize=10)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].set_ylabel(f"max|e| after {SETTLE_TIME:g} s [mrad]")
    fig.suptitle("tracking error per joint and controller", fontsize=10)
    fig.savefig(path, dpi=FIG_DPI)
    plt.close(fig)
    return path


WITHIN_MRAD = 1.0   # the summary's share of runs with max|e| after the settling time below this on every joint


def within_share(ok_rows, n_runs: int) -> float:
    """Share of a controller's ``n_runs`` runs (diverged and failed ones count as outside) whose max|e| after
    the settling time is within WITHIN_MRAD on every joint."""
    inside = sum(1e3 * r[ERROR_KEY] <= WITHIN_MRAD for r in ok_rows)
    return inside / n_runs if n_runs else math.nan


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _pct(values, q):
    return float(np.percentile(values, q)) if len(values) else math.nan


def error_table(rows, controllers) -> str:
    """Per controller: runs ok, median and 90th percentile per joint, the worst run, the share within
    WITHIN_MRAD, diverged and failed runs (Markdown; what ``hydroarc sweep --docs`` writes)."""
    ok = _ok(rows)
    joints = sweep_joints(rows)
    lines = [f"| controller | runs ok | median ({', '.join(joints)}) | 90th percentile | worst run (largest joint) "
             f"| within {WITHIN_MRAD:g} mrad | diverged | failed |", "|---|---|---|---|---|---|---|---|"]
    for ctrl in controllers:
        mine = [r for r in ok if r["controller"] == ctrl]
        per = {j: [1e3 * r[f"{ERROR_KEY}_{j}"] for r in mine if r.get(f"{ERROR_KEY}_{j}") is not None] for j in joints}
        bad = [r for r in rows if r["controller"] == ctrl]
        lines.append(f"| {ctrl} | {len(mine)} | " + ", ".join(f"{_pct(per[j], 50):.3g}" for j in joints) + " | "
                     + ", ".join(f"{_pct(per[j], 90):.3g}" for j in joints) + " | "
                     + (f"{1e3 * max(r[ERROR_KEY] for r in mine):.3g}" if mine else "-") + " | "
                     + (f"{100 * within_share(mine, len(bad)):.1f} %" if bad else "-") + " | "
                     + f"{sum(r['status'] in STOPPED for r in bad)} | {sum(r['status'] == 'error' for r in bad)} |")
    return "\n".join(lines) + "\n"


def summary_markdown(rows, report, figures, foreign: int) -> str:
    sweep, info = report.sweep, report.info
    ok = _ok(rows)
    inputs = list(sweep.input_columns)
    mc = sweep.definition.monte_carlo
    n_grid = math.prod(len(v) for v in sweep.definition.grid.values()) if sweep.definition.grid else 1
    md = [f"# Sweep of {sweep.base.name}" + (f" ({sweep.source})" if sweep.source else ""), "",
          f"{datetime.datetime.now().isoformat(timespec='seconds')}: {len(sweep.runs)} runs = "
          f"{len(sweep.controllers)} controllers x {n_grid} grid points x {mc.samples if mc else 1} samples"
          + (f" ({sweep.duplicates} duplicates merged)" if sweep.duplicates else "") + "; "
          f"{report.computed} computed now, {report.reused} from the table already. "
          f"{len(ok)} ok, {report.diverged} diverged, {report.failed} failed.", "",
          "Varied inputs (table columns): " + (", ".join(f"`{c}`" for c in inputs) if inputs else "none") + ".", ""]
    if foreign:
        md += [f"The table also holds {foreign} runs that are not part of this sweep (an earlier sweep into this "
               "folder); they are kept, and left out here.", ""]
    md += [f"## Tracking error: max\\|e\\| after {SETTLE_TIME:g} s [mrad]", "", error_table(rows, sweep.controllers)]
    plotted = [c for c in inputs if c not in NOT_PLOTTED]
    worst = sorted(ok, key=lambda r: -r[ERROR_KEY])[:5]
    if worst:
        md += ["", "## Worst runs", "", "| run id | controller | " + " | ".join(f"`{c}`" for c in plotted)
               + " | max\\|e\\| [mrad] |", "|---" * (len(plotted) + 3) + "|"]
        md += [f"| `{r['run_id']}` | {r['controller']} | " + " | ".join(_fmt(r[c]) for c in plotted)
               + f" | {1e3 * r[ERROR_KEY]:.3g} |" for r in worst]
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        md += ["", "## Diverged and failed runs", "", "| run id | controller | " + " | ".join(f"`{c}`" for c in plotted)
               + " | what |", "|---" * (len(plotted) + 3) + "|"]
        for r in bad[:30]:
            what = (r["diverged"] or (r["error"].splitlines()[0] if r["error"] else "")).replace("|", "/")
            md.append(f"| `{r['run_id']}` | {r['controller']} | " + " | ".join(_fmt(r[c]) for c in plotted)
                      + f" | {what[:200]} |")
        if len(bad) > 30:
            md.append(f"| ... | {len(bad) - 30} more in the table | |")
    md += ["", "## This session: time and memory", ""]
    if report.computed:
        threads = info.get("threads", 1)
        run_s, task_s = info.get("run_s", math.nan), info.get("task_s", math.nan)
        overhead = (run_s * threads - task_s) / report.computed
        md += [f"- where: {info['scheduler']}, {threads} worker thread{'s' if threads != 1 else ''}"
               + (f"; cluster start {info['cluster_start_s']:.1f} s" if "cluster_start_s" in info else ""),
               f"- {report.computed} runs in {run_s:.1f} s ({report.computed / run_s:.2f} runs/s); the runs themselves "
               f"(on their workers, incl. building plant and controller) {task_s:.1f} s, "
               f"{task_s / report.computed:.3f} s per run, of which CPU {info.get('cpu_s', math.nan):.1f} s "
               f"({100 * info.get('cpu_s', math.nan) / task_s:.0f} %: below 100 % the workers shared their cores)",
               f"- scheduling overhead per run: {overhead:.3f} s (wall of the runs x threads - their own time, "
               f"per run: idle threads at the end included)",
               f"- whole sweep {info['wall_s']:.1f} s (validation, cluster start, table, report)",
               f"- peak memory of this process: {info['peak_rss_mb']:.0f} MiB; RSS after 10 %, ..., 100 % of the runs: "
               + ", ".join(f"{m[1]:.0f}" for m in info["rss_mb"]) + " MiB"]
        series = [m[2] for m in info["rss_mb"] if m[2]]
        if series:
            md.append("- RSS of each worker after 10 %, ..., 100 % of the runs: " + "; ".join(
                f"{w}: " + ", ".join(f"{m[w]:.0f}" for m in series if w in m) for w in sorted(series[0])) + " MiB")
        workers = info.get("workers_memory") or {}
        if workers:
            md.append("- workers at the end: " + "; ".join(
                f"{w}: RSS {m['rss_mb']:.0f} MiB, peak {m['peak_rss_mb']:.0f} MiB, CPU {m['cpu_s']:.1f} s"
                for w, m in sorted(workers.items())))
        what = "the runs" if not workers else "the client" + (
            " and the scheduler" if "LocalCluster" in info["scheduler"] else "")
        md.append(f"- CPU of this process ({what}): {info['process_cpu_s']:.1f} s")
    else:
        md.append("- nothing to compute: every run was in the table already")
    if figures:
        md += ["", "## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures]
    md += ["", "Files: `runs.parquet` (one row per run: the inputs, the metrics, the resolved scenario as JSON), "
           "`sweep.toml` (the resolved sweep)" + (", `arrays/<run id>.npz`" if (report.out / "arrays").exists()
                                                   else "") + ".", ""]
    return "\n".join(md)


def write_report(report, everything: list[dict]) -> None:
    """The sweep's summary.md and figures from ``everything``, every row of its folder's table (rows of
    other sweeps into the same folder are counted, not shown); the counts and figures go into ``report``."""
    wanted = {r.run_id for r in report.sweep.runs}
    rows = [r for r in everything if r["run_id"] in wanted]
    report.failed = sum(r["status"] == "error" for r in rows)
    report.diverged = sum(r["status"] in STOPPED for r in rows)
    figures = [p for p in (error_vs_inputs(rows, report.sweep, report.out / "error_vs_inputs.png"),
                           error_box(rows, report.sweep, report.out / "error_box.png")) if p is not None]
    report.figures = figures
    (report.out / "summary.md").write_text(summary_markdown(rows, report, figures, len(everything) - len(rows)))
