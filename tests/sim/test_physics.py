"""The compiled scene step: its structured inputs, and the yield decisions with and without redraws."""

import numpy as np
import pytest

from levelk_sumo.sim.drivers import NO_CAR, IdmArrays, IdmTuple, cooperative_leaders, idm_accel
from levelk_sumo.sim.dynamics import VehicleArrays, step_kinematics
from levelk_sumo.sim.physics import (
    STEP_PARAMS_DTYPE,
    CarArrays,
    DriverArrays,
    advance_scene,
    lane_table,
    new_yield_state,
    step_params,
)

L, W = 4.0, 1.8
LANE_LOW, LANE_HIGH, CENTRES = np.array([0.0, 3.0]), np.array([3.0, 6.0]), np.array([1.5, 4.5])
LANES = lane_table(LANE_LOW, LANE_HIGH, CENTRES)
SCALARS = dict(
    kp=1.0,
    kd=2.0,
    max_brake=8.0,
    dt=0.1,
    wheelbase=2.5,
    max_steering=0.5,
    max_steering_rate=0.5,
    max_heading=0.4,
    settle_factor=1.0,
    length=L,
    width=W,
    y_min=0.0,
    lane_width=3.0,
)


def params(redraw):
    return step_params(**SCALARS, redraw_each_step=redraw)


def test_the_idm_arrays_are_an_idm_tuple_and_hand_the_kernels_the_same_arrays():
    arrays = IdmArrays(*(np.full(2, float(k)) for k in range(6)))
    assert isinstance(arrays, IdmTuple) and IdmArrays.FIELDS == (
        "v_des",
        "time_headway",
        "s_min",
        "a_max",
        "d_cmf",
        "delta",
    )
    plain = arrays.as_tuple()
    assert type(plain) is IdmTuple  # the type the kernels are compiled for
    assert all(a is getattr(arrays, f) for a, f in zip(plain, IdmArrays.FIELDS))
    taken = arrays.take(np.array([1]))
    assert type(taken) is IdmArrays and taken.a_max.tolist() == [3.0]


def test_step_params_needs_every_field_by_name():
    p = params(True)
    assert p.shape == (1,) and p.dtype == STEP_PARAMS_DTYPE and p["dt"][0] == 0.1 and p["redraw_each_step"][0]
    with pytest.raises(TypeError, match="missing"):
        step_params(**SCALARS)
    with pytest.raises(TypeError, match="unknown"):
        step_params(**SCALARS, redraw_each_step=True, speed=1.0)


def random_scene(rng, n):
    x = np.sort(rng.uniform(0, 150, n))
    lanes = rng.integers(0, 2, n)
    y = CENTRES[lanes] + rng.uniform(-1.2, 1.2, n)
    lanes = (y // 3.0).astype(np.int64)
    speed, heading = rng.uniform(0, 5, n), rng.uniform(-0.2, 0.2, n)
    cars = CarArrays(
        x,
        y,
        speed * np.cos(heading),
        speed * np.sin(heading),
        heading,
        rng.uniform(-0.3, 0.3, n),
        lanes,
        np.where(rng.random(n) < 0.3, 1 - lanes, lanes),
    )
    idm = IdmTuple(
        rng.uniform(0, 5, n),
        rng.uniform(1, 4.5, n),
        rng.uniform(1, 2, n),
        rng.uniform(2.5, 3.5, n),
        rng.uniform(1.5, 2.5, n),
        rng.uniform(3.5, 4.5, n),
    )
    return cars, idm


def test_a_step_is_its_documented_pieces_bit_for_bit():
    """Leaders, clipped IDM, PD law, kinematics and lanes, composed in Python, give the kernel's step exactly."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = 40
        cars, idm = random_scene(rng, n)
        eta, yields, movable = rng.uniform(-0.15, 0.15, n), rng.random(n) < 0.5, rng.random(n) < 0.9
        x0, vx0 = cars.x.copy(), cars.vx.copy()
        state = VehicleArrays(*(a.copy() for a in cars[:6]))
        leader = cooperative_leaders(
            cars.x,
            cars.y,
            cars.heading,
            cars.lanes,
            cars.target_lanes,
            LANE_LOW,
            LANE_HIGH,
            eta,
            yields,
            L,
            W,
        )
        has = leader != NO_CAR
        a_lon = idm_accel(
            vx0,
            IdmArrays(*idm),
            np.where(has, x0[leader] - x0 - L, np.inf),
            np.where(has, vx0[leader], 0.0),
            has,
        )
        target_y = CENTRES[cars.target_lanes]
        a_lat = -SCALARS["kp"] * (state.y - target_y) - SCALARS["kd"] * state.vy
        a_lon, a_lat = (
            np.where(movable, np.maximum(a_lon, -SCALARS["max_brake"]), 0.0),
            np.where(movable, a_lat, 0.0),
        )
        error = np.where(movable, target_y - state.y, 0.0)
        step_kinematics(state, a_lon, a_lat, 0.1, 2.5, 0.5, 0.5, 0.4, error, 1.0)
        intruder, kept = new_yield_state(n)
        advance_scene(
            cars,
            idm,
            DriverArrays(eta, movable, yields, intruder, kept, np.zeros(n, dtype=bool)),
            LANES,
            params(True),
        )
        for got, want in zip(cars[:6], (state.x, state.y, state.vx, state.vy, state.heading, state.steering)):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(cars.lanes, np.clip(np.floor(state.y / 3.0).astype(np.int64), 0, 1))
        np.testing.assert_array_equal(kept, yields)


# A follower (car 0, top lane) 4 m behind a standing car (1) of the bottom lane whose body reaches
# 0.4 m into the top lane: its intruder.  Table I-like IDM: v_des 3 m/s, T 4 s.


def follower_scene(v0=2.0, gap=4.0, extra=()):
    """Cars 0 (follower) and 1 (intruder), then ``extra`` (x, y, lane) cars, all but the follower frozen."""
    x = [0.0, L + gap] + [e[0] for e in extra]
    y = [4.5, 2.5] + [e[1] for e in extra]
    lanes = np.array([1, 0] + [e[2] for e in extra], dtype=np.int64)
    n = len(x)
    cars = CarArrays(
        np.array(x),
        np.array(y),
        np.r_[v0, np.zeros(n - 1)],
        np.zeros(n),
        np.zeros(n),
        np.zeros(n),
        lanes,
        lanes.copy(),
    )
    full = lambda v: np.full(n, float(v))  # noqa: E731
    idm = IdmTuple(full(3.0), full(4.0), full(1.5), full(3.0), full(2.0), full(4.0))
    return cars, idm


def step(cars, idm, draws, state, redraw):
    n = len(cars.x)
    movable = np.zeros(n, dtype=bool)
    movable[0] = True
    advance_scene(
        cars,
        idm,
        DriverArrays(np.zeros(n), movable, np.asarray(draws), *state, np.zeros(n, dtype=bool)),
        LANES,
        params(redraw),
    )


def test_redrawn_each_step_every_draw_decides():
    cars, idm = follower_scene(v0=0.0, gap=30.0)  # too far to pass it in the test's 4 s
    rng = np.random.default_rng(0)
    state = new_yield_state(2)
    decisions = []
    for _ in range(40):
        draws = rng.random(2) < 0.5
        step(cars, idm, draws, state, redraw=True)
        assert state[0][0] == 1  # the same intruder throughout
        assert state[1][0] == draws[0]
        decisions.append(state[1][0])
    assert 0 < sum(decisions) < len(decisions)  # it flips


@pytest.mark.parametrize("first", [True, False])
def test_one_draw_per_intruder_is_kept_while_it_stays(first):
    cars, idm = follower_scene(v0=0.0, gap=30.0)  # too far to pass it in the test's 6 s
    rng = np.random.default_rng(1)
    state = new_yield_state(2)
    step(cars, idm, [first, False], state, redraw=False)
    for _ in range(60):
        step(cars, idm, rng.random(2) < 0.5, state, redraw=False)
        assert state[0][0] == 1 and state[1][0] == first  # never flips


def test_a_new_intruder_gets_a_new_draw():
    # a second intruder (car 2) beyond the first; when the first leaves the yield area, car 2 is the new intruder
    cars, idm = follower_scene(v0=0.0, gap=6.0, extra=[(20.0, 2.5, 0)])
    state = new_yield_state(3)
    step(cars, idm, [True, False, False], state, redraw=False)
    assert state[0][0] == 1 and state[1][0]
    step(cars, idm, [False, False, False], state, redraw=False)
    assert state[0][0] == 1 and state[1][0]  # kept
    cars.y[1] = 1.5  # back to its lane centre: out of the yield area
    step(cars, idm, [False, True, True], state, redraw=False)
    assert state[0][0] == 2 and not state[1][0]  # redrawn for car 2
    step(cars, idm, [True, True, True], state, redraw=False)
    assert state[0][0] == 2 and not state[1][0]  # kept
    cars.y[2] = 1.5  # no intruder left: nothing to decide
    step(cars, idm, [True, True, True], state, redraw=False)
    assert state[0][0] == NO_CAR
    cars.y[2] = 2.5  # car 2 back: a new intruder again, a new draw
    step(cars, idm, [True, False, False], state, redraw=False)
    assert state[0][0] == 2 and state[1][0]


def test_an_intruder_beyond_the_lane_leader_is_none():
    # a car of the follower's own lane 5 m ahead, nearer than the intruder: the follower would not yield to it
    cars, idm = follower_scene(v0=0.0, gap=6.0, extra=[(L + 1.0, 4.5, 1)])
    state = new_yield_state(3)
    step(cars, idm, [True, True, True], state, redraw=False)
    assert state[0][0] == NO_CAR


def reaches(rng, c, redraw, steps=30):
    """Does the follower reach the intruder (bumper gap <= 0) within ``steps`` 0.1 s steps?"""
    cars, idm = follower_scene(v0=2.0, gap=4.0)
    state = new_yield_state(2)
    for _ in range(steps):
        step(cars, idm, rng.random(2) < c, state, redraw)
        if cars.x[1] - cars.x[0] - L <= 0.0:
            return True
    return False


def test_one_draw_lets_a_follower_reach_its_intruder_far_more_often():
    """c = 0.5: with a draw every 0.1 s the follower brakes in about half the steps and almost never
    reaches the intruder within 3 s; with one draw about half of the followers never brake."""
    rng = np.random.default_rng(7)
    trials = 400
    fresh = np.mean([reaches(rng, 0.5, redraw=True) for _ in range(trials)])
    once = np.mean([reaches(rng, 0.5, redraw=False) for _ in range(trials)])
    assert fresh < 0.12  # ~0.04
    assert abs(once - 0.5) < 0.1  # one Bernoulli(0.5) per follower: 0.5 +- 3 sigma (0.075)
    assert once > 4 * fresh


# ---------------------------------------------------------------- physical traffic (docs/model.md section 13)

from levelk_sumo.sim.collision import touching_pairs  # noqa: E402


def lane_change_beside_a_car(guarded: bool, steps: int = 60):
    """Car 0 in the bottom lane, slow, turning up hard (0.18 rad, steering 0.48 rad) and told to change
    lanes, alongside car 1 standing in the top lane 0.4 m behind it, nose down (a scene of a measured
    contact); returns the steps at which their footprints touched, and the cars."""
    x, y = np.array([100.0, 99.6]), np.array([1.95, 4.6])
    heading = np.array([0.18, -0.256])
    speed = np.array([0.5, 0.0])
    cars = CarArrays(
        x,
        y,
        speed * np.cos(heading),
        speed * np.sin(heading),
        heading,
        np.array([0.48, 0.0]),
        np.array([0, 1]),
        np.array([1, 1]),
    )
    full = lambda v: np.full(2, float(v))  # noqa: E731
    idm = IdmTuple(np.array([3.0, 0.0]), full(1.5), full(1.5), full(3.0), full(2.0), full(4.0))
    movable = np.array([True, False])
    state = new_yield_state(2)
    p = step_params(**SCALARS, redraw_each_step=True, rear_offset=1.25, guard_steps=15)
    touched = []
    for k in range(steps):
        advance_scene(
            cars,
            idm,
            DriverArrays(np.zeros(2), movable, np.zeros(2, dtype=bool), *state, np.array([guarded, False])),
            LANES,
            p,
        )
        if len(touching_pairs(cars.x, cars.y, cars.heading, L, W, -1)):
            touched.append(k)
    return touched, cars


def test_the_lateral_guard_keeps_a_learned_car_off_the_car_beside_it():
    unguarded, _ = lane_change_beside_a_car(False)
    guarded, cars = lane_change_beside_a_car(True)
    assert unguarded and not guarded
    assert cars.y[0] < 2.5  # it held its lane


def test_the_guard_leaves_free_lane_changes_alone():
    """Without a car beside it the guarded car's step is the unguarded one, to the bit."""
    rng = np.random.default_rng(5)
    for _ in range(10):
        (a, idm), (b, _) = (
            random_scene(np.random.default_rng(7), 20),
            random_scene(np.random.default_rng(7), 20),
        )
        far = np.arange(20) * 40.0  # 40 m apart: nothing beside anyone
        for cars in (a, b):
            cars.x[:] = far
        movable = np.ones(20, dtype=bool)
        draws = rng.random(20) < 0.5
        for cars, guard in ((a, 0), (b, 15)):
            p = step_params(**SCALARS, redraw_each_step=True, guard_steps=guard)
            advance_scene(
                cars,
                idm,
                DriverArrays(np.zeros(20), movable, draws, *new_yield_state(20), np.ones(20, dtype=bool)),
                LANES,
                p,
            )
        assert all(
            np.array_equal(getattr(a, f), getattr(b, f))
            for f in ("x", "y", "vx", "vy", "heading", "steering")
        )


def test_braking_for_bodies_makes_a_body_in_the_path_a_leader_whoever_yields():
    """Car 0 drives in the top lane; car 1, still in the bottom lane by its centre, covers part of car 0's
    width ahead of it.  Under the yield area alone car 0 follows it only if it yields; with
    brake_for_bodies it always does."""
    from levelk_sumo.sim.drivers import leader_candidates

    x, y, h = np.array([0.0, 6.0]), np.array([4.5, 2.9]), np.array([0.0, 0.35])
    lanes = np.array([1, 0])
    eta = np.array([5.0, 0.0])  # car 0 perceives no yield area at all
    args = (x, y, h, lanes, lanes.copy(), LANE_LOW, LANE_HIGH, eta, L, W)
    assert leader_candidates(*args)[0][0] == NO_CAR
    assert leader_candidates(*args, True)[0][0] == 1
    y_clear = np.array([4.5, 1.5])  # a car wholly in its own lane is no body in the path
    assert leader_candidates(x, y_clear, np.zeros(2), *args[3:], True)[0][0] == NO_CAR
