"""The policy store: one folder per trained level, and frozen policies loaded from it.

``policies/level<k>/`` holds ``model.zip`` (the SB3 model, no replay buffer) and
``metadata.json`` (level, task, resolved training config, timesteps, wall time, git
revision, evaluation history).  A frozen policy maps a batch of observations to greedy
actions with one forward pass; it drives background cars and evaluation egos alike.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from levelk_sumo.config import EnvConfig
from levelk_sumo.errors import PolicyError
from levelk_sumo.resources import shipped_policies
from levelk_sumo.rules import check_level, learned_levels, task_of_level


@dataclass
class FrozenPolicy:
    """A trained Q-network in inference mode: ``act(observations) -> greedy actions``."""

    level: int
    task: str
    q_net: Any  # torch.nn.Module mapping (M, obs_dim) -> (M, n_actions)
    obs_dim: int

    def act(self, observations: np.ndarray) -> np.ndarray:
        import torch

        obs = np.asarray(observations, dtype=np.float32)
        if obs.ndim == 1:
            obs = obs[None]
        if obs.shape[1] != self.obs_dim:
            raise PolicyError(f"level-{self.level} policy expects observations of size {self.obs_dim}, got {obs.shape[1]}")
        with torch.no_grad():
            q = self.q_net(torch.from_numpy(obs))
        return q.argmax(dim=1).numpy()

    def __call__(self, observation: np.ndarray) -> int:
        """Single-observation form, as an ego controller."""
        return int(self.act(observation)[0])


class PolicyStore:
    """Folder of trained levels (default ``policies/`` in the repository)."""

    def __init__(self, root: str | Path | None = None):
        self.root = Path(root) if root is not None else shipped_policies()

    def level_dir(self, level: int) -> Path:
        return self.root / f"level{check_level(level)}"

    def has(self, level: int) -> bool:
        return (self.level_dir(level) / "model.zip").is_file()

    def metadata(self, level: int) -> dict[str, Any]:
        path = self.level_dir(level) / "metadata.json"
        if not path.is_file():
            raise PolicyError(f"level {level} has no metadata at {path}; train it with `make train-level LEVEL={level}`")
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise PolicyError(f"metadata of level {level} is corrupt ({path}: {exc})") from None

    def require(self, levels) -> None:
        """Raise a PolicyError naming every missing level and how to train it."""
        missing = [lv for lv in levels if not self.has(lv)]
        if missing:
            raise PolicyError(
                f"missing trained level(s) {missing} in {self.root}; train them first "
                f"(make train-level LEVEL={missing[0]}, or make curriculum)"
            )

    def load(self, level: int, expect_task: str | None = None) -> FrozenPolicy:
        """Load level ``level``'s frozen policy; a missing, corrupt or wrong-task file is named."""
        level = check_level(level)
        self.require([level])
        meta = self.metadata(level)
        task = meta.get("task")
        if expect_task is not None and task != expect_task:
            raise PolicyError(f"level {level} in {self.level_dir(level)} is a {task!r} policy, expected {expect_task!r}")
        return load_policy(self.level_dir(level) / "model.zip", level=level, task=task)

    def load_model(self, level: int, **kwargs):
        """The full SB3 model of a level (e.g. to warm-start the next level of the same task)."""
        from levelk_sumo.agents import LevelKDQN

        path = self.level_dir(level) / "model.zip"
        self.require([level])
        return _load_model(LevelKDQN, path, **kwargs)


def _load_model(cls, path: Path, **kwargs):
    if not path.is_file():
        raise PolicyError(f"policy file not found: {path}")
    if not zipfile.is_zipfile(path):
        raise PolicyError(f"policy file {path} is corrupt (not a zip archive); retrain or restore it")
    try:
        return cls.load(path, device="cpu", **kwargs)
    except Exception as exc:  # noqa: BLE001 - SB3/torch raise many kinds on damaged archives
        raise PolicyError(f"policy file {path} could not be loaded ({type(exc).__name__}: {exc})") from None


def load_policy(path: str | Path, level: int = 0, task: str = "merge") -> FrozenPolicy:
    """Frozen policy from an SB3 ``model.zip`` (a missing or corrupt file is a PolicyError)."""
    from levelk_sumo.agents import LevelKDQN

    path = Path(path)
    if path.is_dir():
        path = path / "model.zip"
    model = _load_model(LevelKDQN, path)
    q_net = model.policy.q_net
    q_net.eval()
    return FrozenPolicy(level=level, task=task, q_net=q_net, obs_dim=int(model.observation_space.shape[0]))


def load_background_policies(env_config: EnvConfig, store_root: str | Path | None = None) -> dict[int, FrozenPolicy]:
    """Frozen policies of every learned level the env's population draws (PolicyError if missing)."""
    levels = learned_levels(env_config.population)
    store = PolicyStore(store_root)
    store.require(levels)
    return {lv: store.load(lv, expect_task=task_of_level(lv)) for lv in levels}
