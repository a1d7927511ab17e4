"""One 0.1 s step of every car of a scene, compiled: the co-simulation's hot path.

Chains the level-0 driver (:mod:`levelk_sumo.sim.drivers`), the PD lateral controller and the
kinematics with steering limits (:mod:`levelk_sumo.sim.dynamics`) over all cars at once.
Every car follows the same longitudinal law (IDM on its desired speed, so the agents'
speed commands brake for leaders too); only level-0 cars have a cooperation probability,
so only they yield.

The kernel takes its inputs grouped: namedtuples of per-car arrays (:class:`CarArrays`, the
state; :class:`~levelk_sumo.sim.drivers.IdmTuple`, the IDM parameters; :class:`DriverArrays`,
the yield inputs and state) and numpy record arrays of the lanes (:func:`lane_table`) and of
the step's scalars (:func:`step_params`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from levelk_sumo.sim.collision import boxes_overlap
from levelk_sumo.sim.drivers import NO_CAR, IdmTuple, idm_behind, leader_candidates, pick_leaders
from levelk_sumo.sim.dynamics import integrate, pd_lateral_accel, step_car
from levelk_sumo.sim.kernels import njit  # numba's, with the first-run compilation notice
from levelk_sumo.sim.vehicle import VEHICLE_FIELDS, lane_index, params_record

__all__ = [
    "LANE_DTYPE",
    "STEP_PARAMS_DTYPE",
    "CarArrays",
    "DriverArrays",
    "IdmTuple",
    "advance_scene",
    "lane_table",
    "new_yield_state",
    "step_params",
]


class CarArrays(NamedTuple):
    """Per-car state (n each); all but ``target_lanes`` are updated in place by a step."""

    x: np.ndarray  # m, centre, float64
    y: np.ndarray  # m, centre, float64
    vx: np.ndarray  # m/s
    vy: np.ndarray  # m/s
    heading: np.ndarray  # rad
    steering: np.ndarray  # rad
    lanes: np.ndarray  # int64, lane of the centre (written after the step)
    target_lanes: np.ndarray  # int64, lane the PD law tracks (read only)

    def with_int_lanes(self) -> CarArrays:
        """The same arrays, the lane indices as int64 (a copy only of those of another type)."""
        return self._replace(
            lanes=np.asarray(self.lanes, dtype=np.int64),
            target_lanes=np.asarray(self.target_lanes, dtype=np.int64),
        )


class DriverArrays(NamedTuple):
    """Per-car driver inputs of a step and the yield state carried between steps (n each).

    Each step writes ``intruder``, the car each car would yield to (its nearest yield-area
    car ahead, if nearer than its lane leader; see
    :func:`~levelk_sumo.sim.drivers.leader_candidates`), and ``yielding``, the yield decision
    in force this step.  Start an episode with :func:`new_yield_state`.
    """

    eta_percept: np.ndarray  # m, yield-area margin, float64
    movable: np.ndarray  # bool, False freezes the car (the blocked one)
    draws: np.ndarray  # bool, this step's Bernoulli(c) draws, one per car
    intruder: np.ndarray  # int64, in/out: car index, NO_CAR if none
    yielding: (
        np.ndarray
    )  # bool, in/out: the decision in force (kept for ``intruder`` unless redrawn each step)
    guarded: (
        np.ndarray
    )  # bool, the lateral guard holds this car's lateral moves into a car beside it (physics.lateral_guard)


#: One record per lane (m), indexed by lane: its lower and upper border and its centre.
LANE_DTYPE = np.dtype([("low", np.float64), ("high", np.float64), ("centre", np.float64)])

#: The scalars of a step, shared by all cars (one record): the vehicle record's fields
#: (:data:`~levelk_sumo.sim.vehicle.VEHICLE_FIELDS`) and the step's own.
STEP_PARAMS_DTYPE = np.dtype(
    VEHICLE_FIELDS
    + [
        ("redraw_each_step", np.bool_),  # True: a yield draw every step; False: one per intruder
        ("guard_steps", np.int64),  # steps of dt the lateral guard looks ahead (0: no guard)
        ("brake_for_bodies", np.bool_),  # every car brakes for a car whose body already covers its own width
    ]
)
#: Fields of :data:`STEP_PARAMS_DTYPE` that :func:`step_params` may leave out, and their values then
#: (the reproduction's model).
OPTIONAL_STEP_PARAMS = {"rear_offset": 0.0, "guard_steps": 0, "brake_for_bodies": False}


def lane_table(lane_low: np.ndarray, lane_high: np.ndarray, lane_centres: np.ndarray) -> np.ndarray:
    """The lanes as a record array of :data:`LANE_DTYPE` (m each)."""
    lanes = np.empty(len(lane_centres), dtype=LANE_DTYPE)
    lanes["low"], lanes["high"], lanes["centre"] = lane_low, lane_high, lane_centres
    return lanes


def step_params(**values: float | bool) -> np.ndarray:
    """A record array of shape (1,) of :data:`STEP_PARAMS_DTYPE`; every field by name (those of
    :data:`OPTIONAL_STEP_PARAMS` may be left out; :func:`~levelk_sumo.sim.vehicle.vehicle_values` gives
    the vehicle record's of an env config)."""
    return params_record(STEP_PARAMS_DTYPE, {**OPTIONAL_STEP_PARAMS, **values}, "step_params")


def new_yield_state(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(intruder, yielding) of ``n`` cars that face no intruder yet (start of an episode)."""
    return np.full(n, NO_CAR, dtype=np.int64), np.zeros(n, dtype=np.bool_)


GUARD_MARGIN = 0.05  # m, added to every side of both footprints in the lateral guard's check


@njit(cache=True)
def _lateral_contact(xi, yi, hi, y_now, h_now, t, j, x, y, vx, vy, heading, length, width):
    """Does car i's footprint at ``(xi, yi, hi)`` touch car j's, predicted ``t`` s ahead at its constant
    velocity, while the same footprint at i's present lateral position and heading (``y_now``,
    ``h_now``) would not: a contact its lateral move or turn makes?"""
    xj, yj = x[j] + vx[j] * t, y[j] + vy[j] * t
    grown_l, grown_w = length + 2.0 * GUARD_MARGIN, width + 2.0 * GUARD_MARGIN
    return boxes_overlap(xi, yi, hi, xj, yj, heading[j], grown_l, grown_w) and not boxes_overlap(
        xi, y_now, h_now, xj, yj, heading[j], grown_l, grown_w
    )


@njit(cache=True)
def lateral_move_safe(i, a_lon, a_lat, lateral_error, x, y, vx, vy, heading, steering, p):
    """The lateral guard's check (docs/model.md section 13): may car i take this step's command
    (``a_lon``, ``a_lat`` m/s^2; ``lateral_error`` m)?  Yes if, after one step of it, its fail-safe
    manoeuvre (hold the lateral position, ``a_lat = -kd vy``, and brake at ``max_brake``) over the
    next ``guard_steps - 1`` steps brings its footprint onto no other car by a lateral move or a
    turn (:func:`_lateral_contact`), every other car predicted at its constant velocity."""
    n = x.shape[0]
    reach = np.sqrt(p.length * p.length + p.width * p.width) + 2.0 * GUARD_MARGIN
    horizon = p.guard_steps * p.dt
    near = np.zeros(n, dtype=np.bool_)
    count = 0
    for j in range(n):
        if (
            j != i
            and abs(x[j] - x[i]) <= reach + (abs(vx[i]) + abs(vx[j])) * horizon
            and abs(y[j] - y[i]) <= reach + (abs(vy[i]) + abs(vy[j])) * horizon
        ):
            near[j] = True
            count += 1
    if count == 0:
        return True
    cx, cy, cvx, cvy, ch, cd = x[i], y[i], vx[i], vy[i], heading[i], steering[i]
    for k in range(1, p.guard_steps + 1):
        if k == 1:
            lon, lat, err = a_lon, a_lat, lateral_error
        else:
            lon, lat, err = -p.max_brake, pd_lateral_accel(cy, cvy, cy, p.kp, p.kd), 0.0
        cx, cy, cvx, cvy, ch, cd = step_car(cx, cy, cvx, cvy, ch, cd, lon, lat, err, p)
        for j in range(n):
            if near[j] and _lateral_contact(
                cx, cy, ch, y[i], heading[i], k * p.dt, j, x, y, vx, vy, heading, p.length, p.width
            ):
                return False
    return True


@njit  # not cached: numba's cache would not notice edits to the kernels it inlines from other modules
def advance_scene(cars, idm, drivers, lanes_table, params):
    """Advance all cars one step ``dt`` (s) in place; ``cars.lanes`` becomes the lanes after it.

    ``lanes_table``: :func:`lane_table`; ``params``: :func:`step_params`.  Yield decisions:
    with ``redraw_each_step`` each car uses this step's draw; without, a car whose intruder
    (see :class:`DriverArrays`) changed takes this step's draw and keeps it while the intruder
    stays.  Accelerations: cooperative IDM (clipped at ``-max_brake``, m/s^2) and the PD law on
    the offset from each car's target lane centre.
    """
    p = params[0]
    x, y, vx, vy = cars.x, cars.y, cars.vx, cars.vy
    lanes, target_lanes = cars.lanes, cars.target_lanes
    lane_centres = lanes_table.centre
    n = x.shape[0]
    lane_leader, intruder = leader_candidates(
        x,
        y,
        cars.heading,
        lanes,
        target_lanes,
        lanes_table.low,
        lanes_table.high,
        drivers.eta_percept,
        p.length,
        p.width,
        p.brake_for_bodies,
    )
    draws, kept, last = drivers.draws, drivers.yielding, drivers.intruder
    for i in range(n):
        if p.redraw_each_step or intruder[i] != last[i]:
            kept[i] = draws[i]
        last[i] = intruder[i]
    leader = pick_leaders(lane_leader, intruder, kept)
    a_lon = np.zeros(n)
    a_lat = np.zeros(n)
    lateral_error = np.zeros(n)
    for i in range(n):
        if not drivers.movable[i]:
            continue
        a = idm_behind(i, leader[i], x, vx, idm, p.length)
        a_lon[i] = max(a, -p.max_brake)
        a_lat[i] = pd_lateral_accel(y[i], vy[i], lane_centres[target_lanes[i]], p.kp, p.kd)
        lateral_error[i] = lane_centres[target_lanes[i]] - y[i]
        if (
            p.guard_steps > 0
            and drivers.guarded[i]
            and not lateral_move_safe(
                i, a_lon[i], a_lat[i], lateral_error[i], x, y, vx, vy, cars.heading, cars.steering, p
            )
        ):
            # the fail-safe manoeuvre instead: hold the lateral position and brake
            a_lon[i], a_lat[i], lateral_error[i] = (
                -p.max_brake,
                pd_lateral_accel(y[i], vy[i], y[i], p.kp, p.kd),
                0.0,
            )
    integrate(x, y, vx, vy, cars.heading, cars.steering, a_lon, a_lat, lateral_error, p)
    n_lanes = lane_centres.shape[0]
    for i in range(n):
        lanes[i] = lane_index(y[i], p.y_min, p.lane_width, n_lanes)
