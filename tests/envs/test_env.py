"""The SUMO co-simulated Gymnasium env: API checks, determinism, outcomes, rewards, limits."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import levelk_sumo
from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.config import (
    DriverParams,
    EnvConfig,
    ObservationParams,
    PopulationParams,
    SceneParams,
    TaskParams,
)
from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.errors import ConfigError, PolicyError, SumoNotFoundError
from levelk_sumo.sim.drivers import NO_CAR
from levelk_sumo.sim.dynamics import implied_steering
from levelk_sumo.sim.spawn import BLOCKED, EGO

pytestmark = [pytest.mark.sumo]  # starts SUMO

STAY_0, STAY_3, STAY_5, CHANGE_0, CHANGE_3, CHANGE_5 = range(6)


def config(n_cars=(10, 10), task="merge", **kw):
    return EnvConfig(scene=SceneParams(n_cars=n_cars), task=TaskParams(task=task), **kw)


def run(env, policy, seed):
    obs, info = env.reset(seed=seed)
    trace = [obs]
    infos, rewards = [], []
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        trace.append(obs)
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            return np.array(trace), rewards, infos, term, trunc


def test_registered_ids_and_spaces():
    for env_id in levelk_sumo.ENV_IDS.values():
        assert env_id in gym.registry
    env = gym.make("levelk_sumo/KeepLane-v0", config={"scene": {"n_cars": [4, 4]}})
    try:
        assert env.unwrapped.config.task.task == "keep_lane"
        assert env.action_space.n == 6
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
    finally:
        env.close()
    with pytest.raises(gym.error.Error):
        gym.make("levelk_sumo/Overtake-v0")


def test_gymnasium_and_sb3_check_env(make_env):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make_env(config((4, 8)))
    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)


def test_same_seed_same_episode(make_env):
    env = make_env(config((20, 30)))
    rng_policy = lambda seed: (lambda r: lambda obs: int(r.integers(6)))(np.random.default_rng(seed))  # noqa: E731
    a = run(env, rng_policy(1), seed=123)
    b = run(env, rng_policy(1), seed=123)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1]
    c = run(env, rng_policy(1), seed=124)
    assert len(c[0]) != len(a[0]) or not np.array_equal(c[0], a[0])


def test_unseeded_resets_continue_the_seeded_stream(make_env):
    env = make_env(config((10, 20)))
    env.reset(seed=5)
    first = [env.reset()[0] for _ in range(3)]
    env.reset(seed=5)
    again = [env.reset()[0] for _ in range(3)]
    for x, y in zip(first, again):
        np.testing.assert_array_equal(x, y)


def test_merge_success_and_reward_components(make_env):
    env = make_env(config((0, 0)))
    _, rewards, infos, term, trunc = run(env, lambda obs: CHANGE_3, seed=0)
    assert term and not trunc and infos[-1]["outcome"] == "success" and infos[-1]["is_success"]
    comps = [i["reward_components"] for i in infos]
    assert set(comps[0]) == {"collision", "speed_deviation", "top_lane", "passing"}
    for c, r in zip(comps, rewards):
        assert r == pytest.approx(sum(c.values()))
        assert c["collision"] == 0.0 and c["top_lane"] in (0.0, 0.01)
    # success needs the ego 5 s (10 decisions) in the top lane
    assert sum(c["top_lane"] > 0 for c in comps) >= 10
    assert infos[-1]["time"] <= 40.0


def test_speed_deviation_reward_matches_formula(make_env):
    env = make_env(config((0, 0)))
    env.reset(seed=1)
    _, _, _, _, info = env.step(STAY_0)
    v = float(env.state.speed[EGO])
    assert info["reward_components"]["speed_deviation"] == pytest.approx(-0.001 * abs(v - 5.0))


def test_idm_brakes_for_the_blocked_car_instead_of_hitting_it(make_env):
    env = make_env(config((0, 0)))
    _, _, infos, _, trunc = run(env, lambda obs: STAY_5, seed=2)
    assert trunc and infos[-1]["outcome"] == "timeout"
    gap = env.state.x[BLOCKED] - env.state.x[EGO] - env.config.vehicle.length
    assert 0.0 < gap < 3.0


def test_collision_when_footprints_overlap(make_env, turn_car_into_ego):
    env = make_env(config((2, 2)))
    env.reset(seed=0)
    turn_car_into_ego(env)
    _, reward, term, _, info = env.step(STAY_0)
    assert term and info["outcome"] == "collision"
    assert info["reward_components"]["collision"] == -1.0 and reward < -0.99


def test_merging_into_the_jam_can_collide(make_env):
    env = make_env(config((50, 50)))
    outcomes = [run(env, lambda obs: CHANGE_5, seed=seed)[2][-1]["outcome"] for seed in range(6)]
    assert "collision" in outcomes


def test_timeout_after_40_s_in_the_initial_lane(make_env):
    env = make_env(config((0, 0)))
    _, _, infos, term, trunc = run(env, lambda obs: STAY_0, seed=3)
    assert trunc and not term and infos[-1]["outcome"] == "timeout"
    assert infos[-1]["time"] == pytest.approx(40.0)
    assert len(infos) == 80  # 0.5 s decisions


def test_a_merge_begun_before_40_s_is_not_a_timeout(make_env):
    """docs/model.md section 6: time-out means still in the initial lane at 40 s; an ego in the top
    lane then goes on until it has held it 5 s (success) or collides."""
    env = make_env(config((0, 0)))
    decisions = iter(range(10_000))
    _, _, infos, term, _ = run(env, lambda obs: STAY_0 if next(decisions) < 74 else CHANGE_5, seed=3)
    in_top_at_40 = [i for i in infos if i["time"] == pytest.approx(40.0)]
    assert in_top_at_40 and in_top_at_40[0]["outcome"] is None  # top lane reached at ~38-40 s: no time-out
    assert term and infos[-1]["outcome"] == "success"
    assert 40.0 < infos[-1]["time"] <= 45.0 + 1e-9  # at most the 5 s hold beyond the 40 s


def test_keep_lane_success_passing_reward(make_env):
    env = make_env(config((0, 0), task="keep_lane"))
    _, _, infos, term, _ = run(env, lambda obs: STAY_5, seed=4)
    assert term and infos[-1]["outcome"] == "success"
    assert infos[-1]["reward_components"]["passing"] == 1.0
    assert all(i["reward_components"]["top_lane"] == 0.0 for i in infos)  # keep-lane agents get no lane bonus


def test_trajectories_respect_steering_limits_and_blocked_car_stays(make_env):
    env = make_env(config((30, 30)))
    rng = np.random.default_rng(0)
    for seed in range(3):
        env.reset(seed=seed)
        headings, speeds, steering = (
            [env.state.heading.copy()],
            [env.state.speed.copy()],
            [env.state.steering.copy()],
        )
        blocked = (env.state.x[BLOCKED], env.state.y[BLOCKED])
        done = False
        while not done:  # record every 0.1 s step through the decision loop
            env._apply_actions(np.array([EGO]), np.array([int(rng.integers(6))]))
            env._decide_background()
            for _ in range(env.config.decision_period):
                collided = env._sim_step()
                headings.append(env.state.heading.copy())
                speeds.append(env.state.speed.copy())
                steering.append(env.state.steering.copy())
                if collided or env.time >= 40.0:
                    done = True
                    break
        steer = implied_steering(np.array(headings), np.array(speeds), 0.1, env.config.vehicle.wheelbase)
        assert np.all(np.abs(steer) <= 0.5 + 1e-9)
        assert np.all(np.abs(np.diff(np.array(steering), axis=0)) <= 0.4 * 0.1 + 1e-9)
        assert np.all(np.abs(np.array(steering)) <= 0.5 + 1e-12)
        assert (env.state.x[BLOCKED], env.state.y[BLOCKED]) == blocked


def test_every_car_stays_on_the_road(make_env):
    env = make_env(config((50, 50)))
    rng = np.random.default_rng(1)
    lowest, highest, centre_low, centre_high = np.inf, -np.inf, np.inf, -np.inf
    for seed in range(4):
        env.reset(seed=seed)
        while True:
            _, _, term, trunc, _ = env.step(int(rng.integers(6)))
            half = 0.5 * (4.0 * np.abs(np.sin(env.state.heading)) + 1.8 * np.abs(np.cos(env.state.heading)))
            lowest = min(lowest, float((env.state.y - half).min()))
            highest = max(highest, float((env.state.y + half).max()))
            centre_low, centre_high = min(centre_low, env.state.y.min()), max(centre_high, env.state.y.max())
            if term or trunc:
                break
    # Table II's offsets (+-0.75 m) already put bodies at the road edge; turning swings a corner out
    assert 0.5 < centre_low and centre_high < 5.5
    assert lowest > -0.75 and highest < 6.75


def test_sumo_sees_the_same_poses(make_env):
    env = make_env(config((10, 10)))
    env.reset(seed=0)
    env.step(CHANGE_3)
    state = env.bridge.read_state()
    np.testing.assert_allclose(state["x"], env.state.x, atol=1e-6)
    np.testing.assert_allclose(state["y"], env.state.y, atol=1e-6)


def test_rule_based_ego_and_rgb_render(make_env):
    env = make_env(config((10, 10), ego_driver="level0"), render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    # the ego's blue and the blocked car's black are drawn
    assert np.any(np.all(img == [30, 60, 255], axis=-1)) and np.any(np.all(img == [20, 20, 20], axis=-1))
    for _ in range(5):
        env.step(0)  # the action is ignored: the level-0 driver steers the ego


class CountingPolicy:
    """A stand-in learned policy: always 'change lane at 3 m/s'; counts its batched calls."""

    def __init__(self, level):
        self.level, self.calls, self.batch_sizes = level, 0, []

    def act(self, observations):
        self.calls += 1
        self.batch_sizes.append(len(observations))
        assert observations.dtype == np.float32
        return np.full(len(observations), CHANGE_3)


def test_background_policy_hook_one_batched_call_per_decision(make_env):
    pop = PopulationParams(bottom_levels=(1,), top_levels=(0,))
    policy = CountingPolicy(1)
    env = make_env(config((20, 20), population=pop), background_policies={1: policy})
    env.reset(seed=0)
    bottom_cars = int((env.driver == 1).sum())
    assert bottom_cars == 10
    for _ in range(4):
        env.step(STAY_0)
    assert policy.calls == 4 and policy.batch_sizes == [bottom_cars] * 4
    # the learned bottom-lane cars obey "change lane": they now track the top lane
    assert np.all(env.target_lanes[env.driver == 1] == 1) or np.any(env.lanes[env.driver == 1] == 1)


class StandingPolicy(CountingPolicy):
    """A stand-in learned policy that always asks for 0 m/s in its lane."""

    def act(self, observations):
        super().act(observations)
        return np.full(len(observations), STAY_0)


@pytest.mark.parametrize("after_passing", ["policy", "cruise"])
def test_learned_cars_past_the_blocked_car_follow_learned_after_passing(make_env, after_passing):
    pop = PopulationParams(bottom_levels=(0,), top_levels=(2,))
    policy = StandingPolicy(2)
    env = make_env(
        config((20, 20), population=pop, learned_after_passing=after_passing), background_policies={2: policy}
    )
    env.reset(seed=0)
    length = env.config.vehicle.length
    past = (env.driver == 2) & (env.state.x - length / 2 > env.state.x[BLOCKED] + length / 2)
    assert past.any() and (env.driver[~past] == 2).any()  # top-lane cars on both sides of it at spawn
    env.step(STAY_0)
    behind = (env.driver == 2) & ~past
    assert np.all(env.idm.v_des[behind] == 0.0)  # the policy drives the cars that have not passed it
    if after_passing == "cruise":
        assert np.all(env.idm.v_des[past] == env.config.task.desired_speed)
        assert np.all(env.target_lanes[past] == env.lanes[past])
        assert policy.batch_sizes == [int(behind.sum())]  # the policy is not asked for cruising cars
    else:
        assert np.all(env.idm.v_des[past] == 0.0) and policy.batch_sizes == [int((env.driver == 2).sum())]
    for _ in range(10):
        env.step(STAY_0)
    moved = env.state.speed[past].mean()
    assert (moved > 1.0) if after_passing == "cruise" else (moved < 0.5)


def test_unknown_learned_after_passing_is_named():
    with pytest.raises(
        ConfigError, match=r"learned_after_passing must be one of \['policy', 'cruise'\], got 'crusie'"
    ):
        LevelKMergeEnv(config(learned_after_passing="crusie"))


def test_missing_background_policy_is_named():
    pop = PopulationParams(bottom_levels=(0, 1), top_levels=(0, 2))
    with pytest.raises(PolicyError, match=r"level\(s\) \[1, 2\]"):
        LevelKMergeEnv(config(population=pop))


def test_a_background_policy_of_another_observation_size_is_named():
    pop = PopulationParams(bottom_levels=(0, 1), top_levels=(0,))
    policy = PolicyStore().load(1)  # trained on the default observation
    with pytest.raises(
        PolicyError, match=r"level 1 takes observations of size 48, the env's config gives 28"
    ):
        LevelKMergeEnv(
            config(population=pop, observation=ObservationParams(n_slots=4)), background_policies={1: policy}
        )


def test_bad_config_and_render_mode():
    with pytest.raises(ConfigError, match="n_cars=500 cannot fit"):
        LevelKMergeEnv(config((10, 500)))
    with pytest.raises(ConfigError, match="render_mode"):
        LevelKMergeEnv(config(), render_mode="video")
    with pytest.raises(ConfigError, match="unknown config key"):
        LevelKMergeEnv({"scene": {"ncars": [1, 2]}})


def test_missing_sumo_binary_is_reported(monkeypatch):
    import levelk_sumo.sumo.bridge as bridge

    def missing(gui=False):
        raise SumoNotFoundError("SUMO binary 'sumo' not found; install it with `make install`")

    monkeypatch.setattr(bridge, "sumo_binary", missing)
    env = LevelKMergeEnv(config(), sumo_sync="always")
    try:
        with pytest.raises(SumoNotFoundError, match="make install"):
            env.reset(seed=0)
    finally:
        env.close()
    env = LevelKMergeEnv(config())  # on demand: paper traffic needs SUMO only once something reads it
    try:
        env.reset(seed=0)
        env.step(0)
        with pytest.raises(SumoNotFoundError, match="make install"):
            _ = env.bridge
    finally:
        env.close()


def test_step_before_reset_and_after_end(make_env):
    env = make_env(config((0, 0)))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    run(env, lambda obs: STAY_0, seed=2)
    with pytest.raises(RuntimeError, match="ended"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(7)


@pytest.mark.parametrize("with_sumo_state", [False, True])
def test_continue_from_a_saved_moment_reproduces_the_episode(make_env, replay_from_moment, with_sumo_state):
    env = make_env(config((30, 30)))
    actions = [CHANGE_3, STAY_3, CHANGE_0, CHANGE_5, STAY_0, CHANGE_3, CHANGE_3, STAY_5] * 3
    first, again = replay_from_moment(env, 11, actions, with_sumo_state)
    for (obs, r, outcome, _), (obs2, r2, outcome2, _) in zip(first, again):
        np.testing.assert_array_equal(obs, obs2)
        assert r == r2 and outcome == outcome2
    np.testing.assert_allclose(env.bridge.read_state()["x"], env.state.x, atol=1e-5)


def test_restore_rejects_another_config(make_env):
    env = make_env(config((10, 10)))
    env.reset(seed=0)
    snap = env.snapshot()
    snap["config"] = dict(snap["config"], sim_step=0.2)
    with pytest.raises(ConfigError, match="another env config"):
        env.restore(snap)


@pytest.mark.timeout(180)
def test_human_mode_opens_sumo_gui(xvfb, tmp_path):
    image = pytest.importorskip("PIL.Image")
    env = LevelKMergeEnv(config((10, 10)), render_mode="human")
    try:
        env.reset(seed=0)
        assert env.bridge.gui
        env.step(CHANGE_3)
        shot = env.bridge.screenshot(tmp_path / "gui.png", 640, 360)
        env.step(CHANGE_3)  # sumo-gui writes the screenshot during the next step
    finally:
        env.close()
    pixels = np.asarray(image.open(shot).convert("RGB"))
    assert pixels.reshape(-1, 3).std(axis=0).max() > 5.0


def test_training_episodes_go_on_to_the_passing_reward(make_env):
    cfg = config((0, 0))
    cfg = dataclasses.replace(  # far behind the blocked car: the 5 s in the top lane come before passing it
        cfg,
        task=dataclasses.replace(cfg.task, end_at_success=False),
        scene=dataclasses.replace(cfg.scene, ego_gap_to_blocked=(38.0, 40.0)),
    )
    env = make_env(cfg)
    _, rewards, infos, term, trunc = run(env, lambda obs: CHANGE_3, seed=0)
    declared = next(k for k, i in enumerate(infos) if i["outcome"] == "success")
    assert declared < len(infos) - 1  # the episode went on after the success was declared
    assert term and infos[-1]["outcome"] == "success" and infos[-1]["reward_components"]["passing"] == 1.0
    assert all(i["outcome"] == "success" for i in infos[declared:])


def test_level0_cars_keep_their_lane_roles(make_env):
    env = make_env(config((50, 50)))
    env.reset(seed=3)
    keep_lane = (env.driver == 0) & ~env.merging_role
    merging = (env.driver == 0) & env.merging_role
    started_top = env.lanes.copy() == 1
    for _ in range(40):
        _, _, term, trunc, _ = env.step(STAY_0)
        assert np.all(env.target_lanes[keep_lane] == 1)  # top-lane level-0 cars never leave it
        assert np.all(env.target_lanes[merging & (env.lanes == 1)] == 1)  # merged cars do not go back
        if term or trunc:
            break
    assert np.all(started_top[keep_lane])


@pytest.mark.parametrize("intrusion, brakes", [(0.3, True), (-0.3, False)])
def test_agent_speed_command_brakes_for_a_car_cutting_in(make_env, intrusion, brakes):
    env = make_env(config((2, 2)))
    env.reset(seed=0)
    s, other = env.state, 2
    s.x[EGO], s.y[EGO], s.heading[EGO], s.vx[EGO], s.vy[EGO] = 300.0, 1.5, 0.0, 3.0, 0.0
    # a stopped top-lane car 8 m ahead whose body reaches `intrusion` m into the ego's lane
    s.x[other], s.y[other], s.heading[other], s.vx[other], s.vy[other] = (
        308.0,
        3.0 + 0.9 - intrusion,
        0.0,
        0.0,
        0.0,
    )
    env.lanes = env.road.lane_of(s.y)
    env.idm.v_des[other] = 0.0
    env.step(STAY_5)
    assert (env.state.vx[EGO] < 3.0) == brakes


# Yield decisions (env.yield_redraw_each_step): level-0 cars with c = 0.3; ``yield_log`` records,
# after every 0.1 s step, each level-0 car's intruder and the decision in force.


def yield_config(redraw, n_cars=(50, 50)):
    return config(
        n_cars,
        driver_set="custom",
        driver=DriverParams(cooperation=(0.3, 0.3)),
        yield_redraw_each_step=redraw,
    )


def yield_log(env, seeds, decisions=40):
    """(intruder, decision) arrays (steps, level-0 cars) per episode, the step before the first included."""
    episodes = []
    for seed in seeds:
        env.reset(seed=seed)
        level0 = env.cooperation < 1.0
        log = [(env.yield_intruder[level0].copy(), env.yield_kept[level0].copy())]
        env.sim_step_listeners[:] = [
            lambda log=log, level0=level0: log.append(
                (env.yield_intruder[level0].copy(), env.yield_kept[level0].copy())
            )
        ]
        for _ in range(decisions):
            _, _, term, trunc, _ = env.step(STAY_3)
            if term or trunc:
                break
        episodes.append((np.array([i for i, _ in log]), np.array([k for _, k in log])))
    return episodes


def test_without_redraws_a_car_keeps_one_decision_per_intruder(make_env):
    env = make_env(yield_config(redraw=False))
    first, held = [], 0
    for intruder, kept in yield_log(env, range(12)):
        now, before = intruder[1:], intruder[:-1]
        same = (now != NO_CAR) & (now == before)
        np.testing.assert_array_equal(kept[1:][same], kept[:-1][same])  # never flips while the intruder stays
        held += int(same.sum())
        first.extend(kept[1:][(now != NO_CAR) & (now != before)])
    assert held > 1000 and len(first) > 100
    # one Bernoulli(0.3) per (car, intruder): the fraction yielding is c within 0.1 (> 3 sigma for >= 100 draws)
    assert abs(np.mean(first) - 0.3) < 0.1


def test_by_default_every_step_redraws(make_env):
    cfg = yield_config(redraw=True)
    assert EnvConfig().yield_redraw_each_step and cfg.yield_redraw_each_step
    env = make_env(cfg)
    facing, flips = [], 0
    for intruder, kept in yield_log(env, range(4)):
        now = intruder[1:]
        same = (now != NO_CAR) & (now == intruder[:-1])
        flips += int((kept[1:][same] != kept[:-1][same]).sum())
        facing.extend(kept[1:][now != NO_CAR])
    # fresh Bernoulli(0.3) draws every step: a decision flips with probability 2 c (1 - c) = 0.42
    assert len(facing) > 1000 and abs(np.mean(facing) - 0.3) < 0.05 and flips > 200


def test_both_yield_modes_draw_the_same_random_stream(make_env):
    states = []
    for redraw in (True, False):
        env = make_env(yield_config(redraw, n_cars=(30, 30)))
        env.reset(seed=5)
        for _ in range(20):
            _, _, term, trunc, _ = env.step(STAY_3)
            assert not (term or trunc)
        states.append(env.np_random.bit_generator.state)
        env.close()  # one libsumo simulation per process
    assert states[0] == states[1]


def test_a_saved_moment_keeps_the_yield_decisions(make_env):
    env = make_env(yield_config(redraw=False, n_cars=(30, 30)))
    env.reset(seed=11)
    for _ in range(5):
        env.step(STAY_3)
    snap = env.snapshot()
    rest = []
    for _ in range(10):
        obs, *_ = env.step(STAY_3)
        rest.append((obs, env.yield_intruder.copy(), env.yield_kept.copy()))
    env.reset(seed=99)
    env.restore(snap)
    for obs, intruder, kept in rest:
        obs2, *_ = env.step(STAY_3)
        np.testing.assert_array_equal(obs, obs2)
        np.testing.assert_array_equal(env.yield_intruder, intruder)
        np.testing.assert_array_equal(env.yield_kept, kept)
    # a snapshot taken before the yield state existed restores as "no intruder seen yet"
    old = {k: v for k, v in snap.items() if k not in ("yield_intruder", "yield_kept")}
    env.restore(old)
    assert np.all(env.yield_intruder == NO_CAR) and not env.yield_kept.any()
