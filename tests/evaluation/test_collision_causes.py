"""The masked levels' collisions by cause (levelk_sumo/evaluation/collision_causes.py): the env's play-out
replays an episode exactly and leaves it as it was, each cause is told apart on hand-made episodes, and the
``safety-causes`` command runs on the committed masked level and refuses what it cannot explain."""

import dataclasses
import json

import numpy as np
import pytest

from levelk_sumo.config import EnvConfig, SceneParams
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.collision_causes import CAUSES, classify, run_collision_causes, summarise_causes


def dense():
    return EnvConfig(scene=SceneParams(n_cars=(50, 50)))


@pytest.mark.sumo
def test_a_play_out_replays_the_episode_and_leaves_it_as_it_was():
    from levelk_sumo.envs.merge_env import LevelKMergeEnv

    env = LevelKMergeEnv(dense())
    try:
        for seed in range(40):  # an episode of always "change lane at 5 m/s" that collides
            env.reset(seed=seed)
            states, actions, collided = [], [], False
            while True:
                states.append(env.decision_state())
                actions.append(5)
                _, _, terminated, truncated, info = env.step(5)
                if terminated or truncated:
                    collided = info["outcome"] == "collision"
                    break
            if collided and len(states) > 2:
                break
        assert collided
        steps_left = int(round(info["time"] / env.config.sim_step))
        before = env.decision_state()
        # from the first and a later decision, the same actions reach the same contact at the same step
        for k in (0, len(states) - 2):
            step, touched = env.play_out(states[k], actions[k:], steps_left + 10)
            assert step == steps_left - k * env.config.decision_period and touched
        after = env.decision_state()
        assert after["time"] == before["time"]
        assert np.array_equal(after["state"].x, before["state"].x) and np.array_equal(
            after["lanes"], before["lanes"]
        )
        # a plan that stops at once (speed 0, stay) is another future: no contact in its first 0.5 s
        assert env.play_out(states[0], [0], 5) == (None, [])
    finally:
        env.close()


@pytest.mark.sumo
def test_sumo_traffic_cannot_be_played_out():
    from levelk_sumo.envs.merge_env import LevelKMergeEnv

    env = LevelKMergeEnv(dataclasses.replace(EnvConfig(scene=SceneParams(n_cars=(4, 4))), traffic="sumo"))
    try:
        env.reset(seed=0)
        with pytest.raises(ConfigError, match="traffic: sumo"):
            env.decision_state()
    finally:
        env.close()


class FakeEnv:
    """An env whose play-outs give scripted contacts: first the horizon's, then the longer one's."""

    def __init__(self, within, later):
        self.results = [within, later]
        self.unwrapped = self
        self.config = EnvConfig()
        self.safety_horizon_steps = 20
        self.driver = np.array([-1, -2, 0, 3])

    def play_out(self, state, actions, steps):
        assert actions[1] == actions[0] % 3  # the action, then "stay"
        return self.results.pop(0)


def decision(time, fallback, action=4):
    return {
        "state": None,
        "fallback": fallback,
        "action": action,
        "time": time,
        "target_lanes": np.array([0, 0, 1, 1]),
        "x": np.array([100.0, 300.0, 95.0, 120.0]),
        "speed": np.array([1.0, 0.0, 1.0, 2.0]),
    }


def episode(fallbacks, spawn=False, touched=(2,)):
    return {
        "seed": 7,
        "time": 0.5 * len(fallbacks),
        "unavoidable_at_spawn": spawn,
        "touched": list(touched),
        "final_x": np.array([101.0, 300.0, 99.0, 121.0]),
        "final_target_lanes": np.array([0, 0, 1, 1]),
        "decisions": [decision(0.5 * k, f) for k, f in enumerate(fallbacks)],
    }


def test_each_cause_is_told_apart():
    assert classify(FakeEnv(None, None), episode([True, True], spawn=True))["cause"] == "unavoidable_at_spawn"
    trapped = classify(FakeEnv(None, None), episode([True, True, True]))
    assert trapped["cause"] == "trapped_from_the_start" and trapped["partner_driver"] == "level 0"
    missed = classify(FakeEnv((12, [2]), None), episode([False, False, True]))
    assert missed["cause"] == "contact_within_the_horizon" and missed["entry_time"] == 0.5
    assert missed["fallback_decisions_after"] == 1
    beyond = classify(FakeEnv((None, []), (35, [2])), episode([False, True, True, True]))
    assert beyond["cause"] == "beyond_the_horizon" and beyond["contact_after_s"] == pytest.approx(3.5)
    left = classify(FakeEnv((None, []), (None, [])), episode([False, True, True, True]))
    assert left["cause"] == "left_the_plan_in_fallback" and left["contact_after_s"] is None
    # the car touched: behind the ego at the entry decision; 4 m driven in 2 s at 1 m/s is 2 m more than at its speed
    assert left["partner_behind"] and left["partner_gain_m"] == pytest.approx(4.0 - 1.0 * 2.0)
    assert not left["partner_changed_lane"]
    # a lane chosen at the last decision (seen only at the episode's end) counts as a change
    cut_in = episode([False, False])
    cut_in["final_target_lanes"] = np.array([0, 0, 0, 1])
    assert classify(FakeEnv((4, [2]), None), cut_in)["partner_changed_lane"]


def test_the_summary_counts_every_cause_over_all_episodes():
    causes = {0: "beyond_the_horizon", 1: "unavoidable_at_spawn", 7: "beyond_the_horizon"}
    episodes = [
        {
            "seed": s,
            "outcome": "collision" if s in causes else "success",
            "collision": {"seed": s, "cause": causes[s]} if s in causes else None,
        }
        for s in reversed(range(100))
    ]
    summary = summarise_causes(episodes)
    assert summary["episodes"] == 100 and summary["outcomes"] == {"success": 97, "collision": 3}
    assert set(summary["causes"]) == set(CAUSES) and [r["seed"] for r in summary["collisions"]] == [0, 1, 7]
    assert (
        summary["causes"]["beyond_the_horizon"]["count"] == 2
        and summary["causes"]["beyond_the_horizon"]["rate"] == 0.02
    )
    lo, hi = summary["causes"]["beyond_the_horizon"]["ci95"]
    assert lo < 0.02 < hi
    assert summary["causes"]["trapped_from_the_start"]["count"] == 0
    assert summary["partners"] == {"none": 2}  # the spawn collision is not the policy's


def masked_level_spec(first_seed, episodes):
    from levelk_sumo.agents.store import PolicyStore
    from levelk_sumo.evaluation.episodes import evaluation_env_config
    from levelk_sumo.evaluation.fanout import build_spec

    return build_spec(
        1,
        "level1_masked_causes",
        evaluation_env_config(1, None, dense()),
        PolicyStore("experiments/masked/policies/seed0"),
        first_seed,
        episodes,
    )


@pytest.mark.sumo
@pytest.mark.slow
def test_worker_processes_find_the_same_causes_as_one_in_process():
    from levelk_sumo.evaluation.fanout import LocalBackend

    spec = masked_level_spec(2_000_034, 3)  # the committed masked level: two of these collide early
    alone = run_collision_causes(spec, LocalBackend(1), progress=False)
    assert alone["episodes"] == 3 and alone["outcomes"].get("collision", 0) >= 1
    assert run_collision_causes(spec, LocalBackend(2), progress=False) == alone


@pytest.mark.sumo
@pytest.mark.ray
def test_ray_actors_find_the_same_causes_as_one_in_process():
    ray = pytest.importorskip("ray")
    from levelk_sumo.evaluation.fanout import LocalBackend, RayBackend

    spec = masked_level_spec(2_000_034, 2)
    alone = run_collision_causes(spec, LocalBackend(1), progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        assert run_collision_causes(spec, RayBackend(workers=2), progress=False) == alone
    finally:
        ray.shutdown()


@pytest.mark.sumo
def test_the_command_explains_the_committed_masked_level(tmp_path, capsys, monkeypatch):
    from levelk_sumo.cli.app import main

    out = tmp_path / "causes.json"
    assert (
        main(["safety-causes", "--levels", "1", "--episodes", "6", "--workers", "1", "--out", str(out)]) == 0
    )
    report = json.loads(out.read_text())
    level = report["by_level"]["1"]
    assert level["episodes"] == 6 and sum(level["outcomes"].values()) == 6
    assert sum(c["count"] for c in level["causes"].values()) == level["outcomes"].get("collision", 0)
    assert "| level | cause |" in capsys.readouterr().out
    # run again: the level is read back, not played (the same episodes of the same policy)
    from levelk_sumo.cli import safety_command

    monkeypatch.setattr(
        safety_command, "make_backend", lambda *a, **k: pytest.fail("played a level it had explained")
    )
    assert (
        main(["safety-causes", "--levels", "1", "--episodes", "6", "--workers", "1", "--out", str(out)]) == 0
    )
    assert json.loads(out.read_text())["by_level"]["1"] == level and "read back" in capsys.readouterr().out
    monkeypatch.undo()
    # another classification (its version raised): played again
    from levelk_sumo.evaluation import collision_causes

    monkeypatch.setattr(collision_causes, "CAUSES_VERSION", collision_causes.CAUSES_VERSION + 1)
    assert (
        main(["safety-causes", "--levels", "1", "--episodes", "6", "--workers", "1", "--out", str(out)]) == 0
    )
    assert "read back" not in capsys.readouterr().out
    monkeypatch.undo()
    # other episodes: played again
    assert (
        main(["safety-causes", "--levels", "1", "--episodes", "5", "--workers", "1", "--out", str(out)]) == 0
    )
    assert json.loads(out.read_text())["by_level"]["1"]["episodes"] == 5


@pytest.mark.sumo
def test_the_command_refuses_what_it_cannot_explain(tmp_path, capsys):
    from levelk_sumo.cli.app import main

    refusals = [
        (
            ["--policy-store", "experiments/curriculum/policies", "--levels", "1"],
            "level 1 in experiments/curriculum/policies/seed0/level1 was not trained with the safety layer",
        ),
        (["--levels", "2"], "not merging levels"),
        (["--policy-store", str(tmp_path), "--levels", "5"], "holds no trained level 5"),
        (["--update-readme", "--set", "safety.neighbour_front=idm"], "--readme-section"),
        (["--readme-section", "safety_own"], "fills sections named safety_causes"),
        (["--set", "background_collisions=stop"], "background_collisions: pass only"),
        (["--set", "traffic=sumo"], "traffic: paper only"),
        (["--set", "safety.neighbour_front=fast"], "safety.neighbour_front must be one of"),
    ]
    for args, message in refusals:
        assert (
            main(
                [
                    "safety-causes",
                    "--episodes",
                    "1",
                    "--workers",
                    "1",
                    "--out",
                    str(tmp_path / "x.json"),
                    *args,
                ]
            )
            != 0
        )
        assert message in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


def test_the_section_names_its_source_and_settings(tmp_path):
    from levelk_sumo.cli.safety_command import causes_section

    collision = {
        "seed": 3,
        "cause": "beyond_the_horizon",
        "contact_after_s": 3.5,
        "partner_driver": "level 0",
        "partner_behind": True,
    }
    level = summarise_causes(
        [
            {
                "seed": s,
                "outcome": "collision" if s == 3 else "success",
                "collision": collision if s == 3 else None,
            }
            for s in range(10)
        ]
    )
    report = {
        "episodes": 10,
        "first_seed": 2000000,
        "store": "experiments/masked/policies/seed0",
        "overrides": ["safety.horizon=4"],
        "config_file": None,
        "readme_section": "safety_causes_h4",
        "n_cars": [50, 50],
        "policy_store": "experiments/masked/policies",
        "command": "python -m levelk_sumo.cli safety-causes --episodes 10 --seed 2000000 --set safety.horizon=4 "
        "--readme-section safety_causes_h4 --update-readme",
        "by_level": {"1": level},
    }
    text = causes_section(report, tmp_path / "elsewhere.json")
    assert (
        "| 1 | unavoidable at spawn | 0 |" in text and "beyond the horizon" in text and "after 3.5 s" in text
    )
    # the command it names is the one recorded in the report (the run's own command line)
    assert (
        "`python -m levelk_sumo.cli safety-causes --episodes 10 --seed 2000000 --set safety.horizon=4 "
        "--readme-section safety_causes_h4 --update-readme`"
    ) in text and "50 cars" in text
