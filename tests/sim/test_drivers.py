"""Level-0 driver against its equations: IDM, the cooperative yield area, MOBIL."""

import numpy as np
import pytest

from levelk_sumo.sim.drivers import (
    NO_CAR,
    IdmArrays,
    cooperative_leaders,
    find_leaders,
    idm_accel,
    lane_neighbours,
    leader_candidates,
    mobil_lane_choice,
)

L, W = 4.0, 1.8


def idm(n, v_des=5.0, T=1.5, s0=2.0, a=3.0, b=2.0, delta=4.0):
    f = lambda v: np.full(n, float(v))  # noqa: E731
    return IdmArrays(v_des=f(v_des), time_headway=f(T), s_min=f(s0), a_max=f(a), d_cmf=f(b), delta=f(delta))


def test_idm_free_road():
    a = idm_accel(np.array([2.5]), idm(1), np.array([np.inf]), np.array([0.0]), np.array([False]))
    assert a[0] == pytest.approx(3.0 * (1 - (2.5 / 5.0) ** 4))


def test_idm_with_leader_matches_formula():
    v, vl, s = 3.0, 1.0, 6.0
    s_star = 2.0 + v * 1.5 + v * (v - vl) / (2 * np.sqrt(3.0 * 2.0))
    expected = 3.0 * (1 - (v / 5.0) ** 4 - (s_star / s) ** 2)
    a = idm_accel(np.array([v]), idm(1), np.array([s]), np.array([vl]), np.array([True]))
    assert a[0] == pytest.approx(expected)


def test_idm_equilibrium_gap_gives_zero_accel_at_desired_speed_limit():
    # standing still at exactly the jam distance: no acceleration
    a = idm_accel(np.array([0.0]), idm(1), np.array([2.0]), np.array([0.0]), np.array([True]))
    assert a[0] == pytest.approx(0.0, abs=1e-12)


def test_idm_stop_command_brakes():
    a = idm_accel(np.array([2.0]), idm(1, v_des=0.0), np.array([np.inf]), np.array([0.0]), np.array([False]))
    assert a[0] < -10


def test_lane_neighbours():
    x = np.array([0.0, 10.0, 5.0, 20.0, 7.0])
    lanes = np.array([0, 0, 0, 0, 1])
    assert lane_neighbours(x, lanes, 2, 0, 2) == (1, 0)
    assert lane_neighbours(x, lanes, 3, 0, 3) == (NO_CAR, 1)
    assert lane_neighbours(x, lanes, 2, 1, 2) == (4, NO_CAR)  # beside: the other lane's car is ahead


LANE_LOW, LANE_HIGH = np.array([0.0, 3.0]), np.array([3.0, 6.0])


def leaders_for_yield(intruder_y, eta, yields=True):
    # car 0 in the top lane (centre 4.5), car 1 ahead in the bottom lane drifting up, car 2 further ahead in the top lane
    y = np.array([4.5, intruder_y, 4.5])
    x = np.array([0.0, 8.0, 20.0])
    lanes = np.array([1, 0, 1])
    return cooperative_leaders(
        x,
        y,
        np.zeros(3),
        lanes,
        lanes,
        LANE_LOW,
        LANE_HIGH,
        np.full(3, eta),
        np.array([yields, False, False]),
        L,
        W,
    )


def test_yield_area_uses_eta_percept_margin():
    # intruder body top edge = y + 0.9; it reaches 0.2 m into the top lane when y = 2.3
    assert leaders_for_yield(2.3, eta=0.1)[0] == 1
    assert leaders_for_yield(2.3, eta=0.25)[0] == 2
    # negative margin: perceived before crossing the line (top edge 2.95, 0.05 m short)
    assert leaders_for_yield(2.05, eta=-0.1)[0] == 1
    assert leaders_for_yield(2.05, eta=0.0)[0] == 2


def test_cooperative_driver_yields_only_when_drawn():
    assert leaders_for_yield(2.5, eta=0.0, yields=True)[0] == 1  # yields to the intruder
    assert leaders_for_yield(2.5, eta=0.0, yields=False)[0] == 2  # ignores it


def test_heading_widens_the_intrusion():
    # a car turned towards the line reaches further across it: 0.5 (L|sin h| + W|cos h|)
    y = np.array([4.5, 2.0, 4.5])
    x = np.array([0.0, 8.0, 20.0])
    lanes = np.array([1, 0, 1])
    args = (LANE_LOW, LANE_HIGH, np.full(3, 0.0), np.array([True, False, False]), L, W)
    assert cooperative_leaders(x, y, np.zeros(3), lanes, lanes, *args)[0] == 2
    assert cooperative_leaders(x, y, np.array([0.0, 0.3, 0.0]), lanes, lanes, *args)[0] == 1


def test_a_car_changing_lanes_brakes_for_the_target_lanes_leader():
    # car 0 in the bottom lane heading for the top lane: the top-lane car 1 ahead becomes its leader
    x, y = np.array([0.0, 6.0, 30.0]), np.array([1.5, 4.5, 1.5])
    lanes = np.array([0, 1, 0])
    args = (LANE_LOW, LANE_HIGH, np.zeros(3), np.zeros(3, dtype=bool), L, W)
    assert cooperative_leaders(x, y, np.zeros(3), lanes, lanes, *args)[0] == 2
    assert cooperative_leaders(x, y, np.zeros(3), lanes, np.array([1, 1, 0]), *args)[0] == 1


def random_cars(rng, n):
    """Positions x, y, headings, lanes and yield-area margins eta of ``n`` cars on 100 m of the two lanes."""
    x = rng.uniform(0, 100, n)
    y = rng.uniform(0.5, 5.5, n)
    h = rng.uniform(-0.2, 0.2, n)
    lanes = (y // 3.0).astype(np.int64)
    eta = rng.uniform(-0.15, 0.15, n)
    return x, y, h, lanes, eta


def test_leaders_match_pairwise_definition_on_random_scenes():
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = 30
        x, y, h, lanes, eta = random_cars(rng, n)
        yields = rng.random(n) < 0.5
        target = np.where(rng.random(n) < 0.3, 1 - lanes, lanes)
        got = cooperative_leaders(x, y, h, lanes, target, LANE_LOW, LANE_HIGH, eta, yields, L, W)
        half = 0.5 * (L * np.abs(np.sin(h)) + W * np.abs(np.cos(h)))
        for i in range(n):
            cands = []
            for j in range(n):
                if j == i or x[j] <= x[i]:
                    continue
                if lanes[j] == lanes[i] or lanes[j] == target[i]:
                    cands.append(j)
                elif yields[i] and lanes[j] == lanes[i] - 1 and y[j] + half[j] - LANE_LOW[lanes[i]] > eta[i]:
                    cands.append(j)
                elif (
                    yields[i] and lanes[j] == lanes[i] + 1 and LANE_HIGH[lanes[i]] - (y[j] - half[j]) > eta[i]
                ):
                    cands.append(j)
            want = min(cands, key=lambda j: x[j]) if cands else NO_CAR
            assert got[i] == want


def test_the_intruder_is_the_car_a_yielding_driver_would_follow():
    """Intruder: the leader a yield adds (a yield-area car nearer than the lane leader), else NO_CAR."""
    rng = np.random.default_rng(1)
    seen = 0
    for _ in range(50):
        n = 30
        x, y, h, lanes, eta = random_cars(rng, n)
        target = np.where(rng.random(n) < 0.3, 1 - lanes, lanes)
        args = (x, y, h, lanes, target, LANE_LOW, LANE_HIGH, eta)
        lane_leader, intruder = leader_candidates(*args, L, W)
        never = cooperative_leaders(*args, np.zeros(n, dtype=bool), L, W)
        always = cooperative_leaders(*args, np.ones(n, dtype=bool), L, W)
        np.testing.assert_array_equal(lane_leader, never)
        np.testing.assert_array_equal(intruder, np.where(always != never, always, NO_CAR))
        seen += int((intruder != NO_CAR).sum())
    assert seen > 50


def mobil(x, vx, lanes, params, deciders=None, politeness=0.35):
    deciders = np.ones(len(x), dtype=bool) if deciders is None else deciders
    return mobil_lane_choice(x, vx, lanes, 2, params, L, politeness, 2.0, 0.1, deciders)


def test_mobil_changes_to_free_lane_behind_a_stopped_car():
    # car 0 behind a stopped car (1) in lane 0; lane 1 empty
    x = np.array([0.0, 7.0])
    vx = np.array([2.0, 0.0])
    d = mobil(x, vx, np.array([0, 0]), idm(2), deciders=np.array([True, False]))
    assert d.target_lane[0] == 1 and d.changed[0]


def test_mobil_refuses_unsafe_gap():
    # lane 1 has a fast car right behind the gap: the new follower would brake harder than b_safe
    x = np.array([0.0, 7.0, -3.0])
    vx = np.array([2.0, 0.0, 5.0])
    lanes = np.array([0, 0, 1])
    d = mobil(x, vx, lanes, idm(3), deciders=np.array([True, False, False]))
    assert d.target_lane[0] == 0 and not d.changed[0]


def test_mobil_incentive_matches_formula():
    # no followers: incentive = a_new - a_old; compare with the threshold by hand
    x = np.array([0.0, 9.0, 30.0])
    vx = np.array([2.0, 1.0, 2.0])
    lanes = np.array([0, 0, 1])
    p = idm(3)
    a_old = idm_accel(
        np.array([2.0]), p.take(np.array([0])), np.array([5.0]), np.array([1.0]), np.array([True])
    )[0]
    a_new = idm_accel(
        np.array([2.0]), p.take(np.array([0])), np.array([26.0]), np.array([2.0]), np.array([True])
    )[0]
    assert a_new - a_old > 0.1
    d = mobil(x, vx, lanes, p, deciders=np.array([True, False, False]))
    assert d.target_lane[0] == 1
    # a new follower that would have to brake (safely): a large politeness keeps the car in lane
    x2 = np.array([0.0, 9.0, 30.0, -8.0])
    vx2 = np.array([2.0, 1.0, 2.0, 2.0])
    lanes2 = np.array([0, 0, 1, 1])
    d_polite = mobil(x2, vx2, lanes2, idm(4), deciders=np.array([True, False, False, False]), politeness=50.0)
    d_selfish = mobil(x2, vx2, lanes2, idm(4), deciders=np.array([True, False, False, False]), politeness=0.0)
    assert d_selfish.target_lane[0] == 1 and d_polite.target_lane[0] == 0


def test_mobil_only_for_deciders():
    x = np.array([0.0, 7.0])
    d = mobil(x, np.array([2.0, 0.0]), np.array([0, 0]), idm(2), deciders=np.array([False, False]))
    assert not d.changed.any()


def test_the_leader_search_looks_only_among_its_candidates():
    # car 0 in lane 0; ahead of it car 1 (lane 0, 10 m), car 2 (lane 1, 6 m, reaching 0.5 m into lane 0), car 3 (lane 0, 4 m)
    x, y = np.array([0.0, 10.0, 6.0, 4.0]), np.array([1.5, 1.5, 2.5 + 0.9, 1.5])
    lanes, half = np.array([0, 0, 1, 0]), np.full(4, 0.9)

    def leaders(candidates, eta=0.0):
        return find_leaders(
            0.0, 1.5, 0.9, 0, 0, eta, np.array(candidates), 0, x, y, lanes, half, LANE_LOW, LANE_HIGH, False
        )

    assert leaders([0, 1, 2, 3]) == (3, NO_CAR)  # the nearest lane car; the intruder is farther than it
    assert leaders([0, 1, 2]) == (1, 2)  # without car 3: the intruder is nearer than the lane leader
    assert leaders([0, 1, 2], eta=np.inf) == (1, NO_CAR)  # no yield area
    assert leaders([0]) == (NO_CAR, NO_CAR)  # the car itself (skip) is never its own leader
