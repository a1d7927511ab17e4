"""levelk_sumo: level-k curriculum RL for merging in dense traffic, co-simulated with SUMO.

Importing the package registers the Gymnasium ids (a registry entry only; nothing starts):

* ``levelk_sumo/Merge-v0``: the merging task (odd levels), ego in the blocked bottom lane;
* ``levelk_sumo/KeepLane-v0``: the keep-lane task (even levels), ego in the top lane;
* ``levelk_sumo/Merge-v1``, ``levelk_sumo/KeepLane-v1``: the same tasks in physical traffic inside
  SUMO's traffic (``levelk_sumo.config.ENV_VERSIONS``; docs/model.md section 13).

``gymnasium.make("levelk_sumo/Merge-v0", config={...})`` takes an :class:`EnvConfig` or a
mapping of its fields (a mapping goes on top of the version's settings; an EnvConfig is taken
as it is).
"""

from __future__ import annotations

__version__ = "0.1.0"

#: (task, env version) -> Gymnasium id
ENV_VERSION_IDS = {
    ("merge", 0): "levelk_sumo/Merge-v0",
    ("keep_lane", 0): "levelk_sumo/KeepLane-v0",
    ("merge", 1): "levelk_sumo/Merge-v1",
    ("keep_lane", 1): "levelk_sumo/KeepLane-v1",
}
ENV_IDS = {task: env_id for (task, version), env_id in ENV_VERSION_IDS.items() if version == 0}


def make_merge_env(config=None, version: int = 0, **kwargs):
    """Entry point of ``levelk_sumo/Merge-v<version>``."""
    return _make_task_env("merge", config, version, **kwargs)


def make_keep_lane_env(config=None, version: int = 0, **kwargs):
    """Entry point of ``levelk_sumo/KeepLane-v<version>``."""
    return _make_task_env("keep_lane", config, version, **kwargs)


def _make_task_env(task: str, config, version: int, **kwargs):
    import dataclasses

    from levelk_sumo.config import versioned_config
    from levelk_sumo.envs.merge_env import LevelKMergeEnv

    config = versioned_config(version, config)
    config = dataclasses.replace(config, task=dataclasses.replace(config.task, task=task))
    return LevelKMergeEnv(config=config, **kwargs)


def register_envs() -> None:
    """Register the env ids with Gymnasium (idempotent)."""
    import gymnasium

    for (task, version), env_id in ENV_VERSION_IDS.items():
        if env_id not in gymnasium.registry:
            entry = "levelk_sumo:make_merge_env" if task == "merge" else "levelk_sumo:make_keep_lane_env"
            gymnasium.register(
                id=env_id, entry_point=entry, max_episode_steps=None, kwargs={"version": version}
            )


register_envs()
