"""The fail-safe shield: is the ego's fail-safe manoeuvre after a move collision-free to a standstill?

Beyond the paper (docs/model.md section 12, "The fail-safe shield").  The ego's **fail-safe
manoeuvres** from a state: it tracks the centre line of the lane its centre is in there (the PD law
of section 2) and brakes at one of the levels ``safety.shield_failsafe_brakes`` (m/s^2, the hardest
first) until it stands, under the project's own kinematics and steering limits
(:func:`~levelk_sumo.sim.dynamics.integrate_car`).  A gentler level leaves a close follower room to stop
behind the ego; a harder one stops it sooner behind a car ahead.  Each one's controls are a fixed
sequence once its start is known (the ego's motion depends on no other car), so the sequence that
passed is kept and replayed as it was checked.

A **check** takes the ego's path over a prefix of steps (the move being verified) and then the
fail-safe manoeuvre, and tests the ego's footprint after every 0.1 s step against every other car's
**occupancy**: the box holding its footprints at the two bounds of its travel (:func:`hull_box`),
both on its own PD path to its target lane:

* the rear bound brakes at ``lead_brake`` to a standstill (cars may brake at most this hard);
* the front bound speeds up at the car's own IDM ``a_max`` up to its highest speed ``v_cap`` (an IDM
  never asks for more); once the car is found behind the ego with its body across the road
  overlapping the ego's (a follower: the ego is in its lane, partly or wholly) it goes on so for
  ``reaction_steps`` steps, then brakes at ``follower_brake`` (and is free again once they no longer
  overlap);
* cars that do not move (the blocked car, wrecks) stay.

A manoeuvre **passes** if no box touches the ego's footprint (touching counts) until the ego
stands and no other car can reach it any more (:func:`_clear`: a follower once both its bounds
stand, a car ahead once its rear bound is wholly ahead, any other once its lateral corridor misses
the ego's); it fails if that has not happened within ``max_steps``.  A step passes if one of the braking levels'
manoeuvres does (:func:`check_failsafes`, the hardest first).  Standing behind braked leaders
and before braked followers, the ego then stays safe for all time under these assumptions.
"""

from __future__ import annotations

import numpy as np

from levelk_sumo.config import EnvConfig
from levelk_sumo.sim.collision import rectangle_corners
from levelk_sumo.sim.drivers import idm_scalar, lateral_half_extent
from levelk_sumo.sim.dynamics import pd_lateral_accel, track_lane
from levelk_sumo.sim.kernels import njit  # numba's, with the first-run compilation notice
from levelk_sumo.sim.road import RoadGeometry
from levelk_sumo.sim.safety import boxes_overlap_sized
from levelk_sumo.sim.vehicle import VEHICLE_FIELDS, lane_index, params_record, vehicle_values

__all__ = [
    "BREACHES",
    "NOT_SETTLED",
    "SAFE",
    "SHIELD_PARAMS_DTYPE",
    "breached_assumption",
    "check_failsafes",
    "check_manoeuvre",
    "check_scene",
    "extend_bounds",
    "failsafe_brakes",
    "hull_box",
    "near_cars",
    "nominal_prefix",
    "other_bounds",
    "shield_params",
    "verified_actions",
    "verify_scene",
]

SAFE = 0  # a check's result when the manoeuvre passes; otherwise the step (1..) of the first contact
#: a check's result when the manoeuvre has not settled within max_steps (the ego and every car that could reach it)
NOT_SETTLED = np.iinfo(np.int64).max
SETTLED_OFFSET = 0.01  # m, SETTLED_HEADING rad: a car this near its target centre, this parallel, has settled
SETTLED_HEADING = 0.001
#: What a collision the ego causes under the shield breaks, in the order :func:`breached_assumption` looks:
#: no verified plan yet; the car changed its target lane; its speed left its bounds; its footprint left
#: its occupancy box although its speed kept within them (the box holds the bounds' footprints only);
#: no footprint touched (a contact only SUMO reported); nothing (the free bounds' prediction held for the
#: car: the contact is a fault of the check, or of a follower that did not brake as the check assumed,
#: which is held to the free bounds only here).
BREACHES = (
    "unverified_start",
    "changed_target_lane",
    "outside_speed_bounds",
    "left_occupancy_box",
    "no_footprint_contact",
    "none",
)
LATERAL_OVERSHOOT = (
    0.1  # m, beyond its corridor, allowed to a car settling on its target lane (the PD law overshoots less)
)

#: The scalars of a check (one record): the vehicle record's fields
#: (:data:`~levelk_sumo.sim.vehicle.VEHICLE_FIELDS`; ``max_brake``, the physical limit, clips the
#: ego's IDM) and the check's own.
SHIELD_PARAMS_DTYPE = np.dtype(
    VEHICLE_FIELDS
    + [
        ("lead_brake", np.float64),  # m/s^2, the hardest any other car may brake
        ("follower_brake", np.float64),  # m/s^2, the least a follower brakes once it reacted
        ("reaction_steps", np.int64),  # steps a follower takes to react
        ("max_steps", np.int64),  # steps a manoeuvre may take to settle
        ("action_steps", np.int64),  # steps of one decision period
    ]
)


def shield_params(config: EnvConfig, road: RoadGeometry) -> np.ndarray:
    """The record of :data:`SHIELD_PARAMS_DTYPE` for an env config on a road."""
    s, dt = config.safety, config.sim_step
    return params_record(
        SHIELD_PARAMS_DTYPE,
        {
            **vehicle_values(config, road),
            "lead_brake": s.shield_lead_brake,
            "follower_brake": s.shield_follower_brake,
            "reaction_steps": int(round(s.shield_follower_reaction / dt)),
            "max_steps": int(round(s.shield_horizon / dt)),
            "action_steps": config.decision_period,
        },
        "shield_params",
    )


def failsafe_brakes(config: EnvConfig) -> np.ndarray:
    """The braking levels (m/s^2, float64, hardest first) of the ego's fail-safe manoeuvres."""
    return np.array(config.safety.shield_failsafe_brakes, dtype=np.float64)


@njit(cache=True)
def _move(states, k, j, source, a_lon, target_y, p):
    """``states[k, j] =`` one step of ``source`` (x, y, vx, vy, heading, steering) at ``a_lon`` (m/s^2),
    the PD law on ``target_y`` (m) (:func:`~levelk_sumo.sim.dynamics.track_lane`)."""
    out = track_lane(source[0], source[1], source[2], source[3], source[4], source[5], a_lon, target_y, p)
    for f in range(6):
        states[k, j, f] = out[f]


@njit(cache=True)
def _speed_up(state, a_max, v_cap, dt):
    """The front bound's acceleration (m/s^2): ``a_max``, but not past ``v_cap`` (m/s)."""
    speed = np.hypot(state[2], state[3])
    return min(a_max, max(v_cap - speed, 0.0) / dt)


@njit(cache=True)
def other_bounds(cars, near, target_y, movable, a_max, v_cap, params, lo, hi, done):
    """Start every car's two bounds: ``lo`` and ``hi`` (max_steps + 1, n, 6: x, y, vx, vy, heading,
    steering) get step 0, the state ``cars`` (n, 6), and ``done`` (1,) the last step computed, 0.  The
    checks compute further steps as they need them (:func:`_extend_bounds`): the rear bound braking at
    ``lead_brake``, the front bound speeding up at ``a_max`` (m/s^2) up to ``v_cap`` (m/s), both on the PD
    path to ``target_y`` (m); a car that does not move stays at both; cars not ``near`` are left out
    (their rows are not written).  ``params``: :func:`shield_params`."""
    for j in range(cars.shape[0]):
        for f in range(6):
            lo[0, j, f] = cars[j, f]
            hi[0, j, f] = cars[j, f]
    done[0] = 0


@njit(cache=True)
def _hold(states, k, j):
    """``states[k, j] = states[k - 1, j]``: a car that does not move (or stands and may only brake)."""
    for f in range(6):
        states[k, j, f] = states[k - 1, j, f]


@njit(cache=True)
def _extend_bounds(k, near, target_y, movable, a_max, v_cap, p, lo, hi, done):
    """Compute the bounds' steps up to ``k`` (see :func:`other_bounds`)."""
    for step in range(done[0] + 1, k + 1):
        for j in range(lo.shape[1]):
            if not near[j]:
                continue
            if not movable[j]:
                _hold(lo, step, j)
                _hold(hi, step, j)
                continue
            if lo[step - 1, j, 2] == 0.0 and lo[step - 1, j, 3] == 0.0:
                _hold(lo, step, j)  # standing, braking: the kinematics leave it as it is
            else:
                _move(lo, step, j, lo[step - 1, j], -p.lead_brake, target_y[j], p)
            _move(
                hi,
                step,
                j,
                hi[step - 1, j],
                _speed_up(hi[step - 1, j], a_max[j], v_cap[j], p.dt),
                target_y[j],
                p,
            )
    done[0] = max(done[0], k)


@njit(cache=True)
def extend_bounds(k, near, target_y, movable, a_max, v_cap, params, lo, hi, done):
    """Compute the bounds of :func:`other_bounds` up to step ``k`` (``lo``, ``hi`` need k + 1 rows)."""
    _extend_bounds(k, near, target_y, movable, a_max, v_cap, params[0], lo, hi, done)


@njit(cache=True)
def hull_box(ax, ay, ah, bx, by, bh, length, width):
    """(centre x, y, heading, half length, half width) of a box holding two footprints of a car
    (``length`` x ``width`` m at the poses a and b, m and rad): in the frame of a's heading, the extent
    of both footprints' corners."""
    c, s = np.cos(ah), np.sin(ah)
    lo_u, hi_u, lo_v, hi_v = np.inf, -np.inf, np.inf, -np.inf
    for pose in range(2):
        px, py, ph = (ax, ay, ah) if pose == 0 else (bx, by, bh)
        pc, ps = np.cos(ph), np.sin(ph)
        for corner in range(4):
            du = 0.5 * length * (1.0 if corner < 2 else -1.0)
            dv = 0.5 * width * (1.0 if corner % 2 == 0 else -1.0)
            cx, cy = px + du * pc - dv * ps, py + du * ps + dv * pc
            u, v = (cx - ax) * c + (cy - ay) * s, -(cx - ax) * s + (cy - ay) * c
            lo_u, hi_u = min(lo_u, u), max(hi_u, u)
            lo_v, hi_v = min(lo_v, v), max(hi_v, v)
    mu, mv = 0.5 * (lo_u + hi_u), 0.5 * (lo_v + hi_v)
    return ax + mu * c - mv * s, ay + mu * s + mv * c, ah, 0.5 * (hi_u - lo_u), 0.5 * (hi_v - lo_v)


@njit(cache=True)
def _misses(bound, ty, ey, e_half, p):
    """Does the lateral corridor of a car at ``bound`` (6,), from where it is to its target lane centre
    ``ty`` (plus :data:`LATERAL_OVERSHOOT` unless it is settled there), miss the band ``ey`` +- ``e_half``
    (m) across the road?"""
    settled = abs(bound[1] - ty) < SETTLED_OFFSET and abs(bound[4]) < SETTLED_HEADING
    half = (0.0 if settled else LATERAL_OVERSHOOT) + lateral_half_extent(bound[4], p.length, p.width)
    return ey + e_half < min(ty, bound[1]) - half or ey - e_half > max(ty, bound[1]) + half


@njit(cache=True)
def _clear(ex, ey, e_half, rear, front, ty, p):
    """Can a car no longer reach the standing ego (centre ``ex``, ``ey``, half width across the road
    ``e_half``, m)?  ``rear``, ``front``: its two bounds now (6,), ``ty``: its target lane centre (m).  Yes if
    both bounds stand; if its rear bound is wholly ahead of the ego (cars do not reverse); if the
    lateral corridors of both bounds miss the ego's; or if, behind the ego, the front bound's corridor
    misses it and the rear bound stands (a car stopping in between is a follower at a standstill)."""
    rear_stands = rear[2] == 0.0 and rear[3] == 0.0
    if rear_stands and front[2] == 0.0 and front[3] == 0.0:
        return True
    if rear[0] - ex > np.hypot(p.length, p.width):
        return True
    if not _misses(front, ty, ey, e_half, p):
        return False
    return _misses(rear, ty, ey, e_half, p) or (rear_stands and front[0] < ex)


@njit(cache=True)
def check_manoeuvre(
    ego,
    start,
    prefix,
    n_prefix,
    lo,
    hi,
    done,
    near,
    movable,
    a_max,
    v_cap,
    target_y,
    centres,
    params,
    brake,
    plan,
):
    """Does the ego's path, the first ``n_prefix`` states of ``prefix`` (steps 1.., each row x, y, vx,
    vy, heading, steering) from ``start`` (6,), then its fail-safe manoeuvre braking at ``brake`` (m/s^2),
    stay clear of every other
    car's occupancy (see the module)?  ``lo``, ``hi``, ``done``: :func:`other_bounds` from the same moment
    (extended here as far as needed);
    ``near``: the cars that can come within reach of the ego within ``max_steps`` (:func:`near_cars`, the
    others are left out); ``movable``, ``a_max``, ``v_cap``, ``target_y``: per car; ``centres``: the lane
    centre lines (m).

    Returns :data:`SAFE` once the ego stands and no other car can reach it any more (:func:`_clear`;
    a follower once its front bound stands), the step (1..) of the first contact, or :data:`NOT_SETTLED`
    after ``max_steps``.  ``plan`` (max_steps, 3) receives the fail-safe's controls, one row per step after
    the prefix (a_lon, a_lat m/s^2 and the lateral error m the kinematics take); their count is returned
    second, third the car touched or last in the way of settling (-1: none)."""
    p = params[0]
    n, K, L, W = lo.shape[1], p.max_steps, p.length, p.width
    n_lanes = centres.shape[0]
    reach = np.hypot(L, W)
    own = np.empty((1, n, 6))  # a follower's front bound, once it departs from the free one
    follow = np.full(n, -1, dtype=np.int64)  # steps it has followed the ego (-1: not following now)
    departed = np.zeros(n, dtype=np.bool_)
    path = np.empty((2, 1, 6))  # the ego's previous and current state
    for f in range(6):
        path[0, 0, f] = start[f]
    target = 0.0
    rows, culprit = 0, -1
    for k in range(1, K + 1):
        if k <= n_prefix:
            for f in range(6):
                path[1, 0, f] = prefix[k - 1, f]
        else:
            if k == n_prefix + 1:  # the fail-safe starts: the lane its centre is in now
                target = centres[lane_index(path[0, 0, 1], p.y_min, p.lane_width, n_lanes)]
            a_lat = pd_lateral_accel(path[0, 0, 1], path[0, 0, 3], target, p.kp, p.kd)  # the plan records it
            _move(path, 1, 0, path[0, 0], -brake, target, p)
            plan[rows, 0], plan[rows, 1], plan[rows, 2] = -brake, a_lat, target - path[0, 0, 1]
            rows += 1
        if k > done[0]:
            _extend_bounds(k, near, target_y, movable, a_max, v_cap, p, lo, hi, done)
        ex, ey, eh = path[1, 0, 0], path[1, 0, 1], path[1, 0, 4]
        e_half = lateral_half_extent(eh, L, W)
        settled = k > n_prefix and path[1, 0, 2] == 0.0 and path[1, 0, 3] == 0.0
        for j in range(n):
            if j == ego or not near[j]:
                continue
            if departed[j]:  # its own front bound: speeding up until it reacted, then braking
                brakes = follow[j] >= p.reaction_steps
                acc = -p.follower_brake if brakes else _speed_up(own[0, j], a_max[j], v_cap[j], p.dt)
                _move(own, 0, j, own[0, j], acc, target_y[j], p)
                front = own[0, j]
            else:
                front = hi[k, j]
            fx, fy, fh = front[0], front[1], front[4]
            if movable[j] and fx < ex and abs(fy - ey) < e_half + lateral_half_extent(fh, L, W):
                follow[j] += 1
                if not departed[j]:
                    departed[j] = True
                    for f in range(6):
                        own[0, j, f] = hi[k, j, f]
            else:
                follow[j] = -1
            lx = lo[k, j, 0]
            if settled and movable[j] and not _clear(ex, ey, e_half, lo[k, j], front, target_y[j], p):
                settled, culprit = False, j
            if min(abs(lx - ex), abs(fx - ex)) > 2.0 * reach and not lx <= ex <= fx:
                continue
            bx, by, bh, bl, bw = hull_box(lx, lo[k, j, 1], lo[k, j, 4], fx, fy, fh, L, W)
            if boxes_overlap_sized(ex, ey, eh, 0.5 * L, 0.5 * W, bx, by, bh, bl, bw):
                return k, rows, j
        for f in range(6):
            path[0, 0, f] = path[1, 0, f]
        if settled:
            return SAFE, rows, -1
    return NOT_SETTLED, rows, culprit


@njit(cache=True)
def check_failsafes(
    ego, start, prefix, n_prefix, lo, hi, done, near, movable, a_max, v_cap, target_y, centres, params, brakes,
    plan, spare,
):  # fmt: skip
    """:func:`check_manoeuvre` with the braking levels of ``brakes`` (m/s^2) in turn, until one passes: a
    gentler level is tried only while the last one failed on a car behind the ego's start (braking less
    hard leaves a follower more room; it does not help against a car ahead).  Returns (the result, the
    plan's rows, the car named, the level's index) of the level that passed, or else of the hardest
    (index 0).  ``plan`` (max_steps, 3) receives the controls of the level returned; ``spare`` (the same
    shape) is scratch."""
    first = check_manoeuvre(
        ego, start, prefix, n_prefix, lo, hi, done, near, movable, a_max, v_cap, target_y, centres, params,
        brakes[0], plan,
    )  # fmt: skip
    culprit = first[2]
    for level in range(1, brakes.shape[0]):
        if first[0] == SAFE or culprit < 0 or lo[0, culprit, 0] >= start[0]:
            break
        code, rows, culprit = check_manoeuvre(
            ego, start, prefix, n_prefix, lo, hi, done, near, movable, a_max, v_cap, target_y, centres,
            params, brakes[level], spare,
        )  # fmt: skip
        if code == SAFE:
            plan[:rows] = spare[:rows]
            return code, rows, culprit, level
    return first[0], first[1], first[2], 0


@njit(cache=True)
def nominal_prefix(
    ego, cars, v_des, target_lane, time_headway, s_min, a_max, d_cmf, delta, centres, params, out
):
    """The ego's predicted path over one decision period under an action (``v_des`` m/s, ``target_lane``),
    written to ``out`` (action_steps, 6): its IDM (parameters given, m, s, m/s^2) behind the nearest car
    ahead in its lane or the target lane, the others moving on at their constant velocities, and the PD
    law on the target lane.  A nominal prediction: it chooses the action, the check of every step makes
    it safe."""
    p = params[0]
    n, n_lanes, dt, L = cars.shape[0], centres.shape[0], p.dt, p.length
    state = np.empty((2, 1, 6))
    for f in range(6):
        state[0, 0, f] = cars[ego, f]
    ty = centres[target_lane]
    for k in range(p.action_steps):
        t = k * dt
        x, y, vx = state[0, 0, 0], state[0, 0, 1], state[0, 0, 2]
        own_lane = lane_index(y, p.y_min, p.lane_width, n_lanes)
        best, v_lead = np.inf, 0.0
        for j in range(n):
            if j == ego:
                continue
            dx = cars[j, 0] + cars[j, 2] * t - x
            lane_j = lane_index(cars[j, 1] + cars[j, 3] * t, p.y_min, p.lane_width, n_lanes)
            if 0.0 < dx < best and (lane_j == own_lane or lane_j == target_lane):
                best, v_lead = dx, cars[j, 2]
        acc = idm_scalar(vx, v_des, time_headway, s_min, a_max, d_cmf, delta, best - L, v_lead, best < np.inf)
        _move(state, 1, 0, state[0, 0], max(acc, -p.max_brake), ty, p)
        for f in range(6):
            out[k, f] = state[1, 0, f]
            state[0, 0, f] = state[1, 0, f]


@njit(cache=True)
def verified_actions(
    ego,
    cars,
    near,
    target_y,
    movable,
    a_max,
    v_cap,
    idm,
    speeds,
    centres,
    params,
    brakes,
    lo,
    hi,
    done,
    results,
):
    """Which of the ego's 6 actions pass: after every step of the action's decision period
    (:func:`nominal_prefix`), a fail-safe manoeuvre of the braking levels ``brakes`` (m/s^2) passes
    (:func:`check_failsafes`) against the bounds
    ``lo``, ``hi``, ``done`` of this moment.  ``idm``: the ego's IDM parameters (time headway,
    s_min, a_max, d_cmf, delta); ``speeds``: the 3 desired speeds (m/s).  ``results`` (6,) receives
    each action's first failing check (:data:`SAFE` if it passes); returns the bool (6,) mask."""
    p = params[0]
    n_lanes = centres.shape[0]
    own_lane = lane_index(cars[ego, 1], p.y_min, p.lane_width, n_lanes)
    prefix = np.empty((p.action_steps, 6))
    plan, spare = np.empty((p.max_steps, 3)), np.empty((p.max_steps, 3))
    allowed = np.zeros(6, dtype=np.bool_)
    for a in range(6):
        target = min(own_lane + 1, n_lanes - 1) if a >= 3 else own_lane
        nominal_prefix(
            ego, cars, speeds[a % 3], target, idm[0], idm[1], idm[2], idm[3], idm[4], centres, params, prefix
        )
        results[a] = SAFE
        for steps in range(1, p.action_steps + 1):  # after each step of it
            code, _, _, _ = check_failsafes(
                ego, cars[ego], prefix, steps, lo, hi, done, near, movable, a_max, v_cap, target_y, centres,
                params, brakes, plan, spare,
            )  # fmt: skip
            if code != SAFE:
                results[a] = code
                break
        allowed[a] = results[a] == SAFE
    return allowed


def near_cars(cars: np.ndarray, ego: int, v_cap: np.ndarray, params: np.ndarray) -> np.ndarray:
    """The cars (bool per car) that may come within reach of the ego (the diagonals of both cars) within
    ``max_steps``: along the road, the ego at its speed plus the car at its highest speed ``v_cap`` (m/s)
    cover their distance at most; across it, the lanes they may change to are within the same reach."""
    p = params[0]
    horizon = p["max_steps"] * p["dt"]
    speed = np.hypot(cars[:, 2], cars[:, 3])
    travel = (speed[ego] + np.maximum(speed, v_cap)) * horizon
    near = np.abs(cars[:, 0] - cars[ego, 0]) <= 2.0 * np.hypot(p["length"], p["width"]) + travel
    near[ego] = False
    return near


def verify_scene(
    ego, cars, target_y, movable, a_max, v_cap, idm, speeds, centres, params, brakes, bounds=None
) -> tuple[np.ndarray, np.ndarray]:
    """(mask, results) of :func:`verified_actions` of car ``ego`` in the scene ``cars`` (n, 6), its near cars
    and bounds from this moment (``bounds``: :func:`bounds_arrays` to reuse, or None)."""
    near = near_cars(cars, ego, v_cap, params)
    lo, hi, done = bounds_arrays(len(cars), params) if bounds is None else bounds
    other_bounds(cars, near, target_y, movable, a_max, v_cap, params, lo, hi, done)
    results = np.zeros(6, dtype=np.int64)
    mask = verified_actions(
        ego, cars, near, target_y, movable, a_max, v_cap, idm, speeds, centres, params, brakes, lo, hi, done,
        results,
    )  # fmt: skip
    return mask, results


def check_scene(
    ego, cars, prefix, target_y, movable, a_max, v_cap, centres, params, brakes, plan, bounds=None
) -> tuple[int, int, int, int]:
    """:func:`check_failsafes` of car ``ego`` from the scene ``cars`` (n, 6) along the states ``prefix``
    (k, 6) with the braking levels ``brakes`` (m/s^2), its near cars and bounds from this moment (``bounds``
    as in :func:`verify_scene`); ``plan`` (max_steps, 3) receives the fail-safe's controls.  Returns
    (result, the plan's rows, the car named, the braking level's index)."""
    near = near_cars(cars, ego, v_cap, params)
    lo, hi, done = bounds_arrays(len(cars), params) if bounds is None else bounds
    other_bounds(cars, near, target_y, movable, a_max, v_cap, params, lo, hi, done)
    code, rows, culprit, level = check_failsafes(
        ego, cars[ego], prefix, len(prefix), lo, hi, done, near, movable, a_max, v_cap, target_y, centres,
        params, brakes, plan, np.empty_like(plan),
    )  # fmt: skip
    return int(code), int(rows), int(culprit), int(level)


def bounds_arrays(
    n_cars: int, params: np.ndarray, steps: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Empty ``lo``, ``hi``, ``done`` arrays for :func:`other_bounds` of ``n_cars`` cars, for ``steps``
    steps (default ``max_steps``)."""
    shape = (int(params[0]["max_steps"] if steps is None else steps) + 1, n_cars, 6)
    return np.empty(shape), np.empty(shape), np.zeros(1, dtype=np.int64)


def breached_assumption(
    car: int,
    now: np.ndarray,
    now_target_y: float,
    scene: tuple[np.ndarray, ...],
    steps: int,
    params: np.ndarray,
    tolerance: float = 1e-6,
) -> str:
    """Which of :data:`BREACHES` car ``car`` breaks, ``steps`` 0.1 s steps after the start of the check that
    made the ego's plan: ``scene`` = (cars (n, 6), target_y, movable, a_max, v_cap) as that check took
    them (:func:`check_scene`); ``now`` (6,): the car's state, ``now_target_y``: its target lane centre (m)
    now.  Its speed is held to its two bounds from that start and its footprint to the box holding theirs
    (:func:`hull_box`), both within ``tolerance`` (m/s, m); :data:`BREACHES`' "unverified_start" is the
    caller's to tell."""
    cars, target_y, movable, a_max, v_cap = scene
    if abs(now_target_y - target_y[car]) > tolerance:
        return "changed_target_lane"
    p = params[0]
    near = np.zeros(len(cars), dtype=np.bool_)
    near[car] = True
    lo, hi, done = bounds_arrays(len(cars), params, steps)
    other_bounds(cars, near, target_y, movable, a_max, v_cap, params, lo, hi, done)
    extend_bounds(steps, near, target_y, movable, a_max, v_cap, params, lo, hi, done)
    rear, front = lo[steps, car], hi[steps, car]
    speed = np.hypot(now[2], now[3])
    if not np.hypot(rear[2], rear[3]) - tolerance <= speed <= np.hypot(front[2], front[3]) + tolerance:
        return "outside_speed_bounds"
    bx, by, bh, bl, bw = hull_box(
        rear[0], rear[1], rear[4], front[0], front[1], front[4], p["length"], p["width"]
    )
    corners = rectangle_corners(
        np.float64(now[0]), np.float64(now[1]), np.float64(now[4]), p["length"], p["width"]
    )
    corners = corners - (bx, by)
    u = corners[:, 0] * np.cos(bh) + corners[:, 1] * np.sin(bh)
    v = -corners[:, 0] * np.sin(bh) + corners[:, 1] * np.cos(bh)
    if np.any(np.abs(u) > bl + tolerance) or np.any(np.abs(v) > bw + tolerance):
        return "left_occupancy_box"
    return "none"
