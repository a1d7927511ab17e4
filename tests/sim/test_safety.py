"""The safety layer's prediction (levelk_sumo/sim/safety.py) on hand-built scenes: a lane change into a
car masks exactly the lane changes, an all-masked scene falls back to the least unsafe actions, many
observers at once give what each gives alone, and the kernel's pieces (box overlap, pruning)."""

import dataclasses
import functools

import numpy as np
import pytest

from levelk_sumo.config import EnvConfig, SafetyParams
from levelk_sumo.sim.collision import boxes_overlap
from levelk_sumo.sim.drivers import IdmTuple
from levelk_sumo.sim.physics import CarArrays, lane_table
from levelk_sumo.sim.road import RoadGeometry
from levelk_sumo.sim.safety import (
    action_masks,
    allowed_from_contacts,
    boxes_overlap_sized,
    safe_actions,
    safety_params,
)

ROAD = RoadGeometry("road", 0.0, 1000.0, 3.0, (1.5, 4.5))
LANES = lane_table(np.array([0.0, 3.0]), np.array([3.0, 6.0]), np.array([1.5, 4.5]))
SPEEDS = np.array([0.0, 3.0, 5.0])
BLOCKED = (300.0, 1.5, 0.0, 0.0, 0.0)  # car 1: the blocked car, far ahead
STAY, CHANGE = [0, 1, 2], [3, 4, 5]


def predict(cars, observers=(0,), config=None, standing=(), plans=None):
    """(allowed, contacts) of a scene of cars given as (x, y, speed, heading, steering); car 1 is the blocked car,
    the cars in ``standing`` never move either; ``plans``: the observers' plan actions (the keep_plan fallback)."""
    params = safety_params(config or EnvConfig(), ROAD)
    x, y, v, h, d = np.array(cars, dtype=float).T
    n = len(x)
    idm = IdmTuple(*(np.full(n, value) for value in (5.0, 1.5, 1.5, 3.0, 2.0, 4.0)))  # the agents' IDM
    lanes = ROAD.lane_of(y)
    movable = (np.arange(n) != 1) & ~np.isin(np.arange(n), standing)
    return action_masks(
        np.array(observers),
        CarArrays(x, y, v * np.cos(h), v * np.sin(h), h, d, lanes, lanes.copy()),
        movable,
        idm,
        np.zeros(n),
        LANES,
        SPEEDS,
        params,
        plans,
    )


def test_changing_lane_into_a_car_masks_exactly_those_actions():
    # the ego (car 0) on its lane's centre at 3 m/s, starting to steer up; a car drives beside it in the top lane
    ego = (100.0, 1.5, 3.0, 0.05, 0.1)
    allowed, contacts = predict([ego, BLOCKED, (100.0, 4.5, 3.0, 0.0, 0.0)])
    # changing lane at 3 or 5 m/s would run into it; staying, or "changing" at 0 m/s (it stops before the line), would not
    assert allowed[0].tolist() == [True, True, True, True, False, False]
    n_steps = safety_params(EnvConfig(), ROAD)[0]["n_steps"]
    assert (contacts[0, [4, 5], 0] <= n_steps).all() and (contacts[0, :4, 0] == n_steps + 2).all()
    # without the car every action is allowed
    alone, free = predict([ego, BLOCKED])
    assert alone.all() and (free[0, :, 0] == n_steps + 2).all()
    # standing across the lane line is masked even on an empty road: it could only wait for that lane's cars
    leaning, stuck = predict([(100.0, 2.3, 1.0, 0.25, 0.0), BLOCKED])
    assert not leaning[0, 0] and stuck[0, 0, 0] == n_steps + 1


def test_an_empty_road_allows_everything():
    allowed, _ = predict([(100.0, 1.5, 2.0, 0.0, 0.0), BLOCKED])
    assert allowed.all()


def test_an_all_masked_scene_falls_back_to_the_latest_contact_of_the_bodies():
    # the ego already leans far into the top lane, a top-lane car 2 m behind it: every action is predicted to touch
    cars = [(100.0, 2.4, 2.0, 0.3, 0.1), BLOCKED, (98.0, 4.5, 2.0, 0.0, 0.0)]
    allowed, contacts = predict(cars)
    n_steps = safety_params(EnvConfig(), ROAD)[0]["n_steps"]
    grown, bodies = contacts[0, :, 0], contacts[0, :, 1]
    assert (grown <= n_steps).all()  # no action is safe ...
    assert allowed[0].any() and not allowed[0].all()  # ... yet some are allowed: the least unsafe ones
    assert (
        allowed[0].tolist() == (bodies == bodies.max()).tolist()
    )  # here the bodies' latest contact decides alone
    assert allowed[0].tolist() == [True, True, True, True, False, False]


def test_the_fallback_order_bodies_first_then_the_grown_footprint():
    n = 20
    contacts = np.array(
        [
            [[5, 8], [6, 8], [3, 9], [4, 9], [2, 2], [n + 2, n + 1]],  # 5: safe
            [[5, 8], [6, 8], [3, 9], [4, 9], [2, 2], [n + 1, n + 1]],
        ]
    )  # 5: stuck, no contact
    allowed = allowed_from_contacts(contacts[..., 0], contacts[..., 1], n)
    assert allowed[0].tolist() == [False] * 5 + [True]  # a safe action: only it
    assert allowed[1].tolist() == [False] * 5 + [True]  # none safe: no contact at all beats every contact
    contacts[1, 5] = [3, 9]
    allowed = allowed_from_contacts(contacts[..., 0], contacts[..., 1], n)
    assert allowed[1].tolist() == [
        False,
        False,
        False,
        True,
        False,
        False,
    ]  # bodies touch latest (9), then grown latest (4)


def with_safety(config=None, **fields):
    """``config`` (default: the default env) with the given ``env.safety`` fields."""
    config = config or EnvConfig()
    return dataclasses.replace(config, safety=dataclasses.replace(config.safety, **fields))


keep_plan = functools.partial(with_safety, fallback="keep_plan")
idm_front = functools.partial(with_safety, neighbour_front="idm")
any_continuation = functools.partial(with_safety, continuation="any")


def test_the_keep_plan_fallback_continues_each_observers_plan_and_only_when_nothing_is_safe():
    from levelk_sumo.sim.safety import plan_actions

    # "stay" at the speed last given: the nearest of the 3 action speeds (m/s)
    assert plan_actions(np.array([0.0, 3.0, 5.0, 2.9, 0.2]), SPEEDS).tolist() == [0, 1, 2, 1, 0]
    # the all-masked scene above, seen by the ego (plan: stay at 3 m/s) and the top-lane car (plan: stay at 0 m/s)
    cars = [(100.0, 2.4, 2.0, 0.3, 0.1), BLOCKED, (98.0, 4.5, 2.0, 0.0, 0.0)]
    latest, contacts = predict(cars, observers=(0, 2))
    assert not safe_actions(contacts[0, :, 0], safety_params(EnvConfig(), ROAD)[0]["n_steps"]).any()
    allowed, same = predict(cars, observers=(0, 2), plans=np.array([1, 0]))
    assert np.array_equal(same, contacts)  # the same prediction: only the choice among unsafe actions differs
    assert allowed[0].tolist() == [False, True, False, False, False, False]
    n_steps = safety_params(EnvConfig(), ROAD)[0]["n_steps"]
    if safe_actions(
        contacts[1, :, 0], n_steps
    ).any():  # the car behind has a safe action: the plan plays no part
        assert np.array_equal(allowed[1], latest[1])
    else:
        assert allowed[1].tolist() == [True] + [False] * 5
    # an observer without a plan yet (-1) falls back to the latest contact, as without plans
    first, _ = predict(cars, observers=(0, 2), plans=np.array([-1, -1]))
    assert np.array_equal(first, latest)
    # where some action is safe, the fallback changes nothing
    scene = [(100.0, 1.5, 3.0, 0.05, 0.1), BLOCKED, (100.0, 4.5, 3.0, 0.0, 0.0)]
    assert np.array_equal(predict(scene, plans=np.array([5]))[0], predict(scene)[0])
    n = 20
    contacts = np.array([[[5, 8], [6, 8], [3, 9], [4, 9], [2, 2], [n + 2, n + 1]], [[5, 8]] * 6])
    allowed = allowed_from_contacts(contacts[..., 0], contacts[..., 1], n, plans=np.array([1, 4]))
    assert allowed.tolist() == [[False] * 5 + [True], [False] * 4 + [True, False]]


@pytest.mark.sumo
def test_the_env_gives_the_keep_plan_fallback_its_cars_last_actions():
    from levelk_sumo.envs.merge_env import EGO, LevelKMergeEnv
    from levelk_sumo.sim.safety import plan_actions

    config = keep_plan(dataclasses.replace(EnvConfig(), safety=SafetyParams(mode="mask")))
    env = LevelKMergeEnv(config)
    try:
        env.reset(seed=3)
        allowed, contacts = env.compute_masks(np.array([EGO]))  # before the first decision: no plan yet
        n_steps = env.safety_horizon_steps
        assert np.array_equal(allowed, allowed_from_contacts(contacts[..., 0], contacts[..., 1], n_steps))
        env.step(4)  # change lane at 3 m/s: the plan is now "stay at 3 m/s"
        assert plan_actions(env.idm.v_des[[EGO]], env._speeds).tolist() == [1]
        allowed, contacts = env.compute_masks(np.array([EGO]))
        assert np.array_equal(
            allowed, allowed_from_contacts(contacts[..., 0], contacts[..., 1], n_steps, np.array([1]))
        )
    finally:
        env.close()


def test_many_observers_at_once_give_what_each_gives_alone():
    rng = np.random.default_rng(3)
    cars = [(100.0, 1.5, 1.0, 0.0, 0.0), BLOCKED]
    for lane_y in (1.5, 4.5):
        for x in np.arange(60.0, 130.0, 6.5):
            cars.append(
                (
                    x + rng.uniform(-1, 1),
                    lane_y + rng.uniform(-0.6, 0.6),
                    rng.uniform(0, 3),
                    rng.uniform(-0.15, 0.15),
                    rng.uniform(-0.1, 0.1),
                )
            )
    observers = [0] + list(range(2, len(cars), 3))
    together, contacts = predict(cars, observers)
    assert not together.all()  # the dense scene masks something
    for row, i in enumerate(observers):
        alone, own = predict(cars, [i])
        assert (alone[0] == together[row]).all() and (own[0] == contacts[row]).all()


def test_a_far_car_changes_nothing_and_the_blocked_car_never_moves():
    scene = [(100.0, 2.1, 3.0, 0.1, 0.1), BLOCKED, (100.0, 4.5, 3.0, 0.0, 0.0)]
    allowed, contacts = predict(scene)
    far_allowed, far_contacts = predict(scene + [(400.0, 4.5, 5.0, 0.0, 0.0)])
    assert (allowed == far_allowed).all() and (contacts == far_contacts).all()
    # the blocked car right ahead: driving on at 5 m/s would hit it only if it moved towards the ego
    stuck_ahead, c = predict([(100.0, 1.5, 0.0, 0.0, 0.0), (106.0, 1.5, 0.0, 0.0, 0.0)])
    assert stuck_ahead[0, STAY].all()


def test_a_longer_horizon_masks_no_less():
    cars = [(100.0, 1.9, 2.0, 0.15, 0.05), BLOCKED, (92.0, 4.5, 2.5, 0.0, 0.0), (112.0, 4.4, 1.0, 0.0, 0.0)]
    short = dataclasses.replace(EnvConfig(), safety=SafetyParams(horizon=1.0))
    longer = dataclasses.replace(EnvConfig(), safety=SafetyParams(horizon=3.0))
    (_, c_short), (_, c_long) = predict(cars, config=short), predict(cars, config=longer)
    safe_long = c_long[0, :, 0] > 31
    assert not (safe_long & ~(c_short[0, :, 0] > 11)).any()  # safe over 3 s implies safe over 1 s


def test_sized_boxes_agree_with_the_collision_test():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        xa, ya, xb, yb = rng.uniform(-4, 4, 4)
        ha, hb = rng.uniform(-np.pi, np.pi, 2)
        assert boxes_overlap_sized(xa, ya, ha, 2.0, 0.9, xb, yb, hb, 2.0, 0.9) == boxes_overlap(
            xa, ya, ha, xb, yb, hb, 4.0, 1.8
        )
    assert boxes_overlap_sized(0.0, 0.0, 0.0, 2.0, 0.9, 6.0, 0.0, 0.0, 4.0, 0.9)  # a long box reaches further
    assert boxes_overlap_sized(0.0, 0.0, 0.0, 2.0, 0.9, 6.5, 0.0, 0.0, 4.0, 0.9) is not True


def test_the_parameters_follow_the_config():
    config = dataclasses.replace(EnvConfig(), safety=SafetyParams(horizon=1.5, follower_reaction=0.3))
    p = safety_params(config, ROAD)[0]
    assert p["n_steps"] == 15 and p["action_steps"] == 5 and p["reaction_steps"] == 3
    with pytest.raises(Exception, match="safety.mode"):
        dataclasses.replace(EnvConfig(), safety=SafetyParams(mode="maybe")).validate()


def test_an_idm_front_bound_sees_a_standing_car_that_will_move_off():
    # the ego stands leaning 0.8 m into the top lane; a top-lane car stands 2 m behind its rear, the lane ahead empty
    ego = (100.0, 2.9, 0.0, 0.0, 0.0)
    behind = (94.0, 4.5, 0.0, 0.0, 0.0)
    n_steps = safety_params(EnvConfig(), ROAD)[0]["n_steps"]
    _, constant = predict([ego, BLOCKED, behind])
    assert (
        constant[0, [0, 3], 0] > n_steps
    ).all()  # at constant speed it stays where it is: stopping shows no contact
    _, idm = predict([ego, BLOCKED, behind], config=idm_front())
    # by its IDM (a_max 3 m/s^2) it covers the 1.75 m to the ego's grown rear in about 1.1 s: stopping touches
    assert (idm[0, [0, 3], 0] <= n_steps).all()
    assert (idm[0, [0, 3], 0] <= 13).all()


def front_bounds(cars, target_lanes=None, observers=(0,), standing=()):
    """The IDM front bounds (K + 1, n, 6) of a scene as :func:`predict` takes it."""
    from levelk_sumo.sim.safety import _idm_front_bounds

    params = safety_params(idm_front(), ROAD)
    x, y, v, h, d = np.array(cars, dtype=float).T
    n = len(x)
    idm = IdmTuple(*(np.full(n, value) for value in (5.0, 1.5, 1.5, 3.0, 2.0, 4.0)))
    lanes = ROAD.lane_of(y)
    targets = lanes.copy() if target_lanes is None else np.array(target_lanes)
    movable = (np.arange(n) != 1) & ~np.isin(np.arange(n), standing)
    out = np.empty((params[0]["n_steps"] + 1, n, 6))
    cars = CarArrays(x, y, v * np.cos(h), v * np.sin(h), h, d, lanes, targets)
    _idm_front_bounds(np.array(observers), cars, movable, idm, SPEEDS, LANES, params[0], out)
    return out


def test_an_idm_front_bound_follows_the_idm_behind_its_lane_leader():
    ego = (50.0, 1.5, 0.0, 0.0, 0.0)
    # car 2 alone in the top lane from standstill: the IDM's free start, a_max (1 - 0) over the first 0.1 s step
    alone = front_bounds([ego, BLOCKED, (88.0, 4.5, 0.0, 0.0, 0.0)])
    assert alone[1, 2, 2] == pytest.approx(3.0 * 0.1)
    assert alone[-1, 2, 0] > 88.0 + 4.0  # it covers metres within the 2 s horizon
    # behind a car that cannot move, 1 m ahead of its front (below s_min): it never moves
    held = front_bounds([ego, BLOCKED, (88.0, 4.5, 0.0, 0.0, 0.0), (93.0, 4.5, 0.0, 0.0, 0.0)], standing=(3,))
    assert held[-1, 2, 0] == pytest.approx(88.0) and held[-1, 3, 0] == 93.0
    # a leader changing out of the lane (its target lane the other one) holds nobody back
    leaving = front_bounds(
        [ego, BLOCKED, (88.0, 4.5, 0.0, 0.0, 0.0), (93.0, 4.5, 0.0, 0.0, 0.0)],
        target_lanes=[0, 0, 1, 0],
        standing=(3,),
    )
    assert leaving[-1, 2, 0] == pytest.approx(alone[-1, 2, 0])
    # nor does an observer: the prediction follows each observer itself
    observed = front_bounds(
        [ego, BLOCKED, (88.0, 4.5, 0.0, 0.0, 0.0), (93.0, 4.5, 0.0, 0.0, 0.0)],
        observers=(0, 3),
        standing=(3,),
    )
    assert observed[-1, 2, 0] == pytest.approx(alone[-1, 2, 0])


def test_the_idm_front_bound_is_never_behind_the_constant_speed_one():
    # a moving top-lane car with nothing ahead: its IDM speeds it up, so any contact comes no later than at constant speed
    rng = np.random.default_rng(3)
    for _ in range(20):
        ego = (100.0, rng.uniform(1.5, 2.6), rng.uniform(0.0, 3.0), rng.uniform(0.0, 0.3), 0.0)
        other = (100.0 + rng.uniform(-12.0, -3.0), 4.5, rng.uniform(0.0, 4.0), 0.0, 0.0)
        _, constant = predict([ego, BLOCKED, other])
        _, idm = predict([ego, BLOCKED, other], config=idm_front())
        assert (idm[0, :, 0] <= constant[0, :, 0]).all()


@pytest.mark.parametrize(
    "field, bad, other",
    [("fallback", "brake", "keep_plan"), ("neighbour_front", "fast", "idm"), ("continuation", "tree", "any")],
)
def test_a_safety_field_added_later_is_checked_and_left_out_of_masked_identities_at_its_default(
    field, bad, other
):
    from levelk_sumo.config import ConfigError, identity_dict

    with pytest.raises(ConfigError, match=f"safety.{field} must be one of"):
        with_safety(**{field: bad}).validate()
    masked = dataclasses.replace(EnvConfig(), safety=SafetyParams(mode="mask"))
    assert field not in identity_dict(masked)["safety"]
    assert identity_dict(with_safety(masked, **{field: other}))["safety"][field] == other


def test_the_idm_front_bound_reaches_the_kernel_parameters():
    assert (
        safety_params(idm_front(), ROAD)[0]["neighbour_idm"] == 1
        and safety_params(EnvConfig(), ROAD)[0]["neighbour_idm"] == 0
    )


def test_any_continuation_allows_a_lane_change_that_only_pressing_on_saves():
    # the ego leans towards the top lane at 1 m/s; a slow top-lane car 10 m ahead, another 20 m behind.  Changing lane
    # at 3 or 5 m/s, then "stay" (giving the change up), is predicted to touch; pressing on at the next decision is not
    cars = [(100.0, 2.2, 1.0, 0.15, 0.05), BLOCKED, (80.0, 4.5, 3.0, 0.0, 0.0), (110.0, 4.5, 1.0, 0.0, 0.0)]
    stay, _ = predict(cars)
    deeper, _ = predict(cars, config=any_continuation())
    assert not stay[0, [4, 5]].any() and deeper[0, [4, 5]].all()
    assert safety_params(any_continuation(), ROAD)[0]["any_continuation"] == 1
    assert safety_params(EnvConfig(), ROAD)[0]["any_continuation"] == 0


def test_any_continuation_finds_safe_what_stay_finds_safe_and_ranks_every_action_no_lower():
    # "stay" at the same speed is one of the continuations searched: whatever it finds safe, the search does, and each
    # action's least unsafe continuation ranks at least as high (body contact first, then the grown footprint)
    rng = np.random.default_rng(7)
    for _ in range(20):
        cars = [(100.0, 1.5 + rng.uniform(0, 1.2), rng.uniform(0, 4), rng.uniform(0, 0.2), 0.0), BLOCKED]
        for lane_y in (1.5, 4.5):
            for x in np.arange(70.0, 130.0, 7.0):
                if abs(x - 100.0) > 5.0 or lane_y > 3.0:
                    cars.append(
                        (x + rng.uniform(-1, 1), lane_y + rng.uniform(-0.4, 0.4), rng.uniform(0, 4), 0.0, 0.0)
                    )
        observers = [0] + list(range(2, len(cars), 4))
        _, c_stay = predict(cars, observers)
        _, c_deep = predict(cars, observers, config=any_continuation())
        n_steps = safety_params(EnvConfig(), ROAD)[0]["n_steps"]
        safe_stay, safe_deep = safe_actions(c_stay[..., 0], n_steps), safe_actions(c_deep[..., 0], n_steps)
        assert not (safe_stay & ~safe_deep).any()
        rank = lambda c: c[..., 1] * 1000 + c[..., 0]  # noqa: E731
        assert (rank(c_deep) >= rank(c_stay)).all()
