"""The traffic strategies of the env (levelk_sumo/envs/traffic.py): which cars SUMO drives, how SUMO is
started, and what a paper-traffic env does before anything reads SUMO (no SUMO at all)."""

import numpy as np
import pytest

from levelk_sumo.config import EnvConfig, SceneParams
from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.envs.population import STATIC
from levelk_sumo.envs.traffic import SUMO_STATE_PRECISION, PaperTraffic, SumoTraffic
from levelk_sumo.sim.spawn import FIRST_BACKGROUND


def config(traffic="paper"):
    return EnvConfig(scene=SceneParams(n_cars=(6, 6)), traffic=traffic)


def test_paper_traffic_runs_without_sumo_until_something_reads_it():
    env = LevelKMergeEnv(config())
    try:
        assert type(env.traffic) is PaperTraffic and not env.sumo_follows
        env.reset(seed=1)
        for _ in range(3):
            env.step(1)
        assert env._bridge is None and not env.sumo_driven.any()  # no SUMO started, none of its cars
        assert (env.external == (env.driver != STATIC)).all() and env.traffic.bridge_options() == {}
    finally:
        env.close()


@pytest.mark.parametrize("sumo_sync, follows", [("on_demand", False), ("always", True)])
def test_paper_traffic_follows_from_the_start_only_if_asked(sumo_sync, follows):
    env = LevelKMergeEnv(config(), sumo_sync=sumo_sync)
    assert env.sumo_follows is follows and env.traffic.follow_from_start is follows
    env.close()
    assert env.sumo_follows is follows  # closed: back to how it started


def test_sumo_traffic_drives_the_level0_background_and_asks_for_precise_states():
    env = LevelKMergeEnv(config("sumo"))
    try:
        traffic = env.traffic
        assert type(traffic) is SumoTraffic and env.sumo_follows and not traffic.replayable
        level0_background = np.arange(8) >= FIRST_BACKGROUND
        assert traffic.sumo_drives(level0_background) is level0_background
        options = traffic.bridge_options()
        assert (
            options["state_precision"] == SUMO_STATE_PRECISION
            and options["collisions"]
            and options["lane_box"]
        )
        assert traffic.template  # the scenario's vehicle-type template, read at construction
    finally:
        env.close()
