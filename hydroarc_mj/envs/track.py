"""A Gymnasium environment: track a scenario's reference motion with the valve commands.

:class:`TrackEnv` is one scenario (:mod:`hydroarc_mj.run.scenario`: the machine, payload, motion, sensor
noise, plant effects, disturbance) as an episode. Each action is held for ``1 / action_rate`` seconds,
over which the compiled loop (:mod:`hydroarc_mj.run.loop`) runs the controller samples at the scenario's
rate and the plant steps at its own; the loop's arithmetic is that of every other run
(:class:`~hydroarc_mj.run.episode.Episode`). Spaces, reward and episode ends: docs/envs.md.

* observation: :data:`OBSERVATION_FIELDS`, each one value per joint, concatenated field by field: what
  the sensors read (q, qd, P1, P2 with the scenario's noise, as the controllers read them), the
  reference sample (q_d and its first two derivatives) and the measured tracking error q - q_d; clipped
  to the Box (:func:`observation_bounds`).
* action: valve commands [V], Box(-u_max, u_max) per joint; the plant saturates the total command at
  +-u_max. With ``residual="<controller>"`` that controller runs inside and the action is added to its
  command: a zero action gives the controller's own run of the scenario, bit for bit.
* reward: minus the weighted mean absolute tracking error over the action's samples [mrad, summed over
  joints], the weighted valve effort (mean of sum (u / u_max)^2) and, on termination, a weight per action
  left; each term is in ``info``.
"""

from __future__ import annotations

import math
import time
from os import PathLike
from typing import NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hydroarc_mj.arm.native import timers_off
from hydroarc_mj.arm.plant import HydraulicArm
from hydroarc_mj.control import registry
from hydroarc_mj.control.controller import NoCommand, nominal_model
from hydroarc_mj.envs import kernels
from hydroarc_mj.run import loop
from hydroarc_mj.run.build import scenario_controller, scenario_plant
from hydroarc_mj.run.cases import get_case
from hydroarc_mj.run.episode import Episode, start
from hydroarc_mj.run.motion import reference_eval
from hydroarc_mj.run.result import RunResult
from hydroarc_mj.run.scenario import Scenario, load_scenario, to_toml_data

#: the observation's fields, each n values (one per joint), in this order
OBSERVATION_FIELDS = ("q", "qd", "P1", "P2", "q_des", "qd_des", "qdd_des", "e")
#: the reward's terms and their default weights (docs/envs.md)
REWARD_WEIGHTS = {"tracking": 1.0, "effort": 0.1, "termination": 100.0}
Q_MARGIN = 0.1               # [rad] the angle fields' bounds beyond the joint range (end-stop overshoot, noise)
QD_BOUND = 2 * math.pi       # [rad/s] the joint velocity bound (a joint under its valve is far slower)
P_BOUNDS = (-0.1, 2.0)       # the pressure bounds as fractions of the supply pressure (noise; transients)
RENDER_CAMERAS = ("machine", "arm")   # the scene's camera that render() uses, the first one it has


def resolve_scenario(scenario, machine: str = "arm") -> Scenario:
    """The scenario an environment runs: a Scenario, a scenario file's path, or None (the machine's no-load
    case: the paper's case 1 on the arm). Bad input is a ValueError naming ``scenario``."""
    if scenario is None:
        return get_case("no_load", machine)
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str | PathLike):
        try:
            return load_scenario(scenario)
        except ValueError as exc:
            raise ValueError(f"scenario: {exc}") from None
    raise ValueError(f"scenario must be a Scenario, a scenario file's path or None; got {type(scenario).__name__}")


def samples_per_action(action_rate, control_dt: float) -> int:
    """The controller samples one action is held for, or a ValueError naming ``action_rate``."""
    try:
        rate = float(action_rate)
    except (TypeError, ValueError):
        raise ValueError(f"action_rate must be a number [Hz]; got {action_rate!r}") from None
    m = 1.0 / (rate * control_dt) if math.isfinite(rate) and rate > 0 else math.nan
    if not (math.isfinite(m) and m >= 1 - 1e-9 and abs(m - round(m)) < 1e-9):
        raise ValueError(f"action_rate must divide the controller rate {1 / control_dt:g} Hz (whose period is a "
                         f"whole number of plant steps): {1 / control_dt:g} / action_rate a whole number >= 1; "
                         f"got {action_rate!r} Hz")
    return int(round(m))


def check_reward_weights(weights) -> dict:
    """The default weights with ``weights`` in place, or a ValueError naming the term."""
    out = dict(REWARD_WEIGHTS)
    if weights is None:
        return out
    if not isinstance(weights, dict):
        raise ValueError(f"reward_weights must be a dict of {sorted(REWARD_WEIGHTS)}; got {type(weights).__name__}")
    for key, value in weights.items():
        if key not in REWARD_WEIGHTS:
            raise ValueError(f"reward_weights: unknown term {key!r}; the terms are {sorted(REWARD_WEIGHTS)}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"reward_weights.{key} must be a number >= 0; got {value!r}") from None
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"reward_weights.{key} must be a finite number >= 0; got {value!r}")
        out[key] = v
    return out


def residual_controller(residual) -> str | None:
    """The name of the controller a residual env runs inside, or a ValueError naming ``residual``."""
    if residual is None:
        return None
    names = registry.names()
    if not isinstance(residual, str) or residual not in names:
        raise ValueError(f"residual: unknown controller {residual!r}; registered: {list(names)} (or None)")
    return residual


def reference_table(motion, n: int, control_dt: float, n_joints: int) -> np.ndarray:
    """(n, 4, joints) the reference at every controller sample (what the loop evaluates there)."""
    out = np.empty((n, 4, n_joints))
    args = motion.args()
    for k in range(n):
        reference_eval(k * control_dt, *args, out[k])
    return out


def observation_bounds(joint_range: np.ndarray, Ps: float, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the observation: the angles within the joint range widened by Q_MARGIN, the velocity
    within +-QD_BOUND, the pressures within P_BOUNDS of the supply, the reference's derivatives within
    1.5 times their largest value along the motion, the error within the angles' span."""
    lo, hi = joint_range[:, 0] - Q_MARGIN, joint_range[:, 1] + Q_MARGIN
    n = lo.shape[0]
    qd = np.full(n, QD_BOUND)
    p_lo, p_hi = np.full(n, P_BOUNDS[0] * Ps), np.full(n, P_BOUNDS[1] * Ps)
    d1 = 1.5 * np.abs(reference[:, 1]).max(axis=0) + 1e-3
    d2 = 1.5 * np.abs(reference[:, 2]).max(axis=0) + 1e-3
    span = hi - lo
    low = np.concatenate([lo, -qd, p_lo, p_lo, lo, -d1, -d2, -span])
    high = np.concatenate([hi, qd, p_hi, p_hi, hi, d1, d2, span])
    return low, high


def reward_terms(weights: dict, tracking, effort, terminated, actions_left) -> dict:
    """The reward's terms, each to be subtracted (floats, or arrays over envs): the weighted tracking error
    [mrad] and effort of an action and, where it ended the episode early, the termination weight per action
    left (``actions_left``: at least one)."""
    return {"tracking": weights["tracking"] * tracking, "effort": weights["effort"] * effort,
            "termination": weights["termination"] * actions_left * terminated}


def step_info(t, q, q_des, u, tracking, terms: dict) -> dict:
    """A step's info (docs/envs.md): the observation's time, the true angles, the reference, the applied
    command at the action's last sample, the unweighted tracking term [mrad] and each reward term (negative).
    Floats and (n,) arrays for one env, arrays over the envs for a vector env."""
    return {"t": t, "q": q, "q_des": q_des, "u": u, "tracking_error_mrad": tracking,
            **{f"reward_{name}": -value for name, value in terms.items()}}


class StepOutput(NamedTuple):
    """What the compiled step writes (:class:`~hydroarc_mj.envs.kernels.EnvRun`'s arrays)."""

    x: np.ndarray       # (4n,) the true [q, qd, P1, P2] at the end of the action
    obs: np.ndarray     # the observation there
    hit: np.ndarray     # (n,) bool: the joint reached an end of its range during the action
    res: np.ndarray     # (6,) int64: kernels.STATUS, LAST_K, CAVITATING, LAST_K1, LOGGED, HIT
    u: np.ndarray       # (n,) the law's last command
    terms: np.ndarray   # (2,) tracking [mrad] and effort, unweighted


class TrackEnv(gym.Env):
    """Track a scenario's reference motion (module docstring; docs/envs.md).

    ``scenario``: a Scenario, a scenario file or None (``machine``'s no-load case). ``action_rate`` [Hz]:
    how often an action is taken (a divisor of the scenario's controller rate). ``reward_weights``: any of
    :data:`REWARD_WEIGHTS`. ``residual``: a registered controller that runs inside, the action added to
    its command (its gain set and gains from the scenario's ``[controller]`` where it names that
    controller, else its default set). ``render_mode="rgb_array"`` renders the machine's camera (needs
    MuJoCo's offscreen OpenGL: MUJOCO_GL=egl).

    ``reset(seed=s)`` seeds the sensor noise with s; the first reset without a seed takes the scenario's
    seed (so a zero-action residual episode is the scenario's own run); later ones draw a seed from the
    env's generator.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, scenario: Scenario | str | PathLike | None = None, action_rate: float = 100.0,
                 reward_weights: dict | None = None, residual: str | None = None, render_mode: str | None = None,
                 machine: str = "arm"):
        self.scenario = resolve_scenario(scenario, machine)
        self.residual = residual_controller(residual)
        self.weights = check_reward_weights(reward_weights)
        self.control_dt = self.scenario.control_dt
        self.samples_per_action = samples_per_action(action_rate, self.control_dt)
        self.action_rate = 1.0 / (self.samples_per_action * self.control_dt)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}; got {render_mode!r}")
        self.render_mode = render_mode
        self.plant: HydraulicArm = scenario_plant(self.scenario)
        self.joint_names = self.plant.joint_names
        self.n_joints = nj = self.plant.n
        self.motion = self.scenario.reference_motion()
        self.nominal = nominal_model(self.scenario.nominal_params(), self.scenario.machine(),
                                     self.scenario.nominal_valve())
        self.n_samples = int(np.floor(self.motion_duration / self.control_dt + 1e-9)) + 1
        self.reference = reference_table(self.motion, self.n_samples, self.control_dt, nj)
        self.u_max = float(self.plant.params.u_max)
        self.joint_range = self.plant.joint_range
        self.joint_lo, self.joint_hi = (np.ascontiguousarray(c) for c in self.joint_range.T)
        low, high = observation_bounds(self.joint_range, float(self.plant.params.Ps), self.reference)
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self.action_space = spaces.Box(-self.u_max, self.u_max, shape=(nj,), dtype=np.float64)
        #: actions in a whole episode
        self.episode_actions = math.ceil((self.n_samples - 1) / self.samples_per_action)
        self.episode: Episode | None = None
        self._seeded_once = False
        self._renderer = None
        self._gain_set, self._options = None, {}
        self._obs = None
        self._over = False

    @property
    def motion_duration(self) -> float:
        return self.scenario.duration if self.scenario.duration is not None else self.motion.duration

    # --------------------------------------------------------------------------------------- episodes
    def controller(self):
        """(a fresh controller for an episode, its gain set, its options): the residual controller, or one
        that commands nothing."""
        if self.residual is None:
            return NoCommand(self.nominal, self.control_dt), None, {}
        return scenario_controller(self.scenario, self.residual)

    def noise_seed(self, seed: int | None) -> int:
        if seed is not None:
            return int(seed)
        if not self._seeded_once:
            return int(self.scenario.seed)
        return int(self.np_random.integers(2**63 - 1))

    def begin(self, seed: int | None = None, out: StepOutput | None = None) -> Episode:
        """A new episode at the motion's start (the plant reset, the controller fresh, the noise seeded);
        the compiled step writes into ``out`` (default: arrays of its own; a vector env hands in rows of its
        own arrays)."""
        noise_seed = self.noise_seed(seed)
        self._seeded_once = True
        ctrl, self._gain_set, self._options = self.controller()
        s = start(self.plant, ctrl, self.motion, self.motion_duration, self.control_dt, self.scenario.noise_model(),
                  noise_seed, self.scenario.disturbance_torque())
        ep = self.episode = Episode(self.plant, ctrl, self.motion, control_dt=self.control_dt, begun=s)
        bound = loop.bind(ep.kernel, ep.native, ep.run, ep.log)   # one action a call: the run bound once
        self.steps = kernels.compiled_steps(bound)
        nj = self.n_joints
        self.out = out if out is not None else StepOutput(
            np.zeros(4 * nj), np.zeros(self.observation_space.shape), np.zeros(nj, np.bool_), np.zeros(6, np.int64),
            np.zeros(nj), np.zeros(2))
        space = self.observation_space
        #: the episode as the compiled step takes it (it writes into :attr:`out`)
        self.env_run = self.steps.make(bound.bound, self.reference, space.low, space.high, self.joint_lo,
                                       self.joint_hi, self.u_max, *self.out)
        return ep

    def reset(self, *, seed: int | None = None, options: dict | None = None, out: StepOutput | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset options: none are taken; got {sorted(options)}")
        ep = self.begin(seed, out)
        self._over = False
        nat, x = ep.native, self.out.x
        kernels.observe(nat.sensordata, nat.act, nat.sensor_idx, nat.act_idx, ep.run.noise, 0, self.reference,
                        self.observation_space.low, self.observation_space.high, x, self.out.obs)
        self._obs = self.out.obs.copy()
        return self._obs.copy(), self.info(ep, 0, x, {"tracking": 0.0, "effort": 0.0, "termination": 0.0})

    def step(self, action):
        ep = self.episode
        if ep is None:
            raise RuntimeError("call reset() before step()")
        if self._over:
            raise RuntimeError("the episode has ended: call reset()")
        du = self.check_action(action)
        k0 = ep.k
        t0 = time.perf_counter()
        with timers_off():
            self.steps.step(self.env_run, k0, k0 + self.samples_per_action, du)
        ep.wall_time += time.perf_counter() - t0
        return self.outcome(k0)

    def check_action(self, action) -> np.ndarray:
        """The action as a (n,) float array, or a ValueError naming it."""
        if type(action) is np.ndarray and action.dtype == np.float64 and action.shape == (self.n_joints,) \
                and math.isfinite(action.sum()):
            return action          # what a policy hands in: nothing to convert (the step only reads it)
        try:
            du = np.array(action, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise ValueError(f"action must be {self.n_joints} valve commands [V]; got {action!r}") from None
        if du.shape != (self.n_joints,):
            raise ValueError(f"action must have shape ({self.n_joints},) ({', '.join(self.joint_names)} volts); "
                             f"got {np.shape(action)}")
        if not np.all(np.isfinite(du)):
            raise ValueError(f"action must be finite; got {du.tolist()}")
        return du

    def outcome(self, k0: int):
        """(observation, reward, terminated, truncated, info) of the action whose compiled step
        (:func:`~hydroarc_mj.envs.kernels.env_step`) ran from sample k0 and wrote into :attr:`out`."""
        ep, out = self.episode, self.out
        status, last_k, cav, last_k1, _, hit = out.res.tolist()
        tracking, effort = out.terms.tolist()
        ep.settle(status, last_k, cav, out.u.copy(), last_k1)
        diverged = status != loop.OK
        if diverged:   # the state is no longer finite: the last observation stands
            obs = self._obs.copy()
        else:
            obs = self._obs = out.obs.copy()
        k_end = min(ep.k, ep.n - 1)
        terminated = diverged or hit == 1
        truncated = not terminated and ep.k >= ep.n
        left = max(self.episode_actions - -(-k_end // self.samples_per_action), 1)
        terms = reward_terms(self.weights, tracking, effort, terminated, left)

        info = self.info(ep, k_end, out.x, terms, tracking)
        if hit:
            info["end_stop"] = [self.joint_names[i] for i in np.flatnonzero(out.hit)]
        if ep.failure is not None:
            info["failure"] = ep.failure.text
        self._over = terminated or truncated
        return obs, -sum(terms.values()), terminated, truncated, info

    def actions_left(self, k):
        """The actions an episode has left after sample k, at least one (an array of k gives an array)."""
        return np.maximum(self.episode_actions - -(-np.asarray(k) // self.samples_per_action), 1)

    def info(self, ep: Episode, k: int, x: np.ndarray, terms: dict, tracking_error: float = 0.0) -> dict:
        """What a step or reset reports besides the observation (docs/envs.md): x is the true state at sample k."""
        u = ep.log.block[ep.k - 1, kernels.U_ROW].copy() if ep.k else np.zeros(self.n_joints)
        return step_info(k * self.control_dt, x[:self.n_joints].copy(), self.reference[k, 0].copy(), u,
                         tracking_error, terms)

    def result(self) -> RunResult:
        """The episode so far as a run's result (the arrays every report reads; the whole run once it ended)."""
        if self.episode is None:
            raise RuntimeError("no episode yet: call reset()")
        return self.episode.result(self.scenario.name, self._gain_set, to_toml_data(self._options))

    # --------------------------------------------------------------------------------------- rendering
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        import mujoco

        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.plant.model, 480, 640)
            except Exception as exc:   # no OpenGL context (MUJOCO_GL unset or no EGL/OSMesa here)
                raise RuntimeError(f"render_mode='rgb_array' needs MuJoCo's offscreen OpenGL (MUJOCO_GL=egl): {exc}") \
                    from exc
        m = self.plant.model
        cams = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name) for name in RENDER_CAMERAS]
        cam = next((c for c in cams if c >= 0), -1)
        self._renderer.update_scene(self.plant.data, camera=cam)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

