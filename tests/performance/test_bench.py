"""The benchmark machinery (numbers come from `make bench`, never from tests)."""

import dataclasses
import shutil

import numpy as np
import pytest
import torch

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.config import EnvConfig, SceneParams
from levelk_sumo.performance.bench import format_bench, level5_policies, run_bench
from levelk_sumo.performance.training_bench import stand_in_policies
from levelk_sumo.rules import curriculum_population

pytestmark = [pytest.mark.sumo, pytest.mark.slow]  # starts SUMO (and takes a while)


def test_bench_round_replays_the_envs_own_sumo_work():
    result = run_bench(
        EnvConfig(scene=SceneParams(n_cars=(10, 10))), n_decisions=20, rounds=1, training=False
    )
    r = result["rounds"][0]
    assert r["steps"] >= 20  # the replay ran the env's SUMO steps (up to 5 per decision)
    assert r["ratio"] > 0 and r["level5_ratio"] > 0
    # the env on demand beside the synced one, and the compiled step alone, in the same round
    assert r["synced_decisions_per_s"] > 0 and r["on_demand_to_synced"] > 0
    assert r["kernel_decisions_per_s"] > 0 and 0 < r["kernel_share"] and r["kernel_us_per_step"] > 0
    assert result["levels_learned_in_level5"] == [1, 2, 3, 4, 5]
    assert result["levels_shipped_in_level5"] == []
    assert r["mask_ratio"] > 0 and r["level5_mask_ratio"] > 0  # the safety layer's cost, in the same round
    assert 0 < r["mask_share"] < 1 and 0 < r["level5_mask_share"] < 1  # the mask's own time, timed per call
    assert r["mask_us_per_decision"] > 0 and r["level5_mask_us_per_decision"] > 0
    text = format_bench(result)
    assert "synced env / SUMO limit" in text and "[1, 2, 3, 4, 5] untrained stand-ins" in text
    assert "on demand / synced" in text and "env on demand / kernel limit" in text
    # the SUMO-traffic env and its limit in the same run
    assert r["sumo_ratio"] > 0 and r["sumo_to_paper"] > 0 and r["sumo_limit_decisions_per_s"] > 0
    assert "SUMO-traffic env" in text and "its SUMO limit (same traffic, same moveToXY calls)" in text
    assert "with the safety mask" in text and "every learned car masked" in text
    assert "the mask's own time" in text


def test_the_sumo_limit_replays_the_same_sumo_traffic():
    """Replayed, the SUMO-traffic env's calls make SUMO drive its cars exactly as in the env."""
    from levelk_sumo.config import load_config
    from levelk_sumo.envs.merge_env import LevelKMergeEnv
    from levelk_sumo.performance.sumo_limit import BridgeRecorder, replay_sumo_work
    from levelk_sumo.sumo.bridge import SumoBridge

    recorders = []
    env = LevelKMergeEnv(
        load_config(EnvConfig, None, {"scene.n_cars": "[10,10]", "traffic": "sumo"}),
        bridge_wrapper=lambda b: recorders.append(BridgeRecorder(b)) or recorders[-1],
    )
    env.reset(seed=4)
    for _ in range(6):
        env.step(5)
    seen = env.bridge.read_state()
    env.close()
    rec = recorders[0]
    replayed = {}
    original_step = SumoBridge.step

    def step_and_read(self):
        original_step(self)
        replayed["state"] = self.read_state()

    SumoBridge.step = step_and_read
    try:
        replay_sumo_work(env.files.sumocfg, rec.calls, bridge_options=rec.bridge_options)
    finally:
        SumoBridge.step = original_step
    np.testing.assert_array_equal(replayed["state"]["x"], seen["x"])


def test_the_level5_env_is_driven_by_the_stores_policies_where_it_has_them(tmp_path):
    level5 = dataclasses.replace(EnvConfig(), population=curriculum_population(6))
    shutil.copytree(PolicyStore().level_dir(2), tmp_path / "level2")  # the shipped level 2 only
    policies, shipped = level5_policies(level5, tmp_path)
    assert shipped == [2] and sorted(policies) == [1, 2, 3, 4, 5]
    obs = np.random.default_rng(0).uniform(-1, 1, (4, policies[2].obs_dim)).astype(np.float32)
    with torch.no_grad():
        shipped_q = policies[2].q_net(torch.as_tensor(obs))
        stand_in_q = stand_in_policies(level5)[2].q_net(torch.as_tensor(obs))
        stored_q = PolicyStore(tmp_path).load(2).q_net(torch.as_tensor(obs))
    assert torch.allclose(shipped_q, stored_q) and not torch.allclose(shipped_q, stand_in_q)


def test_an_unmasked_env_spends_no_time_in_the_mask():
    from levelk_sumo.performance.bench import measure_env, with_mask

    config = EnvConfig(scene=SceneParams(n_cars=(10, 10)))
    assert measure_env(config, 10)["mask_s"] == 0.0
    assert measure_env(with_mask(config), 10)["mask_s"] > 0.0


def test_a_training_budget_adds_up_learning_evaluations_and_the_choice():
    from levelk_sumo.performance.bench import training_budget

    result = {
        "median": {"synced_decisions_per_s": 500.0, "env_decisions_per_s": 2000.0},
        "decisions": 2000,
        "rounds": [{"resets": 40}],
        "training_synced": {"steps_per_s": 400.0},
        "training": {"steps_per_s": 800.0},
    }
    b = training_budget(result)  # level 1: 1 000 000 steps, 40 evaluations of 60 episodes, 5 x 300 on 2 envs
    assert b["timesteps"] == 1_000_000 and b["decisions_per_episode"] == 50.0
    assert b["synced"]["learning_h"] == pytest.approx(1e6 / 400 / 3600)
    assert b["synced"]["evaluations_h"] == pytest.approx(40 * 60 * 50 / 500 / 3600)
    assert b["now"]["selection_h"] == pytest.approx(5 * 300 * 50 / (2 * 2000) / 3600)
    assert b["ratio"] == pytest.approx(b["synced"]["total_h"] / b["now"]["total_h"]) and b["ratio"] > 2


def test_sumos_step_is_timed_without_each_of_its_parts():
    from levelk_sumo.performance.sumo_step import (
        VARIANTS,
        _without_lane_changes,
        format_sumo_step,
        profile_sumo_step,
    )

    profile = profile_sumo_step(EnvConfig(scene=SceneParams(n_cars=(10, 10))), 20, rounds=1)
    assert set(profile["wall_s"]) == set(VARIANTS) and all(t > 0 for t in profile["wall_s"].values())
    assert set(profile["share"]) == set(VARIANTS[1:])
    assert "sublane model" in format_sumo_step(profile)[0]
    calls = [
        ("add_vehicles", (["a", "b"],), {"lane_change_modes": [512, 256]}),
        ("set_lane_change_mode", ([0], 1), {}),
        ("step", (), {}),
    ]
    assert _without_lane_changes(calls) == [
        ("add_vehicles", (["a", "b"],), {"lane_change_modes": [0, 0]}),
        ("step", (), {}),
    ]
