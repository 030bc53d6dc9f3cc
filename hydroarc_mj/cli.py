"""The ``hydroarc`` command: the study, single runs, benchmarks and the plant's checks as subcommands.

    hydroarc study --out results/                      # the paper's study: table, figures, recordings
    hydroarc run SCENARIO.toml --out out/               # one run described by a scenario file
    hydroarc run load --controller observer --out out/  # a paper case (scenarios/paper/load.toml)
    hydroarc sweep SWEEP.toml --out sweep/              # many runs: a grid and Monte Carlo draws, on Dask
    hydroarc tune --controller observer --trials 100 --out tune/   # gains by the one tuning protocol
    hydroarc compare --out compare/                     # tuned and paper gains, training and held-out scenarios
    hydroarc bench --quick
    hydroarc crosscheck                                 # MuJoCo plant vs the scipy ODE, shrinking steps
    hydroarc convergence                                # study metrics when the plant step is halved
    hydroarc integrators                                # Euler and RK4 at 0.125-1 ms: error and study metrics
    hydroarc check-machine mjcf/arm.xml                 # a machine's strokes, volumes, holding pressures, model
    hydroarc render --png docs/arm.png                  # the arm from MuJoCo's offscreen renderer
    hydroarc screenshot RUN.rrd --out docs/replay.png   # a recording in Rerun's web viewer

Exit status: 0 when everything ran (a diverged run included: it is reported), 1 when a run raised an
error, 2 for bad input (the message names what is wrong) or a refused output folder.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from hydroarc_mj.control import registry
from hydroarc_mj.control.registry import GAIN_SETS
from hydroarc_mj.run.cases import CASES

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT, EXIT_NO_GL = 0, 1, 2, 3


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0; got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0; got {text!r}")
    return v


def non_negative_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0; got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0; got {v}")
    return v


def pixels(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WIDTHxHEIGHT in pixels; got {text!r}") from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"size must be at least 16x16 pixels; got {text!r}")
    return w, h


def page_point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"a click is X,Y in page pixels; got {text!r}") from None
    return x, y


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1; got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1; got {v}")
    return v


def _add_docs_option(p, what: str, block: str, note: str = "") -> None:
    p.add_argument("--docs", type=Path, nargs="?", const=Path("."), default=None, metavar="ROOT",
                   help=f"also write {what} into README.md and docs/*.md under ROOT (default: here), between "
                        f"their {block} markers{note}")


# ------------------------------------------------------------------------------------------- study
def _add_study(sub) -> None:
    p = sub.add_parser("study", help="the paper's comparative study (every controller on every case)",
                       description="Run the paper's study: per run .npz/.json/.rrd, summary.md/.csv/.json with "
                                   "the findings claim by claim, and the figures.")
    p.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: results)")
    from hydroarc_mj.run.cases import case_machines, machine_cases

    machines = case_machines()
    p.add_argument("--machine", default="arm", choices=machines,
                   help="a shipped machine (default: arm, the paper's); its cases are scenarios/paper/ (the arm) "
                        "or scenarios/<machine>/")
    p.add_argument("--case", nargs="+", action="extend",
                   choices=list(dict.fromkeys(c for m in machines for c in machine_cases(m))),
                   help=f"cases (default: all of the machine's; the paper arm's: {', '.join(CASES)})")
    p.add_argument("--controller", nargs="+", action="extend", choices=registry.names(),
                   help="controllers (default: all registered)")
    p.add_argument("--duration", type=positive_float, default=None,
                   help="simulated time per run [s] (default: the whole reference motion)")
    p.add_argument("--seed", type=int, default=0, help="seed of the measurement noise")
    p.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1,
                   help="worker processes (default: cores); 1 runs everything in this process")
    p.add_argument("--overwrite", action="store_true", help="clear the study's files in a non-empty --out first")
    p.add_argument("--no-record", action="store_true", help="skip the Rerun recordings")
    p.add_argument("--gains", nargs="+", action="extend", choices=list(GAIN_SETS),
                   help="gain sets (default: tuned paper; the first is the headline of figures and file names)")
    _add_docs_option(p, "the study table", "study-table", "; the whole study only")
    p.set_defaults(func=_study)


def _study(args) -> int:
    from hydroarc_mj.experiments.study import OutputRefused, run_study

    try:
        report = run_study(args.out, args.case, args.controller, args.duration, args.seed, args.jobs,
                           args.overwrite, not args.no_record, gain_sets=args.gains, docs=args.docs,
                           machine=args.machine)
    except (OutputRefused, ValueError) as exc:
        print(f"hydroarc study: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    for r in report.failures:
        failure = r["result"].failure
        if r["result"].error:
            print(f"hydroarc study: {r['case']}-{r['controller']}: {failure.text}", file=sys.stderr)
            if failure.detail:
                print(failure.detail, file=sys.stderr)
        if r["recording_error"]:
            print(f"hydroarc study: {r['case']}-{r['controller']}: {r['recording_error']}", file=sys.stderr)
    for case, by_ctrl in report.metrics.items():
        for ctrl, m in by_ctrl.items():
            if m.get("diverged") and not m.get("failed"):
                print(f"hydroarc study: {case}-{ctrl} diverged: {m['diverged']}", file=sys.stderr)
    for gs, findings in report.findings_by_gain_set.items():
        for f in findings:
            print(f"[{gs} gains: {'reproduced' if f['reproduced'] else 'NOT reproduced'}] {f['claim']}")
    info = report.info
    n_rrd = len(info["recording_bytes"])
    total_mb = sum(info["recording_bytes"].values()) / 1e6
    print(f"{info['runs']} runs in {info['wall_time_s']:.1f} s "
          f"(runs {info['runs_wall_time_s']:.1f} s, {info['jobs']} processes); {n_rrd} recordings, {total_mb:.1f} MB; "
          f"summary in {report.out / 'summary.md'}")
    for path in info.get("docs_written", []):
        print(f"study table written into {path}")
    return EXIT_RUN_FAILED if report.raised else EXIT_OK


# ------------------------------------------------------------------------------------------- run
def _out_is_a_file(command: str, out: Path) -> bool:
    """Whether --out names an existing file (said on stderr): the commands that write a folder refuse it."""
    if out.exists() and not out.is_dir():
        print(f"hydroarc {command}: --out {out} exists and is not a folder", file=sys.stderr)
        return True
    return False


def _add_run(sub) -> None:
    p = sub.add_parser("run", help="one closed-loop run of a scenario file, saved as <name>.npz/.json/.parquet",
                       description="One closed-loop run described by a scenario file (TOML: [plant], [motion], "
                                   "[sensors], [disturbance], [controller]; every key optional, the defaults are "
                                   "the paper's case 1; see docs/experiments.md). Writes <name>.npz "
                                   "(arrays), <name>.json (metrics) and <name>.parquet (the log: t, and per "
                                   "joint the command and what the sensors read), with --record the Rerun recording "
                                   "<name>.rrd; <name> is the scenario's name, with -<controller> appended when "
                                   "--controller names it. The same run from Python: "
                                   "hydroarc_mj.run.build.run_scenario(load_scenario(FILE)).")
    p.add_argument("scenario", help="a scenario file (.toml), or the name of a paper case: "
                                    f"{', '.join(CASES)} (scenarios/paper/<name>.toml)")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--controller", default=None,
                   help="the controller to run (any registered name; required when the file names none, "
                        "replaces the file's otherwise)")
    p.add_argument("--duration", type=positive_float, default=None,
                   help="simulated time [s] (replaces the file's; default: the whole reference motion)")
    p.add_argument("--seed", type=non_negative_int, default=None, help="seed of the sensor noise (replaces the file's)")
    p.add_argument("--gains", choices=list(GAIN_SETS), default=None,
                   help="the controller's gain set (replaces the file's controller.gain_set; default: tuned "
                        "where the controller has it, else paper)")
    p.add_argument("--record", action="store_true", help="also write the Rerun recording <name>.rrd")
    p.add_argument("--machine", default=None, metavar="NAME|MJCF",
                   help="the machine to run on (replaces the file's plant.machine): a shipped machine (arm, "
                        "excavator) or a machine's MJCF path; a case name is then that machine's case")
    p.set_defaults(func=_run)


def scenario_path(text: str, machine: str | None = None) -> Path:
    """A scenario argument: a file, or the name of a case of the paper arm (or of a shipped ``machine``)."""
    from hydroarc_mj.run.cases import machine_cases, paper_case_file

    path = Path(text)
    if path.exists() or path.suffix == ".toml":
        return path
    try:
        cases = machine_cases(machine or "arm")
    except ValueError:
        return path
    return paper_case_file(text, machine or "arm") if text in cases else path


def _run(args) -> int:
    from hydroarc_mj.run.build import run_scenario
    from hydroarc_mj.run.machine_log import write_log
    from hydroarc_mj.run.scenario import ScenarioError, load_scenario

    machine = args.machine
    if machine is not None:
        from hydroarc_mj.arm.machine import load_machine
        from hydroarc_mj.run.scenario import machine_path

        try:
            load_machine(machine)
        except ValueError as exc:
            print(f"hydroarc run: --machine: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        machine = machine_path(machine, Path.cwd())
    path = scenario_path(args.scenario, args.machine)
    overrides = {k: v for k, v in (("controller.name", args.controller), ("duration", args.duration),
                                   ("seed", args.seed), ("controller.gain_set", args.gains),
                                   ("plant.machine", machine)) if v is not None}
    try:
        scenario = load_scenario(path, overrides)
        if scenario.controller.name is None:
            raise ScenarioError(("controller", "name"), "required: name the controller in the file ([controller] "
                                f"name = ...) or with --controller; registered: {registry.names()}", path)
    except ScenarioError as exc:
        if exc.message == "no such file" and not exc.path:
            exc = ScenarioError((), f"no such file (or name a paper case: {', '.join(CASES)})", path)
        print(f"hydroarc run: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if _out_is_a_file("run", args.out):
        return EXIT_BAD_INPUT
    stem = scenario.name if args.controller is None else f"{scenario.name}-{scenario.controller.name}"
    result = run_scenario(scenario)
    written = list(result.save(args.out, stem))
    written.append(write_log(result, args.out / f"{stem}.parquet"))
    if args.record:
        from hydroarc_mj.replay.recording import record_run

        written.append(record_run(result, args.out / f"{stem}.rrd"))
    print(json.dumps(result.metrics(), indent=2))
    for path in written:
        print(f"wrote {path}", file=sys.stderr)
    if result.diverged:
        print(f"run diverged: {result.diverged}", file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK


# ------------------------------------------------------------------------------------------- sweep
SWEEP_FORMAT = """\
A sweep file (TOML):

    base = "boom-heavy.toml"          # a scenario file (relative to this file), or an inline [base] table
    controllers = ["observer", "overparam", "independent"]   # default: the base's controller

    believe_base = ["beta_e"]         # the controllers believe the base arm's beta_e whatever a draw makes it

    [gains.independent]               # gains of a controller other than the base's (optional), over its
    k1 = 150.0                        # gain set (the base's [controller] gain_set; default: tuned)

    [grid]                            # every combination of these values; any scenario key path
    "plant.payload" = [0, 15, 30, 45, 60]

    [monte_carlo]                     # plus `samples` seeded random draws per grid point
    samples = 200
    seed = 1
    "plant.params.beta_e" = { uniform = [1.8e8, 3.6e8] }
    "plant.params.coulomb_friction" = { scale_lognormal = 0.5 }   # base value x exp(N(0, 0.5^2))
    "sensors.noise.q" = { uniform = [0, 1e-4] }

Distributions: uniform = [lo, hi], normal = [mean, std], scale_uniform = [lo, hi],
scale_lognormal = sigma, choice = [a, b, ...]. Sample i reads its sensor noise with seed base.seed + i;
every controller and grid point gets the same draws. A controller's belief is the true arm unless
[base.controller].nominal pins it (vary plant.params.X and pin controller.nominal.X to model an error).

Writes DIR/runs.parquet (a row per run: run_id, the varied inputs, controller, status, the metrics,
error text, the resolved scenario), DIR/sweep.toml (the resolved sweep), DIR/summary.md and the
figures error_vs_inputs.png, error_box.png; with --keep-arrays DIR/arrays/<run_id>.npz. A run is keyed
by a hash of its resolved scenario: rerunning a sweep into the same folder computes only the missing
runs. A run that diverges or raises is a row, never a crashed sweep.

Exit status: 0 when every run ran (diverged ones included), 1 when a run raised, 2 for bad input.
"""


def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="many runs: a grid and Monte Carlo draws over a scenario, on Dask",
                       description="Run every combination of a sweep file on Dask distributed (an embedded "
                                   "LocalCluster, or an existing cluster with --scheduler) into one table.",
                       epilog=SWEEP_FORMAT, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep", type=Path, help="the sweep file (TOML)")
    p.add_argument("--out", required=True, type=Path, help="output folder (an earlier run of the sweep there is "
                                                           "resumed)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="an existing Dask scheduler, e.g. tcp://host:8786 (dask-jobqueue, Kubernetes, ...); its "
                            "workers need hydroarc installed and, with --keep-arrays, the output folder")
    where.add_argument("--serial", action="store_true",
                       help="run in this process, one after another (no Dask: debugging, controllers registered "
                            "at run time, a sequential baseline)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="processes of the embedded LocalCluster (default: cores)")
    p.add_argument("--threads-per-worker", type=positive_int, default=1,
                   help="threads of each LocalCluster process (default 1); runs on threads go side by side")
    p.add_argument("--keep-arrays", action="store_true", help="also write each run's arrays to DIR/arrays/<run_id>.npz")
    p.add_argument("--machine", default=None, metavar="NAME|MJCF",
                   help="the machine of every run (replaces the base scenario's plant.machine)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_docs_option(p, "the sweep's error table", "sweep-<sweep file stem>")
    p.set_defaults(func=_sweep)


def _sweep(args) -> int:
    from hydroarc_mj.experiments.sweep import SweepFailed, SweepRefused, load_sweep, run_sweep
    from hydroarc_mj.run.scenario import ScenarioError

    if args.workers is not None and (args.scheduler or args.serial):
        print("hydroarc sweep: --workers sets the embedded cluster's size; it does not go with --scheduler or "
              "--serial", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        sweep = load_sweep(args.sweep, machine=args.machine)
    except ScenarioError as exc:
        print(f"hydroarc sweep: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        report = run_sweep(sweep, args.out, scheduler=args.scheduler, workers=args.workers,
                           keep_arrays=args.keep_arrays, serial=args.serial, progress=not args.no_progress,
                           threads_per_worker=args.threads_per_worker, docs=args.docs)
    except SweepRefused as exc:
        print(f"hydroarc sweep: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SweepFailed as exc:
        print(f"hydroarc sweep: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    info = report.info
    print(f"{len(sweep.runs)} runs: {report.computed} computed now, {report.reused} from the table; "
          f"{report.failed} failed, {report.diverged} diverged; {info['wall_s']:.1f} s; "
          f"summary in {report.out / 'summary.md'}")
    for path in info.get("docs_written", []):
        print(f"error table written into {path}")
    return EXIT_RUN_FAILED if report.failed else EXIT_OK


# ------------------------------------------------------------------------------------------- checks
def _add_checks(sub) -> None:
    from hydroarc_mj.arm.assets import DEFAULT_TIMESTEP
    from hydroarc_mj.run.cases import case_machines

    p = sub.add_parser("crosscheck", help="the MuJoCo plant against the scipy reference ODE, shrinking steps",
                       description="Open loop under the cross-check valve commands, 20 kg payload, 2 s, friction "
                                   "on: how far the MuJoCo plant is from the scipy ODE for each plant step.")
    p.add_argument("--steps", type=positive_float, nargs="+",
                   default=[DEFAULT_TIMESTEP, DEFAULT_TIMESTEP / 2, DEFAULT_TIMESTEP / 4],
                   help="plant steps to try [s]; each must divide 1 ms")
    p.add_argument("--integrator", choices=("euler", "rk4"), default="euler", help="the plant's integrator")
    p.add_argument("--hold", type=positive_float, default=None, metavar="S",
                   help="hold the command over samples of S seconds in the plant and the ODE (a controller's "
                        "sample: the difference is then the integration alone; default: each plant step holds it)")
    p.set_defaults(func=_crosscheck)
    p = sub.add_parser("integrators", help="the plant's integrators and steps against the scipy ODE and over the "
                                           "study's metrics",
                       description="Per integrator and plant step: the open-loop error against the scipy ODE "
                                   "(command held over 1 ms) and the largest change of any study metric (every "
                                   "case, controller and gain set) against RK4 and Euler at 0.125 ms.")
    p.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1, help="worker processes")
    p.add_argument("--machine", default="arm", choices=case_machines(),
                   help="a shipped machine whose cases are run (default: arm; the scipy columns are the arm's)")
    _add_docs_option(p, "the tables", "integrator-table and integrator-study (prefixed by the machine but for the "
                                      "arm)")
    p.set_defaults(func=_integrators)
    p = sub.add_parser("convergence", help="how the study's metrics change when the plant step is halved",
                       description="Runs every case and controller at each plant step and prints the largest "
                                   "relative change of the tracking-error metrics between consecutive steps.")
    p.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES))
    p.add_argument("--controllers", nargs="+", choices=registry.names(), default=registry.names())
    p.add_argument("--steps", type=positive_float, nargs="+",
                   default=[2 * DEFAULT_TIMESTEP, DEFAULT_TIMESTEP, DEFAULT_TIMESTEP / 2])
    p.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1, help="worker processes")
    p.set_defaults(func=_convergence)


def _crosscheck(args) -> int:
    from hydroarc_mj.verify.checks import crosscheck_table

    print(crosscheck_table(args.steps, args.integrator, args.hold))
    return EXIT_OK


def _integrators(args) -> int:
    from hydroarc_mj.reports.docs_tables import check_block, write_block
    from hydroarc_mj.verify.checks import integrator_blocks, integrator_table

    blocks = integrator_blocks(args.machine)
    try:
        if args.docs is not None:
            for block in blocks:
                check_block(args.docs, block)
    except ValueError as exc:
        print(f"hydroarc integrators: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    table, study, _ = integrator_table(args.jobs, machine=args.machine)
    print(table + "\n" + study)
    if args.docs is not None:
        for block, text in zip(blocks, (table, study)):
            for path in write_block(args.docs, block, text):
                print(f"wrote {block} into {path}", file=sys.stderr)
    return EXIT_OK


def _convergence(args) -> int:
    from hydroarc_mj.verify.checks import convergence_table

    print(convergence_table(args.cases, args.controllers, args.steps, args.jobs))
    return EXIT_OK


# ------------------------------------------------------------------------------------------- bench
def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="speed of the plant and the closed loops, measured in one run",
                       add_help=False)
    p.add_argument("bench_args", nargs=argparse.REMAINDER, help="the options of the benchmark (--help lists them)")
    p.set_defaults(func=_bench)


def _bench(args) -> int:
    from hydroarc_mj.verify.bench import main as bench_main

    return bench_main(args.bench_args)


# ------------------------------------------------------------------------------------------- pictures
RENDER_SIZE = (720, 480)   # [px] each view of the README picture
PNG_COLOURS = 128          # an adaptive palette keeps the PNG small (flat shading) at no visible cost


def _add_pictures(sub) -> None:
    p = sub.add_parser("render", help="the arm at rest and at the goal pose, from MuJoCo's offscreen renderer",
                       description="Renders the scene's 'arm' camera with MUJOCO_GL (default egl). Exit status 3 "
                                   "when no OpenGL context can be made.")
    p.add_argument("--png", type=Path, help="write the rest and goal views side by side to this PNG")
    p.add_argument("--npz", type=Path, help="write every view as arrays '<pose>_<layer>' to this .npz")
    p.add_argument("--size", type=pixels, default=RENDER_SIZE, help="WIDTHxHEIGHT of each view [px]")
    p.add_argument("--payload", type=float, default=0.0, help="payload [kg] (drawn when > 0)")
    p.add_argument("--machine", default=None, metavar="NAME|MJCF",
                   help="the machine to draw (default: the paper arm): a shipped machine's name or an MJCF path")
    p.set_defaults(func=_render)
    p = sub.add_parser("screenshot", help="a recording in Rerun's web viewer, in headless Chromium",
                       description="Serves RRD with rerun on loopback, opens it in headless Chromium and saves "
                                   "a screenshot of the page (hydroarc_mj.replay.screenshot).")
    p.add_argument("rrd", type=Path, help="the recording (.rrd)")
    p.add_argument("--out", type=Path, required=True, help="the PNG to write")
    p.add_argument("--size", type=pixels, default=(1600, 900), help="WIDTHxHEIGHT of the page [px]")
    p.add_argument("--wait", type=positive_float, default=40.0,
                   help="seconds to wait for the viewer to load and play before the screenshot")
    p.add_argument("--fragment", default="", help="appended to the viewer URL, e.g. '#when=...'")
    p.add_argument("--click", type=page_point, action="append", default=[],
                   help="X,Y: click there after the wait (e.g. on a tab), before the screenshot; repeatable")
    p.add_argument("--theme", choices=("light", "dark"), default="light", help="the system theme the page sees")
    p.add_argument("--chromium", default=None, help="the Chromium binary (default: chromium on the PATH)")
    p.add_argument("--rerun", default=None, help="the rerun CLI (default: the one beside this Python)")
    p.set_defaults(func=_screenshot)


def _render(args) -> int:
    if args.png is None and args.npz is None:
        raise ValueError("give --png and/or --npz")
    if "MUJOCO_GL" not in os.environ:
        # MuJoCo picks its OpenGL backend when it is first imported (long ago here): render in a fresh
        # process that sets it first
        import subprocess

        env = dict(os.environ, MUJOCO_GL="egl")
        return subprocess.run([sys.executable, "-m", "hydroarc_mj.cli", *args.argv], env=env).returncode
    import numpy as np

    from hydroarc_mj.replay.look import NoGLContext, render_views, side_by_side

    try:
        images = render_views(*args.size, payload=args.payload, machine=args.machine)
    except ValueError as exc:   # an unknown machine
        print(f"hydroarc render: --machine: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except NoGLContext as exc:
        print(f"hydroarc render: {exc}", file=sys.stderr)
        return EXIT_NO_GL
    if args.npz is not None:
        np.savez_compressed(args.npz, **{f"{pose}_{layer}": img for (pose, layer), img in images.items()})
    if args.png is not None:
        from PIL import Image

        Image.fromarray(side_by_side(images)).quantize(colors=PNG_COLOURS).save(args.png, optimize=True)
    return EXIT_OK


def _screenshot(args) -> int:
    import shutil

    from hydroarc_mj.replay.screenshot import screenshot

    if not args.rrd.is_file():
        raise ValueError(f"no recording at {args.rrd}")
    chromium = args.chromium or shutil.which("chromium") or "chromium"
    rerun = args.rerun or shutil.which("rerun", path=str(Path(sys.executable).parent)) or "rerun"
    screenshot(args.rrd, args.out, *args.size, args.wait, chromium, rerun, args.fragment, args.click, args.theme)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e3:.0f} kB)")
    return EXIT_OK


# ------------------------------------------------------------------------------------------- tune
def _add_cluster_options(p) -> None:
    """Where the runs of tune and compare go: an embedded LocalCluster, a running scheduler, or here."""
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, default=None, help="LocalCluster worker processes "
                                                                          "(default: cores)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS", help="a running Dask scheduler instead")
    where.add_argument("--serial", action="store_true", help="run everything in this process (no Dask)")


def _add_tune(sub) -> None:
    p = sub.add_parser("tune", help="tune a controller's gains (Optuna, the one protocol of every controller)",
                       description="Tune a controller's gains with Optuna's seeded TPE sampler under the budget, "
                                   "objective and constraints shared by every controller "
                                   "(hydroarc_mj.experiments.tuning): "
                                   "each trial runs the paper's three cases on the nominal and on a perturbed arm "
                                   "in parallel on Dask. Writes DIR/history.csv, DIR/history.png and "
                                   "DIR/<controller>.toml (the record to commit).")
    p.add_argument("--controller", required=True, help="the controller to tune (any registered one with a "
                                                       "search_space)")
    p.add_argument("--trials", type=positive_int, required=True, help="trial budget")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of the sampler (default 0)")
    p.add_argument("--machine", default="arm", metavar="NAME",
                   help="a shipped machine whose no_load, load and noise cases are the training scenarios "
                        "(default: arm, the paper's)")
    p.add_argument("--plant", nargs="+", default=[], metavar="FIELD=VALUE",
                   help="ArmParams fields of the training plant beyond its cases' (a TOML value each), e.g. "
                        "valve_bandwidth_hz=80 valve_damping=0.7: the 'tuned_valve' set is tuned so")
    p.add_argument("--nominal", nargs="+", default=[], metavar="FIELD=VALUE",
                   help="ArmParams fields the controller is told of in every training run (controller.nominal), "
                        "e.g. valve_bandwidth_hz=80 valve_damping=0.7 for the valve-aware designs")
    p.add_argument("--start", nargs="+", default=[], metavar="SOURCE",
                   help="trials right after the paper gains': a gain set of the controller (tuned, tuned_valve) "
                        "or a scenario file whose controller it is (its gains), each clipped into the ranges")
    p.add_argument("--narrow", type=float, default=None, metavar="FRACTION",
                   help="search only the box the starts span, widened on each side by FRACTION (0.001-1) of each "
                        "range (on its log scale where the range is log)")
    p.add_argument("--fix", nargs="+", default=[], metavar="OPTION=VALUE",
                   help="controller options outside the search space held in every trial and written with the "
                        "gains (a TOML value or a bare word each), e.g. betas=from_theta payload_estimator=ls for "
                        "the overparametrizing ARC's variant")
    p.add_argument("--hold", default=None, metavar="SET",
                   help="also run the training cases on the machine's own plant (without --plant, told nothing "
                        "more) and keep their objective within the protocol's hold ratio of gain set SET's there "
                        "(constraint 'hold': tuning.HOLD_RATIO, docs/fair-comparison.md)")
    _add_cluster_options(p)
    p.add_argument("--update", type=Path, default=None,
                   help="also merge the record into this gain file (controllers/tuned_gains.toml for the arm, "
                        "controllers/tuned_gains.<machine>.toml for another machine, "
                        "controllers/tuned_valve_gains[.<machine>].toml for the tuned_valve set)")
    p.set_defaults(func=_tune)


def plant_fields(items, option: str = "--plant", words: bool = False) -> dict:
    """``["valve_bandwidth_hz=80", ...]`` as {field: value} (TOML values; with ``words`` a bare word such as
    ``from_theta`` is that string), or a ValueError naming the option and the item."""
    import re
    import tomllib

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{option} {item!r}: expected FIELD=VALUE")
        try:
            out[key.strip()] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            if words and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", value.strip()):
                out[key.strip()] = value.strip()
                continue
            raise ValueError(f"{option} {item!r}: {value!r} is not a TOML value (a number or a list)") from None
    return out


def _tune(args) -> int:
    from hydroarc_mj.experiments.executor import Executor, ExecutorError
    from hydroarc_mj.experiments.tuning import TuningError, checked_space, merge_record, tune

    try:
        plant = plant_fields(args.plant)
        told = plant_fields(args.nominal, "--nominal")
        fixed = plant_fields(args.fix, "--fix", words=True)
        checked_space(args.controller, args.machine, plant, told, tuple(args.start), args.narrow, args.hold, fixed)
    except (TuningError, ValueError) as exc:
        print(f"hydroarc tune: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if _out_is_a_file("tune", args.out):
        return EXIT_BAD_INPUT
    command = "hydroarc " + " ".join(a for a in args.argv if not a.startswith("--update") and a != str(args.update))
    try:
        with Executor.choose(args.serial, args.scheduler, args.workers) as executor:
            report = tune(args.controller, args.trials, args.out, args.seed, executor, command=command,
                          machine=args.machine, plant=plant, nominal=told, starts=tuple(args.start),
                          narrow=args.narrow, hold=args.hold, fixed=fixed)
    except ExecutorError as exc:
        print(f"hydroarc tune: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    if report.best is None:
        print(f"hydroarc tune: no feasible trial in {args.trials}; history in {args.out / 'history.csv'}",
              file=sys.stderr)
        return EXIT_RUN_FAILED
    b = report.best
    print(f"{args.controller}: best feasible objective {b['objective'] * 1e3:.4g} mrad (trial {b['best_trial'] + 1}"
          f" of {args.trials}; paper gains {b['objective_paper'] * 1e3:.4g} mrad, "
          f"{'feasible' if b['paper_feasible'] else 'infeasible'}); {report.wall_s:.0f} s; "
          f"record in {args.out / (args.controller + '.toml')}")
    if args.update is not None:
        print(f"merged into {merge_record(args.controller, b, args.update)}")
    return EXIT_OK


# ------------------------------------------------------------------------------------------- compare
def _add_compare(sub) -> None:
    p = sub.add_parser("compare", help="every controller, tuned and paper gains, on the training and held-out "
                                       "scenarios",
                       description="Run every built-in controller (or --controller ...) with its tuned and paper "
                                   "gains on the paper's three cases and on scenarios/heldout/*.toml (another "
                                   "machine: its cases scenarios/<machine>/*.toml and scenarios/<machine>/heldout/), "
                                   "on Dask; writes DIR/compare.md, .csv, .json (hydroarc_mj.experiments.compare).")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    from hydroarc_mj.run.cases import case_machines

    p.add_argument("--machine", default="arm", choices=case_machines(),
                   help="a shipped machine (default: arm, the paper's); its cases and held-out scenarios")
    p.add_argument("--controller", nargs="+", action="extend", choices=registry.names(),
                   help="controllers (default: the built-in ones)")
    p.add_argument("--gains", nargs="+", action="extend", choices=list(GAIN_SETS), help="gain sets (default: both)")
    p.add_argument("--scenario", nargs="+", action="extend", help="scenario names (default: all)")
    p.add_argument("--duration", type=positive_float, default=None, help="simulated time per run [s]")
    _add_cluster_options(p)
    _add_docs_option(p, "the comparison's matrix", "compare-table (another machine: <machine>-compare-table)",
                     "; the whole comparison only")
    p.set_defaults(func=_compare)


def _compare(args) -> int:
    from hydroarc_mj.experiments.compare import run_compare
    from hydroarc_mj.experiments.executor import Executor, ExecutorError

    if _out_is_a_file("compare", args.out):
        return EXIT_BAD_INPUT
    try:
        with Executor.choose(args.serial, args.scheduler, args.workers) as executor:
            report = run_compare(args.out, args.controller, args.gains, executor, args.scenario, args.duration,
                                 docs=args.docs, machine=args.machine)
    except ValueError as exc:
        print(f"hydroarc compare: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ExecutorError as exc:
        print(f"hydroarc compare: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    failed = [r for r in report.rows if r["metrics"].get("failed")]
    for r in failed:
        print(f"hydroarc compare: {r['scenario']}-{r['controller']} ({r['gain_set']}): {r['metrics']['error']}",
              file=sys.stderr)
    print(f"{len(report.rows)} runs in {report.wall_s:.1f} s; table in {report.out / 'compare.md'}")
    return EXIT_RUN_FAILED if failed else EXIT_OK


# ------------------------------------------------------------------------------------------- train-residual
def _add_train_residual(sub) -> None:
    p = sub.add_parser("train-residual", help="learn a residual policy over the PID in the Gymnasium env (an "
                                              "evolution strategy in numpy) and compare before and after",
                       description="Train a small linear residual policy over the PID on the paper's cases "
                                   "(hydroarc_mj.experiments.residual), then run the PID with and without it on "
                                   "the paper's cases and scenarios/heldout/; writes DIR/residual.json, .md and "
                                   "residual_curve.png.")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--generations", type=positive_int, default=30, help="generations (default 30)")
    p.add_argument("--pairs", type=positive_int, default=4,
                   help="antithetic pairs per generation (default 4: 9 episodes a generation with the policy)")
    p.add_argument("--sigma", type=positive_float, default=0.05, help="perturbation scale (default 0.05)")
    p.add_argument("--step", type=positive_float, default=0.003, help="step size (default 0.003)")
    p.add_argument("--seed", type=int, default=0, help="seed of the perturbations and the noise (default 0)")
    _add_docs_option(p, "the before/after table", "residual-table")
    p.set_defaults(func=_train_residual)


def _train_residual(args) -> int:
    from hydroarc_mj.experiments.residual import run_training

    if _out_is_a_file("train-residual", args.out):
        return EXIT_BAD_INPUT
    try:
        record = run_training(args.out, args.generations, args.pairs, args.sigma, args.step, args.seed, args.docs)
    except ValueError as exc:
        print(f"hydroarc train-residual: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print((args.out / "residual.md").read_text())
    print(f"{record['episodes']} episodes in {record['train_wall_s']:.0f} s; wrote {args.out}/residual.json, "
          f"residual.md, residual_curve.png")
    return EXIT_OK


# ------------------------------------------------------------------------------------------- valves
def _add_valves(sub) -> None:
    p = sub.add_parser("valves", help="every controller with a real valve in the plant: its ideal-valve and "
                                      "valve-aware designs, tuned against tuned_valve",
                       description="Case 1 with a second-order spool in the plant: every controller with its "
                                   "ideal-valve design and, where the law has a valve step, its valve-aware design "
                                   "told of the spool, each with its 'tuned' and 'tuned_valve' gains; the valve "
                                   "ideal and at 300, 150, 80 Hz; held-out valve plants; max|e| after 0.5 s against "
                                   "the bandwidth (hydroarc_mj.experiments.valves). Writes DIR/valves.md, "
                                   "valves.json, valve_bandwidth.png.")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    _add_cluster_options(p)
    _add_docs_option(p, "the tables (and the figure into docs/)",
                     "valve-table, valve-targets, valve-heldout and valve-readme")
    p.set_defaults(func=_valves)


def _valves(args) -> int:
    from hydroarc_mj.experiments.executor import Executor, ExecutorError
    from hydroarc_mj.experiments.valves import run_valves

    if _out_is_a_file("valves", args.out):
        return EXIT_BAD_INPUT
    try:
        with Executor.choose(args.serial, args.scheduler, args.workers) as executor:
            run_valves(args.out, executor, args.docs)
    except ValueError as exc:
        print(f"hydroarc valves: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ExecutorError as exc:
        print(f"hydroarc valves: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    print((args.out / "valves.md").read_text())
    print(f"wrote {args.out}/valves.md, valves.json, valve_bandwidth.png", file=sys.stderr)
    return EXIT_OK


# ------------------------------------------------------------------------------------------- identify
def _add_identify(sub) -> None:
    p = sub.add_parser("identify", help="fit a machine's parameters to a log (equation error, then output error "
                                        "over short windows)",
                       description="Fit the named parameters of a machine to a log (Parquet or CSV: t, u_<joint>, "
                                   "q_<joint>, optionally qd_, P1_, P2_; docs/experiments.md), with standard errors, "
                                   "warnings for what the log does not excite and a validation on its held-out "
                                   "end (hydroarc_mj.experiments.identify). Writes DIR/identified.toml, report.md, "
                                   "identify.json, validation.png. Exit 2 on a bad log or argument, nothing "
                                   "written.")
    p.add_argument("log", type=Path, help="the log (.parquet or .csv)")
    p.add_argument("--machine", default="arm", metavar="NAME|MJCF",
                   help="the machine (a shipped one's name or an MJCF path; default: arm)")
    p.add_argument("--fit", nargs="+", required=True, metavar="FIELD",
                   help="the parameters to fit: beta_e, flow_gain_scale, coulomb_friction, viscous_friction, "
                        "leakage_internal, valve_deadband, valve_bandwidth_hz, payload (a wrong name: exit 2 "
                        "with the list)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--window", type=positive_float, default=1.0, help="window length [s] (default 1)")
    p.add_argument("--holdout", type=positive_float, default=0.25,
                   help="the log's last fraction kept for validation (default 0.25)")
    p.add_argument("--method", choices=("both", "equation", "output"), default="both",
                   help="equation error then output error (default), the equation error alone (fast; needs the "
                        "pressures, and no valve field), or the output error alone")
    p.add_argument("--workers", type=positive_int, default=None, help="threads for the windows (default: the cores)")
    p.set_defaults(func=_identify)


def _identify(args) -> int:
    from hydroarc_mj.experiments.executor import Executor
    from hydroarc_mj.experiments.identify import run_identify

    try:
        with Executor("threads", workers=args.workers) as executor:
            fit = run_identify(args.log, args.machine, args.fit, args.out, args.window, args.holdout, executor,
                               args.method)
    except ValueError as exc:
        print(f"hydroarc identify: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print((args.out / "report.md").read_text())
    for w in fit.warnings:
        print(f"hydroarc identify: warning: {w}", file=sys.stderr)
    print(f"wrote {args.out}/identified.toml, report.md, identify.json, validation.png", file=sys.stderr)
    return EXIT_OK


# ------------------------------------------------------------------------------------------- check-machine
def _add_check_machine(sub) -> None:
    p = sub.add_parser("check-machine", help="compile a machine and check its strokes, volumes, holding pressures "
                                             "and model",
                       description="Compile a machine (an MJCF and the hydraulics file with its stem beside it) and "
                                   "check, per actuator, the cylinder's stroke against the joint range, positive "
                                   "chamber volumes over the stroke and the holding pressures at home within the "
                                   "supply, and the analytic model against MuJoCo's (hydroarc_mj.verify.machine_check)."
                                   " Exit 2 on a problem, naming the actuator and the field.")
    p.add_argument("machine", help="the machine's MJCF file, or the name of a shipped machine (arm, excavator)")
    p.set_defaults(func=_check_machine)


def _check_machine(args) -> int:
    from hydroarc_mj.arm.assets import MJCF_DIR
    from hydroarc_mj.verify.machine_check import check_machine, report_text

    path = Path(args.machine)
    if not path.is_file() and (MJCF_DIR / f"{args.machine}.xml").is_file():
        path = MJCF_DIR / f"{args.machine}.xml"
    try:
        report = check_machine(path)
    except ValueError as exc:   # MachineError, HydraulicsFileError: the machine cannot be built
        print(f"hydroarc check-machine: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(report_text(report))
    return EXIT_OK if report.ok else EXIT_BAD_INPUT


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hydroarc", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_study(sub)
    _add_run(sub)
    _add_sweep(sub)
    _add_tune(sub)
    _add_compare(sub)
    _add_bench(sub)
    _add_checks(sub)
    _add_check_machine(sub)
    _add_train_residual(sub)
    _add_identify(sub)
    _add_valves(sub)
    _add_pictures(sub)
    return p


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = parser()
    # argparse's REMAINDER does not take options that come first ("bench --quick"): the benchmark's
    # options are passed on as whatever the top-level parser did not know
    args, extra = p.parse_known_args(argv)
    if extra:
        if args.command != "bench":
            p.error(f"unrecognized arguments: {' '.join(extra)}")
        args.bench_args = extra + args.bench_args
    args.argv = argv
    try:
        return args.func(args) or EXIT_OK
    except ValueError as exc:   # bad input found past argparse: one message (HYDROARC_TRACEBACK=1 for more)
        if os.environ.get("HYDROARC_TRACEBACK"):
            raise
        print(f"hydroarc {args.command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
