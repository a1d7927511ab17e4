"""What ``make bench`` measures of training: the throughput of LevelKDQN learning in its training envs, and
untrained stand-ins for learned levels a store does not hold (they cost what trained ones cost)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.config import EnvConfig, PopulationParams
from levelk_sumo.rules import learned_levels, task_of_level
from levelk_sumo.training.trainer import build_model, level_env_config, make_vec_env
from levelk_sumo.training_config import AgentParams, TrainConfig


def stand_in_policies(env_config: EnvConfig, seed: int = 0) -> dict[int, Any]:
    """Untrained frozen policies, with the trained ones' network, for every learned level the
    population draws: they cost exactly what trained ones cost (benchmarks, tests)."""
    from levelk_sumo.agents.store import FrozenPolicy
    from levelk_sumo.envs.merge_env import LevelKMergeEnv

    pop = env_config.population
    levels = learned_levels(pop)
    probe = LevelKMergeEnv(
        dataclasses.replace(env_config, population=PopulationParams())
    )  # spaces only; SUMO not started
    policies = {}
    for level in levels:
        model = build_model(TrainConfig(seed=seed + level), probe, PolicyStore(), Path("."))
        q_net = model.policy.q_net.eval()
        policies[level] = FrozenPolicy(
            level=level, task=task_of_level(level), q_net=q_net, obs_dim=int(probe.observation_space.shape[0])
        )
    probe.close()
    return policies


class LearningClock(BaseCallback):
    """Notes the wall clock (``perf_counter``, s) and the interactions when learning starts: at the first step
    with ``learning_starts`` interactions or more."""

    def __init__(self, learning_starts: int):
        super().__init__()
        self.learning_starts = learning_starts
        self.start: float | None = None
        self.start_steps = 0

    def _on_step(self) -> bool:
        if self.start is None and self.model.num_timesteps >= self.learning_starts:
            self.start, self.start_steps = time.perf_counter(), self.model.num_timesteps
        return True


def measure_training_throughput(
    n_envs: int = 2,
    timesteps: int = 4_000,
    learning_starts: int = 1_000,
    seed: int = 0,
    overlap_updates: bool = False,
    sumo_sync: str = "on_demand",
) -> dict:
    """Env interactions per second while LevelKDQN learns (after ``learning_starts``), for ``make bench``
    (``sumo_sync="always"``: the training envs push every pose into SUMO, the path before SUMO followed on demand)."""
    import torch

    torch.set_num_threads(1)
    config = TrainConfig(
        total_timesteps=timesteps,
        n_envs=n_envs,
        seed=seed,
        progress_bar=False,
        agent=dataclasses.replace(
            AgentParams(),
            learning_starts=learning_starts,
            buffer_size=50_000,
            overlap_updates=overlap_updates,
        ),
    )
    env_config = level_env_config(config)
    vec_env = make_vec_env(
        env_config, n_envs, seed, sumo_sync=sumo_sync, in_process=False if overlap_updates else None
    )
    clock = LearningClock(learning_starts)
    try:
        model = build_model(config, vec_env, PolicyStore(), Path("."))
        model.learn(total_timesteps=timesteps, callback=clock)
        wall = time.perf_counter() - clock.start
        steps = model.num_timesteps - clock.start_steps
    finally:
        vec_env.close()
    return {"steps_per_s": steps / wall, "steps": steps, "n_envs": n_envs, "overlap_updates": overlap_updates}
