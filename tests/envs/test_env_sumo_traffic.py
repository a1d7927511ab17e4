"""The env under traffic: sumo (level-0 cars SUMO's own, every car read back), and collisions
between background cars, seen in both traffics."""

import numpy as np
import pytest

from levelk_sumo.config import EnvConfig, PopulationParams, load_config
from levelk_sumo.sim.spawn import BLOCKED, EGO, FIRST_BACKGROUND

pytestmark = [pytest.mark.sumo]

STAY_0, STAY_3, STAY_5, CHANGE_0, CHANGE_3, CHANGE_5 = range(6)


def config(n_cars=(10, 10), **overrides) -> EnvConfig:
    return load_config(
        EnvConfig, None, {"scene.n_cars": f"[{n_cars[0]},{n_cars[1]}]", "traffic": "sumo", **overrides}
    )


def run(env, policy, seed):
    obs, info = env.reset(seed=seed)
    trace, infos = [obs], []
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        trace.append(obs)
        infos.append(info)
        if term or trunc:
            return np.array(trace), infos


def test_level0_cars_are_sumos_and_every_car_is_read_back(make_env):
    env = make_env(config((20, 20)))
    env.reset(seed=3)
    background = np.arange(len(env.ids)) >= FIRST_BACKGROUND
    assert (env.sumo_driven == background).all() and env.external[EGO] and not env.external[BLOCKED]
    x0 = env.state.x.copy()
    for _ in range(4):
        env.step(STAY_0)
    state = env.bridge.read_state()
    np.testing.assert_allclose(env.state.x, state["x"], atol=1e-9)  # the env's state is SUMO's
    np.testing.assert_allclose(env.state.y, state["y"], atol=1e-9)
    ext, own = env.external, env.sumo_driven
    np.testing.assert_allclose(env.state.heading[ext], state["heading"][ext], atol=1e-9)
    np.testing.assert_array_equal(env.lanes, state["lane"])
    # a SUMO car is SUMO's box along the lane, moving at SUMO's speed in the direction of SUMO's angle
    np.testing.assert_allclose(env.state.vx[own], state["speed"][own])
    np.testing.assert_allclose(env.state.vy[own], state["speed"][own] * np.tan(state["heading"][own]))
    assert (env.state.heading[own] == 0.0).all()
    assert (env.state.x[background] > x0[background]).any()  # SUMO moved its cars
    assert env.state.x[BLOCKED] == pytest.approx(x0[BLOCKED]) and env.state.speed[BLOCKED] == 0.0  # held


def test_sumo_steps_the_env_s_simulation_step(make_env):
    env = make_env(config((10, 10), sim_step="0.05"))
    env.reset(seed=3)
    start = env.bridge.time
    env.step(STAY_3)  # one decision: decision_period steps of 0.05 s
    assert env.bridge.step_length == 0.05
    assert env.bridge.time - start == pytest.approx(env.config.decision_period * 0.05)
    np.testing.assert_allclose(env.state.x, env.bridge.read_state()["x"], atol=1e-9)


def test_lateral_offsets_and_partial_lane_occupancy_exist(make_env):
    env = make_env(config((50, 50)))
    env.reset(seed=5)
    cars = env.sumo_driven
    offset = env.state.y - np.asarray(env.road.lane_centres_y)[env.lanes]
    assert (
        np.abs(offset[cars]).max() > 0.5 and np.abs(offset[cars]).mean() > 0.2
    )  # Table II's offsets, in SUMO
    half = 0.5 * env.config.vehicle.width
    over_the_line = (np.abs(offset[cars]) + half > 0.5 * env.road.lane_width).sum()
    assert over_the_line > 0  # bodies reaching into the next lane
    for _ in range(10):
        env.step(STAY_0)
    later = env.state.y - np.asarray(env.road.lane_centres_y)[env.lanes]
    # SL2015's alignment brings most of them back to their lane's centre (some are changing lanes)
    assert np.median(np.abs(later[cars])) < 0.5 * np.median(np.abs(offset[cars]))


def test_same_seed_same_episode_and_not_the_paper_s(make_env):
    env = make_env(config((20, 30)))
    rng_policy = lambda seed: (lambda r: lambda obs: int(r.integers(6)))(np.random.default_rng(seed))  # noqa: E731
    a, ia = run(env, rng_policy(1), seed=123)
    b, ib = run(env, rng_policy(1), seed=123)
    np.testing.assert_array_equal(a, b)
    assert [i["outcome"] for i in ia] == [i["outcome"] for i in ib]
    env.reset(seed=7)
    env.reset()  # an unseeded reset between: the seeded episode does not depend on what ran before
    c, _ = run(env, rng_policy(1), seed=123)
    np.testing.assert_array_equal(a, c)
    env.close()  # libsumo: one simulation per process
    paper = make_env(config((20, 30), traffic="paper"))
    p, _ = run(paper, rng_policy(1), seed=123)
    # the same scene at reset (SUMO's cars as SUMO's boxes: their initial headings only make them move sideways)
    np.testing.assert_allclose(a[0], p[0], atol=1e-2)
    assert len(p) != len(a) or not np.array_equal(p, a)  # then other traffic


def test_gymnasium_and_sb3_check_env(make_env):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make_env(config((4, 8)))
    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)


def overlap_two_background_cars(env) -> None:
    """Put background car 3 on top of background car 2 for the next step, whoever moves them."""
    s = env.state
    if env.sumo_traffic:  # SUMO's cars: placed once by moveToXY, then SUMO drives them on from there
        env.bridge.set_poses_of(np.array([3]), s.x[[2]] + 1.0, s.y[[2]], s.heading[[2]], None, env.lanes[[2]])
    else:
        s.x[3], s.y[3], s.heading[3] = s.x[2] + 1.0, s.y[2], s.heading[2]


@pytest.mark.parametrize("traffic", ["paper", "sumo"])
def test_a_collision_between_two_background_cars_is_counted(make_env, traffic):
    env = make_env(config((6, 6), traffic=traffic))
    _, info = env.reset(seed=2)
    assert info["background_collisions"] == 0
    overlap_two_background_cars(env)
    infos = [env.step(STAY_0)[4] for _ in range(2)]
    assert infos[-1]["background_collisions"] >= 1 and (2, 3) in {
        tuple(p) for p in env.background_pairs.tolist()
    }
    assert infos[-1]["outcome"] in (None, "timeout")  # the ego is not involved


@pytest.mark.parametrize("traffic", ["paper", "sumo"])
def test_background_collisions_stop_halts_both_cars(make_env, traffic):
    env = make_env(config((6, 6), traffic=traffic, background_collisions="stop"))
    env.reset(seed=2)
    overlap_two_background_cars(env)
    env.step(STAY_0)
    env.step(STAY_0)
    assert env.wrecked[[2, 3]].all() and not env.wrecked[[EGO, BLOCKED]].any()
    where = env.state.x[[2, 3]].copy()
    for _ in range(3):
        env.step(STAY_0)
    np.testing.assert_allclose(env.state.x[[2, 3]], where, atol=1e-6)
    assert (env.state.speed[[2, 3]] == 0.0).all()


def test_learned_background_cars_are_driven_as_under_paper(make_env):
    class Recorder:
        level = 1

        def __init__(self):
            self.calls = []

        def act(self, observations):
            self.calls.append(len(observations))
            return np.full(len(observations), STAY_5)

    policy = Recorder()
    cfg = config((10, 10), population=PopulationParams(bottom_levels=(1,), top_levels=(0,)))
    env = make_env(cfg, background_policies={1: policy})
    env.reset(seed=0)
    learned = env.driver == 1
    assert learned.sum() == 5 and (env.external == (learned | (np.arange(len(learned)) == EGO))).all()
    assert not env.sumo_driven[learned].any() and env.sumo_driven.sum() == 5
    assert len(env.bridge.ghost_ids) == learned.sum() + 1  # one ghost per car the project places
    x0 = env.state.x.copy()
    for _ in range(4):
        env.step(STAY_0)
    assert policy.calls == [5, 5, 5, 5]  # one batched call per decision
    assert (env.idm.v_des[learned] == 5.0).all()
    np.testing.assert_allclose(env.bridge.read_state()["x"][learned], env.state.x[learned], atol=1e-9)
    assert (env.state.x[learned] >= x0[learned] - 1e-9).all()


def test_a_rule_based_ego_in_sumo_traffic(make_env):
    env = make_env(config((10, 10), ego_driver="level0"))
    _, infos = run(env, lambda obs: 0, seed=1)
    assert infos[-1]["outcome"] in ("success", "collision", "timeout")


@pytest.mark.parametrize("with_sumo_state", [False, True])
def test_continue_from_a_saved_moment_reproduces_the_episode(make_env, replay_from_moment, with_sumo_state):
    """The episode is played again to the moment (SUMO's state files would not do: they lack part
    of SUMO's lane-change state), so the rest is the same, with or without the SUMO state."""
    env = make_env(config((20, 20)))
    actions = [CHANGE_3, STAY_3, CHANGE_0, STAY_3, STAY_0, STAY_3, CHANGE_3, STAY_5, STAY_3, STAY_0]
    first, again = replay_from_moment(env, 11, actions, with_sumo_state)
    for (obs, _, _, x), (obs2, _, _, x2) in zip(first, again):
        np.testing.assert_array_equal(obs, obs2)
        np.testing.assert_array_equal(x2, x)
    np.testing.assert_allclose(env.bridge.read_state()["x"], env.state.x, atol=1e-9)


def test_an_approximate_continuation_from_sumo_s_state_alone(make_env, tmp_path):
    """Without the episode's start (older snapshots), SUMO's state file continues it closely."""
    env = make_env(config((20, 20)))
    env.reset(seed=11)
    for a in (CHANGE_3, STAY_3, CHANGE_0, STAY_3, STAY_0):
        env.step(a)
    snap = dict(env.snapshot(), episode_start_rng=None)
    state = env.bridge.save_state(tmp_path / "moment.xml")
    for _ in range(3):
        env.step(STAY_3)
    x = env.state.x.copy()
    env.restore(snap, state)
    for _ in range(3):
        env.step(STAY_3)
    np.testing.assert_allclose(env.state.x, x, atol=0.5)
