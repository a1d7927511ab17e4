"""The env's two tasks: ``LevelKMergeEnv(config)`` is the task's subclass, each Gymnasium id builds
its task in its traffic, and each task's hooks decide success, time-out and the top-lane reward."""

import gymnasium as gym
import pytest

import levelk_sumo
from levelk_sumo.config import EnvConfig, SceneParams, TaskParams
from levelk_sumo.envs.merge_env import KeepLaneEnv, LevelKMergeEnv, MergeEnv
from levelk_sumo.envs.traffic import PaperTraffic, SumoTraffic
from levelk_sumo.errors import ConfigError


def config(task="merge"):
    return EnvConfig(scene=SceneParams(n_cars=(0, 0)), task=TaskParams(task=task))


@pytest.mark.parametrize("task, cls", [("merge", MergeEnv), ("keep_lane", KeepLaneEnv)])
def test_the_env_of_a_config_is_its_task_s(task, cls):
    env = LevelKMergeEnv(config(task))
    assert type(env) is cls and isinstance(env, LevelKMergeEnv) and env.task == task
    assert type(LevelKMergeEnv({"task": {"task": task}})) is cls  # a mapping of fields too
    env.close()


def test_a_task_refuses_another_task_s_config():
    with pytest.raises(ConfigError, match="KeepLaneEnv is the 'keep_lane' task, the config's is 'merge'"):
        KeepLaneEnv(config("merge"))
    with pytest.raises(ConfigError, match="task.task must be"):
        LevelKMergeEnv({"task": {"task": "overtake"}})


@pytest.mark.parametrize(
    "version, traffic",
    [(0, PaperTraffic), (1, SumoTraffic)],
)
def test_each_id_builds_its_task_in_its_traffic(version, traffic):
    for (task, v), env_id in levelk_sumo.ENV_VERSION_IDS.items():
        if v != version:
            continue
        env = gym.make(env_id, config={"scene": {"n_cars": [2, 2]}}).unwrapped
        try:
            assert type(env) is {"merge": MergeEnv, "keep_lane": KeepLaneEnv}[task]
            assert type(env.traffic) is traffic and env.sumo_traffic == (traffic is SumoTraffic)
        finally:
            env.close()


def at_the_time_out(env, in_top: bool, passed: bool = False):
    """The env's outcome of a step at the time-out, the ego in the top lane or not, with no collision."""
    env.reset(seed=0)
    env.time, env.passed, env.top_lane_time = env.config.task.timeout, passed, 0.0
    return env._outcome(False, in_top)


def test_a_merging_ego_in_the_top_lane_at_the_time_out_goes_on():
    env = LevelKMergeEnv(config("merge"))
    try:
        assert at_the_time_out(env, in_top=False) == "timeout"
        assert at_the_time_out(env, in_top=True) is None  # it has up to the hold time to succeed
        env.top_lane_time = env.config.task.success_hold_time
        assert env._outcome(False, True) == "success" and env._outcome(True, True) == "collision"
        assert env._top_lane_reward() == env.config.task.top_lane_reward_merge
    finally:
        env.close()


def test_a_keep_lane_ego_succeeds_past_the_blocked_car_in_the_top_lane():
    env = LevelKMergeEnv(config("keep_lane"))
    try:
        assert at_the_time_out(env, in_top=True) == "timeout"  # no hold time to wait for
        assert at_the_time_out(env, in_top=True, passed=True) == "success"
        assert at_the_time_out(env, in_top=False, passed=True) == "timeout"
        assert env._top_lane_reward() == env.config.task.top_lane_reward_keep
    finally:
        env.close()
