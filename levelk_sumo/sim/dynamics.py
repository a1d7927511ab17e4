"""Vehicle kinematics of the paper (eqs. 4-7) with PD lateral control and steering limits.

All functions work on numpy arrays over cars.  Coordinates: ``x`` along the road (m),
``y`` across it (m, up = towards the top lane); velocities ``vx`` (longitudinal) and ``vy``
(lateral) in m/s; heading in rad counter-clockwise from +x.

How steering relates to the paper's state: the heading is the direction of the velocity,
``phi = atan2(vy, vx)``, and a kinematic bicycle with wheelbase ``L`` turns at yaw rate
``omega = v tan(delta) / L``.  Each step the explicit-Euler update of eqs. 4-7 proposes a new
velocity; the lateral acceleration is realised by the steering angle that produces it,
clipped to ``|delta| <= max_steering`` and ``|delta' - delta| <= max_steering_rate * dt``, and
the velocity follows the heading that the clipped steering yields.  A trajectory
produced here therefore never violates either limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levelk_sumo.sim.kernels import njit  # numba's, with the first-run compilation notice
from levelk_sumo.sim.vehicle import VEHICLE_PARAMS_DTYPE


@dataclass
class VehicleArrays:
    """Struct of arrays over all cars of an episode (index 0 is the ego)."""

    x: np.ndarray  # m, centre
    y: np.ndarray  # m, centre
    vx: np.ndarray  # m/s
    vy: np.ndarray  # m/s
    heading: np.ndarray  # rad
    steering: np.ndarray  # rad

    @property
    def speed(self) -> np.ndarray:
        return np.hypot(self.vx, self.vy)

    def copy(self) -> VehicleArrays:
        return VehicleArrays(
            *(a.copy() for a in (self.x, self.y, self.vx, self.vy, self.heading, self.steering))
        )


@njit(cache=True)
def pd_lateral_accel(y, vy, target_y, kp, kd):
    """Paper eq. 3: ``a_lat = -kp * p_lat - kd * v_lat`` with ``p_lat`` the offset from the target lane centre (m/s^2)."""
    return -kp * (y - target_y) - kd * vy


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi]."""
    return np.arctan2(np.sin(a), np.cos(a))


@njit(cache=True)
def integrate_car(
    x,
    y,
    vx,
    vy,
    phi,
    delta,
    a_lon,
    a_lat,
    dt,
    wheelbase,
    max_steering,
    max_steering_rate,
    max_heading,
    lateral_error,
    settle_factor,
    rear_offset,
):
    """One car's step of :func:`integrate`: its new ``(x, y, vx, vy, heading, steering)``.

    The one place the kinematics are written: :func:`integrate` runs it for every car of a
    scene, the safety layer (:mod:`levelk_sumo.sim.safety`) for predicted trajectories.
    ``(x, y)`` is the body centre.  ``rear_offset`` (m): 0 moves the centre along the heading (the car
    turns about its centre, the reproduction's model); ``d > 0`` moves the point ``d`` behind the
    centre along the heading, the car turning about it (a kinematic bicycle's rear axle at
    ``d = wheelbase / 2``), and ``(vx, vy)`` is that point's velocity.
    """
    step = max_steering_rate * dt
    settle = 2.0 * settle_factor * np.tan(max_steering) / wheelbase
    if rear_offset > 0.0:  # the reference point behind the centre
        x -= rear_offset * np.cos(phi)
        y -= rear_offset * np.sin(phi)
    x += vx * dt
    y += vy * dt
    speed = max(np.hypot(vx, vy) + a_lon * dt, 0.0)
    if speed > 1e-6:
        wanted = np.arctan2(vy + a_lat * dt, max(vx + a_lon * dt, 1e-9))
        wanted = min(max(wanted, -max_heading), max_heading)
        if settle > 0.0 and wanted * lateral_error > 0.0:
            wanted = np.copysign(min(abs(wanted), np.sqrt(settle * abs(lateral_error))), wanted)
        error = np.arctan2(np.sin(wanted - phi), np.cos(wanted - phi))
        yaw_accel = speed * max_steering_rate / wheelbase
        yaw_rate = min(abs(error) / dt, np.sqrt(2.0 * yaw_accel * abs(error)))
        wanted_delta = np.arctan(np.copysign(yaw_rate, error) * wheelbase / speed)
        delta = min(max(wanted_delta, max(delta - step, -max_steering)), min(delta + step, max_steering))
        phi = phi + speed * np.tan(delta) / wheelbase * dt
    if rear_offset > 0.0:  # back to the centre, ahead of the reference point along the new heading
        x += rear_offset * np.cos(phi)
        y += rear_offset * np.sin(phi)
    return x, y, speed * np.cos(phi), speed * np.sin(phi), phi, delta


@njit(cache=True)
def step_car(x, y, vx, vy, heading, steering, a_lon, a_lat, lateral_error, p):
    """:func:`integrate_car` over one step ``p.dt`` with the limits of a kernel's parameter record ``p``
    (the fields of :data:`~levelk_sumo.sim.vehicle.VEHICLE_FIELDS`)."""
    return integrate_car(
        x,
        y,
        vx,
        vy,
        heading,
        steering,
        a_lon,
        a_lat,
        p.dt,
        p.wheelbase,
        p.max_steering,
        p.max_steering_rate,
        p.max_heading,
        lateral_error,
        p.settle_factor,
        p.rear_offset,
    )


@njit(cache=True)
def track_lane(x, y, vx, vy, heading, steering, a_lon, target_y, p):
    """One step of a car at ``a_lon`` (m/s^2) whose PD law tracks the lane centre ``target_y`` (m): its new
    ``(x, y, vx, vy, heading, steering)`` (:func:`step_car`)."""
    return step_car(
        x, y, vx, vy, heading, steering, a_lon, pd_lateral_accel(y, vy, target_y, p.kp, p.kd), target_y - y, p
    )


@njit(cache=True)
def integrate(x, y, vx, vy, heading, steering, a_lon, a_lat, lateral_error, p):
    """Advance every car one step ``p.dt`` (s), in place, with the limits of the record ``p`` (the fields
    of :data:`~levelk_sumo.sim.vehicle.VEHICLE_FIELDS`).

    Positions use the velocities before the update (explicit Euler, eqs. 4-5).  ``a_lon``
    changes the speed along the heading, ``v' = max(v + a_lon dt, 0)`` (no reversing; for
    the small headings of a lane change this is eq. 6 to within ``1 - cos(heading)``).
    Eqs. 6-7 give the velocity the PD law asks for, hence a wanted heading
    ``atan2(vy + a_lat dt, vx + a_lon dt)``, at most ``max_heading`` (rad).  A kinematic bicycle (yaw rate ``v' tan(delta) / L``)
    steers towards it: the wanted yaw rate is the one that reaches it in one step, capped at
    ``sqrt(2 alpha |error|)`` so that the rate-limited steering (yaw acceleration
    ``alpha ~ v' max_steering_rate / L``) can still bring the turn to rest on the wanted
    heading; the steering is then clipped to the rate and angle limits.

    ``lateral_error`` (m, target lane centre minus ``y``) bounds a heading that points towards
    the target: at most ``sqrt(2 settle_factor tan(max_steering) |error| / L)``, from which the
    bicycle turns parallel again within the remaining offset (v cancels: the lateral travel while
    turning back at yaw rate ``f v tan(max_steering) / L`` is ``phi^2 L / (2 f tan(max_steering))``).
    ``settle_factor`` 0 disables the bound.  ``rear_offset`` (m): the point the car turns about, behind
    its centre (0: the centre).  Each car's step is :func:`integrate_car`.
    """
    for i in range(x.shape[0]):
        x[i], y[i], vx[i], vy[i], heading[i], steering[i] = step_car(
            x[i], y[i], vx[i], vy[i], heading[i], steering[i], a_lon[i], a_lat[i], lateral_error[i], p
        )


def step_kinematics(
    state: VehicleArrays,
    a_lon: np.ndarray,
    a_lat: np.ndarray,
    dt: float,
    wheelbase: float,
    max_steering: float,
    max_steering_rate: float,
    max_heading: float = 0.4,
    lateral_error: np.ndarray | None = None,
    settle_factor: float = 0.0,
    rear_offset: float = 0.0,
) -> VehicleArrays:
    """Advance ``state`` one step in place (see :func:`integrate`) and return it.

    Without ``lateral_error`` (m, target centre minus y) no settling bound applies; ``rear_offset``
    (m): the point the cars turn about, behind their centres."""
    if lateral_error is None:
        lateral_error, settle_factor = np.zeros(state.x.shape[0]), 0.0
    limits = np.zeros(1, dtype=VEHICLE_PARAMS_DTYPE)  # the kinematics read only these fields
    for field, value in (
        ("dt", dt),
        ("wheelbase", wheelbase),
        ("max_steering", max_steering),
        ("max_steering_rate", max_steering_rate),
        ("max_heading", max_heading),
        ("settle_factor", settle_factor),
        ("rear_offset", rear_offset),
    ):
        limits[field] = value
    integrate(
        state.x,
        state.y,
        state.vx,
        state.vy,
        state.heading,
        state.steering,
        np.asarray(a_lon, dtype=np.float64),
        np.asarray(a_lat, dtype=np.float64),
        np.asarray(lateral_error, dtype=np.float64),
        limits[0],
    )
    return state


def implied_steering(heading: np.ndarray, speed: np.ndarray, dt: float, wheelbase: float) -> np.ndarray:
    """Steering angles (rad) that explain a recorded trajectory, inverting the yaw update.

    ``heading[t+1] - heading[t] = speed[t+1] tan(delta) dt / L``; ``heading`` and ``speed`` are
    (T, ...) arrays; returns (T-1, ...) (0 where the car stands still).  Used to audit
    recordings against the steering limits.
    """
    dphi = wrap_angle(np.diff(heading, axis=0))
    v = speed[1:]
    moving = v > 1e-6
    return np.where(moving, np.arctan(dphi * wheelbase / (np.where(moving, v, 1.0) * dt)), 0.0)
