"""levelk_sumo: level-k curriculum RL for merging in dense traffic, co-simulated with SUMO.

Importing the package registers the Gymnasium ids (a registry entry only; nothing starts):

* ``levelk_sumo/Merge-v0``: the merging task (odd levels), ego in the blocked bottom lane;
* ``levelk_sumo/KeepLane-v0``: the keep-lane task (even levels), ego in the top lane.

``gymnasium.make("levelk_sumo/Merge-v0", config={...})`` takes an :class:`EnvConfig` or a
mapping of its fields.
"""

from __future__ import annotations

__version__ = "0.1.0"

ENV_IDS = {"merge": "levelk_sumo/Merge-v0", "keep_lane": "levelk_sumo/KeepLane-v0"}


def make_merge_env(config=None, **kwargs):
    """Entry point of ``levelk_sumo/Merge-v0``."""
    return _make_task_env("merge", config, **kwargs)


def make_keep_lane_env(config=None, **kwargs):
    """Entry point of ``levelk_sumo/KeepLane-v0``."""
    return _make_task_env("keep_lane", config, **kwargs)


def _make_task_env(task: str, config, **kwargs):
    import dataclasses

    from levelk_sumo.config import EnvConfig, from_dict
    from levelk_sumo.envs.merge_env import LevelKMergeEnv

    if config is None:
        config = EnvConfig()
    elif not isinstance(config, EnvConfig):
        config = from_dict(EnvConfig, config)
    config = dataclasses.replace(config, task=dataclasses.replace(config.task, task=task))
    return LevelKMergeEnv(config=config, **kwargs)


def register_envs() -> None:
    """Register the env ids with Gymnasium (idempotent)."""
    import gymnasium

    for task, env_id in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            entry = "levelk_sumo:make_merge_env" if task == "merge" else "levelk_sumo:make_keep_lane_env"
            gymnasium.register(id=env_id, entry_point=entry, max_episode_steps=None)


register_envs()
