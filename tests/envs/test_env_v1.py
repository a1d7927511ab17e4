"""Merge-v1 and KeepLane-v1: physical traffic inside SUMO's traffic (docs/model.md section 13)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import levelk_sumo
from levelk_sumo.config import ENV_VERSIONS, EnvConfig, versioned_config
from levelk_sumo.errors import ConfigError
from levelk_sumo.sim.contacts import CAUSES

pytestmark = [pytest.mark.sumo]

SMALL = {"scene": {"n_cars": [12, 12]}}


def config():
    return versioned_config(1, SMALL)


@pytest.mark.parametrize("env_id", ["levelk_sumo/Merge-v1", "levelk_sumo/KeepLane-v1"])
def test_v1_ids_pass_the_env_checkers(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, config=SMALL)
    try:
        cfg = env.unwrapped.config
        assert (
            cfg.traffic == "sumo" and cfg.physics.reference_point == "rear_axle" and cfg.physics.lateral_guard
        )
        assert cfg.physics.collision_geometry == "footprint" and cfg.physics.spawn_clearance == 0.3
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=False)
    finally:
        env.close()


def test_v0_ids_keep_the_reproduction():
    assert levelk_sumo.ENV_VERSION_IDS[("merge", 0)] == "levelk_sumo/Merge-v0"
    env = gym.make("levelk_sumo/Merge-v0", config=SMALL)
    try:
        assert env.unwrapped.config.physics == EnvConfig().physics and env.unwrapped.config.traffic == "paper"
    finally:
        env.close()
    with pytest.raises(ConfigError, match="unknown env version 7"):
        versioned_config(7)
    with pytest.raises(ConfigError, match=r"env version 1 sets traffic, physics.reference_point"):
        gym.make("levelk_sumo/Merge-v1", config=EnvConfig())  # an EnvConfig of v0 asked to be v1
    assert versioned_config(1, versioned_config(1, SMALL)) == versioned_config(1, SMALL)
    assert set(ENV_VERSIONS) == {0, 1}


def play(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append(obs)
        if terminated or truncated:
            break
    return np.array(out), info


def test_v1_is_deterministic_per_seed(make_env):
    actions = [1, 4, 4, 2, 5, 5, 0, 4] * 6
    env = make_env()  # libsumo: one simulation per process
    a, c, b = play(env, 3, actions), play(env, 4, actions), play(env, 3, actions)
    assert np.array_equal(a[0], b[0]) and a[1]["outcome"] == b[1]["outcome"]
    assert a[0].shape != c[0].shape or not np.array_equal(a[0], c[0])
    assert set(a[1]["background_contact_causes"]) == set(CAUSES)
    assert {"pairs", "sumo_only", "footprint_only", "ego_reported"} <= set(a[1]["sumo_cross_check"])


@pytest.mark.parametrize("geometry, counted", [("footprint", 0), ("footprint_or_sumo", 1)])
def test_a_pair_only_sumo_reports_is_a_cross_check_under_the_footprint_geometry(make_env, geometry, counted):
    cfg = config()
    env = make_env(
        dataclasses.replace(cfg, physics=dataclasses.replace(cfg.physics, collision_geometry=geometry))
    )
    env.reset(seed=1)
    env.step(1)  # past the first step (a contact there is a spawn contact)
    far = [
        (i, j) for i in range(2, 14) for j in range(i + 1, 14) if abs(env.state.x[i] - env.state.x[j]) > 20
    ][0]  # two cars 20 m apart: their footprints do not touch
    env.bridge.collisions = lambda: np.array([far], dtype=np.int64)  # SUMO "reports" them
    _, _, _, _, info = env.step(1)
    assert info["background_collisions"] == counted
    assert info["sumo_cross_check"]["sumo_only"] == [far] and info["sumo_cross_check"]["pairs"] == 1
    assert info["background_contact_causes"]["sumo_geometry"] == counted


def test_sumo_and_the_recording_hold_the_turned_ego_at_the_pose_the_project_gives_it(make_env, tmp_path):
    """Rear-axle kinematics, the body centre as the one reference: the ego turned in a lane change is placed
    in SUMO (front bumper at the centre's lateral position, SUMO's box along the lane) so that SUMO's pose
    reads back as the centre and heading of the env's state, and the recording keeps the same poses."""
    from levelk_sumo.envs.recording import RecordEpisode, load_recording

    base = make_env()
    env = RecordEpisode(base, tmp_path, save_on=())
    env.reset(seed=3)
    turned, poses = 0.0, []
    for _ in range(10):  # speed 3 m/s and change lanes: the ego turns towards the top lane
        _, _, terminated, truncated, _ = env.step(4)
        read = base.bridge.read_state()  # SUMO's pose of every car as of the last step, back to centres
        s = base.state
        assert read["x"][0] == pytest.approx(s.x[0], abs=1e-6)
        assert read["y"][0] == pytest.approx(s.y[0], abs=1e-6)
        assert read["heading"][0] == pytest.approx(s.heading[0], abs=1e-6)
        turned = max(turned, abs(float(s.heading[0])))
        poses.append((s.x[0], s.y[0], s.heading[0]))
        if terminated or truncated:
            break
    env.reset(seed=4)  # the first episode is written
    assert turned > 0.05  # the check ran on a turned ego
    frames = load_recording(tmp_path / "seed_3").arrays
    decisions = frames["decision_frame"][1:].tolist() + [len(frames["x"]) - 1]  # each decision's last frame
    recorded = [(frames["x"][k, 0], frames["y"][k, 0], frames["heading"][k, 0]) for k in decisions]
    np.testing.assert_array_equal(np.array(recorded), np.array(poses))
