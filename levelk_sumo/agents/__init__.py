"""RL agent: SB3 DQN with double Q, prioritized replay and a per-vehicle dueling network.

The names below are loaded on first use (PEP 562): importing ``levelk_sumo.agents`` or one of its
light modules (``store``, ``schedules``) does not import torch or stable-baselines3, so that the
command line starts quickly; ``from levelk_sumo.agents import LevelKDQN`` imports them as before.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: Each public name and the module of this package that defines it.
_LAZY = {
    "LevelKDQN": "dqn",
    "OverlappedUpdatesVecEnv": "dqn",
    "DuelingQNetwork": "networks",
    "LevelKDQNPolicy": "networks",
    "PerVehicleExtractor": "networks",
    "default_policy_kwargs": "networks",
    "PrioritizedReplayBuffer": "per_buffer",
    "PrioritizedReplayBufferSamples": "per_buffer",
    "SumTree": "per_buffer",
}

__all__ = [
    "DuelingQNetwork",
    "LevelKDQN",
    "OverlappedUpdatesVecEnv",
    "LevelKDQNPolicy",
    "PerVehicleExtractor",
    "PrioritizedReplayBuffer",
    "PrioritizedReplayBufferSamples",
    "SumTree",
    "default_policy_kwargs",
]

if TYPE_CHECKING:  # for type checkers and IDEs only: at run time these load on first use
    from levelk_sumo.agents.dqn import LevelKDQN, OverlappedUpdatesVecEnv
    from levelk_sumo.agents.networks import (
        DuelingQNetwork,
        LevelKDQNPolicy,
        PerVehicleExtractor,
        default_policy_kwargs,
    )
    from levelk_sumo.agents.per_buffer import PrioritizedReplayBuffer, PrioritizedReplayBufferSamples, SumTree


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # looked up once
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
