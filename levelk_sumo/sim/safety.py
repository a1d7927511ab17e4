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

import numpy as np

from levelk_sumo.config import EnvConfig, rear_offset
from levelk_sumo.sim.drivers import idm_scalar, lateral_half_extent
from levelk_sumo.sim.dynamics import integrate_car, pd_lateral_accel
from levelk_sumo.sim.kernels import njit  # numba's, with the first-run compilation notice
from levelk_sumo.sim.road import RoadGeometry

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
STUCK_SPEED = (
    0.5  # m/s: an observer slower than this at the horizon's end, reaching out of its lane, is stuck there
)

#: The scalars of a prediction (one record, as :data:`~levelk_sumo.sim.physics.STEP_PARAMS_DTYPE`).
SAFETY_PARAMS_DTYPE = np.dtype(
    [
        ("dt", np.float64),  # s, the simulation step
        ("n_steps", np.int64),  # steps of the horizon
        (
            "action_steps",
            np.int64,
        ),  # steps the action itself is held (one decision period); then the continuation
        ("kp", np.float64),  # 1/s^2, PD lateral gain
        ("kd", np.float64),  # 1/s, PD lateral damping
        ("max_brake", np.float64),  # m/s^2, the observer's IDM output is clipped at -max_brake
        ("wheelbase", np.float64),  # m
        ("max_steering", np.float64),  # rad
        ("max_steering_rate", np.float64),  # rad/s
        ("max_heading", np.float64),  # rad
        ("settle_factor", np.float64),  # -
        ("length", np.float64),  # m, car length
        ("width", np.float64),  # m, car width
        ("y_min", np.float64),  # m, lower edge of the road
        ("lane_width", np.float64),  # m
        ("margin_long", np.float64),  # m, added to the observer's front and rear
        ("margin_lat", np.float64),  # m, added to each of its sides
        ("neighbour_brake", np.float64),  # m/s^2, rear bound of a neighbour's travel
        ("neighbour_accel", np.float64),  # m/s^2, front bound of a neighbour's travel
        ("follower_brake", np.float64),  # m/s^2, front bound of a follower's travel once it reacted
        ("reaction_steps", np.int64),  # steps a follower takes to react
        (
            "end_intrusion",
            np.float64,
        ),  # m, how far the observer's body may reach out of its lane at the horizon's end
        (
            "neighbour_idm",
            np.int64,
        ),  # 1: a neighbour's front bound by its own IDM (neighbour_front: idm); 0: at neighbour_accel
        (
            "any_continuation",
            np.int64,
        ),  # 1: safe if one of the 6 actions, taken at the next decision, keeps it free (continuation: any)
        (
            "rear_offset",
            np.float64,
        ),  # m, the point the cars turn about, behind their centres (physics.reference_point)
    ]
)


def safety_params(config: EnvConfig, road: RoadGeometry) -> np.ndarray:
    """The record of :data:`SAFETY_PARAMS_DTYPE` for an env config on a road."""
    s, veh = config.safety, config.vehicle
    params = np.zeros(1, dtype=SAFETY_PARAMS_DTYPE)
    values = {
        "dt": config.sim_step,
        "n_steps": int(round(s.horizon / config.sim_step)),
        "action_steps": min(config.decision_period, int(round(s.horizon / config.sim_step))),
        "kp": veh.kp_lat,
        "kd": veh.kd_lat,
        "max_brake": veh.max_brake,
        "wheelbase": veh.wheelbase,
        "max_steering": veh.max_steering,
        "max_steering_rate": veh.max_steering_rate,
        "max_heading": veh.max_lane_change_heading,
        "settle_factor": veh.settle_factor,
        "length": veh.length,
        "width": veh.width,
        "y_min": road.y_min,
        "lane_width": road.lane_width,
        "margin_long": s.margin_long,
        "margin_lat": s.margin_lat,
        "neighbour_brake": s.neighbour_brake,
        "neighbour_accel": s.neighbour_accel,
        "follower_brake": s.follower_brake,
        "reaction_steps": int(round(s.follower_reaction / config.sim_step)),
        "end_intrusion": s.end_intrusion,
        "neighbour_idm": int(s.neighbour_front == "idm"),
        "any_continuation": int(s.continuation == "any"),
        "rear_offset": rear_offset(config),
    }
    for name, value in values.items():
        params[name] = value
    return params


@njit(cache=True)
def boxes_overlap_sized(xa, ya, ha, la, wa, xb, yb, hb, lb, wb):
    """Do two oriented rectangles overlap (touching counts)?  Centres (m), headings (rad), half
    lengths ``la``, ``lb`` and half widths ``wa``, ``wb`` (m).  Separating-axis theorem on the four
    edge normals, as :func:`~levelk_sumo.sim.collision.boxes_overlap` for boxes of any sizes."""
    return _overlap_cs(xa, ya, np.cos(ha), np.sin(ha), la, wa, xb, yb, np.cos(hb), np.sin(hb), lb, wb)


@njit(cache=True)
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
def _lane(y, y_min, lane_width, n_lanes):
    lane = int(np.floor((y - y_min) / lane_width))
    return min(max(lane, 0), n_lanes - 1)


@njit(cache=True)
def _bound_box(lo_x, lo_y, lo_h, hi_x, hi_y, hi_h, length, width):
    """Centre, heading and half sizes of a box holding a car's footprints at both of its bounds (and,
    approximately, everywhere between): in the frame of their mean heading, each footprint turned by
    half their heading difference, the two centres apart by their difference."""
    half_turn = 0.5 * abs(np.arctan2(np.sin(hi_h - lo_h), np.cos(hi_h - lo_h)))
    h = lo_h + np.arctan2(np.sin(hi_h - lo_h), np.cos(hi_h - lo_h)) * 0.5
    ch, sh = np.cos(h), np.sin(h)
    dx, dy = hi_x - lo_x, hi_y - lo_y
    c, s = np.cos(half_turn), np.sin(half_turn)
    half_l = 0.5 * abs(dx * ch + dy * sh) + 0.5 * length * c + 0.5 * width * s
    half_w = 0.5 * abs(dy * ch - dx * sh) + 0.5 * length * s + 0.5 * width * c
    return 0.5 * (lo_x + hi_x), 0.5 * (lo_y + hi_y), h, half_l, half_w


@njit(cache=True)
def _idm_front_bounds(
    observers,
    x,
    y,
    vx,
    vy,
    heading,
    steering,
    lanes,
    target_lanes,
    movable,
    idm,
    speeds,
    lanes_table,
    params,
    free,
):
    """Every car's front bound over the horizon by its own IDM (``neighbour_front: idm``), written to
    ``free`` (K + 1, n, 6: x, y, vx, vy, heading, steering): from step to step each movable car
    speeds up as its IDM would behind its lane leader's front bound, at the highest desired speed it
    could hold (its own, or the agents' top speed).  A leader is the nearest car ahead whose centre
    is in the car's lane and that keeps that lane (its target lane); the observers are never
    leaders (the prediction follows each observer itself).  A car's real IDM leader is that one or
    nearer, and the IDM speeds up less behind a nearer or slower leader, so a car that does not
    yield and keeps its lane stays behind its front bound."""
    p = params[0]
    n, K, dt, L = x.shape[0], p.n_steps, p.dt, p.length
    n_lanes = lanes_table.shape[0]
    centres = lanes_table.centre
    top_speed = 0.0
    for s in range(speeds.shape[0]):
        top_speed = max(top_speed, speeds[s])
    leader_ok = np.ones(n, dtype=np.bool_)
    for row in range(observers.shape[0]):
        leader_ok[observers[row]] = False
    for j in range(n):
        free[0, j, 0], free[0, j, 1], free[0, j, 2], free[0, j, 3], free[0, j, 4], free[0, j, 5] = (
            x[j],
            y[j],
            vx[j],
            vy[j],
            heading[j],
            steering[j],
        )
    lane_now = np.empty(n, dtype=np.int64)
    for k in range(1, K + 1):
        for j in range(n):
            lane_now[j] = _lane(free[k - 1, j, 1], p.y_min, p.lane_width, n_lanes)
        for j in range(n):
            fx, fy, fvx, fvy, fh, fd = (
                free[k - 1, j, 0],
                free[k - 1, j, 1],
                free[k - 1, j, 2],
                free[k - 1, j, 3],
                free[k - 1, j, 4],
                free[k - 1, j, 5],
            )
            if movable[j]:
                best, v_lead = np.inf, 0.0
                for q in range(n):
                    if (
                        q == j
                        or not leader_ok[q]
                        or lane_now[q] != lane_now[j]
                        or target_lanes[q] != lane_now[q]
                    ):
                        continue
                    dx = free[k - 1, q, 0] - fx
                    if 0.0 < dx < best:
                        best, v_lead = dx, free[k - 1, q, 2]
                acc = idm_scalar(
                    fvx,
                    max(idm.v_des[j], top_speed),
                    idm.time_headway[j],
                    idm.s_min[j],
                    idm.a_max[j],
                    idm.d_cmf[j],
                    idm.delta[j],
                    best - L,
                    v_lead,
                    best < np.inf,
                )
                ty = centres[target_lanes[j]]
                fx, fy, fvx, fvy, fh, fd = integrate_car(
                    fx,
                    fy,
                    fvx,
                    fvy,
                    fh,
                    fd,
                    max(acc, -p.max_brake),
                    pd_lateral_accel(fy, fvy, ty, p.kp, p.kd),
                    dt,
                    p.wheelbase,
                    p.max_steering,
                    p.max_steering_rate,
                    p.max_heading,
                    ty - fy,
                    p.settle_factor,
                    p.rear_offset,
                )
            free[k, j, 0], free[k, j, 1], free[k, j, 2], free[k, j, 3], free[k, j, 4], free[k, j, 5] = (
                fx,
                fy,
                fvx,
                fvy,
                fh,
                fd,
            )


@njit(cache=True)
def _contact_steps(
    observers,
    x,
    y,
    vx,
    vy,
    heading,
    steering,
    lanes,
    target_lanes,
    movable,
    idm,
    eta_percept,
    lanes_table,
    speeds,
    params,
):
    """Steps (1..n_steps) of each observer's and action's first predicted contact, (M, 6, 2): [..., 0] of
    the footprint grown by the margins, [..., 1] of the car's body itself; n_steps + 1: none.  With
    ``any_continuation``, of the action's least unsafe continuation (the first free of contact, if any)."""
    p = params[0]
    n, m = x.shape[0], observers.shape[0]
    n_lanes = lanes_table.shape[0]
    centres, low, high = lanes_table.centre, lanes_table.low, lanes_table.high
    K, dt, L, W = p.n_steps, p.dt, p.length, p.width
    horizon = K * dt
    out = np.full((m, 6, 2), K + 1, dtype=np.int64)  # [..., 0] is K + 2 where the action is safe
    speed = np.empty(n)
    for j in range(n):
        speed[j] = np.hypot(vx[j], vy[j])
    # every neighbour's two bounds, each driven by the kinematics with its PD law on its own target lane: braking at
    # neighbour_brake (rear bound) and speeding up at neighbour_accel (front bound, unless it follows the observer)
    lo = np.empty((K + 1, n, 4))  # x, y, heading, longitudinal speed
    free = np.empty((K + 1, n, 6))  # x, y, vx, vy, heading, steering
    box = np.empty((K + 1, n, 6))  # x, y, cos and sin of the heading, half length and half width
    half_l_obs, half_w_obs = 0.5 * L + p.margin_long, 0.5 * W + p.margin_lat
    r_obs, r_car = np.hypot(half_l_obs, half_w_obs), np.hypot(0.5 * L, 0.5 * W)
    # neighbours that could reach an observer within the horizon, by the bounds of both cars' travel
    near = np.zeros((m, n), dtype=np.bool_)
    needed = np.zeros(n, dtype=np.bool_)
    for row in range(m):
        i = observers[row]
        reach_obs = speed[i] * horizon + 0.5 * idm.a_max[i] * horizon * horizon
        for j in range(n):
            accel_j = max(p.neighbour_accel, idm.a_max[j]) if p.neighbour_idm else p.neighbour_accel
            reach_j = speed[j] * horizon + 0.5 * accel_j * horizon * horizon
            if j != i and np.hypot(x[j] - x[i], y[j] - y[i]) <= r_obs + r_car + reach_obs + reach_j:
                near[row, j] = needed[j] = True
    for j in range(n):
        if not needed[j]:
            continue
        lx, ly, lvx, lvy, lh, ld = x[j], y[j], vx[j], vy[j], heading[j], steering[j]
        fx, fy, fvx, fvy, fh, fd = lx, ly, lvx, lvy, lh, ld
        ty = centres[target_lanes[j]]
        lo[0, j, 0], lo[0, j, 1], lo[0, j, 2], lo[0, j, 3] = lx, ly, lh, lvx
        free[0, j, 0], free[0, j, 1], free[0, j, 2], free[0, j, 3], free[0, j, 4], free[0, j, 5] = (
            fx,
            fy,
            fvx,
            fvy,
            fh,
            fd,
        )
        for k in range(1, K + 1):
            if movable[j]:
                lx, ly, lvx, lvy, lh, ld = integrate_car(
                    lx,
                    ly,
                    lvx,
                    lvy,
                    lh,
                    ld,
                    -p.neighbour_brake,
                    pd_lateral_accel(ly, lvy, ty, p.kp, p.kd),
                    dt,
                    p.wheelbase,
                    p.max_steering,
                    p.max_steering_rate,
                    p.max_heading,
                    ty - ly,
                    p.settle_factor,
                    p.rear_offset,
                )
                if not p.neighbour_idm:
                    fx, fy, fvx, fvy, fh, fd = integrate_car(
                        fx,
                        fy,
                        fvx,
                        fvy,
                        fh,
                        fd,
                        p.neighbour_accel,
                        pd_lateral_accel(fy, fvy, ty, p.kp, p.kd),
                        dt,
                        p.wheelbase,
                        p.max_steering,
                        p.max_steering_rate,
                        p.max_heading,
                        ty - fy,
                        p.settle_factor,
                        p.rear_offset,
                    )
            lo[k, j, 0], lo[k, j, 1], lo[k, j, 2], lo[k, j, 3] = lx, ly, lh, lvx
            if not p.neighbour_idm:
                free[k, j, 0], free[k, j, 1], free[k, j, 2], free[k, j, 3], free[k, j, 4], free[k, j, 5] = (
                    fx,
                    fy,
                    fvx,
                    fvy,
                    fh,
                    fd,
                )
    if p.neighbour_idm:
        _idm_front_bounds(
            observers,
            x,
            y,
            vx,
            vy,
            heading,
            steering,
            lanes,
            target_lanes,
            movable,
            idm,
            speeds,
            lanes_table,
            params,
            free,
        )
    for j in range(n):
        if not needed[j]:
            continue
        for k in range(1, K + 1):
            # the box of a car free at its front bound is the same for every observer and action
            bx, by, bh, bl, bw = _bound_box(
                lo[k, j, 0], lo[k, j, 1], lo[k, j, 2], free[k, j, 0], free[k, j, 1], free[k, j, 4], L, W
            )
            box[k, j, 0], box[k, j, 1], box[k, j, 2], box[k, j, 3] = bx, by, np.cos(bh), np.sin(bh)
            box[k, j, 4], box[k, j, 5] = bl, bw
    nearby = np.empty(n, dtype=np.int64)
    own = np.empty((n, 6))  # a follower's front bound, once it departs from the free one
    follow = np.empty(n, dtype=np.int64)  # steps it has followed the observer (-1: not following)
    departed = np.empty(n, dtype=np.bool_)
    for row in range(m):
        i = observers[row]
        count = 0
        for j in range(n):
            if near[row, j]:
                nearby[count] = j
                count += 1
        for a in range(6):
            best_contact, best_touch = -1, -1
            for cont in range(6 if p.any_continuation else 1):  # the continuations tried after the action
                v_des = speeds[a % 3]
                target = lanes[i] if a < 3 else min(lanes[i] + 1, n_lanes - 1)
                target_y = centres[target]
                ox, oy, ovx, ovy, oh, od = x[i], y[i], vx[i], vy[i], heading[i], steering[i]
                for c in range(count):
                    j = nearby[c]
                    follow[j], departed[j] = -1, False
                contact, touch = K + 1, K + 1
                repeated = False
                for k in range(1, K + 1):
                    if (
                        k == p.action_steps + 1
                    ):  # the next decision: "stay" (the lane change, if any, given up), or
                        target = _lane(
                            oy, p.y_min, p.lane_width, n_lanes
                        )  # with any_continuation, action `cont`
                        if p.any_continuation:
                            v_des = speeds[cont % 3]
                            if cont >= 3:
                                if (
                                    target + 1 >= n_lanes
                                ):  # no lane above: the same path as "stay" at that speed
                                    repeated = True
                                    break
                                target += 1
                        target_y = centres[target]
                    # the observer's IDM leader at the start of the step, among the neighbours' rear bounds
                    o_lane = _lane(oy, p.y_min, p.lane_width, n_lanes)
                    best, gap, v_lead = np.inf, np.inf, 0.0
                    for c in range(count):
                        j = nearby[c]
                        dx = lo[k - 1, j, 0] - ox
                        if dx <= 0.0 or dx >= best:
                            continue
                        yj = lo[k - 1, j, 1]
                        lj = _lane(yj, p.y_min, p.lane_width, n_lanes)
                        leads = lj == o_lane or lj == target
                        if not leads:
                            half = lateral_half_extent(lo[k - 1, j, 2], L, W)
                            if lj == o_lane - 1:
                                leads = yj + half - low[o_lane] > eta_percept[i]
                            elif lj == o_lane + 1:
                                leads = high[o_lane] - (yj - half) > eta_percept[i]
                        if leads:
                            best, gap, v_lead = dx, dx - L, lo[k - 1, j, 3]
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
                        best < np.inf,
                    )
                    a_lon = max(acc, -p.max_brake)
                    a_lat = pd_lateral_accel(oy, ovy, target_y, p.kp, p.kd)
                    ox, oy, ovx, ovy, oh, od = integrate_car(
                        ox,
                        oy,
                        ovx,
                        ovy,
                        oh,
                        od,
                        a_lon,
                        a_lat,
                        dt,
                        p.wheelbase,
                        p.max_steering,
                        p.max_steering_rate,
                        p.max_heading,
                        target_y - oy,
                        p.settle_factor,
                        p.rear_offset,
                    )
                    o_lane = _lane(oy, p.y_min, p.lane_width, n_lanes)
                    oc, os_ = np.cos(oh), np.sin(oh)
                    for c in range(count):
                        j = nearby[c]
                        # the front bound: free, unless the car follows the observer in its lane (it was behind it at the
                        # decision and its centre is in the observer's lane); from reaction_steps on it then brakes
                        if departed[j]:
                            ty = centres[target_lanes[j]]
                            brakes = follow[j] >= p.reaction_steps
                            own[j, 0], own[j, 1], own[j, 2], own[j, 3], own[j, 4], own[j, 5] = integrate_car(
                                own[j, 0],
                                own[j, 1],
                                own[j, 2],
                                own[j, 3],
                                own[j, 4],
                                own[j, 5],
                                -p.follower_brake if brakes else p.neighbour_accel,
                                pd_lateral_accel(own[j, 1], own[j, 3], ty, p.kp, p.kd),
                                dt,
                                p.wheelbase,
                                p.max_steering,
                                p.max_steering_rate,
                                p.max_heading,
                                ty - own[j, 1],
                                p.settle_factor,
                                p.rear_offset,
                            )
                            hx, hy, hh = own[j, 0], own[j, 1], own[j, 4]
                        else:
                            hx, hy, hh = free[k, j, 0], free[k, j, 1], free[k, j, 4]
                        if movable[j] and x[j] < x[i] and _lane(hy, p.y_min, p.lane_width, n_lanes) == o_lane:
                            follow[j] += 1
                            if not departed[j]:
                                departed[j] = True
                                for f in range(6):
                                    own[j, f] = free[k, j, f]
                        else:
                            follow[j] = -1
                        if departed[j]:
                            bx, by, bh, bl, bw = _bound_box(
                                lo[k, j, 0], lo[k, j, 1], lo[k, j, 2], hx, hy, hh, L, W
                            )
                            bc, bs = np.cos(bh), np.sin(bh)
                        else:
                            bx, by, bc, bs, bl, bw = (
                                box[k, j, 0],
                                box[k, j, 1],
                                box[k, j, 2],
                                box[k, j, 3],
                                box[k, j, 4],
                                box[k, j, 5],
                            )
                        if contact > K and _overlap_cs(
                            ox, oy, oc, os_, half_l_obs, half_w_obs, bx, by, bc, bs, bl, bw
                        ):
                            contact = k
                        if contact <= K and _overlap_cs(
                            ox, oy, oc, os_, 0.5 * L, 0.5 * W, bx, by, bc, bs, bl, bw
                        ):
                            touch = k
                            break
                    if touch <= K:
                        break
                if repeated:
                    continue
                if (
                    contact > K
                ):  # no contact: is the observer settled at the end, its body (nearly) within its lane?
                    half = lateral_half_extent(oh, L, W)
                    over = 0.0
                    if o_lane + 1 < n_lanes:
                        over = max(over, oy + half - high[o_lane])
                    if o_lane > 0:
                        over = max(over, low[o_lane] - (oy - half))
                    stuck = over > p.end_intrusion and np.hypot(ovx, ovy) < STUCK_SPEED
                    contact = K + 1 if stuck else K + 2
                # the least unsafe continuation, as the fallback ranks actions: the latest body contact, then the
                # latest contact of the grown footprint (a continuation free of contact ranks first)
                if touch > best_touch or (touch == best_touch and contact > best_contact):
                    best_contact, best_touch = contact, touch
                if best_contact == K + 2:  # a continuation free of contact: the action is safe
                    break
                if (
                    touch <= p.action_steps
                ):  # the bodies touch within the action itself: every continuation alike
                    break
            out[row, a, 0] = best_contact
            out[row, a, 1] = best_touch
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
    observers,
    x,
    y,
    vx,
    vy,
    heading,
    steering,
    lanes,
    target_lanes,
    movable,
    idm,
    eta_percept,
    lanes_table,
    speeds,
    params,
    plans=None,
) -> tuple[np.ndarray, np.ndarray]:
    """(allowed, contacts) of every observer (M,) and action: bool (M, 6), and the steps of the first
    predicted contact (M, 6, 2) of the margin-grown footprint ([..., 0]) and of the body itself
    ([..., 1], followed only after the first), ``n_steps + 1`` where none is predicted.

    ``target_lanes``: the lane each car's PD law tracks; ``movable``: False for the blocked car (it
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
        x,
        y,
        vx,
        vy,
        heading,
        steering,
        np.asarray(lanes, dtype=np.int64),
        np.asarray(target_lanes, dtype=np.int64),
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
