"""An outside agent as the ego: a Stable-Baselines3 model of any algorithm, trained on the env's observation.

The project's own levels load from a policy store (:mod:`levelk_sumo.agents.store`); an agent trained
elsewhere (``gym.make("levelk_sumo/Merge-v0")`` and any SB3 algorithm, docs/extending.md) comes as its
``model.zip`` and the name of its algorithm, and plays the same episodes as the levels.
"""

from __future__ import annotations

import io
import json
import zipfile
from typing import Any

import numpy as np

from levelk_sumo.errors import PolicyError, require_observation_size

#: The Stable-Baselines3 algorithms with a discrete action space (the env's 6 actions).
ALGORITHMS = ("A2C", "DQN", "PPO")


class OutsideAgent:
    """The greedy (deterministic) action of an SB3 model for one observation: ``agent(obs) -> action``."""

    masked = False

    def __init__(self, model: Any):
        self.model = model

    def __call__(self, observation: np.ndarray) -> int:
        return int(self.model.predict(observation, deterministic=True)[0])


def saved_algorithm(model_zip: bytes) -> str | None:
    """Which of :data:`ALGORITHMS` an SB3 ``model.zip`` was saved by, told by its saved hyperparameters (A2C
    and PPO share a policy class, so a model loads as either); None if the archive does not tell."""
    try:
        with zipfile.ZipFile(io.BytesIO(model_zip)) as archive:
            keys = set(json.loads(archive.read("data")))
    except (zipfile.BadZipFile, KeyError, ValueError):
        return None  # the load names a file of another kind
    if "target_update_interval" in keys:
        return "DQN"
    if "clip_range" in keys:
        return "PPO"
    return "A2C" if "vf_coef" in keys else None


def load_outside_agent(
    algorithm: str, model_zip: bytes, obs_dim: int, source: str = "the agent"
) -> OutsideAgent:
    """The agent of an SB3 ``model.zip`` (bytes) of ``algorithm`` (one of :data:`ALGORITHMS`); a wrong name, a
    file that does not load as that algorithm, or another observation size than ``obs_dim`` is named."""
    if algorithm not in ALGORITHMS:
        raise PolicyError(f"--agent-algorithm {algorithm!r}: choose one of {list(ALGORITHMS)}")
    saved = saved_algorithm(model_zip)
    if saved is not None and saved != algorithm:
        raise PolicyError(
            f"{source} is a Stable-Baselines3 {saved} model, not {algorithm}: pass --agent-algorithm {saved}"
        )
    import stable_baselines3

    try:
        model = getattr(stable_baselines3, algorithm).load(io.BytesIO(model_zip), device="cpu")
    except Exception as exc:  # noqa: BLE001 - SB3/torch raise many kinds on a file of another kind
        raise PolicyError(
            f"{source} does not load as a Stable-Baselines3 {algorithm} model ({type(exc).__name__}: {exc})"
        ) from None
    require_observation_size(source, getattr(model.observation_space, "shape", None), obs_dim)
    if getattr(model.action_space, "n", None) != 6:
        raise PolicyError(f"{source} has the action space {model.action_space}, the env's is Discrete(6)")
    return OutsideAgent(model)
