"""The compiled part of an environment's step: the bound run advanced by one action, the observation and
the reward's terms, in one GIL-free call per env (:func:`env_step`) or one for all of a vector env's envs
on numba's threads (:func:`env_step_batch`). Both envs run these, so a vector env's env i is a single env.

The vector env's threads are numba's (its ``parallel`` loops): on Linux its OpenMP layer, which takes
parallel calls from several Python threads at once; numba's own fallback layer (``workqueue``, where
neither OpenMP nor TBB is found) does not, and aborts the process if two threads step vector envs at
the same moment.
"""

from __future__ import annotations

import threading
import types as pytypes
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange, types
from numba.experimental import structref

from hydroarc_mj.run import loop
from hydroarc_mj.run.loop import LOG_ROWS

ERROR_UNIT = 1e-3            # [rad] the tracking term's unit (mrad)
Q_ROW, Q_DES_ROW, U_ROW = LOG_ROWS.index("q"), LOG_ROWS.index("q_des"), LOG_ROWS.index("u")
STATUS, LAST_K, CAVITATING, LAST_K1, LOGGED, HIT = range(6)   # the entries of EnvRun.res (HIT: any joint hit)


@njit(cache=True)
def observe(sensordata, act, sensor_idx, act_idx, noise, k, reference, low, high, x, obs):
    """Write the true state [q, qd, P1, P2] now into x and the observation at sample k into obs (the
    fields of :data:`hydroarc_mj.envs.track.OBSERVATION_FIELDS`: x plus noise row k, the reference at k,
    the measured error; clipped to [low, high])."""
    nj = x.shape[0] // 4
    for i in range(2 * nj):
        x[i] = sensordata[sensor_idx[i]]
        x[2 * nj + i] = act[act_idx[i]]
    noisy = noise.shape[0] > 0
    for i in range(4 * nj):
        obs[i] = x[i] + noise[k, i] if noisy else x[i]
    for i in range(nj):
        obs[4 * nj + i] = reference[k, 0, i]
        obs[5 * nj + i] = reference[k, 1, i]
        obs[6 * nj + i] = reference[k, 2, i]
        obs[7 * nj + i] = obs[i] - reference[k, 0, i]
    for i in range(obs.shape[0]):
        obs[i] = min(max(obs[i], low[i]), high[i])


@njit(cache=True)
def step_terms(block, k0, k1, x_end, q_des_end, lo, hi, u_max, hit):
    """(tracking [mrad], effort) of the action that ran samples k0 .. k1 - 1 of the log block: the mean over
    the states it led to (samples k0 + 1 .. k1 - 1 and the end state x_end) of sum |q - q_d|, and the mean
    over its samples of sum (u / u_max)^2; hit[i] set where joint i reached its range's end in any of them."""
    nj = hit.shape[0]
    err = 0.0
    for i in range(nj):
        err += abs(x_end[i] - q_des_end[i])
        if not lo[i] < x_end[i] < hi[i]:
            hit[i] = True
    effort = 0.0
    for k in range(k0, k1):
        for i in range(nj):
            q = block[k, Q_ROW, i]
            if k > k0:
                err += abs(q - block[k, Q_DES_ROW, i])
            if not lo[i] < q < hi[i]:
                hit[i] = True
            effort += (block[k, U_ROW, i] / u_max) ** 2
    return err / max(k1 - k0, 1) / ERROR_UNIT, effort / max(k1 - k0, 1)


@structref.register
class EnvRunType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class EnvRun(structref.StructRefProxy):
    """An env's episode as its compiled step takes it, unboxed once per episode: the bound run
    (:class:`~hydroarc_mj.run.loop.BoundLoop`), the constants of the observation and reward, and the arrays
    the step writes (x: the true state at the end; obs; hit: the joints at an end of their range; res: see
    :data:`STATUS` ..; u: the law's last command; terms: tracking and effort)."""


ENV_RUN_FIELDS = ("bound", "reference", "low", "high", "lo", "hi", "u_max", "x", "obs", "hit", "res", "u", "terms")
structref.define_proxy(EnvRun, EnvRunType, list(ENV_RUN_FIELDS))


def env_step(run, k0, k1, du):
    """One action: the bound run over samples k0 .. k1 - 1 with du added, then the last sample too where
    only it is left (logged, no plant step after it); the observation at the end (where the plant is still
    finite) and the reward's terms (:func:`step_terms`), all written into ``run``'s arrays."""
    bound = run.bound
    status, k, cav, u = bound.loop(bound.step, bound.theta, bound.plant, bound.run, bound.args, bound.state,
                                   bound.log, k0, k1, du)
    n = bound.run.n
    last_k1 = k1
    logged = loop.samples_logged(status, k, k1, n)
    if status == loop.OK and logged == n - 1:
        status, k, cav2, u = bound.loop(bound.step, bound.theta, bound.plant, bound.run, bound.args, bound.state,
                                        bound.log, n - 1, n, du)
        cav += cav2
        last_k1 = n
        logged = loop.samples_logged(status, k, n, n)
    k_end = min(logged, n - 1)
    hit, x = run.hit, run.x
    nj = hit.shape[0]
    block = bound.log.block
    if status == loop.OK:
        p = bound.plant
        observe(p.sensordata, p.act, p.sensor_idx, p.act_idx, bound.run.noise, k_end, run.reference, run.low,
                run.high, x, run.obs)
    else:
        for i in range(nj):
            x[i] = block[max(logged - 1, 0), Q_ROW, i]
    for i in range(nj):
        hit[i] = False
    tracking, effort = step_terms(block, k0, logged, x, run.reference[k_end, 0], run.lo, run.hi, run.u_max, hit)
    run.terms[0], run.terms[1] = tracking, effort
    res = run.res
    res[0], res[1], res[2], res[3], res[4] = status, k, cav, last_k1, logged
    res[5] = 0
    for i in range(nj):
        if hit[i]:
            res[5] = 1
    for i in range(min(u.shape[0], run.u.shape[0])):
        run.u[i] = u[i]


def env_step_batch(runs, k0, k1, du):
    """:func:`env_step` of every env of a typed list of env runs (env i over k0[i] .. k1[i] - 1 with du[i]),
    spread over numba's threads (as many as ``numba.set_num_threads`` set for the calling thread); an env
    with k0[i] >= k1[i] is left alone."""
    for j in prange(len(runs)):
        i = np.int64(j)
        if k0[i] < k1[i]:
            env_step(runs[i], k0[i], k1[i], du[i])


def make_env_run(bound, reference, low, high, lo, hi, u_max, x, obs, hit, res, u, terms):
    return EnvRun(bound, reference, low, high, lo, hi, u_max, x, obs, hit, res, u, terms)


_compiled: dict = {}
_lock = threading.Lock()


class EnvSteps(NamedTuple):
    """The compiled functions of one law's env runs."""

    make: object    # make(bound, reference, low, high, lo, hi, u_max, x, obs, hit, res, u, terms) -> EnvRun
    step: object    # env_step(run, k0, k1, du)
    batch: object   # env_step_batch(runs, k0, k1, du)


def compiled_steps(bound: loop.Bound) -> EnvSteps:
    """The env functions compiled for this bound run's type (per law, cached on disk like the loop)."""
    key = numba.typeof(bound.bound)
    with _lock:
        fns = _compiled.get(key)
        if fns is None:
            make = njit(cache=True)(loop.law_copy(bound.law, make_env_run))
            step = njit(cache=True, nogil=True)(loop.law_copy(bound.law, env_step))
            batch_globals = dict(env_step_batch.__globals__, env_step=step)
            batch_py = pytypes.FunctionType(env_step_batch.__code__, batch_globals, env_step_batch.__name__)
            batch = njit(cache=True, nogil=True, parallel=True)(loop.law_copy(bound.law, batch_py))
            fns = _compiled[key] = EnvSteps(make, step, batch)
        return fns
