"""Gymnasium environments of hydroarc's machines (docs/envs.md): importing this package registers

* ``hydroarc/Track-v0``: the paper arm tracking a scenario's motion (default: the paper's case 1);
* ``hydroarc/ExcavatorTrack-v0``: the same on the excavator (default: its no-load case).

``gymnasium.make(id, scenario=..., action_rate=..., reward_weights=..., residual=...)`` builds a
:class:`~hydroarc_mj.envs.track.TrackEnv`; ``gymnasium.make_vec(id, num_envs=N,
vectorization_mode="vector_entry_point")`` a :class:`~hydroarc_mj.envs.vector.TrackVectorEnv`, which
steps its N plants in compiled, GIL-free calls on threads.
"""

from __future__ import annotations

import gymnasium

from hydroarc_mj.envs.track import TrackEnv
from hydroarc_mj.envs.vector import TrackVectorEnv

#: id -> the machine whose no-load case is the default scenario
ENV_IDS = {"hydroarc/Track-v0": "arm", "hydroarc/ExcavatorTrack-v0": "excavator"}

for _id, _machine in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point="hydroarc_mj.envs.track:TrackEnv",
                           vector_entry_point="hydroarc_mj.envs.vector:TrackVectorEnv",
                           kwargs={"machine": _machine}, disable_env_checker=False)

__all__ = ["ENV_IDS", "TrackEnv", "TrackVectorEnv"]
