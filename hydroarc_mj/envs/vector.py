"""N copies of :class:`~hydroarc_mj.envs.track.TrackEnv` stepped together: one compiled, GIL-free call
advances all N plants by an action on numba's threads (:func:`hydroarc_mj.envs.kernels.env_step_batch`),
in parallel on threads, not processes.

Gymnasium 1.x semantics: ``reset(seed=s)`` seeds env i with s + i (a list seeds each), as
``SyncVectorEnv`` does, so env i equals a single env reset with that seed; autoreset is "next step"
(an env that ended returns its final observation, and on the following ``step`` it is reset, its action
ignored, reward 0, neither terminated nor truncated).
"""

from __future__ import annotations

import time

import numba
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import typed

from hydroarc_mj.arm.native import timers_off
from hydroarc_mj.envs import kernels
from hydroarc_mj.envs.track import StepOutput, TrackEnv, reward_terms, step_info
from hydroarc_mj.run import loop


class TrackVectorEnv(VectorEnv):
    """``num_envs`` TrackEnvs of one scenario (the keyword arguments are TrackEnv's), advanced on
    ``threads`` of numba's threads (default: all of them, ``NUMBA_NUM_THREADS``: the machine's cores; at
    most num_envs)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, threads: int | None = None, **kwargs):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1; got {num_envs!r}")
        if kwargs.get("render_mode") is not None:
            raise ValueError("render_mode: the vector env does not render; render a single TrackEnv")
        kwargs.pop("render_mode", None)
        self.num_envs = int(num_envs)
        first = TrackEnv(**kwargs)
        self.envs = [first] + [TrackEnv(scenario=first.scenario, **{k: v for k, v in kwargs.items()
                                                                    if k != "scenario"})
                               for _ in range(self.num_envs - 1)]
        pool = numba.config.NUMBA_NUM_THREADS
        if threads is None:
            threads = min(self.num_envs, pool)
        if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or not 1 <= threads <= pool:
            raise ValueError(f"threads must be an integer in [1, {pool}] (numba's threads: NUMBA_NUM_THREADS); "
                             f"got {threads!r}")
        self.threads = min(int(threads), self.num_envs)
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, self.num_envs)
        self.action_space = batch_space(first.action_space, self.num_envs)
        self.n_joints = first.n_joints
        self._runs = None
        nj, dim = self.n_joints, first.observation_space.shape[0]
        # what the compiled steps write: one array per field, row i env i's (StepOutput)
        self._out = StepOutput(np.zeros((self.num_envs, 4 * nj)), np.zeros((self.num_envs, dim)),
                               np.zeros((self.num_envs, nj), np.bool_), np.zeros((self.num_envs, 6), np.int64),
                               np.zeros((self.num_envs, nj)), np.zeros((self.num_envs, 2)))
        self._last_obs = np.zeros((self.num_envs, dim))
        self.samples_per_action = first.samples_per_action
        self._n_samples = first.n_samples
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._k0 = np.zeros(self.num_envs, dtype=np.int64)
        self._k1 = np.zeros(self.num_envs, dtype=np.int64)
        self.wall_time = 0.0   # [s] spent in the compiled steps

    # ------------------------------------------------------------------------------------------ episodes
    def _seeds(self, seed) -> list:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed must be an int or one seed per env ({self.num_envs}); got {len(seeds)}")
        return seeds

    def _reset_one(self, i: int, seed=None):
        env = self.envs[i]
        obs, info = env.reset(seed=seed, out=StepOutput(*(a[i] for a in self._out)))
        if self._runs is None:
            self._runs = typed.List([env.env_run] * self.num_envs)
        self._runs[i] = env.env_run
        self._needs_reset[i] = False
        self._last_obs[i] = obs
        return obs, info

    def reset(self, *, seed=None, options=None):
        if options:
            raise ValueError(f"reset options: none are taken; got {sorted(options)}")
        results = [self._reset_one(i, s) for i, s in enumerate(self._seeds(seed))]
        obs = np.stack([r[0] for r in results])
        return obs, self._batch_infos([r[1] for r in results])

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, self.n_joints):
            raise ValueError(f"actions must have shape ({self.num_envs}, {self.n_joints}); got {actions.shape}")
        du = np.ascontiguousarray(actions)
        stepping = ~self._needs_reset
        for i in np.flatnonzero(stepping):
            env = self.envs[i]
            du[i] = env.check_action(du[i])
            self._k0[i] = env.episode.k
        self._k1[:] = np.where(stepping, self._k0 + self.samples_per_action, 0)
        self._k0[~stepping] = 0
        self._advance(du)
        out = self._out
        failures, ks = {}, np.empty(self.num_envs, dtype=np.int64)
        for i in range(self.num_envs):
            ep = self.envs[i].episode
            if stepping[i]:
                status, last_k, cav, last_k1, _, _ = out.res[i].tolist()
                ep.settle(status, last_k, cav, out.u[i].copy(), last_k1)
                if ep.failure is not None:
                    failures[i] = ep.failure.text
            ks[i] = ep.k
        n = self._n_samples
        k_end = np.minimum(ks, n - 1)
        diverged = out.res[:, kernels.STATUS] != loop.OK
        hit = out.res[:, kernels.HIT] == 1
        terminated = stepping & (diverged | hit)
        truncated = stepping & ~terminated & (ks >= n)
        first = self.envs[0]
        terms = reward_terms(first.weights, out.terms[:, 0], out.terms[:, 1], terminated, first.actions_left(k_end))
        rewards = -sum(terms.values())
        fresh = stepping & ~diverged           # a diverged env's last observation stands
        self._last_obs[fresh] = out.obs[fresh]
        obs = self._last_obs.copy()
        nj = self.n_joints
        last = np.maximum(ks - 1, 0)
        u = np.stack([self.envs[i].episode.log.block[last[i], kernels.U_ROW] for i in range(self.num_envs)])
        values = step_info(k_end * first.control_dt, out.x[:, :nj].copy(), first.reference[k_end, 0], u,
                           out.terms[:, 0].copy(), terms)
        infos = {}
        for key, value in values.items():   # Gymnasium's vector info: the values and the mask of envs that have them
            infos[key], infos[f"_{key}"] = value, stepping.copy()
        stops = {i: [first.joint_names[j] for j in np.flatnonzero(out.hit[i])] for i in np.flatnonzero(stepping & hit)}
        for key, found in (("end_stop", stops), ("failure", failures)):
            if found:
                infos[key] = np.array([found.get(i) for i in range(self.num_envs)] + [None], dtype=object)[:-1]
                infos[f"_{key}"] = np.array([i in found for i in range(self.num_envs)])
        for i in np.flatnonzero(~stepping):      # the envs that ended last step start again
            obs[i], info = self._reset_one(i)
            for key, value in info.items():
                if key in infos:
                    infos[key][i] = value
                    infos[f"_{key}"][i] = True
            rewards[i] = 0.0
        self._needs_reset = terminated | truncated
        return obs, rewards, terminated, truncated, infos

    def _advance(self, du: np.ndarray) -> None:
        """The compiled step of every env that steps: one call, on ``threads`` of numba's threads."""
        batch = self.envs[0].steps.batch
        before = numba.get_num_threads()
        numba.set_num_threads(self.threads)      # (numba's setting is the calling thread's own)
        t0 = time.perf_counter()
        try:
            with timers_off():
                batch(self._runs, self._k0, self._k1, du)
        finally:
            numba.set_num_threads(before)
        self.wall_time += time.perf_counter() - t0

    def _batch_infos(self, infos: list[dict]) -> dict:
        """Gymnasium's vector info: each key an array over the envs and ``_key`` the mask of envs that have it."""
        out: dict = {}
        keys = dict.fromkeys(k for info in infos for k in info)
        for key in keys:
            have = np.array([key in info for info in infos])
            values = [info.get(key) for info in infos]
            if all(have) and all(isinstance(v, float | int | np.ndarray) and not isinstance(v, bool) for v in values):
                out[key] = np.stack([np.asarray(v, dtype=float) for v in values])
            else:
                arr = np.empty(self.num_envs, dtype=object)
                arr[:] = values
                out[key] = arr
            out[f"_{key}"] = have
        return out

    def close_extras(self, **kwargs):
        for env in self.envs:
            env.close()
