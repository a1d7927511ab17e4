"""The fail-safe shield's check (levelk_sumo.sim.shield) on hand-built scenes: it refuses exactly the
merges whose fail-safe manoeuvre can be run into, and a manoeuvre it accepts stays free to a standstill."""

from __future__ import annotations

import numpy as np
import pytest

from levelk_sumo.config import EnvConfig
from levelk_sumo.sim.collision import boxes_overlap
from levelk_sumo.sim.drivers import lateral_half_extent
from levelk_sumo.sim.dynamics import integrate_car, pd_lateral_accel
from levelk_sumo.sim.road import RoadGeometry
from levelk_sumo.sim.shield import (
    BREACHES,
    NOT_SETTLED,
    SAFE,
    bounds_arrays,
    breached_assumption,
    check_manoeuvre,
    check_scene,
    failsafe_brakes,
    hull_box,
    near_cars,
    nominal_prefix,
    other_bounds,
    shield_params,
    verify_scene,
)

ROAD = RoadGeometry("road", 0.0, 1000.0, 3.0, (1.5, 4.5))
CENTRES = np.array(ROAD.lane_centres_y)
CONFIG = EnvConfig()
PARAMS = shield_params(CONFIG, ROAD)
P = PARAMS.view(np.recarray)[0]
SPEEDS = np.array(CONFIG.action_speeds)
BRAKES = failsafe_brakes(CONFIG)  # m/s^2, the fail-safe manoeuvres' braking levels, hardest first
EGO_IDM = np.array([1.5, 1.5, 3.0, 2.0, 4.0])  # the agents' IDM: T, s_min, a_max, d_cmf, delta
A_MAX = 3.0  # m/s^2, every car's IDM a_max here
L, W = CONFIG.vehicle.length, CONFIG.vehicle.width


def scene(gap_behind: float, speed: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """The ego half-way through a merge (its centre still in the bottom lane, heading 0.3 rad) at 3 m/s,
    the blocked car 50 m ahead, and one top-lane car ``gap_behind`` m (centre to centre) behind the ego
    at ``speed``: rows x, y, vx, vy, heading, steering, and the lanes."""
    h = 0.3
    cars = np.array(
        [
            [300.0, 2.3, 3.0 * np.cos(h), 3.0 * np.sin(h), h, 0.0],
            [350.0, 1.5, 0.0, 0.0, 0.0, 0.0],
            [300.0 - gap_behind, 4.5, speed, 0.0, 0.0, 0.0],
        ]
    )
    return cars, np.array([0, 0, 1])


def per_car(cars, lanes):
    movable = np.array([True, False, True])
    a_max = np.full(3, A_MAX)
    v_cap = np.maximum(np.hypot(cars[:, 2], cars[:, 3]), SPEEDS.max())
    return CENTRES[lanes], movable, a_max, v_cap, near_cars(cars, 0, v_cap, PARAMS)


def shield_mask(cars, lanes):
    target_y, movable, a_max, v_cap, _ = per_car(cars, lanes)
    return verify_scene(0, cars, target_y, movable, a_max, v_cap, EGO_IDM, SPEEDS, CENTRES, PARAMS, BRAKES)


def step(state, a_lon, target_y):
    """One step of the project's kinematics with the PD law on ``target_y``."""
    x, y, vx, vy, h, d = state
    a_lat = pd_lateral_accel(y, vy, target_y, P.kp, P.kd)
    return np.array(
        integrate_car(
            x, y, vx, vy, h, d, a_lon, a_lat, P.dt, P.wheelbase, P.max_steering, P.max_steering_rate,
            P.max_heading, target_y - y, P.settle_factor, P.rear_offset,
        )
    )  # fmt: skip


def ego_path(cars, action, branch, brake=P.max_brake):
    """The ego's states: ``branch`` steps of the action's nominal prefix, then its fail-safe braking at
    ``brake`` (m/s^2) to a stand."""
    prefix = np.empty((P.action_steps, 6))
    target = 1 if action >= 3 else 0
    nominal_prefix(0, cars, SPEEDS[action % 3], target, *EGO_IDM, CENTRES, PARAMS, prefix)
    path = list(prefix[:branch])
    lane_y = CENTRES[ROAD.lane_of(path[-1][1])]
    while np.hypot(path[-1][2], path[-1][3]) > 0.0:
        path.append(step(path[-1], -brake, lane_y))
    return path


def adversary_hits(path, car, accel, steps=60):
    """Does the top-lane car, speeding up (or braking) at ``accel`` until it has followed the ego's body
    (behind it, overlapping across the road) for the reaction time, then braking at the follower's
    braking to a stand, touch the ego along ``path`` (held at its last state)?"""
    following = -1
    for k in range(1, steps + 1):
        ego = path[min(k, len(path) - 1)]
        brakes = following >= P.reaction_steps
        speed = np.hypot(car[2], car[3])
        a = -P.follower_brake if brakes else min(accel, (SPEEDS.max() - speed) / P.dt)
        car = step(car, a, 4.5)
        overlap = abs(car[1] - ego[1]) < lateral_half_extent(ego[4], L, W) + lateral_half_extent(car[4], L, W)
        following = following + 1 if car[0] < ego[0] and overlap else -1
        if boxes_overlap(ego[0], ego[1], ego[4], car[0], car[1], car[4], L, W):
            return True
    return False


def some_fail_safe_is_hit(cars, action):
    """Ground truth by brute force: after some step of the action's decision period, is every one of the
    ego's fail-safe manoeuvres (each braking level) run into by the top-lane car driving in one of the
    ways the assumptions allow?"""
    for branch in range(1, P.action_steps + 1):
        if all(
            any(adversary_hits(ego_path(cars, action, branch, brake), cars[2].copy(), accel) for accel in
                np.linspace(-P.lead_brake, A_MAX, 6))
            for brake in BRAKES
        ):  # fmt: skip
            return True
    return False


@pytest.mark.parametrize("gap_behind", [4.0, 40.0])
def test_the_shield_refuses_exactly_the_actions_whose_fail_safe_is_run_into(gap_behind):
    cars, lanes = scene(gap_behind)
    mask, results = shield_mask(cars, lanes)
    for action in range(6):
        assert mask[action] == (not some_fail_safe_is_hit(cars, action)), (action, results)


def test_a_close_car_behind_refuses_the_fast_merges_and_a_far_one_none():
    """4 m behind (centres), the top-lane car refuses both moving merges under the hardest fail-safe alone;
    with the gentler levels the merge at 5 m/s, which pulls ahead of it, can brake softly enough for it."""
    close, _ = shield_mask(*scene(4.0))
    far, _ = shield_mask(*scene(40.0))
    assert far.all()
    assert not close[4] and close[5]
    target_y, movable, a_max, v_cap, _ = per_car(*scene(4.0))
    hardest, _ = verify_scene(
        0, scene(4.0)[0], target_y, movable, a_max, v_cap, EGO_IDM, SPEEDS, CENTRES, PARAMS, BRAKES[:1]
    )
    assert not hardest[4] and not hardest[5]


def bounds_of(cars, lanes):
    target_y, movable, a_max, v_cap, near = per_car(cars, lanes)
    lo, hi, done = bounds_arrays(len(cars), PARAMS)
    other_bounds(cars, near, target_y, movable, a_max, v_cap, PARAMS, lo, hi, done)
    return (lo, hi, done), near, movable, a_max, v_cap, target_y


def test_an_accepted_fail_safe_stays_free_to_a_standstill_and_stays_accepted():
    """From an accepted step, the recorded plan replayed control by control reproduces the checked
    manoeuvre, is never touched by the other car at either extreme of what it may do, and is accepted
    again from every state along it (the check is consistent over time)."""
    cars, lanes = scene(12.0)
    bounds, near, movable, a_max, v_cap, target_y = bounds_of(cars, lanes)
    prefix = np.empty((P.action_steps, 6))
    nominal_prefix(0, cars, SPEEDS[2], 1, *EGO_IDM, CENTRES, PARAMS, prefix)  # merge at 5 m/s
    plan = np.zeros((P.max_steps, 3))
    code, rows, _ = check_manoeuvre(
        0,
        cars[0],
        prefix,
        1,
        *bounds,
        near,
        movable,
        a_max,
        v_cap,
        target_y,
        CENTRES,
        PARAMS,
        P.max_brake,
        plan,
    )
    assert code == SAFE and rows > 0
    ego = [prefix[0]]
    for a_lon, a_lat, error in plan[:rows]:  # the controls as recorded
        x, y, vx, vy, h, d = ego[-1]
        ego.append(
            np.array(
                integrate_car(
                    x,
                    y,
                    vx,
                    vy,
                    h,
                    d,
                    a_lon,
                    a_lat,
                    P.dt,
                    P.wheelbase,
                    P.max_steering,
                    P.max_steering_rate,
                    P.max_heading,
                    error,
                    P.settle_factor,
                    P.rear_offset,
                )
            )  # fmt: skip
        )
    assert np.hypot(*ego[-1][2:4]) == 0.0  # it ends standing
    lane_y = CENTRES[ROAD.lane_of(prefix[0][1])]
    assert np.allclose(ego[1], step(prefix[0], -P.max_brake, lane_y), rtol=0, atol=0)
    path = [cars[0], *ego]
    for accel in (-P.lead_brake, 0.0, A_MAX):  # the other car braking, steady, speeding up
        assert not adversary_hits(path, cars[2].copy(), accel)
    # from each state along the plan, with the other car advanced along either bound, it passes again
    for k in range(1, len(ego)):
        for bound in bounds[:2]:
            later = cars.copy()
            later[0] = ego[k - 1]
            later[2] = bound[k, 2]
            b2, n2, m2, a2, v2, t2 = bounds_of(later, lanes)
            rest = np.array(ego[k:]) if k < len(ego) else np.empty((0, 6))
            code, _, _ = check_manoeuvre(
                0,
                later[0],
                rest,
                len(rest),
                *b2,
                n2,
                m2,
                a2,
                v2,
                t2,
                CENTRES,
                PARAMS,
                P.max_brake,
                plan.copy(),
            )
            assert code == SAFE, (k, code)


def test_an_ego_standing_across_the_lane_line_must_leave_that_lane_s_car_room_to_stop():
    """Stopped half in the top lane (heading 0.4 rad): a top-lane car coming at 5 m/s is a follower of
    the ego's body; 20 m behind it can stop (passes), 4 m behind it cannot (it is the car run into)."""
    for behind, safe in ((20.0, True), (4.0, False)):
        cars = np.array(
            [
                [300.0, 2.6, 0.0, 0.0, 0.4, 0.0],
                [350.0, 1.5, 0.0, 0.0, 0.0, 0.0],
                [300.0 - behind, 4.5, 5.0, 0.0, 0.0, 0.0],
            ]
        )
        bounds, near, movable, a_max, v_cap, target_y = bounds_of(cars, np.array([0, 0, 1]))
        code, _, culprit = check_manoeuvre(
            0, cars[0], np.empty((0, 6)), 0, *bounds, near, movable, a_max, v_cap, target_y, CENTRES, PARAMS,
            P.max_brake, np.zeros((P.max_steps, 3)),
        )  # fmt: skip
        assert (code == SAFE) == safe, (behind, code)
        assert culprit == (-1 if safe else 2)


def test_a_car_ahead_braking_hardest_is_what_the_ego_must_stop_behind():
    """A leader 6 m ahead (centres; 2 m bumper gap) at the ego's 5 m/s: the ego's stop (0.1 s late at
    8 m/s^2) fits behind it braking at 8 m/s^2 too; at a 0.5 m gap it does not."""
    for gap, safe in ((2.0, True), (0.5, False)):
        cars = np.array(
            [
                [300.0, 1.5, 5.0, 0.0, 0.0, 0.0],
                [350.0, 1.5, 0.0, 0.0, 0.0, 0.0],
                [300.0 + L + gap, 1.5, 5.0, 0.0, 0.0, 0.0],
            ]
        )
        bounds, near, movable, a_max, v_cap, target_y = bounds_of(cars, np.array([0, 0, 0]))
        reached = step(cars[0], 0.0, 1.5)[None, :]  # one step at constant speed, then the fail-safe
        code, _, _ = check_manoeuvre(
            0, cars[0], reached, 1, *bounds, near, movable, a_max, v_cap, target_y, CENTRES, PARAMS,
            P.max_brake, np.zeros((P.max_steps, 3)),
        )  # fmt: skip
        assert (code == SAFE) == safe, (gap, code)


def test_the_hull_box_holds_both_footprints():
    cx, cy, h, hl, hw = hull_box(10.0, 1.0, 0.1, 14.0, 1.3, 0.3, L, W)
    for x, y, heading in ((10.0, 1.0, 0.1), (14.0, 1.3, 0.3)):
        c, s = np.cos(heading), np.sin(heading)
        for du, dv in ((L / 2, W / 2), (L / 2, -W / 2), (-L / 2, W / 2), (-L / 2, -W / 2)):
            px, py = x + du * c - dv * s, y + du * s + dv * c
            u = (px - cx) * np.cos(h) + (py - cy) * np.sin(h)
            v = -(px - cx) * np.sin(h) + (py - cy) * np.cos(h)
            assert abs(u) <= hl + 1e-9 and abs(v) <= hw + 1e-9
    assert NOT_SETTLED > P.max_steps


def close_follower_scene(gap: float) -> tuple[np.ndarray, np.ndarray]:
    """The ego at 4 m/s in the bottom lane, a car ``gap`` m (bumper to bumper) behind it in the same lane
    at the same speed, the blocked car far ahead: rows x, y, vx, vy, heading, steering, and the lanes."""
    cars = np.array(
        [
            [300.0, 1.5, 4.0, 0.0, 0.0, 0.0],
            [500.0, 1.5, 0.0, 0.0, 0.0, 0.0],
            [300.0 - L - gap, 1.5, 4.0, 0.0, 0.0, 0.0],
        ]
    )
    return cars, np.array([0, 0, 0])


def follower_hits(path, car, accel, steps=80):
    """Does the car behind, speeding up (or braking) at ``accel`` for the reaction time, then braking at
    the follower's braking to a stand, run into the ego along ``path`` (held at its last state)?"""
    for k in range(1, steps + 1):
        ego = path[min(k, len(path) - 1)]
        speed = np.hypot(car[2], car[3])
        a = -P.follower_brake if k > P.reaction_steps else min(accel, (SPEEDS.max() - speed) / P.dt)
        car = step(car, a, 1.5)
        if boxes_overlap(ego[0], ego[1], ego[4], car[0], car[1], car[4], L, W):
            return True
    return False


def test_a_close_follower_refuses_the_hardest_fail_safe_but_a_gentler_one_passes_and_holds():
    """0.6 m behind at 4 m/s, the follower cannot stop behind an ego braking at 8 m/s^2, but it can behind
    one braking more gently: the check passes on a gentler level, and its plan, replayed, is never run into
    by the follower at either extreme of what it may do before it reacts."""
    cars, lanes = close_follower_scene(0.6)
    bounds, near, movable, a_max, v_cap, target_y = bounds_of(cars, lanes)
    args = (0, cars[0], np.empty((0, 6)), 0, *bounds, near, movable, a_max, v_cap, target_y, CENTRES, PARAMS)
    hardest, _, culprit = check_manoeuvre(*args, BRAKES[0], np.zeros((P.max_steps, 3)))
    assert hardest != SAFE and culprit == 2
    plan = np.zeros((P.max_steps, 3))
    code, rows, _, level = check_scene(
        0, cars, np.empty((0, 6)), target_y, movable, a_max, v_cap, CENTRES, PARAMS, BRAKES, plan
    )
    assert code == SAFE and level > 0
    assert np.all(plan[:rows, 0] == -BRAKES[level])
    path = [cars[0]]
    for a_lon, _, _ in plan[:rows]:
        path.append(step(path[-1], a_lon, 1.5))
    assert np.hypot(*path[-1][2:4]) == 0.0
    assert not follower_hits(path, cars[2].copy(), A_MAX) and not follower_hits(path, cars[2].copy(), 0.0)
    assert follower_hits(ego_path(cars, 0, 1, BRAKES[0])[1:], cars[2].copy(), 0.0)  # the hardest is run into
    # with the hardest level alone there is no verified fail-safe
    alone, _, _, _ = check_scene(
        0, cars, np.empty((0, 6)), target_y, movable, a_max, v_cap, CENTRES, PARAMS, BRAKES[:1], plan
    )
    assert alone != SAFE


def lane_changer(speed: float) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """Car 1 half-way through a lane change to the top lane (y 2.3 m, heading 0.3 rad) at ``speed`` m/s,
    far from car 0: the cars (2, 6) and the scene a check takes (cars, target_y, movable, a_max, v_cap)."""
    h = 0.3
    cars = np.array(
        [[0.0, 1.5, 0.0, 0.0, 0.0, 0.0], [300.0, 2.3, speed * np.cos(h), speed * np.sin(h), h, 0.0]]
    )
    v_cap = np.maximum(np.hypot(cars[:, 2], cars[:, 3]), SPEEDS.max())
    return cars, (cars, CENTRES[[0, 1]], np.array([True, True]), np.full(2, A_MAX), v_cap)


def breaches_along(speed: float, accelerations, target_y: float = 4.5) -> list[str]:
    """What :func:`breached_assumption` names at each step of the lane changer driven by ``accelerations``
    (m/s^2, one per step) on its PD path to ``target_y`` (m)."""
    cars, scene = lane_changer(speed)
    state, found = cars[1].copy(), []
    for k, a_lon in enumerate(accelerations, start=1):
        state = step(state, a_lon, target_y)
        found.append(breached_assumption(1, state, target_y, scene, k, PARAMS))
    return found


def test_a_car_at_either_bound_breaks_nothing_and_one_beyond_them_is_named():
    assert set(breaches_along(4.0, [-P.lead_brake] * 40)) == {"none"}
    assert set(breaches_along(4.0, [A_MAX] * 3)) == {"none"}
    assert breaches_along(4.0, [A_MAX + 2.0] * 3)[-1] == "outside_speed_bounds"  # faster than its IDM can
    assert breaches_along(4.0, [0.0] * 3, target_y=1.5)[-1] == "changed_target_lane"
    assert BREACHES[0] == "unverified_start" and BREACHES[-1] == "none"


def test_a_lane_changer_keeping_its_speed_leaves_the_box_of_its_bounds_and_is_named_so():
    """The gap docs/model.md states: the box holds the bounds' footprints, not those of every speed
    between them; a car mid lane change at a constant 2 m/s ends outside it while its speed keeps within
    its bounds."""
    found = breaches_along(2.0, [0.0] * 30)
    assert "left_occupancy_box" in found and "outside_speed_bounds" not in found
