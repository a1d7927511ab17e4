"""The safety layer's prediction: which of the 6 actions of each observer car are safe.

Beyond the paper (docs/model.md section 12).  Before a decision, each action of each observer
(the ego, or a learned background car of a masked level) is predicted over the horizon: the
action itself for one decision period, then "stay" (the lane its centre is in at the next
decision, the same desired speed), the continuation always open to it, so that an action is
judged by whether the observer could still give up or finish a lane change after it.  With
``continuation: any`` an action is judged by the best of the observer's 6 actions taken at the next
decision and then held (a search one decision deeper): it is allowed if one of them keeps the
observer free of contact, and otherwise ranks by the least unsafe of them.

* **The observer** moves by the project's own kinematics (:func:`~levelk_sumo.sim.dynamics.integrate_car`,
  steering limits included): its PD law tracks the target lane, its IDM (its own parameters)
  the desired speed, braking for the nearest neighbour ahead in its lane, in the lane it changes
  to, or reaching into its lane (a yield area with cooperation 1, as the agents' IDM), taken at
  that neighbour's rear bound.
* **Every neighbour** keeps its target lane (the same kinematics and PD law) and its speed lies
  between two bounds: braking at ``neighbour_brake`` (the rear bound) and speeding up at
  ``neighbour_accel`` (the front bound; 0: constant speed).  Its predicted footprint at a step is
  a box holding its footprints at both bounds.
* **A car that follows the observer in its lane** (behind it at the decision, its centre in the
  observer's lane) has the observer as its IDM leader whatever its cooperation: from
  ``follower_reaction`` after that moment its front bound brakes at ``follower_brake`` (less than
  an IDM brakes at such distances); once the observer's centre has left its lane it is free again.

The observer's footprint, grown by ``margin_long`` front and back and ``margin_lat`` on each side,
is tested against every neighbour's box after each 0.1 s step (separating axes, touching counts).
An action is *allowed* if no contact is predicted within the horizon and the observer does not end
it stuck (slower than ``STUCK_SPEED`` with its body reaching more than ``end_intrusion`` into
another lane, where it could only wait for that lane's cars to go round it).  If no action of an
observer is allowed, the fallback is (``fallback``) either the least unsafe ones, the latest
predicted contact of the bodies themselves (without margins) and among those the latest contact of
the grown footprints (``latest_contact``, the default), or the action that continues the plan of
the last decision, "stay" at its desired speed (``keep_plan``; before an observer's first
decision, the least unsafe ones as well).

All observers and actions of a decision go through one compiled call; neighbours that cannot
reach an observer within the horizon (by the bounds of both cars' travel) are left out.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from levelk_sumo.config import EnvConfig
from levelk_sumo.sim.drivers import NO_CAR, choose_leader, find_leaders, idm_scalar, lateral_half_extent
from levelk_sumo.sim.dynamics import track_lane
from levelk_sumo.sim.kernels import njit  # numba's, with the first-run compilation notice
from levelk_sumo.sim.road import RoadGeometry
from levelk_sumo.sim.vehicle import VEHICLE_FIELDS, lane_index, params_record, vehicle_values

__all__ = [
    "N_ACTIONS",
    "SAFETY_PARAMS_DTYPE",
    "action_masks",
    "allowed_from_contacts",
    "boxes_overlap_sized",
    "plan_actions",
    "safe_actions",
    "safety_params",
]

N_ACTIONS = 6  # {stay, change lane} x 3 desired speeds: action a = 3 * change + speed index
STUCK_SPEED = 0.5  # m/s: an observer slower than this at the horizon's end, out of its lane, is stuck there
REPEATED = -1  # the steps of a continuation that repeats another one (a lane change with no lane above)

#: The scalars of a prediction (one record): the vehicle record's fields
#: (:data:`~levelk_sumo.sim.vehicle.VEHICLE_FIELDS`) and the prediction's own.
SAFETY_PARAMS_DTYPE = np.dtype(
    VEHICLE_FIELDS
    + [
        ("n_steps", np.int64),  # steps of the horizon
        ("action_steps", np.int64),  # steps the action itself is held, then the continuation's
        ("margin_long", np.float64),  # m, added to the observer's front and rear
        ("margin_lat", np.float64),  # m, added to each of its sides
        ("neighbour_brake", np.float64),  # m/s^2, rear bound of a neighbour's travel
        ("neighbour_accel", np.float64),  # m/s^2, front bound of a neighbour's travel
        ("follower_brake", np.float64),  # m/s^2, front bound of a follower's travel once it reacted
        ("reaction_steps", np.int64),  # steps a follower takes to react
        ("end_intrusion", np.float64),  # m, how far the observer's body may reach out of its lane at the end
        ("neighbour_idm", np.int64),  # 1: a neighbour's front bound by its own IDM (neighbour_front: idm)
        ("any_continuation", np.int64),  # 1: the best of 6 actions at the next decision (continuation: any)
    ]
)


def safety_params(config: EnvConfig, road: RoadGeometry) -> np.ndarray:
    """The record of :data:`SAFETY_PARAMS_DTYPE` for an env config on a road."""
    s = config.safety
    n_steps = int(round(s.horizon / config.sim_step))
    return params_record(
        SAFETY_PARAMS_DTYPE,
        {
            **vehicle_values(config, road),
            "n_steps": n_steps,
            "action_steps": min(config.decision_period, n_steps),
            "margin_long": s.margin_long,
            "margin_lat": s.margin_lat,
            "neighbour_brake": s.neighbour_brake,
            "neighbour_accel": s.neighbour_accel,
            "follower_brake": s.follower_brake,
            "reaction_steps": int(round(s.follower_reaction / config.sim_step)),
            "end_intrusion": s.end_intrusion,
            "neighbour_idm": int(s.neighbour_front == "idm"),
            "any_continuation": int(s.continuation == "any"),
        },
        "safety_params",
    )


class NeighbourBands(NamedTuple):
    """Every neighbour's predicted travel over the horizon, the same for every observer and action
    (filled for the cars some observer can meet; step k of the horizon first).  ``box``: (K + 1, n, 6),
    the box holding both bounds: x, y (m), cos and sin of its heading, half length and half width (m)."""

    rear: np.ndarray  # (K + 1, n, 6) its rear bound: x, y (m), vx, vy (m/s), heading, steering (rad)
    front: np.ndarray  # (K + 1, n, 6) its front bound, as ``rear``
    box: np.ndarray
    rear_lane: np.ndarray  # (K + 1, n) int64, the lane of the rear bound's centre
    rear_half: np.ndarray  # (K + 1, n) m, the rear bound's half extent across the road


class Followers(NamedTuple):
    """The neighbours' state as followers of the observer along one predicted path (n each)."""

    follow: np.ndarray  # int64, steps each has followed the observer in its lane (-1: not following)
    departed: np.ndarray  # bool, its front bound left the band's (it follows, or followed, the observer)
    own: np.ndarray  # (n, 6) its front bound once departed: x, y, vx, vy, heading, steering


@njit(cache=True)
def boxes_overlap_sized(xa, ya, ha, la, wa, xb, yb, hb, lb, wb):
    """Do two oriented rectangles overlap (touching counts)?  Centres (m), headings (rad), half
    lengths ``la``, ``lb`` and half widths ``wa``, ``wb`` (m).  Separating-axis theorem on the four
    edge normals, as :func:`~levelk_sumo.sim.collision.boxes_overlap` for boxes of any sizes."""
    return _overlap_cs(xa, ya, np.cos(ha), np.sin(ha), la, wa, xb, yb, np.cos(hb), np.sin(hb), lb, wb)


@njit(cache=True, inline="always")
def _overlap_cs(xa, ya, ca, sa, la, wa, xb, yb, cb, sb, lb, wb):
    """:func:`boxes_overlap_sized` with each heading given by its cosine and sine."""
    dx, dy = xb - xa, yb - ya
    reach = np.hypot(la, wa) + np.hypot(lb, wb)
    if dx * dx + dy * dy > reach * reach:
        return False
    c = abs(ca * cb + sa * sb)  # |cos D|
    s = abs(sa * cb - ca * sb)  # |sin D|
    return (
        abs(dx * ca + dy * sa) <= la + lb * c + wb * s
        and abs(dy * ca - dx * sa) <= wa + lb * s + wb * c
        and abs(dx * cb + dy * sb) <= lb + la * c + wa * s
        and abs(dy * cb - dx * sb) <= wb + la * s + wa * c
    )


@njit(cache=True)
def _bound_box(lo_x, lo_y, lo_h, hi_x, hi_y, hi_h, length, width):
    """Centre, heading and half sizes of a box holding a car's footprints at both of its bounds (and,
    approximately, everywhere between): in the frame of their mean heading, each footprint turned by
    half their heading difference, the two centres apart by their difference (m, rad)."""
    half_turn = 0.5 * abs(np.arctan2(np.sin(hi_h - lo_h), np.cos(hi_h - lo_h)))
    h = lo_h + np.arctan2(np.sin(hi_h - lo_h), np.cos(hi_h - lo_h)) * 0.5
    ch, sh = np.cos(h), np.sin(h)
    dx, dy = hi_x - lo_x, hi_y - lo_y
    c, s = np.cos(half_turn), np.sin(half_turn)
    half_l = 0.5 * abs(dx * ch + dy * sh) + 0.5 * length * c + 0.5 * width * s
    half_w = 0.5 * abs(dy * ch - dx * sh) + 0.5 * length * s + 0.5 * width * c
    return 0.5 * (lo_x + hi_x), 0.5 * (lo_y + hi_y), h, half_l, half_w


@njit(cache=True, inline="always")
def _box_cs(lo_x, lo_y, lo_h, hi_x, hi_y, hi_h, p):
    """:func:`_bound_box` of a car's footprints at its two bounds, as the bands' boxes are stored: x, y (m),
    cos and sin of the heading, half length and half width (m)."""
    bx, by, bh, bl, bw = _bound_box(lo_x, lo_y, lo_h, hi_x, hi_y, hi_h, p.length, p.width)
    return bx, by, np.cos(bh), np.sin(bh), bl, bw


# ---------------------------------------------------------------- the neighbours: their bands


@njit(cache=True)
def _in_reach(observers, cars, a_max, p):
    """Which cars could reach each observer within the horizon (bool (M, n)), by the bounds of both
    cars' travel: the observer speeding up at its IDM's ``a_max`` (m/s^2), a neighbour at its front
    bound's acceleration (``neighbour_accel``; with ``neighbour_idm`` at least its own ``a_max``)."""
    n, m = cars.x.shape[0], observers.shape[0]
    horizon = p.n_steps * p.dt
    r_obs = np.hypot(0.5 * p.length + p.margin_long, 0.5 * p.width + p.margin_lat)
    r_car = np.hypot(0.5 * p.length, 0.5 * p.width)
    speed = np.empty(n)
    for j in range(n):
        speed[j] = np.hypot(cars.vx[j], cars.vy[j])
    near = np.zeros((m, n), dtype=np.bool_)
    for row in range(m):
        i = observers[row]
        reach_obs = speed[i] * horizon + 0.5 * a_max[i] * horizon * horizon
        for j in range(n):
            accel_j = max(p.neighbour_accel, a_max[j]) if p.neighbour_idm else p.neighbour_accel
            reach_j = speed[j] * horizon + 0.5 * accel_j * horizon * horizon
            distance = np.hypot(cars.x[j] - cars.x[i], cars.y[j] - cars.y[i])
            near[row, j] = j != i and distance <= r_obs + r_car + reach_obs + reach_j
    return near


@njit(cache=True)
def _start_states(cars, out):
    """Every car's state at the decision into ``out[0]`` ((K + 1, n, 6): x, y, vx, vy, heading, steering)."""
    for j in range(cars.x.shape[0]):
        out[0, j, 0], out[0, j, 1], out[0, j, 2] = cars.x[j], cars.y[j], cars.vx[j]
        out[0, j, 3], out[0, j, 4], out[0, j, 5] = cars.vy[j], cars.heading[j], cars.steering[j]


@njit(cache=True)
def _hold_acceleration(j, a_lon, cars, movable, centres, p, out):
    """Car j's states over the horizon at the constant acceleration ``a_lon`` (m/s^2), its PD law on its
    target lane, into ``out[1:, j]`` (as :func:`_start_states`); a car that cannot move stays where it is."""
    x, y, vx, vy, h, d = out[0, j, 0], out[0, j, 1], out[0, j, 2], out[0, j, 3], out[0, j, 4], out[0, j, 5]
    target_y = centres[cars.target_lanes[j]]
    for k in range(1, p.n_steps + 1):
        if movable[j]:
            x, y, vx, vy, h, d = track_lane(x, y, vx, vy, h, d, a_lon, target_y, p)
        out[k, j, 0], out[k, j, 1], out[k, j, 2] = x, y, vx
        out[k, j, 3], out[k, j, 4], out[k, j, 5] = vy, h, d


@njit(cache=True)
def _lane_keepers(states, target_lanes, may_lead, n_lanes, p, lane_now, keepers):
    """The lane of each car's centre at ``states`` ((n, 6) x, y, ...) into ``lane_now``, and the number
    of cars written to ``keepers``: those that may lead (``may_lead``) and keep their lane (their target)."""
    count = 0
    for j in range(states.shape[0]):
        lane_now[j] = lane_index(states[j, 1], p.y_min, p.lane_width, n_lanes)
        if may_lead[j] and target_lanes[j] == lane_now[j]:
            keepers[count] = j
            count += 1
    return count


@njit(cache=True)
def _idm_step(j, states, lane_now, keepers, no_extent, v_des, idm, target_y, lanes_table, p):
    """Car j's next state ((x, y, vx, vy, heading, steering) from ``states[j]``) by its IDM at the desired
    speed ``v_des`` (m/s) behind its lane leader among the ``keepers`` (:func:`_lane_keepers`; no yield
    area: the lateral extents ``no_extent`` (n,) play no part), its PD law on ``target_y`` (m)."""
    x, y, vx, vy, h, d = states[j, 0], states[j, 1], states[j, 2], states[j, 3], states[j, 4], states[j, 5]
    lane = lane_now[j]
    lead, _ = find_leaders(
        x,
        y,
        0.0,
        lane,
        lane,
        np.inf,
        keepers,
        j,
        states[:, 0],
        states[:, 1],
        lane_now,
        no_extent,
        lanes_table.low,
        lanes_table.high,
        False,
    )
    gap, v_lead = (np.inf, 0.0) if lead == NO_CAR else (states[lead, 0] - x - p.length, states[lead, 2])
    acc = idm_scalar(
        vx,
        v_des,
        idm.time_headway[j],
        idm.s_min[j],
        idm.a_max[j],
        idm.d_cmf[j],
        idm.delta[j],
        gap,
        v_lead,
        lead != NO_CAR,
    )
    return track_lane(x, y, vx, vy, h, d, max(acc, -p.max_brake), target_y, p)


@njit(cache=True)
def _idm_front_bounds(observers, cars, movable, idm, speeds, lanes_table, p, front):
    """Every car's front bound over the horizon by its own IDM (``neighbour_front: idm``), written to
    ``front`` ((K + 1, n, 6): x, y, vx, vy, heading, steering): from step to step each movable car
    speeds up as its IDM would behind its lane leader's front bound (:func:`_idm_step`), at the highest
    desired speed it could hold (its own, or the agents' top speed).  A leader is the nearest car ahead
    whose centre is in the car's lane and that keeps that lane (its target lane); the observers are never
    leaders (the prediction follows each observer itself).  A car's real IDM leader is that one or
    nearer, and the IDM speeds up less behind a nearer or slower leader, so a car that does not
    yield and keeps its lane stays behind its front bound."""
    n, n_lanes = cars.x.shape[0], lanes_table.shape[0]
    top_speed = 0.0
    for s in range(speeds.shape[0]):
        top_speed = max(top_speed, speeds[s])
    may_lead = np.ones(n, dtype=np.bool_)
    for row in range(observers.shape[0]):
        may_lead[observers[row]] = False
    _start_states(cars, front)
    lane_now, keepers, no_extent = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64), np.zeros(n)
    for k in range(1, p.n_steps + 1):
        count = _lane_keepers(front[k - 1], cars.target_lanes, may_lead, n_lanes, p, lane_now, keepers)
        for j in range(n):
            front[k, j, :] = front[k - 1, j, :]
            if movable[j]:
                target_y = lanes_table.centre[cars.target_lanes[j]]
                v_des = max(idm.v_des[j], top_speed)
                state = _idm_step(
                    j,
                    front[k - 1],
                    lane_now,
                    keepers[:count],
                    no_extent,
                    v_des,
                    idm,
                    target_y,
                    lanes_table,
                    p,
                )
                front[k, j, 0], front[k, j, 1], front[k, j, 2] = state[0], state[1], state[2]
                front[k, j, 3], front[k, j, 4], front[k, j, 5] = state[3], state[4], state[5]


@njit(cache=True)
def _neighbour_bands(observers, cars, movable, needed, idm, speeds, lanes_table, p):
    """The :class:`NeighbourBands` of the ``needed`` cars (bool (n,)): the rear bound braking at
    ``neighbour_brake``, the front bound speeding up at ``neighbour_accel`` or (``neighbour_idm``) by
    :func:`_idm_front_bounds`, the box holding both at each step (:func:`_bound_box`)."""
    n, K, n_lanes = cars.x.shape[0], p.n_steps, lanes_table.shape[0]
    rear, front = np.empty((K + 1, n, 6)), np.empty((K + 1, n, 6))
    _start_states(cars, rear)
    for j in range(n):
        if needed[j]:
            _hold_acceleration(j, -p.neighbour_brake, cars, movable, lanes_table.centre, p, rear)
    if p.neighbour_idm:
        _idm_front_bounds(observers, cars, movable, idm, speeds, lanes_table, p, front)
    else:
        _start_states(cars, front)
        for j in range(n):
            if needed[j]:
                _hold_acceleration(j, p.neighbour_accel, cars, movable, lanes_table.centre, p, front)
    box = np.empty((K + 1, n, 6))
    rear_lane, rear_half = np.zeros((K + 1, n), dtype=np.int64), np.zeros((K + 1, n))
    for j in range(n):
        if not needed[j]:
            continue
        for k in range(K + 1):
            rear_lane[k, j] = lane_index(rear[k, j, 1], p.y_min, p.lane_width, n_lanes)
            rear_half[k, j] = lateral_half_extent(rear[k, j, 4], p.length, p.width)
            if k > 0:
                box[k, j, 0], box[k, j, 1], box[k, j, 2], box[k, j, 3], box[k, j, 4], box[k, j, 5] = _box_cs(
                    rear[k, j, 0],
                    rear[k, j, 1],
                    rear[k, j, 4],
                    front[k, j, 0],
                    front[k, j, 1],
                    front[k, j, 4],
                    p,
                )
    return NeighbourBands(rear, front, box, rear_lane, rear_half)


# ---------------------------------------------------------------- the observer: its path under one action
# (the helpers of the per-step, per-neighbour loop are inlined: a compiled call there costs as much as the test)


@njit(cache=True, inline="always")
def _continuation(cont, oy, speeds, n_lanes, p):
    """(target lane, desired speed m/s) of the continuation ``cont``, an action taken at the next decision
    with the observer's centre at ``oy`` (m): "stay" in that lane, or change to the lane above (-1: there
    is none, the path of "stay" at that speed)."""
    target = lane_index(oy, p.y_min, p.lane_width, n_lanes)
    if cont >= 3:
        target = target + 1 if target + 1 < n_lanes else -1
    return target, speeds[cont % 3]


@njit(cache=True, inline="always")
def _contacts_at(k, contact, touch, ox, oy, oc, os_, bx, by, bc, bs, bl, bw, p):
    """(contact, touch) after step k's test of the observer's footprint (centre m, heading's cosine and
    sine) against one neighbour's box: the first step of contact of the footprint grown by the margins
    and, from then on, of the body itself (``n_steps + 1``: none yet)."""
    half_l, half_w = 0.5 * p.length, 0.5 * p.width
    if contact > p.n_steps and _overlap_cs(
        ox, oy, oc, os_, half_l + p.margin_long, half_w + p.margin_lat, bx, by, bc, bs, bl, bw
    ):
        contact = k
    if contact <= p.n_steps and _overlap_cs(ox, oy, oc, os_, half_l, half_w, bx, by, bc, bs, bl, bw):
        touch = k
    return contact, touch


@njit(cache=True, inline="always")
def _ends_stuck(oy, ovx, ovy, oh, lanes_table, p):
    """Does the observer end the horizon stuck: slower than :data:`STUCK_SPEED` with its body reaching
    more than ``end_intrusion`` (m) out of the lane of its centre (``oy`` m, ``oh`` rad)?"""
    low, high, n_lanes = lanes_table.low, lanes_table.high, lanes_table.shape[0]
    lane = lane_index(oy, p.y_min, p.lane_width, n_lanes)
    half = lateral_half_extent(oh, p.length, p.width)
    over = 0.0
    if lane + 1 < n_lanes:
        over = max(over, oy + half - high[lane])
    if lane > 0:
        over = max(over, low[lane] - (oy - half))
    return over > p.end_intrusion and np.hypot(ovx, ovy) < STUCK_SPEED


@njit(cache=True, inline="always")
def _follow_on(x, y, vx, vy, heading, steering, follow, target_y, p):
    """One step of the own front bound (x, y, vx, vy, heading, steering) of a neighbour that follows, or
    followed, the observer, its PD law on ``target_y`` (m): speeding up at ``neighbour_accel`` until it
    has followed for ``reaction_steps`` (``follow``), braking at ``follower_brake`` from then on."""
    a_lon = -p.follower_brake if follow >= p.reaction_steps else p.neighbour_accel
    return track_lane(x, y, vx, vy, heading, steering, a_lon, target_y, p)


@njit(cache=True, inline="always")
def _observer_step(state, target, v_des, i, k, nearby, idm, eta_percept, bands, lanes_table, p):
    """The observer's (car i's) state after step k ((x, y, vx, vy, heading, steering) from ``state``):
    its IDM at ``v_des`` (m/s) behind its leader at the start of the step, its PD law on the centre of
    the ``target`` lane.  The leader: the nearest of the ``nearby`` neighbours ahead at their rear bounds,
    in its lane, in its target lane or in its yield area (it yields: cooperation 1;
    :func:`~levelk_sumo.sim.drivers.find_leaders`)."""
    ox, oy, ovx, ovy, oh, od = state
    rear = bands.rear[k - 1]
    lane_leader, intruder = find_leaders(
        ox,
        oy,
        0.0,
        lane_index(oy, p.y_min, p.lane_width, lanes_table.shape[0]),
        target,
        eta_percept[i],
        nearby,
        NO_CAR,
        rear[:, 0],
        rear[:, 1],
        bands.rear_lane[k - 1],
        bands.rear_half[k - 1],
        lanes_table.low,
        lanes_table.high,
        False,
    )
    lead = choose_leader(lane_leader, intruder, True)
    gap, v_lead = (np.inf, 0.0) if lead == NO_CAR else (rear[lead, 0] - ox - p.length, rear[lead, 2])
    acc = idm_scalar(
        ovx,
        v_des,
        idm.time_headway[i],
        idm.s_min[i],
        idm.a_max[i],
        idm.d_cmf[i],
        idm.delta[i],
        gap,
        v_lead,
        lead != NO_CAR,
    )
    return track_lane(ox, oy, ovx, ovy, oh, od, max(acc, -p.max_brake), lanes_table.centre[target], p)


@njit(cache=True)
def _neighbour_contacts(
    k, contact, touch, observer, i, o_lane, nearby, cars, movable, bands, followers, centre, p
):
    """(contact, touch) after step k's tests of the observer's footprint (``observer``: x, y (m), cos and
    sin of its heading) against the ``nearby`` neighbours (:func:`_contacts_at`; the tests stop where the
    bodies touch), observer i's centre now in ``o_lane``.  A neighbour's box is the band's, unless it
    follows (or followed) the observer in its lane: movable, behind it at the decision, the centre of its
    front bound in the observer's lane; from then on its front bound is its own (:func:`_follow_on`,
    updated in ``followers``) and its box holds that and its rear bound.

    The arrays are bound once here and the loop calls scalar helpers only: an array handed to an inlined
    helper inside the loop costs a reference count update, as much as the box test itself."""
    follow, departed, own = followers.follow, followers.departed, followers.own
    box, rear, front = bands.box, bands.rear, bands.front
    x_start, target_lanes = cars.x, cars.target_lanes
    ox, oy, oc, os_ = observer
    n_lanes = centre.shape[0]
    for c in range(nearby.shape[0]):
        j = nearby[c]
        if departed[j]:
            own[j, 0], own[j, 1], own[j, 2], own[j, 3], own[j, 4], own[j, 5] = _follow_on(
                own[j, 0],
                own[j, 1],
                own[j, 2],
                own[j, 3],
                own[j, 4],
                own[j, 5],
                follow[j],
                centre[target_lanes[j]],
                p,
            )
            hx, hy, hh = own[j, 0], own[j, 1], own[j, 4]
        else:
            hx, hy, hh = front[k, j, 0], front[k, j, 1], front[k, j, 4]
        if (
            movable[j]
            and x_start[j] < x_start[i]
            and lane_index(hy, p.y_min, p.lane_width, n_lanes) == o_lane
        ):
            follow[j] += 1
            if not departed[j]:
                departed[j] = True
                own[j, :] = front[k, j, :]
        else:
            follow[j] = -1
        if departed[j]:
            bx, by, bc, bs, bl, bw = _box_cs(rear[k, j, 0], rear[k, j, 1], rear[k, j, 4], hx, hy, hh, p)
        else:
            bx, by, bc, bs, bl, bw = (
                box[k, j, 0],
                box[k, j, 1],
                box[k, j, 2],
                box[k, j, 3],
                box[k, j, 4],
                box[k, j, 5],
            )
        contact, touch = _contacts_at(k, contact, touch, ox, oy, oc, os_, bx, by, bc, bs, bl, bw, p)
        if touch <= p.n_steps:
            break
    return contact, touch


@njit(cache=True)
def _plan_contacts(
    i, a, cont, nearby, cars, movable, idm, eta_percept, bands, followers, lanes_table, speeds, p
):
    """(contact, touch) of observer i taking action ``a`` for ``action_steps``, then the continuation
    ``cont``: the first steps (1..n_steps) of contact with one of the ``nearby`` neighbours of its
    footprint grown by the margins and of its body (:func:`_neighbour_contacts`); ``n_steps + 1`` for
    none, and with no contact ``n_steps + 2`` if it does not end stuck (:func:`_ends_stuck`).
    (REPEATED, REPEATED) for a continuation that repeats another (:func:`_continuation`).  The observer
    moves by :func:`_observer_step`."""
    K, n_lanes = p.n_steps, lanes_table.shape[0]
    v_des = speeds[a % 3]
    target = cars.lanes[i] if a < 3 else min(cars.lanes[i] + 1, n_lanes - 1)
    state = (cars.x[i], cars.y[i], cars.vx[i], cars.vy[i], cars.heading[i], cars.steering[i])
    for c in range(nearby.shape[0]):
        followers.follow[nearby[c]], followers.departed[nearby[c]] = -1, False
    contact, touch = K + 1, K + 1
    for k in range(1, K + 1):
        if k == p.action_steps + 1:  # the next decision
            target, v_des = _continuation(cont, state[1], speeds, n_lanes, p)
            if target < 0:
                return REPEATED, REPEATED
        state = _observer_step(state, target, v_des, i, k, nearby, idm, eta_percept, bands, lanes_table, p)
        ox, oy, oh = state[0], state[1], state[4]
        o_lane = lane_index(oy, p.y_min, p.lane_width, n_lanes)
        observer = (ox, oy, np.cos(oh), np.sin(oh))
        contact, touch = _neighbour_contacts(
            k,
            contact,
            touch,
            observer,
            i,
            o_lane,
            nearby,
            cars,
            movable,
            bands,
            followers,
            lanes_table.centre,
            p,
        )
        if touch <= K:
            return contact, touch
    if contact > K:
        ox, oy, ovx, ovy, oh, od = state
        contact = K + 1 if _ends_stuck(oy, ovx, ovy, oh, lanes_table, p) else K + 2
    return contact, touch


@njit(cache=True)
def _best_continuation(
    i, a, nearby, cars, movable, idm, eta_percept, bands, followers, lanes_table, speeds, p
):
    """(contact, touch) of action ``a``'s least unsafe continuation among the observer's 6 actions
    (``continuation: any``), as the fallback ranks actions: the latest body contact, then the latest
    contact of the grown footprint, a continuation free of contact first (the search stops there, or
    where the bodies touch within the action itself, every continuation alike)."""
    best_contact, best_touch = -1, -1
    for cont in range(N_ACTIONS):
        contact, touch = _plan_contacts(
            i, a, cont, nearby, cars, movable, idm, eta_percept, bands, followers, lanes_table, speeds, p
        )
        if contact == REPEATED:
            continue
        if touch > best_touch or (touch == best_touch and contact > best_contact):
            best_contact, best_touch = contact, touch
        if best_contact == p.n_steps + 2 or touch <= p.action_steps:
            break
    return best_contact, best_touch


@njit(cache=True)
def _contact_steps(observers, cars, movable, idm, eta_percept, lanes_table, speeds, params):
    """Steps (1..n_steps) of each observer's and action's first predicted contact, (M, 6, 2): [..., 0] of
    the footprint grown by the margins, [..., 1] of the car's body itself; n_steps + 1: none, and
    n_steps + 2 in [..., 0] where the action is safe.  The action is followed by "stay" at its speed
    (:func:`_plan_contacts`) or, with ``any_continuation``, by its least unsafe continuation
    (:func:`_best_continuation`); the neighbours out of every observer's reach are left out."""
    p = params[0]
    n, m = cars.x.shape[0], observers.shape[0]
    near = _in_reach(observers, cars, idm.a_max, p)
    needed = np.zeros(n, dtype=np.bool_)
    for row in range(m):
        needed |= near[row]
    bands = _neighbour_bands(observers, cars, movable, needed, idm, speeds, lanes_table, p)
    followers = Followers(np.empty(n, dtype=np.int64), np.empty(n, dtype=np.bool_), np.empty((n, 6)))
    out = np.empty((m, N_ACTIONS, 2), dtype=np.int64)
    for row in range(m):
        i, nearby = observers[row], np.flatnonzero(near[row])
        for a in range(N_ACTIONS):
            if p.any_continuation:
                contact, touch = _best_continuation(
                    i, a, nearby, cars, movable, idm, eta_percept, bands, followers, lanes_table, speeds, p
                )
            else:
                contact, touch = _plan_contacts(
                    i,
                    a,
                    a % 3,
                    nearby,
                    cars,
                    movable,
                    idm,
                    eta_percept,
                    bands,
                    followers,
                    lanes_table,
                    speeds,
                    p,
                )
            out[row, a, 0], out[row, a, 1] = contact, touch
    return out


def safe_actions(contacts: np.ndarray, n_steps: int) -> np.ndarray:
    """The actions predicted free of contact and not ending stuck (bool, as ``contacts``): the grown
    footprint's first-contact steps ``contacts`` beyond the horizon's ``n_steps + 1`` (the stuck mark)."""
    return np.asarray(contacts) > n_steps + 1


def allowed_from_contacts(
    contacts: np.ndarray, touches: np.ndarray, n_steps: int, plans: np.ndarray | None = None
) -> np.ndarray:
    """The allowed actions (bool (M, 6)): those with no predicted contact of the margin-grown
    footprint within the horizon (``contacts > n_steps``); where an observer has none, the
    fallback: its action in ``plans`` (M,) alone if it has one there (>= 0, ``fallback:
    keep_plan``), else the least unsafe ones, the latest predicted contact of the bodies
    themselves (``touches``), and among those the latest contact of the grown footprint
    (``fallback: latest_contact``)."""
    contacts, touches = np.asarray(contacts), np.asarray(touches)
    allowed = safe_actions(contacts, n_steps)
    none = ~allowed.any(axis=-1)
    if none.any():
        rank = touches * (n_steps + 3) + contacts  # lexicographic: touches first
        fallback = rank == rank.max(axis=-1, keepdims=True)
        if plans is not None:
            plans = np.asarray(plans)
            fallback = np.where((plans >= 0)[..., None], np.arange(N_ACTIONS) == plans[..., None], fallback)
        allowed = np.where(none[..., None], fallback, allowed)
    return allowed


def plan_actions(v_des: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """The action that continues each observer's plan once it has decided: "stay" at the desired
    speed (m/s) its last action gave it, the nearest of the 3 action ``speeds`` (m/s)."""
    return np.abs(
        np.asarray(v_des, dtype=np.float64)[:, None] - np.asarray(speeds, dtype=np.float64)[None, :]
    ).argmin(axis=1)


def action_masks(
    observers, cars, movable, idm, eta_percept, lanes_table, speeds, params, plans=None
) -> tuple[np.ndarray, np.ndarray]:
    """(allowed, contacts) of every observer (M,) and action: bool (M, 6), and the steps of the first
    predicted contact (M, 6, 2) of the margin-grown footprint ([..., 0]) and of the body itself
    ([..., 1], followed only after the first), ``n_steps + 1`` where none is predicted.

    ``cars``: a :class:`~levelk_sumo.sim.physics.CarArrays` of every car (``target_lanes``: the lane
    each car's PD law tracks); ``movable``: False for the blocked car (it
    never moves); ``idm``: an :class:`~levelk_sumo.sim.drivers.IdmTuple` of every car (the observers' own
    parameters are used; ``v_des`` is the action's); ``eta_percept`` (m): each observer's yield-area
    margin; ``lanes_table``: :func:`~levelk_sumo.sim.physics.lane_table`; ``speeds``: the 3 desired
    speeds (m/s); ``params``: :func:`safety_params`; ``plans``: for the ``keep_plan`` fallback, each
    observer's plan action (:func:`plan_actions`; -1: none yet), None for ``latest_contact``.
    """
    observers = np.ascontiguousarray(observers, dtype=np.int64)
    if observers.size == 0:
        return np.zeros((0, N_ACTIONS), dtype=bool), np.zeros((0, N_ACTIONS, 2), dtype=np.int64)
    contacts = _contact_steps(
        observers,
        cars.with_int_lanes(),
        np.asarray(movable, dtype=np.bool_),
        idm,
        eta_percept,
        lanes_table,
        np.asarray(speeds, dtype=np.float64),
        params,
    )
    return allowed_from_contacts(
        contacts[..., 0], contacts[..., 1], int(params[0]["n_steps"]), plans
    ), contacts
