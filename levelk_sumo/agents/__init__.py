"""RL agent: SB3 DQN with double Q, prioritized replay and a per-vehicle dueling network."""

from levelk_sumo.agents.dqn import LevelKDQN, OverlappedUpdatesVecEnv
from levelk_sumo.agents.networks import (
    DuelingQNetwork,
    LevelKDQNPolicy,
    PerVehicleExtractor,
    default_policy_kwargs,
)
from levelk_sumo.agents.per_buffer import PrioritizedReplayBuffer, PrioritizedReplayBufferSamples, SumTree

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
