"""The policy store: one folder per training seed and level, and frozen policies loaded from it.

A store root holds one folder per training seed, ``<root>/seed<s>/``, and each of those one
folder per level (a :class:`PolicyStore`).  Level k of seed s was trained against levels
0..k-1 of seed s and warm-started from level k-2 of seed s; :func:`check_same_seed` refuses
anything else.  ``policies/seed<s>/level<k>/`` holds ``model.zip`` (the SB3 model, no replay buffer) and
``metadata.json`` (level, task, resolved training config, timesteps, wall time, git
revision, evaluation history, and its provenance: the hashes of the levels it trained against and
started from, the revision and time of each session, :mod:`levelk_sumo.agents.provenance`).  Loading
a level checks that provenance against the store's files (:func:`check_provenance`).  A frozen policy
maps a batch of observations to greedy actions with one forward pass; it drives background cars and
evaluation egos alike.
"""

from __future__ import annotations

import json
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from levelk_sumo.agents.provenance import check_provenance
from levelk_sumo.config import EnvConfig
from levelk_sumo.errors import PolicyError
from levelk_sumo.resources import shipped_policies
from levelk_sumo.rules import check_level, learned_levels, task_of_level
from levelk_sumo.schema import migrate


@dataclass
class FrozenPolicy:
    """A trained Q-network in inference mode: ``act(observations) -> greedy actions``.

    ``masked``: the level was trained with the safety layer (``agent.safety: mask``); whoever drives
    with it (the env's background cars, the evaluation's ego) hands it the layer's masks, and it
    takes the greedy action among the allowed ones.
    """

    level: int
    task: str
    q_net: Any  # torch.nn.Module mapping (M, obs_dim) -> (M, n_actions)
    obs_dim: int
    masked: bool = False

    def act(self, observations: np.ndarray, masks: np.ndarray | None = None) -> np.ndarray:
        """Greedy actions (M,) of observations (M, obs_dim); with ``masks`` (M, 6) bool, among the allowed ones."""
        import torch

        obs = np.asarray(observations, dtype=np.float32)
        if obs.ndim == 1:
            obs = obs[None]
        if obs.shape[1] != self.obs_dim:
            raise PolicyError(
                f"level-{self.level} policy expects observations of size {self.obs_dim}, got {obs.shape[1]}"
            )
        with torch.no_grad():
            q = self.q_net(torch.from_numpy(obs))
        if masks is not None:
            allowed = torch.from_numpy(np.asarray(masks, dtype=bool).reshape(q.shape))
            q = q.masked_fill(~allowed, -torch.inf)
        return q.argmax(dim=1).numpy()

    def __call__(self, observation: np.ndarray, mask: np.ndarray | None = None) -> int:
        """Single-observation form, as an ego controller (``mask``: the env's ``action_masks()``)."""
        return int(self.act(observation, None if mask is None else np.asarray(mask)[None])[0])


def trained_masked(meta: dict[str, Any]) -> bool:
    """Was the level of this metadata trained with the safety layer (``agent.safety: mask``)?"""
    return trained_variant(meta) == "masked"


def safety_variant(agent_safety: str, env_safety_mode: str) -> str | None:
    """The kind of a level trained with ``agent.safety`` and ``env.safety.mode``: ``"masked"`` (the agent acts
    on the safety layer's masks), ``"shielded"`` (the env's fail-safe shield replaces refused actions), or None
    (the shipped kind)."""
    if agent_safety == "mask":
        return "masked"
    return "shielded" if env_safety_mode == "shield" else None


def trained_variant(meta: dict[str, Any]) -> str | None:
    """:func:`safety_variant` of the level whose metadata is ``meta`` (its training config's fields)."""
    config = meta.get("config") or {}
    env_safety = (config.get("env") or {}).get("safety") or {}
    return safety_variant((config.get("agent") or {}).get("safety", "none"), env_safety.get("mode", "none"))


SEED_PATTERN = re.compile(r"seed(\d+)")


def seed_store(root: str | Path | None, seed: int) -> PolicyStore:
    """The levels of training seed ``seed`` in the store root ``root`` (default: the shipped one)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise PolicyError(f"a training seed is an integer >= 0, got {seed!r}")
    return PolicyStore((Path(root) if root is not None else shipped_policies()) / f"seed{int(seed)}")


def trained_seeds(root: str | Path | None = None, level: int | None = None) -> list[int]:
    """The training seeds a store root holds (those with ``level``, if given), in order."""
    base = Path(root) if root is not None else shipped_policies()
    found = [
        int(m.group(1)) for p in base.glob("seed*") if p.is_dir() and (m := SEED_PATTERN.fullmatch(p.name))
    ]
    return sorted(s for s in found if level is None or seed_store(base, s).has(level))


def parse_seeds(text: str | None, root: str | Path | None = None, level: int | None = None) -> list[int]:
    """``"0,1,2"`` -> [0, 1, 2]; ``"all"`` -> every seed the store holds (with ``level``); None -> [0]."""
    if text is None:
        return [0]
    if text.strip() == "all":
        seeds = trained_seeds(root, level)
        if not seeds:
            raise PolicyError(
                f"no trained seeds{'' if level is None else f' of level {level}'} in "
                f"{Path(root) if root is not None else shipped_policies()}"
            )
        return seeds
    try:
        seeds = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise PolicyError(
            f"training seeds are a comma-separated list of integers or 'all', got {text!r}"
        ) from None
    if not seeds or any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise PolicyError(f"training seeds must be distinct integers >= 0, got {text!r}")
    return seeds


def require_seeds(root: str | Path | None, seeds: list[int], level: int | None = None) -> None:
    """A PolicyError naming each asked-for training seed the store root lacks (or lacks ``level`` in)."""
    held = trained_seeds(root, level)
    missing = [s for s in seeds if s not in held]
    if missing:
        base = Path(root) if root is not None else shipped_policies()
        raise PolicyError(
            f"training seed(s) {missing} have no trained level{'' if level is None else f' {level}'} in {base} "
            f"(it holds {held or 'none'}); train them with make train-level LEVEL=k SEEDS=..."
        )


class PolicyStore:
    """Folder of one training seed's trained levels (default: seed 0 of the shipped ``policies/``)."""

    def __init__(self, root: str | Path | None = None):
        self.root = Path(root) if root is not None else shipped_policies() / "seed0"

    @property
    def seed(self) -> int | None:
        """The training seed the folder's name says (``seed<s>``), or None for a folder of another name."""
        m = SEED_PATTERN.fullmatch(self.root.name)
        return int(m.group(1)) if m else None

    def level_dir(self, level: int) -> Path:
        return self.root / f"level{check_level(level)}"

    def has(self, level: int) -> bool:
        return (self.level_dir(level) / "model.zip").is_file()

    def metadata(self, level: int) -> dict[str, Any]:
        """Level ``level``'s ``metadata.json``, brought to the current schema."""
        path = self.level_dir(level) / "metadata.json"
        if not path.is_file():
            raise PolicyError(
                f"level {level} has no metadata at {path}; train it with `make train-level LEVEL={level}`"
            )
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise PolicyError(f"metadata of level {level} is corrupt ({path}: {exc})") from None
        return migrate(data, "policy_metadata", path)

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
            raise PolicyError(
                f"level {level} in {self.level_dir(level)} is a {task!r} policy, expected {expect_task!r}"
            )
        self.check(level, meta)
        return load_policy(
            self.level_dir(level) / "model.zip", level=level, task=task, masked=trained_masked(meta)
        )

    def check(self, level: int, meta: dict[str, Any] | None = None) -> None:
        """Refuse level ``level`` if it was trained with another seed than its folder's, or on other
        files than the store's (:func:`check_same_seed`, :func:`check_provenance`)."""
        meta = meta if meta is not None else self.metadata(level)
        check_same_seed(self, level, meta)
        check_provenance(self.root, level, meta)

    def load_model(self, level: int, **kwargs):
        """The full SB3 model of a level (e.g. to warm-start the next level of the same task)."""
        from levelk_sumo.agents import LevelKDQN

        path = self.level_dir(level) / "model.zip"
        self.require([level])
        self.check(level)
        return _load_model(LevelKDQN, path, **kwargs)


def check_same_seed(store: PolicyStore, level: int, meta: dict[str, Any] | None = None) -> None:
    """A level in folder ``seed<s>`` must have been trained with training seed s: a level copied
    from another seed's folder would mix two independent curricula, so it is refused by name."""
    if store.seed is None:
        return
    meta = meta if meta is not None else store.metadata(level)
    trained = meta.get("config", {}).get("seed")
    if trained is not None and int(trained) != store.seed:
        raise PolicyError(
            f"{store.level_dir(level)} holds a level trained with training seed {trained}, not {store.seed}: "
            f"seeds never mix (level k of seed s trains against levels 0..k-1 of seed s)"
        )


def _load_model(cls, path: Path, **kwargs):
    if not path.is_file():
        raise PolicyError(f"policy file not found: {path}")
    if not zipfile.is_zipfile(path):
        raise PolicyError(f"policy file {path} is corrupt (not a zip archive); retrain or restore it")
    try:
        return cls.load(path, device="cpu", **kwargs)
    except Exception as exc:  # noqa: BLE001 - SB3/torch raise many kinds on damaged archives
        raise PolicyError(f"policy file {path} could not be loaded ({type(exc).__name__}: {exc})") from None


def load_policy(path: str | Path, level: int = 0, task: str = "merge", masked: bool = False) -> FrozenPolicy:
    """Frozen policy from an SB3 ``model.zip`` (a missing or corrupt file is a PolicyError); ``masked``:
    it acts on the safety layer's masks (see :class:`FrozenPolicy`)."""
    from levelk_sumo.agents import LevelKDQN

    path = Path(path)
    if path.is_dir():
        path = path / "model.zip"
    model = _load_model(LevelKDQN, path)
    q_net = model.policy.q_net
    q_net.eval()
    return FrozenPolicy(
        level=level, task=task, q_net=q_net, obs_dim=int(model.observation_space.shape[0]), masked=masked
    )


def load_background_policies(
    env_config: EnvConfig, store_root: str | Path | None = None
) -> dict[int, FrozenPolicy]:
    """Frozen policies of every learned level the env's population draws (PolicyError if missing)."""
    levels = learned_levels(env_config.population)
    store = PolicyStore(store_root)
    store.require(levels)
    return {lv: store.load(lv, expect_task=task_of_level(lv)) for lv in levels}
