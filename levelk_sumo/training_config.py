"""The typed config of a training run, beside the env's (:mod:`levelk_sumo.config`): ``TrainConfig`` (one level's
run: its budget, evaluations, checkpoints and the choice of the shipped model) and ``AgentParams`` (LevelKDQN's
hyper-parameters, docs/model.md section 7), filled from ``configs/train/*.yaml`` and ``--set`` overrides like every
config.  :mod:`levelk_sumo.training.trainer` re-exports both names (they were defined there).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from levelk_sumo.config import SAFETY_MODES, EnvConfig, from_dict
from levelk_sumo.errors import ConfigError
from levelk_sumo.rules import SELECTION_SEED, TRAINING_EVAL_SEED, check_level
from levelk_sumo.schema import migrate


@dataclass(frozen=True)
class AgentParams:
    """LevelKDQN hyper-parameters (docs/model.md section 7)."""

    learning_rate: float = 2.5e-4
    learning_rate_final: float | None = None  # if set: linear decay from learning_rate to this over the run
    gamma: float = 0.95  # at a 0.5 s decision period
    batch_size: int = 32
    buffer_size: int = 400_000
    learning_starts: int = 5_000  # env steps before the first update
    train_freq: int = 4  # transitions (all envs together) per gradient update
    gradient_steps: int = 1
    n_steps: int = 1  # n-step returns (with or without prioritized replay)
    target_update_interval: int = 5_000  # env steps
    exploration_fraction: float = 0.3  # of the run, epsilon initial -> final
    exploration_initial_eps: float = 1.0  # a warm-started level may start lower
    exploration_final_eps: float = 0.01
    max_grad_norm: float = 10.0
    double_q: bool = True
    prioritized_replay: bool = True
    dueling: bool = True
    per_alpha: float = 0.6
    per_beta0: float = 0.4
    overlap_updates: bool = False  # gradient steps run while the env processes step (both cores busy)
    slot_hidden: tuple[int, ...] = (32, 32)
    ego_hidden: tuple[int, ...] = (32,)
    extractor_out: int = 64
    net_arch: tuple[int, ...] = (64,)
    # "mask": the agent acts on the safety layer's masks (greedy, exploration, the double-Q target; docs/model.md
    # section 12) and the training env computes them (env.safety.mode is set to mask); "none": the shipped levels
    safety: str = "none"


@dataclass(frozen=True)
class TrainConfig:
    """One level's training run."""

    level: int = 1
    total_timesteps: int = 500_000  # env interactions (decisions), all env processes together
    n_envs: int = 2  # env processes (libsumo allows one simulation per process)
    seed: int = (
        0  # the training seed: network init, exploration and the training episodes (see env_seed_base)
    )
    eval_every: int = 25_000  # env interactions between evaluations
    eval_episodes: int = 60
    eval_n_cars: int = 50
    eval_seed: int = (
        TRAINING_EVAL_SEED  # evaluation episodes use seeds eval_seed + i: the same at every evaluation
    )
    checkpoint_every: int = 50_000
    warm_start: bool = True  # start from level k-2 (same task) where it exists; levels 1 and 2 start fresh
    train_end_at_success: bool = (
        False  # training episodes go on to the passing reward (see TaskParams.end_at_success)
    )
    progress_bar: bool = True
    ship: str = "best"  # "best": the best of the kept models (see below); "last": the final one
    ship_candidates: int = 5  # models of the best periodic evaluations kept for the final choice
    select_episodes: int = (
        300  # validation episodes per kept model for the final choice (0: best periodic evaluation)
    )
    select_seed: int = (
        SELECTION_SEED  # validation episodes use seeds select_seed + i (evaluate-level: EVALUATION_SEED + i)
    )
    agent: AgentParams = field(default_factory=AgentParams)
    env: EnvConfig = field(default_factory=EnvConfig)

    def validate(self) -> TrainConfig:
        check_level(self.level)
        if self.ship not in ("best", "last"):
            raise ConfigError(f"ship must be 'best' or 'last', got {self.ship!r}")
        for name in (
            "total_timesteps",
            "n_envs",
            "eval_every",
            "eval_episodes",
            "checkpoint_every",
            "ship_candidates",
        ):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.select_episodes < 0:
            raise ConfigError(f"select_episodes must be >= 0, got {self.select_episodes}")
        a = self.agent
        if not a.learning_rate > 0 or (
            a.learning_rate_final is not None and not 0 <= a.learning_rate_final <= a.learning_rate
        ):
            raise ConfigError(
                f"learning rates must satisfy 0 < learning_rate ({a.learning_rate}) and "
                f"0 <= learning_rate_final ({a.learning_rate_final}) <= learning_rate"
            )
        if not 0 <= a.exploration_final_eps <= a.exploration_initial_eps <= 1:
            raise ConfigError(
                f"exploration must satisfy 0 <= exploration_final_eps ({a.exploration_final_eps}) <= "
                f"exploration_initial_eps ({a.exploration_initial_eps}) <= 1"
            )
        if not 0 < a.gamma <= 1:
            raise ConfigError(f"agent.gamma must be in (0, 1], got {a.gamma}")
        if a.safety not in SAFETY_MODES:
            raise ConfigError(f"agent.safety must be one of {list(SAFETY_MODES)}, got {a.safety!r}")
        if a.safety == "mask" and not a.prioritized_replay and a.n_steps > 1:
            raise ConfigError("agent.safety=mask with agent.n_steps > 1 needs agent.prioritized_replay=true")
        self.env.validate()
        return self


def recorded_train_config(record: Mapping[str, Any], source: str | Path | None = None) -> TrainConfig:
    """The TrainConfig a run or a policy recorded (its ``config.yaml``, its metadata's ``config``), brought to
    the current schema (:func:`levelk_sumo.schema.migrate`); the fields added since are at their defaults."""
    return from_dict(TrainConfig, migrate(record, "train_config", source))
