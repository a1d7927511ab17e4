"""Observation slots: 8 closest within 30 m in own and neighbouring lanes, absent vector, ordering."""

import numpy as np
import pytest

from levelk_sumo.config import ObservationParams
from levelk_sumo.sim.observation import ABSENT_SLOT, EGO_DIM, SLOT_DIM, encode_observations, observation_size
from levelk_sumo.sim.physics import CarArrays

CENTRES = np.array([1.5, 4.5])


def encode(observers, x, y, lanes=None, vx=None, params=None, **kw):
    params = params or ObservationParams()
    n = len(x)
    x, y = np.asarray(x, float), np.asarray(y, float)
    lanes = (y // 3.0).astype(np.int64) if lanes is None else np.asarray(lanes)
    vx = np.zeros(n) if vx is None else np.asarray(vx, float)
    return encode_observations(
        np.asarray(observers),
        CarArrays(x, y, vx, np.zeros(n), np.zeros(n), np.zeros(n), lanes, lanes.copy()),
        lane_centres=CENTRES,
        lane_width=3.0,
        blocked_x=100.0,
        top_lane=1,
        max_steering=0.5,
        params=params,
        **kw,
    )


def slots(obs, params=None):
    params = params or ObservationParams()
    return obs[EGO_DIM:].reshape(params.n_slots, SLOT_DIM)


def test_size_and_dtype():
    obs = encode([0], [0.0, 5.0], [1.5, 1.5])
    assert obs.shape == (1, observation_size(ObservationParams())) and obs.dtype == np.float32
    assert observation_size(ObservationParams()) == EGO_DIM + 8 * SLOT_DIM


def test_eight_closest_in_order_and_radius():
    # 12 cars ahead in the ego's lane at 3, 6, ..., 36 m: 8 slots, nearest first; 33 and 36 m are out of range anyway
    x = np.concatenate([[0.0], 3.0 * np.arange(1, 13)])
    obs = encode([0], x, np.full(13, 1.5))[0]
    s = slots(obs)
    assert np.all(s[:, 0] == 1)
    np.testing.assert_allclose(s[:, 1], 3.0 * np.arange(1, 9) / 30.0, rtol=1e-6)


def test_radius_and_absent_vector():
    x = [0.0, 10.0, -29.0, 31.0, 0.0]
    y = [1.5, 1.5, 1.5, 1.5, 4.5]
    s = slots(encode([0], x, y)[0])
    present = s[s[:, 0] == 1]
    assert len(present) == 3  # 31 m away is out of view
    np.testing.assert_allclose(sorted(present[:, 1] * 30), [-29.0, 0.0, 10.0], atol=1e-5)
    np.testing.assert_array_equal(s[3:], np.tile(ABSENT_SLOT, (5, 1)))


def test_lane_reach():
    # three lanes: a car two lanes up is not observed with lane_reach=1
    x, y, lanes = [0.0, 5.0, 6.0], [1.5, 4.5, 7.5], [0, 1, 2]
    s = slots(encode([0], x, y, lanes=lanes)[0])
    assert s[:, 0].sum() == 1 and s[0, 2] == pytest.approx(1.0)  # dy = 3 m / lateral scale 3 m


def test_relative_velocity_and_ego_features():
    obs = encode([0], [90.0, 95.0], [1.8, 4.5], vx=[2.0, 3.0])[0]
    assert obs[0] == pytest.approx(10.0 / 50.0)  # distance to the blocked car
    assert obs[1] == pytest.approx(0.3 / 3.0)  # offset from the lane centre
    assert obs[3] == pytest.approx(2.0 / 5.0)
    s = slots(obs)
    assert s[0, 3] == pytest.approx(1.0 / 5.0)


def test_many_observers_equal_one_at_a_time():
    rng = np.random.default_rng(0)
    n = 40
    x = rng.uniform(0, 150, n)
    y = rng.uniform(0.2, 5.8, n)
    vx = rng.uniform(0, 5, n)
    all_at_once = encode(np.arange(n), x, y, vx=vx)
    for i in range(n):
        np.testing.assert_array_equal(all_at_once[i], encode([i], x, y, vx=vx)[0])


def test_fewer_cars_than_slots_and_visibility_mask():
    obs = encode([0], [0.0, 5.0, 8.0], [1.5, 1.5, 4.5], visible=np.array([True, True, False]))[0]
    s = slots(obs)
    assert s[:, 0].sum() == 1
    np.testing.assert_array_equal(s[1:], np.tile(ABSENT_SLOT, (7, 1)))
