"""Level-0 driver against its equations: IDM, the cooperative yield area, MOBIL."""

import numpy as np
import pytest

from levelk_sumo.drivers import (
    NO_CAR,
    IdmArrays,
    gap_and_speed,
    idm_accel,
    mobil_lane_choice,
    nearest_ahead,
    nearest_behind,
    select_leaders,
    yield_area_intruders,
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


def test_nearest_ahead_and_behind():
    x = np.array([0.0, 10.0, 5.0, 20.0])
    dx = x[None, :] - x[:, None]
    cand = np.ones((4, 4), dtype=bool)
    np.fill_diagonal(cand, False)
    np.testing.assert_array_equal(nearest_ahead(dx, cand), [2, 3, 1, NO_CAR])
    np.testing.assert_array_equal(nearest_behind(dx, cand), [NO_CAR, 2, 0, 1])


def scene_for_yield(intruder_y, eta):
    # car 0 in the top lane (centre 4.5), car 1 ahead in the bottom lane (centre 1.5) drifting up
    y = np.array([4.5, intruder_y, 4.5])
    x = np.array([0.0, 8.0, 20.0])
    lanes = np.array([1, 0, 1])
    low, high = np.array([3.0, 0.0, 3.0]), np.array([6.0, 3.0, 6.0])
    mask = yield_area_intruders(y, np.zeros(3), lanes, low, high, np.full(3, eta), L, W)
    return x, lanes, mask


def test_yield_area_uses_eta_percept_margin():
    # intruder body top edge = y + 0.9; it reaches 0.2 m into the top lane when y = 2.3
    _, _, mask = scene_for_yield(2.3, eta=0.1)
    assert mask[0, 1]
    _, _, mask = scene_for_yield(2.3, eta=0.25)
    assert not mask[0, 1]
    # negative margin: perceived before crossing the line (top edge 2.95, 0.05 m short)
    _, _, mask = scene_for_yield(2.05, eta=-0.1)
    assert mask[0, 1]
    _, _, mask = scene_for_yield(2.05, eta=0.0)
    assert not mask[0, 1]


def test_cooperative_driver_yields_only_when_drawn():
    x, lanes, mask = scene_for_yield(2.5, eta=0.0)
    dx = x[None, :] - x[:, None]
    same = lanes[None, :] == lanes[:, None]
    assert select_leaders(dx, same, mask, np.array([True, False, False]))[0] == 1  # yields to the intruder
    assert select_leaders(dx, same, mask, np.array([False, False, False]))[0] == 2  # ignores it


def test_gap_is_bumper_to_bumper():
    x = np.array([0.0, 10.0])
    gap, v, has = gap_and_speed(x, np.array([1.0, 2.0]), np.array([1, NO_CAR]), L)
    assert gap[0] == pytest.approx(6.0) and v[0] == 2.0 and has[0] and not has[1]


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
    a_old = idm_accel(np.array([2.0]), p.take(np.array([0])), np.array([5.0]), np.array([1.0]), np.array([True]))[0]
    a_new = idm_accel(np.array([2.0]), p.take(np.array([0])), np.array([26.0]), np.array([2.0]), np.array([True]))[0]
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
