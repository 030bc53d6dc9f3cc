"""Figures of the study, after the paper's Figs. 2-14 (matplotlib, Agg: no display needed).

Each function takes finished runs (objects with the arrays of :class:`~hydroarc_mj.run.result.RunResult`:
``t``, ``q``, ``q_des``, ``u``, ``theta_hat``, ``theta_names``, and its ``joints``, ``machine`` and
``payload``) and writes one small PNG. The joints (one panel or one line each) are the runs' own, so a
machine of any number of joints gets its figures; the titles name the paper's figures only for runs on
the paper arm.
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
from hydroarc_mj.run.cases import PAPER_MACHINE, get_case  # noqa: E402
from hydroarc_mj.run.motion import ReferenceMotion  # noqa: E402

CASE_TITLES = {"no_load": "without load", "load": "with load", "noise": "with noise"}
# the paper's figure numbers: tracking errors (swing, boom, stick) and swing valve input per case
PAPER_FIGS = {"no_load": ("3-5", "6"), "load": ("7-9", "10"), "noise": ("11-13", "14")}
DPI = 100
MRAD = 1e3
VALVE_JOINT = "swing"   # the joint of the valve-input figure (the paper's Figs. 6, 10, 14), where a machine has it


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


def run_joints(runs) -> tuple[str, ...]:
    """The joint names of ``runs`` (a dict of runs, or runs): the columns of their arrays. A ValueError when
    they ran on machines with different joints (one figure holds one machine's)."""
    runs = list(runs.values()) if isinstance(runs, dict) else list(runs)
    found = list(dict.fromkeys(tuple(r.joints) for r in runs))
    if len(found) > 1:
        raise ValueError(f"the runs of one figure must have the same joints; got {found}")
    if not found:
        raise ValueError("no runs")
    return found[0]


def _on_paper_arm(runs) -> bool:
    runs = runs.values() if isinstance(runs, dict) else runs
    return all(getattr(r, "machine", PAPER_MACHINE) == PAPER_MACHINE for r in runs)


def valve_joint(joints) -> str:
    """The joint of the valve-input figure: ``VALVE_JOINT`` where the machine has it, else its first joint."""
    joints = tuple(joints)
    return VALVE_JOINT if VALVE_JOINT in joints else joints[0]


def _desired_figure(path, t, q_d, qd_d, joints, title: str) -> Path:
    fig, (ax_q, ax_v) = plt.subplots(2, 1, figsize=(7, 5), sharex=True, constrained_layout=True)
    for j, joint in enumerate(joints):
        ax_q.plot(t, q_d[:, j], label=joint)
        ax_v.plot(t, qd_d[:, j], label=joint)
    ax_q.set_ylabel("q_d [rad]")
    ax_v.set_ylabel("dq_d/dt [rad/s]")
    ax_v.set_xlabel("time [s]")
    ax_q.set_title(title)
    for ax in (ax_q, ax_v):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def desired_trajectories(path, reference: ReferenceMotion | None = None, dt: float = 1e-3,
                         joints=JOINT_NAMES) -> Path:
    """Fig. 2: q_d and its rate for each joint; ``joints`` name the reference's columns (default the paper
    arm's, and the paper's reference motion)."""
    joints = tuple(joints)
    reference = ReferenceMotion() if reference is None else reference
    t = np.arange(0.0, reference.duration + dt / 2, dt)
    ref = reference.evaluate(t)   # (4, T, n)
    if ref.shape[2] != len(joints):
        raise ValueError(f"the reference moves {ref.shape[2]} joints; got {len(joints)} names {joints}")
    title = "Desired trajectories (paper Fig. 2)" if joints == tuple(JOINT_NAMES) else "Desired trajectories"
    return _desired_figure(path, t, ref[0], ref[1], joints, title)


def _machine_reference(runs: dict) -> ReferenceMotion | None:
    """The reference motion of a shipped machine's case among ``runs`` (case -> controller -> run), else None."""
    for case, by_ctrl in runs.items():
        machine = next((getattr(r, "machine", None) for r in by_ctrl.values()), None)
        try:
            return get_case(case, machine).reference_motion()
        except (ValueError, TypeError):
            continue
    return None


def tracking_errors(case: str, runs: dict, path, controllers=PAPER_ARCS) -> Path | None:
    """Figs. 3-5 / 7-9 / 11-13: e = q - q_d per joint, the ARC controllers on one plot per joint."""
    names = [c for c in controllers if c in runs]
    if not names:
        return None
    joints = run_joints([runs[c] for c in names])
    fig, axes = plt.subplots(len(joints), 1, figsize=(7, 1 + 2 * len(joints)), sharex=True, constrained_layout=True,
                             squeeze=False)
    axes = axes[:, 0]
    for j, (ax, joint) in enumerate(zip(axes, joints)):
        for c in names:
            r = runs[c]
            ax.plot(r.t, (r.q[:, j] - r.q_des[:, j]) * MRAD, label=_label(c), **_style(c))
        ax.set_ylabel(f"{joint} e [mrad]")
        ax.grid(True, alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=len(names), fontsize=8)
    axes[-1].set_xlabel("time [s]")
    paper = _on_paper_arm([runs[c] for c in names])
    fig.suptitle(f"Tracking error {CASE_TITLES.get(case, case)}"
                 + (f" (paper Figs. {PAPER_FIGS.get(case, ('?',))[0]})" if paper else ""), fontsize=10)
    return _save(fig, path)


def valve_input(case: str, runs: dict, path, joint: str | None = None, controllers=PAPER_ARCS) -> Path | None:
    """Figs. 6 / 10 / 14: the valve command of one joint (default :func:`valve_joint`: the swing where the
    machine has one, else its first joint), one panel per controller (same axes)."""
    names = [c for c in controllers if c in runs]
    if not names:
        return None
    joints = run_joints([runs[c] for c in names])
    joint = valve_joint(joints) if joint is None else joint
    if joint not in joints:
        raise ValueError(f"the runs have no joint {joint!r}; their joints are {list(joints)}")
    j = joints.index(joint)
    fig, axes = plt.subplots(len(names), 1, figsize=(7, 1.9 * len(names) + 0.8), sharex=True, sharey=True,
                             constrained_layout=True, squeeze=False)
    for ax, c in zip(axes[:, 0], names):
        ax.plot(runs[c].t, runs[c].u[:, j], **_style(c))
        ax.set_ylabel("u [V]")
        ax.set_title(_label(c), fontsize=9, loc="left")
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    paper = _on_paper_arm([runs[c] for c in names])
    fig.suptitle(f"Control input for {joint} joint {CASE_TITLES.get(case, case)}"
                 + (f" (paper Fig. {PAPER_FIGS.get(case, ('', '?'))[1]})" if paper else ""), fontsize=10)
    return _save(fig, path)


def true_payload(runs: dict) -> float | None:
    """The payload [kg] the runs (controller -> run) carried, None when they carried none (or disagree)."""
    loads = {float(r.payload) for r in runs.values() if np.isfinite(r.payload)}
    return loads.pop() if len(loads) == 1 else None


def payload_estimate(case: str, runs: dict, path, param: str = "m_L", true_value: float | None = None) -> Path | None:
    """The load estimate against its true value (described, not shown, in the paper); the true value is the
    runs' payload unless given."""
    names = [c for c, r in runs.items() if param in tuple(r.theta_names)]
    if not names:
        return None
    true_value = true_payload({c: runs[c] for c in names}) if true_value is None else true_value
    if true_value is None:
        raise ValueError(f"case {case}: the runs carried different payloads; give true_value")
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


def figure_names(case: str, valve: str = VALVE_JOINT) -> dict:
    """File names of the per-case figures (so that a study can find and clear them); ``valve``: the joint of
    the valve-input figure."""
    err, fig_valve = PAPER_FIGS.get(case, ("x", "x"))
    return {"tracking": f"fig{err.replace('-', '_')}_tracking_error_{case}.png",
            "valve": f"fig{fig_valve}_valve_{valve}_{case}.png",
            "payload": f"fig_payload_estimate_{case}.png"}


DESIRED_NAME = "fig2_desired_trajectories.png"


def write_figures(runs: dict, out_dir, reference: ReferenceMotion | None = None, suffix: str = "") -> list[Path]:
    """All figures for ``runs`` (case -> controller -> result, all on one machine) into out_dir, ``suffix``
    before each per-case figure's ``.png`` (the desired trajectories only without one); returns the files
    written. ``reference``: the desired trajectories' motion; None: the paper's for runs on the paper arm,
    else the machine's case's (a shipped machine), else the runs' own q_d."""
    out_dir = Path(out_dir)
    written = []
    every = [r for by_ctrl in runs.values() for r in by_ctrl.values()]
    if not suffix and not every:   # no run to take the joints from: the reference as it is
        written.append(desired_trajectories(out_dir / DESIRED_NAME, reference))
    elif not suffix:
        joints = run_joints(every)
        if reference is None and not _on_paper_arm(every):
            reference = _machine_reference(runs)
            if reference is None:   # a machine of the user's own: the longest run's q_d as it ran
                r = max(every, key=lambda r: r.t.size)
                written.append(_desired_figure(out_dir / DESIRED_NAME, r.t, r.q_des, r.qd_des, joints,
                                               "Desired trajectories"))
        if not written:
            written.append(desired_trajectories(out_dir / DESIRED_NAME, reference, joints=joints))
    for case, by_ctrl in runs.items():
        if not by_ctrl:
            continue
        valve = valve_joint(run_joints(by_ctrl))
        names = {k: v.removesuffix(".png") + suffix + ".png" for k, v in figure_names(case, valve).items()}
        written.append(tracking_errors(case, by_ctrl, out_dir / names["tracking"]))
        written.append(valve_input(case, by_ctrl, out_dir / names["valve"], valve))
        if (true_payload(by_ctrl) or 0.0) > 0:
            written.append(payload_estimate(case, by_ctrl, out_dir / names["payload"]))
    return [p for p in written if p is not None]


def learning_curve(history: list[dict], path, baseline: dict | None = None) -> Path:
    """A residual policy's training (:func:`hydroarc_mj.experiments.residual.train`): per generation the
    cost (minus the return) of the policy it started from and the mean of its candidates, one colour per
    case; ``baseline`` (case -> return of the controller alone) as dashed lines."""
    fig, ax = plt.subplots(figsize=(7, 3.6))
    cases = list(dict.fromkeys(h["case"] for h in history))
    for i, case in enumerate(cases):
        rows = [h for h in history if h["case"] == case]
        g = [h["generation"] for h in rows]
        colour = f"C{i}"
        ax.plot(g, [-h["policy_return"] for h in rows], "o-", color=colour, label=f"{case}: policy")
        ax.plot(g, [-h["mean_return"] for h in rows], ".", color=colour, alpha=0.5, label=f"{case}: candidates' mean")
        if baseline and case in baseline:
            ax.axhline(-baseline[case], color=colour, ls="--", lw=0.8)
    ax.set_xlabel("generation")
    ax.set_ylabel("episode cost (minus the return)")
    ax.set_yscale("log")
    ax.set_title("residual policy over the PID, per generation (dashed: the PID alone)", fontsize=9)
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    return _save(fig, path)


def valve_bandwidth(panels: dict[str, list[dict]], path) -> Path:
    """Error against valve bandwidth (:mod:`hydroarc_mj.experiments.valves`): a panel per controller, per curve
    (label, bandwidths [Hz], error [mrad], ideal [mrad], colour index) the error as a line and the same variant
    with the ideal valve as a thin dotted one."""
    names = list(panels)
    cols = min(3, len(names))
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 3.2 * rows), sharex=True, sharey=True, squeeze=False)
    for ax, name in zip(axes.flat, names):
        for c in panels[name]:
            colour = f"C{c['colour']}"
            ax.plot(c["bandwidths"], c["error"], "-", color=colour, marker="o", ms=3, label=c["label"])
            ax.axhline(c["ideal"], color=colour, lw=0.6, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(name, fontsize=9)
        ax.legend(fontsize=6)
    for ax in axes.flat[len(names):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("valve bandwidth [Hz] (damping 0.7)")
    for ax in axes[:, 0]:
        ax.set_ylabel("max|e| after 0.5 s, geo. mean [mrad]")
    fig.suptitle("case 1 with a real valve; dotted: the same design and gains with the ideal valve", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)
