"""The env under ``safety.mode: shield`` (levelk_sumo.envs.shield): the action it executes, the
intervention penalty, its info, and that a shielded ego never causes a collision in dense scenes."""

from __future__ import annotations

import pytest
import yaml
from gymnasium.utils.env_checker import check_env

from levelk_sumo.config import load_config
from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.envs.shield import FAILSAFE, replacement_order
from levelk_sumo.resources import experiment_dir, train_configs
from levelk_sumo.sim.spawn import FIRST_BACKGROUND
from levelk_sumo.training_config import TrainConfig

SHIELD = {"safety": {"mode": "shield"}, "scene": {"n_cars": [50, 50]}}
DENSE = {"safety": {"mode": "shield"}, "scene": {"n_cars": [50, 50], "gap": [0.4, 3.0]}}


@pytest.fixture
def make_env():
    envs = []

    def make(cfg):
        envs.append(LevelKMergeEnv(cfg))
        return envs[-1]

    yield make
    for env in envs:
        env.close()


def test_replacement_order_keeps_the_lateral_choice_then_the_nearest_slower_speed():
    assert replacement_order(5) == [4, 3, 2, 1, 0]
    assert replacement_order(1) == [0, 2, 4, 3, 5]
    for action in range(6):
        assert sorted([action, *replacement_order(action)]) == list(range(6))


def test_check_env_passes_with_the_shield(make_env):
    check_env(make_env(SHIELD), skip_render_check=True)


def test_the_default_env_has_no_shield_but_every_end_has_a_fault_entry(make_env):
    env = make_env({"scene": {"n_cars": [20, 20]}})
    env.reset(seed=3)
    info = {}
    for _ in range(200):
        _, _, term, trunc, info = env.step(2)
        assert "shield_action" not in info and "action_mask" not in info
        assert set(info["reward_components"]) == {"collision", "speed_deviation", "top_lane", "passing"}
        if term or trunc:
            break
    assert "collision_fault" in info
    assert (info["collision_fault"] is None) == (info["outcome"] != "collision")


def eager_episode(env, seed, decisions=60):
    """Merge as fast as possible, whatever the shield says; returns the last info and every step's."""
    env.reset(seed=seed)
    infos = []
    for _ in range(decisions):
        _, reward, term, trunc, info = env.step(5)
        infos.append((reward, info))
        if term or trunc:
            break
    return infos


def test_the_executed_action_is_the_request_if_verified_else_the_first_verified_replacement(make_env):
    env = make_env(SHIELD)
    seen_replaced = False
    for seed in (0, 1):
        env.reset(seed=seed)
        for _ in range(40):
            mask = env.action_masks()
            verified = env._shield.mask.copy()
            _, reward, term, trunc, info = env.step(5)
            assert info["shield_requested"] == 5
            if verified[5]:
                assert info["shield_action"] == 5
            elif verified.any():
                first = next(a for a in replacement_order(5) if verified[a])
                assert info["shield_action"] == first and info["shield_intervened"]
                seen_replaced = True
            else:
                assert info["shield_action"] == FAILSAFE and mask.tolist() == [True] + [False] * 5
            penalty = info["reward_components"]["shield_intervention"]
            assert penalty == (-env.config.safety.shield_penalty if info["shield_intervened"] else 0.0)
            assert reward == pytest.approx(sum(info["reward_components"].values()))
            if term or trunc:
                break
    assert seen_replaced


def test_a_shielded_ego_causes_no_collision_in_dense_scenes(make_env):
    """Dense traffic (bumper gaps 0.4-3 m), an ego that always asks to merge at 5 m/s: from a verified
    start, no collision is the ego's fault; and the shield does step in (the test can fail)."""
    env = make_env(DENSE)
    interventions, ends = 0, []
    for seed in range(4):
        infos = eager_episode(env, 500 + seed)
        ends += [info for _, info in infos if "is_success" in info]
        interventions += sum(info["shield_intervened"] for _, info in infos)
        assert all(info["shield_start_verified"] == env._shield.start_verified for _, info in infos)
        if env._shield.start_verified:
            assert infos[-1][1].get("collision_fault") != "ego_at_fault", seed
    assert interventions > 0 and ends
    for info in ends:  # every end names the assumption an ego-at-fault collision breaks, and only then
        assert "shield_breach" in info
        assert (info["shield_breach"] is None) == (info.get("collision_fault") != "ego_at_fault")


def test_after_a_refused_step_the_ego_drives_the_fail_safe_manoeuvre_that_was_checked(make_env):
    """Once a step is refused, the ego keeps to the plan step by step, over the rest of the decision and
    into the next ones: after its m-th step on a plan, it stands exactly where the checked manoeuvre puts
    it, the state its check started from moved m times by the lane-keeping law at the plan's braking to
    the centre of its lane (past a standstill, where it stood)."""
    import numpy as np

    from levelk_sumo.sim.dynamics import track_lane

    env = make_env(DENSE)
    shield, p = env._shield, env._shield.params[0]
    keep, follow = shield._keep_plan, shield._follow_plan
    manoeuvre: list[np.ndarray] = []  # the checked path of the plan the ego is on, from its start
    longest = 0

    def spy_keep(start):
        keep(start)
        manoeuvre[:] = [np.array(start, dtype=float)]

    def spy_follow(start):
        nonlocal longest
        follow(start)
        target = env.road.lane_centres_y[int(env.road.lane_of(manoeuvre[0][1]))]
        while len(manoeuvre) <= shield.plan_next:
            last = manoeuvre[-1]
            standing = last[2] == 0.0 and last[3] == 0.0
            manoeuvre.append(last if standing else np.array(track_lane(*last, -shield.plan_brake, target, p)))
        s = env.state
        ego = np.array([s.x[0], s.y[0], s.vx[0], s.vy[0], s.heading[0], s.steering[0]])
        np.testing.assert_array_equal(ego, manoeuvre[shield.plan_next])
        longest = max(longest, shield.plan_next)

    shield._keep_plan, shield._follow_plan = spy_keep, spy_follow
    refused_mid_decision = 0
    for seed in range(3):
        for _, info in eager_episode(env, 700 + seed):
            refused_mid_decision += info["shield_action"] != -1 and info["shield_plan_steps"] > 0
    assert refused_mid_decision > 0  # a step of an executed action was refused, and the plan took over
    assert longest > env.config.decision_period  # and the ego stayed on one plan beyond that decision


def test_a_car_that_left_what_the_plan_assumed_of_it_is_named(make_env):
    """Against the plan's check: a settled car where the check put it breaks nothing; moved across the road
    past its occupancy box, or given another target lane, it is named; before any verified step, the start;
    and a contact no footprint shows (SUMO's alone)."""
    import numpy as np

    env = make_env(SHIELD)
    env.reset(seed=2)
    for _ in range(10):
        env.step(1)
    shield, s = env._shield, env.state
    centres = np.asarray(env.road.lane_centres_y)
    settled = [
        k
        for k in range(FIRST_BACKGROUND, len(s.x))
        if env.movable[k]
        and env.target_lanes[k] == env.lanes[k]
        and abs(s.y[k] - centres[env.lanes[k]]) < 0.01
        and abs(s.heading[k]) < 0.001
    ]
    assert settled  # the test can fail only where it looks
    j = settled[0]
    assert shield.breach([j]) == "none"
    s.y[j] += 2.0
    assert shield.breach([j]) == "left_occupancy_box"
    env.target_lanes[j] = 1 - env.target_lanes[j]
    assert shield.breach([j]) == "changed_target_lane"
    assert shield.breach([]) == "no_footprint_contact"
    shield.verified = False
    assert shield.breach([j]) == "unverified_start"


def flat(tree, prefix=""):
    out = {}
    for key, value in tree.items():
        out.update(flat(value, f"{prefix}{key}.") if isinstance(value, dict) else {f"{prefix}{key}": value})
    return out


@pytest.mark.parametrize("level", (1, 3, 5))
def test_a_shield_training_config_is_the_shipped_one_plus_the_shield(level):
    shipped = flat(yaml.safe_load((train_configs() / f"level{level}.yaml").read_text()))
    shielded = flat(yaml.safe_load((experiment_dir("shield") / "train" / f"level{level}.yaml").read_text()))
    assert shielded == {**shipped, "env.safety.mode": "shield", "env.safety.shield_penalty": 0.05}
    config = load_config(
        TrainConfig,
        [train_configs() / f"level{level}.yaml", experiment_dir("shield") / "train" / f"level{level}.yaml"],
        {"level": str(level)},
    )
    assert config.env.safety.mode == "shield" and config.agent.safety == "none"
