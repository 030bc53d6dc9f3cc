"""Figures of the study, after the paper's Figs. 2-14 (matplotlib, Agg: no display needed).

Each function takes finished runs (objects with the arrays of :class:`~hydroarc_mj.run.result.RunResult`:
``t``, ``q``, ``q_des``, ``u``, ``theta_hat``, ``theta_names``) and writes one small PNG.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hydroarc_mj.arm.params import JOINT_NAMES  # noqa: E402
from hydroarc_mj.control import registry  # noqa: E402
from hydroarc_mj.reports.findings import PAPER_ARCS  # noqa: E402
from hydroarc_mj.run.cases import CASES  # noqa: E402
from hydroarc_mj.run.motion import ReferenceMotion  # noqa: E402

CASE_TITLES = {"no_load": "without load", "load": "with load", "noise": "with noise"}
# the paper's figure numbers: tracking errors (swing, boom, stick) and swing valve input per case
PAPER_FIGS = {"no_load": ("3-5", "6"), "load": ("7-9", "10"), "noise": ("11-13", "14")}
DPI = 100
MRAD = 1e3


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _label(name: str) -> str:
    try:
        return registry.label(name)
    except ValueError:   # a run of a controller registered elsewhere: its name is its label
        return name


def _style(name: str) -> dict:
    """One colour per controller, by its place among the registered ones (the same in every figure)."""
    names = registry.names()
    k = names.index(name) if name in names else len(names)
    return dict(color=f"C{k % 10}", lw=1.0)


def desired_trajectories(path, reference: ReferenceMotion | None = None, dt: float = 1e-3) -> Path:
    """Fig. 2: q_d and its rate for the three joints."""
    reference = ReferenceMotion() if reference is None else reference
    t = np.arange(0.0, reference.duration + dt / 2, dt)
    ref = reference.evaluate(t)   # (4, T, 3)
    fig, (ax_q, ax_v) = plt.subplots(2, 1, figsize=(7, 5), sharex=True, constrained_layout=True)
    for j, joint in enumerate(JOINT_NAMES):
        ax_q.plot(t, ref[0, :, j], label=joint)
        ax_v.plot(t, ref[1, :, j], label=joint)
    ax_q.set_ylabel("q_d [rad]")
    ax_v.set_ylabel("dq_d/dt [rad/s]")
    ax_v.set_xlabel("time [s]")
    ax_q.set_title("Desired trajectories (paper Fig. 2)")
    for ax in (ax_q, ax_v):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def tracking_errors(case: str, runs: dict, path, controllers=PAPER_ARCS) -> Path | None:
    """Figs. 3-5 / 7-9 / 11-13: e = q - q_d per joint, the ARC controllers on one plot per joint."""
    names = [c for c in controllers if c in runs]
    if not names:
        return None
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True, constrained_layout=True)
    for j, (ax, joint) in enumerate(zip(axes, JOINT_NAMES)):
        for c in names:
            r = runs[c]
            ax.plot(r.t, (r.q[:, j] - r.q_des[:, j]) * MRAD, label=_label(c), **_style(c))
        ax.set_ylabel(f"{joint} e [mrad]")
        ax.grid(True, alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=len(names), fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"Tracking error {CASE_TITLES.get(case, case)} (paper Figs. {PAPER_FIGS.get(case, ('?',))[0]})",
                 fontsize=10)
    return _save(fig, path)


def valve_input(case: str, runs: dict, path, joint: str = "swing", controllers=PAPER_ARCS) -> Path | None:
    """Figs. 6 / 10 / 14: the valve command of one joint, one panel per controller (same axes)."""
    names = [c for c in controllers if c in runs]
    if not names:
        return None
    j = JOINT_NAMES.index(joint)
    fig, axes = plt.subplots(len(names), 1, figsize=(7, 1.9 * len(names) + 0.8), sharex=True, sharey=True,
                             constrained_layout=True, squeeze=False)
    for ax, c in zip(axes[:, 0], names):
        ax.plot(runs[c].t, runs[c].u[:, j], **_style(c))
        ax.set_ylabel("u [V]")
        ax.set_title(_label(c), fontsize=9, loc="left")
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"Control input for {joint} joint {CASE_TITLES.get(case, case)} "
                 f"(paper Fig. {PAPER_FIGS.get(case, ('', '?'))[1]})", fontsize=10)
    return _save(fig, path)


def payload_estimate(case: str, runs: dict, path, param: str = "m_L", true_value: float | None = None) -> Path | None:
    """The load estimate against its true value (described, not shown, in the paper)."""
    names = [c for c, r in runs.items() if param in tuple(r.theta_names)]
    if not names:
        return None
    true_value = CASES[case].plant.payload if true_value is None else true_value
    fig, ax = plt.subplots(figsize=(7, 3.5), constrained_layout=True)
    for c in names:
        r = runs[c]
        ax.plot(r.t, r.theta_hat[:, list(r.theta_names).index(param)], label=_label(c), **_style(c))
        # a controller that also runs a separate estimator reports it as ls_<param>: dotted, same colour
        if "ls_" + param in r.theta_names:
            ax.plot(r.t, r.theta_hat[:, list(r.theta_names).index("ls_" + param)], ls=":",
                    label=f"{_label(c)}: least-squares estimator", **_style(c))
    ax.axhline(true_value, color="k", ls="--", lw=1.0, label=f"true {true_value:g} kg")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{param} estimate [kg]")
    ax.set_title(f"Payload estimate {CASE_TITLES.get(case, case)}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def figure_names(case: str) -> dict:
    """File names of the per-case figures (so that a study can find and clear them)."""
    err, valve = PAPER_FIGS.get(case, ("x", "x"))
    return {"tracking": f"fig{err.replace('-', '_')}_tracking_error_{case}.png",
            "valve": f"fig{valve}_valve_swing_{case}.png",
            "payload": f"fig_payload_estimate_{case}.png"}


DESIRED_NAME = "fig2_desired_trajectories.png"


def write_figures(runs: dict, out_dir, reference: ReferenceMotion | None = None, suffix: str = "") -> list[Path]:
    """All figures for ``runs`` (case -> controller -> result) into out_dir, ``suffix`` before each per-case
    figure's ``.png`` (the desired trajectories only without one); returns the files written."""
    out_dir = Path(out_dir)
    written = [] if suffix else [desired_trajectories(out_dir / DESIRED_NAME, reference)]
    for case, by_ctrl in runs.items():
        names = {k: v.removesuffix(".png") + suffix + ".png" for k, v in figure_names(case).items()}
        written.append(tracking_errors(case, by_ctrl, out_dir / names["tracking"]))
        written.append(valve_input(case, by_ctrl, out_dir / names["valve"]))
        if CASES.get(case) is not None and CASES[case].plant.payload > 0:
            written.append(payload_estimate(case, by_ctrl, out_dir / names["payload"]))
    return [p for p in written if p is not None]
