"""Learning a residual policy over a controller in the Gymnasium env, by an evolution strategy in numpy.

The policy is small and linear: per joint, the residual command [V] is a weighted sum of three features
of the observation (:func:`features`: the measured tracking error, its rate against the reference's and
the reference acceleration, each in a unit that makes it of order one), clipped at ``RESIDUAL_MAX``; its
weights start at zero, where the env runs the controller alone. They are searched by OpenAI's
evolution strategy (Salimans et al. 2017: antithetic Gaussian perturbations, centred ranks, plain
gradient steps), each generation's perturbations run as one native vector env (one compiled call per
step for all of them), on the paper's three cases in turn, every candidate of a generation on the same
noise seed. No gradient and no torch: the budget is stated in episodes, and the result is what it turns
out to be: :func:`before_after` runs the controller with and without the learned residual on the paper
cases and the held-out scenarios (``scenarios/heldout/``) and reports the study's error metric for both.
"""

from __future__ import annotations

import math
import shutil
import time
from dataclasses import dataclass, field

import numpy as np

from hydroarc_mj.envs.track import OBSERVATION_FIELDS, TrackEnv
from hydroarc_mj.envs.vector import TrackVectorEnv
from hydroarc_mj.experiments.compare import heldout_scenarios
from hydroarc_mj.run.cases import PAPER_CASES, get_case
from hydroarc_mj.run.result import ERROR_KEY

FEATURES = ("e", "e_rate", "qdd_des")           # per joint, what the policy weighs
FEATURE_UNITS = np.array([1e-3, 1e-2, 1.0])     # [rad, rad/s, rad/s^2]: mrad, 10 mrad/s, rad/s^2
RESIDUAL_MAX = 1.0                              # [V] the residual's bound (the valve saturates at 10 V)
BASE = "pid"                                    # the controller the residual is learned over


def features(obs: np.ndarray, n: int) -> np.ndarray:
    """(..., n, 3) the policy's features of observations (..., 8n) (:data:`FEATURES` over :data:`FEATURE_UNITS`)."""
    f = {name: obs[..., i * n:(i + 1) * n] for i, name in enumerate(OBSERVATION_FIELDS)}
    return np.stack([f["e"], f["qd"] - f["qd_des"], f["qdd_des"]], axis=-1) / FEATURE_UNITS


def act(weights: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """The residual commands [V] of policies ``weights`` (..., n, 3) on observations (..., 8n)."""
    n = weights.shape[-2]
    return np.clip(np.einsum("...jk,...jk->...j", weights, features(obs, n)), -RESIDUAL_MAX, RESIDUAL_MAX)


def episode_returns(venv: TrackVectorEnv, weights: np.ndarray, seed: int) -> np.ndarray:
    """The return of one episode per env, env i under policy weights[i], all on noise seed ``seed``."""
    obs, _ = venv.reset(seed=[seed] * venv.num_envs)
    total = np.zeros(venv.num_envs)
    running = np.ones(venv.num_envs, dtype=bool)
    while running.any():
        obs, reward, terminated, truncated, _ = venv.step(act(weights, obs) * running[:, None])
        total += np.where(running, reward, 0.0)
        running &= ~(terminated | truncated)
    return total


def centred_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks of x scaled to [-0.5, 0.5] (the strategy's fitness shaping).

    >>> centred_ranks(np.array([3.0, -1.0, 10.0]))
    array([ 0. , -0.5,  0.5])
    """
    ranks = np.empty(len(x))
    ranks[np.argsort(x)] = np.arange(len(x))
    return ranks / (len(x) - 1) - 0.5


@dataclass
class Training:
    """What :func:`train` did: the weights after each generation and the returns it saw."""

    weights: np.ndarray                 # (n, 3) the final policy
    #: per generation: its case, the return of the policy it started from and the mean and best of its candidates
    history: list = field(default_factory=list)
    episodes: int = 0
    wall_s: float = 0.0
    settings: dict = field(default_factory=dict)


def train(generations: int = 30, pairs: int = 4, sigma: float = 0.05, step: float = 0.003, seed: int = 0,
          base: str = BASE, duration: float | None = None) -> Training:
    """Train the residual policy: ``generations`` generations of ``pairs`` antithetic pairs (2 * pairs + 1
    episodes each, the policy itself the last; one vector env per paper case), perturbation scale ``sigma``
    and step ``step`` in weight units, over the controller ``base``; ``duration`` shortens the episodes
    (default: the cases' own)."""
    for name, value in (("generations", generations), ("pairs", pairs)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1; got {value!r}")
    for name, value in (("sigma", sigma), ("step", step)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a number > 0; got {value!r}")
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    cases = {name: get_case(name) if duration is None else get_case(name).override({"duration": duration})
             for name in PAPER_CASES}
    # 2 * pairs candidates and the current policy itself (its return is the learning curve)
    envs = {name: TrackVectorEnv(num_envs=2 * pairs + 1, scenario=sc, residual=base) for name, sc in cases.items()}
    n = envs[PAPER_CASES[0]].n_joints
    weights = np.zeros((n, len(FEATURES)))
    out = Training(weights, settings=dict(generations=generations, pairs=pairs, sigma=sigma, step=step, seed=seed,
                                          base=base, duration=duration))
    for g in range(generations):
        case = PAPER_CASES[g % len(PAPER_CASES)]
        eps = rng.standard_normal((pairs, n, len(FEATURES)))
        candidates = weights + sigma * np.concatenate([eps, -eps, np.zeros((1, n, len(FEATURES)))])
        returns = episode_returns(envs[case], candidates, seed=int(rng.integers(2**31)))
        current, returns = returns[-1], returns[:-1]
        shaped = centred_ranks(returns)
        gradient = np.einsum("p,pjk->jk", shaped[:pairs] - shaped[pairs:], eps) / (2 * pairs * sigma)
        weights = weights + step * gradient
        out.history.append(dict(generation=g, case=case, policy_return=float(current),
                                mean_return=float(returns.mean()), best_return=float(returns.max())))
        out.episodes += 2 * pairs + 1
    for venv in envs.values():
        venv.close()
    out.weights, out.wall_s = weights, time.perf_counter() - t0
    return out


def run_with_policy(scenario, weights: np.ndarray | None, base: str = BASE):
    """The RunResult of ``base`` on ``scenario`` with the residual policy (None: without one)."""
    env = TrackEnv(scenario, residual=base)
    obs, _ = env.reset()
    while True:
        action = np.zeros(env.n_joints) if weights is None else act(weights, obs)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            return env.result()


def before_after(weights: np.ndarray, base: str = BASE, duration: float | None = None) -> list[dict]:
    """Per scenario (the paper's cases, then the held-out ones): max|e| after the settling time per joint
    [mrad] of ``base`` alone and with the residual policy (``duration``: shorter runs)."""
    scenarios = [("training", name, get_case(name)) for name in PAPER_CASES]
    scenarios += [("held out", name, sc) for name, sc in heldout_scenarios().items()]
    rows = []
    for split, name, sc in scenarios:
        sc = sc if duration is None else sc.override({"duration": duration})
        before, after = run_with_policy(sc, None, base), run_with_policy(sc, weights, base)
        row = dict(split=split, scenario=name)
        for label, r in (("before", before), ("after", after)):
            m = r.metrics()
            row[label] = [1e3 * v for v in m[ERROR_KEY]] if not r.diverged else None
            row[f"{label}_failure"] = None if r.failure is None else r.failure.text
        rows.append(row)
    return rows


def table(rows: list[dict], joints: tuple[str, ...]) -> str:
    """The before/after rows as a Markdown table."""
    head = ", ".join(joints)
    lines = [f"| split | scenario | {BASE} alone: max\\|e\\| {head} [mrad] | with the residual | "
             "change (geometric mean) |", "|---|---|---|---|---|"]
    fmt = lambda v: "failed" if v is None else ", ".join(f"{x:.3g}" for x in v)
    for r in rows:
        change = "n/a"
        if r["before"] is not None and r["after"] is not None:
            ratio = math.exp(np.mean(np.log(np.maximum(r["after"], 1e-9) / np.maximum(r["before"], 1e-9))))
            change = f"{ratio - 1:+.1%}"
        lines.append(f"| {r['split']} | {r['scenario']} | {fmt(r['before'])} | {fmt(r['after'])} | {change} |")
    return "\n".join(lines) + "\n"


def baseline_returns(base: str = BASE, duration: float | None = None) -> dict:
    """Per paper case, the return of an episode of ``base`` alone (zero residual) on the case's own seed."""
    out = {}
    for name in PAPER_CASES:
        sc = get_case(name) if duration is None else get_case(name).override({"duration": duration})
        venv = TrackVectorEnv(num_envs=1, scenario=sc, residual=base)
        out[name] = float(episode_returns(venv, np.zeros((1, venv.n_joints, len(FEATURES))), sc.seed)[0])
        venv.close()
    return out


DOCS_BLOCK = "residual-table"


def run_training(out, generations: int = 30, pairs: int = 4, sigma: float = 0.05, step: float = 0.003,
                 seed: int = 0, docs=None, duration: float | None = None) -> dict:
    """Train (:func:`train`), compare before and after (:func:`before_after`) and write into the folder
    ``out``: residual.json (settings, history, weights, the comparison), residual.md (the table) and
    residual_curve.png (:func:`~hydroarc_mj.reports.figures.learning_curve`); ``duration`` shortens every
    episode and run (for trying it out: the settling metric needs more than 0.5 s); with ``docs`` (a folder), the
    table also into the ``residual-table`` block of its README.md and docs/*.md, and the figure into its docs/."""
    import json
    from pathlib import Path

    from hydroarc_mj.reports.docs_tables import check_block, write_block
    from hydroarc_mj.reports.figures import learning_curve

    if docs is not None:
        check_block(Path(docs), DOCS_BLOCK)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    baseline = baseline_returns(duration=duration)
    trained = train(generations, pairs, sigma, step, seed, duration=duration)
    t0 = time.perf_counter()
    rows = before_after(trained.weights, duration=duration)
    joints = TrackEnv(get_case(PAPER_CASES[0])).joint_names
    text = table(rows, joints)
    shorter = "" if duration is None else f", episodes and runs cut to {duration:g} s"
    note = (f"{generations} generations x {2 * pairs + 1} episodes{shorter} ({trained.episodes} episodes, "
            f"{trained.wall_s:.0f} s on this machine), sigma {sigma:g}, step {step:g}, seed {seed}; written by "
            f"`hydroarc train-residual`")
    record = dict(settings=trained.settings, features=list(FEATURES), feature_units=FEATURE_UNITS.tolist(),
                  residual_max_V=RESIDUAL_MAX, weights=trained.weights.tolist(), history=trained.history,
                  baseline_returns=baseline, episodes=trained.episodes, train_wall_s=trained.wall_s,
                  compare_wall_s=time.perf_counter() - t0, rows=rows)
    (out / "residual.json").write_text(json.dumps(record, indent=1))
    (out / "residual.md").write_text(text + "\n" + note + "\n")
    learning_curve(trained.history, out / "residual_curve.png", baseline)
    if docs is not None:
        write_block(Path(docs), DOCS_BLOCK, text + "\n" + note + "\n")
        if (Path(docs) / "docs").is_dir():    # the figure docs/envs.md shows
            shutil.copyfile(out / "residual_curve.png", Path(docs) / "docs" / "residual_curve.png")
    return record
