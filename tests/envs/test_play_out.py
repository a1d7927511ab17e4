"""Decisions replayed without SUMO (levelk_sumo/envs/play_out.py): the unavoidable-at-spawn search of a
collision no action avoids, and the env put back as it was after a search."""

import numpy as np

from levelk_sumo.config import EnvConfig, SceneParams
from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.envs.play_out import moving_state, unavoidable_at_spawn

STAY_0 = 0


def same(a: dict, b: dict) -> bool:
    """Two moving states alike to the bit."""
    arrays = ("lanes", "target_lanes", "yield_intruder", "yield_kept", "v_des")
    states = ("x", "y", "vx", "vy", "heading", "steering")
    return (
        all(np.array_equal(a[k], b[k]) for k in arrays)
        and all(np.array_equal(getattr(a["state"], k), getattr(b["state"], k)) for k in states)
        and (a["time"], a["rng"]) == (b["time"], b["rng"])
    )


def test_a_car_rotated_into_the_ego_at_spawn_is_unavoidable_and_the_search_leaves_the_env_as_it_was(
    turn_car_into_ego,
):
    env = LevelKMergeEnv(EnvConfig(scene=SceneParams(n_cars=(2, 2))))
    try:
        env.reset(seed=0)
        turn_car_into_ego(env)
        spawn = moving_state(env)
        _, _, terminated, _, info = env.step(STAY_0)
        assert terminated and info["outcome"] == "collision" and info["unavoidable_at_spawn"]
        end = moving_state(env)
        assert unavoidable_at_spawn(env, spawn, decisions=4)  # the same verdict searched again
        assert same(moving_state(env), end) and env.time == end["time"]
    finally:
        env.close()
