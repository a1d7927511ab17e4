"""Kinematics (paper eqs. 4-7), PD lateral control (eq. 3) and the steering limits."""

import numpy as np
import pytest

from levelk_sumo.sim.dynamics import VehicleArrays, implied_steering, pd_lateral_accel, step_kinematics

DT, L, MAX_D, MAX_RATE, MAX_HEADING = 0.1, 2.5, 0.5, 0.4, 0.4


def arrays(**kw):
    n = len(next(iter(kw.values())))
    base = dict(
        x=np.zeros(n),
        y=np.zeros(n),
        vx=np.zeros(n),
        vy=np.zeros(n),
        heading=np.zeros(n),
        steering=np.zeros(n),
    )
    base.update({k: np.asarray(v, dtype=float) for k, v in kw.items()})
    return VehicleArrays(**base)


def test_pd_matches_equation():
    a = pd_lateral_accel(np.array([0.6, -1.0]), np.array([0.2, 0.5]), np.array([0.0, 0.0]), kp=3.0, kd=3.0)
    np.testing.assert_allclose(a, [-3 * 0.6 - 3 * 0.2, -3 * -1.0 - 3 * 0.5])


def test_straight_motion_is_explicit_euler():
    s = arrays(x=[10.0], vx=[2.0])
    step_kinematics(s, np.array([1.0]), np.array([0.0]), DT, L, MAX_D, MAX_RATE)
    assert s.x[0] == pytest.approx(10.0 + 2.0 * DT)  # p' = p + v dt (old v)
    assert s.vx[0] == pytest.approx(2.0 + 1.0 * DT)  # v' = v + a dt
    assert s.vy[0] == 0 and s.heading[0] == 0


def test_small_lateral_command_follows_paper_update():
    # a gentle lateral acceleration needs less steering than the limits: eqs. 6-7 hold exactly
    s = arrays(vx=[3.0])
    step_kinematics(s, np.array([0.0]), np.array([0.05]), DT, L, MAX_D, MAX_RATE)
    assert s.vy[0] == pytest.approx(0.005, rel=1e-3)
    assert s.vx[0] == pytest.approx(3.0, rel=1e-5)  # eq. 6 up to 1 - cos(heading)


def test_no_reversing():
    s = arrays(vx=[0.1])
    step_kinematics(s, np.array([-5.0]), np.array([0.0]), DT, L, MAX_D, MAX_RATE)
    assert s.vx[0] == 0.0


def test_steering_rate_and_angle_limits_bound_lateral_motion():
    s = arrays(vx=[2.0])
    headings, vxs, steer = [0.0], [2.0], [0.0]
    for _ in range(60):  # hard lateral command, held
        step_kinematics(s, np.array([0.0]), np.array([50.0]), DT, L, MAX_D, MAX_RATE)
        headings.append(s.heading[0])
        vxs.append(s.speed[0])
        steer.append(s.steering[0])
    steer = np.array(steer)
    assert np.all(np.abs(steer) <= MAX_D + 1e-12)
    assert np.all(np.abs(np.diff(steer)) <= MAX_RATE * DT + 1e-12)
    np.testing.assert_allclose(np.diff(steer[:6]), MAX_RATE * DT)  # a hard command is rate-limited
    assert np.max(np.abs(headings)) <= MAX_HEADING + 0.02  # and turns the car no further than the heading cap
    assert headings[-1] == pytest.approx(MAX_HEADING, abs=1e-3)
    implied = implied_steering(np.array(headings), np.array(vxs), DT, L)
    np.testing.assert_allclose(implied, steer[1:], atol=1e-9)
    # the lateral command does not speed the car up
    np.testing.assert_allclose(vxs, 2.0)

    # after one step the paper's unconstrained update would give vy = 5 m/s; the limits allow little
    assert abs(headings[1]) <= 2.0 * np.tan(MAX_RATE * DT) / L * DT + 1e-12


def step_towards_y0(s: VehicleArrays, settle_factor: float) -> None:
    """One step of the PD law (kp = kd = 3) steering the car onto y = 0, no longitudinal command."""
    a_lat = pd_lateral_accel(s.y, s.vy, np.zeros(1), kp=3.0, kd=3.0)
    step_kinematics(
        s,
        np.zeros(1),
        a_lat,
        DT,
        L,
        MAX_D,
        MAX_RATE,
        MAX_HEADING,
        lateral_error=-s.y,
        settle_factor=settle_factor,
    )


def settle_from(offset: float, speed: float, settle_factor: float, seconds: float = 30.0) -> np.ndarray:
    """Lateral offsets (m) of a car recentring from ``offset`` under the PD law at ``speed``."""
    s = arrays(y=[offset], vx=[speed])
    out = []
    for _ in range(int(seconds / DT)):
        step_towards_y0(s, settle_factor)
        out.append(s.y[0])
    return np.array(out)


@pytest.mark.parametrize("speed", [0.5, 1.0, 2.0, 4.0])
def test_slow_cars_settle_on_the_lane_centre_without_weaving(speed):
    # Table II's 0.75 m initial offset: without the settling bound a 1 m/s car swings 0.35 m past
    # the centre (its corner then crosses the lane line); with it, at most 0.1 m, and it still settles
    free = settle_from(0.75, speed, settle_factor=0.0)
    bounded = settle_from(0.75, speed, settle_factor=0.3)
    assert -bounded.min() <= 0.1 and abs(bounded[-1]) < 0.01
    if speed <= 1.0:
        assert -free.min() > 0.3
    # a lane change is untouched by the bound until ~1.2 m from its target: it crosses the lane line as before
    paths = []
    for factor in (0.0, 0.3):
        s = arrays(y=[-3.0], vx=[speed])
        path = []
        while s.y[0] < -1.5:
            step_towards_y0(s, factor)
            path.append((s.x[0], s.y[0], s.heading[0]))
        paths.append(np.array(path))
    np.testing.assert_array_equal(paths[0], paths[1])


def rear_axle_of(s, d):
    return s.x - d * np.cos(s.heading), s.y - d * np.sin(s.heading)


def test_the_rear_axle_reference_moves_the_rear_axle_along_the_heading():
    """With ``rear_offset`` d the point d behind the centre travels along the heading, and the car turns
    about it: the centre sits d ahead of it on the new heading (the kinematic bicycle's rear axle)."""
    d = 1.25
    s = arrays(vx=[2.0], heading=[0.0])
    for _ in range(30):  # a left turn at full steering rate
        rx, ry = rear_axle_of(s, d)
        vx, vy = s.vx.copy(), s.vy.copy()
        step_kinematics(s, np.array([0.0]), np.array([2.0]), DT, L, MAX_D, MAX_RATE, rear_offset=d)
        nx, ny = rear_axle_of(s, d)
        np.testing.assert_allclose([nx[0], ny[0]], [rx[0] + vx[0] * DT, ry[0] + vy[0] * DT], atol=1e-12)
    assert s.heading[0] > 0.2


def test_turning_about_the_rear_axle_swings_no_rear_out():
    """From straight ahead, a left turn about the centre swings the rear axle to the right (below its
    start); about the rear axle it never goes below it."""
    lowest = {}
    for d in (0.0, 1.25):
        s = arrays(vx=[2.0])
        y_rear = []
        for _ in range(20):
            step_kinematics(s, np.array([0.0]), np.array([2.0]), DT, L, MAX_D, MAX_RATE, rear_offset=d)
            y_rear.append((s.y - 1.25 * np.sin(s.heading))[0])
        lowest[d] = min(y_rear)
    assert lowest[0.0] < -1e-3 and lowest[1.25] >= -1e-12


def test_a_zero_rear_offset_is_the_centre_reference_to_the_bit():
    rng = np.random.default_rng(3)
    a, b = (arrays(vx=rng.uniform(0, 5, 8), heading=rng.uniform(-0.2, 0.2, 8)) for _ in range(2))
    b = a.copy()
    for _ in range(10):
        lon, lat = rng.uniform(-3, 3, 8), rng.uniform(-2, 2, 8)
        step_kinematics(a, lon, lat, DT, L, MAX_D, MAX_RATE)
        step_kinematics(b, lon, lat, DT, L, MAX_D, MAX_RATE, rear_offset=0.0)
    assert all(
        np.array_equal(getattr(a, f), getattr(b, f)) for f in ("x", "y", "vx", "vy", "heading", "steering")
    )
