"""One 0.1 s step of every car of a scene, compiled: the co-simulation's hot path.

Chains the level-0 driver (:mod:`levelk_sumo.sim.drivers`), the PD lateral controller and the
kinematics with steering limits (:mod:`levelk_sumo.sim.dynamics`) over all cars at once.
Every car follows the same longitudinal law (IDM on its desired speed, so the agents'
speed commands brake for leaders too); only level-0 cars have a cooperation probability,
so only they yield.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from levelk_sumo.sim.drivers import NO_CAR, cooperative_leaders, idm_scalar
from levelk_sumo.sim.dynamics import integrate, pd_lateral_accel


@njit  # not cached: numba's cache would not notice edits to the kernels it inlines from other modules
def advance_scene(
    x, y, vx, vy, heading, steering, lanes, target_lanes,
    v_des, time_headway, s_min, a_max, d_cmf, delta,
    eta_percept, yields, movable,
    lane_low, lane_high, lane_centres, road_y_min, lane_width,
    kp, kd, max_brake, dt, wheelbase, max_steering, max_steering_rate, max_heading, settle_factor, length, width,
):
    """Advance all cars one step in place; ``lanes`` is updated to the lanes after the step.

    ``yields`` are this step's Bernoulli(c) draws; ``movable`` False freezes a car (the
    blocked one).  Accelerations: cooperative IDM (clipped at ``-max_brake``, m/s^2) and the
    PD law on the offset from each car's target lane centre.
    """
    n = x.shape[0]
    leader = cooperative_leaders(x, y, heading, lanes, target_lanes, lane_low, lane_high, eta_percept, yields, length, width)
    a_lon = np.zeros(n)
    a_lat = np.zeros(n)
    lateral_error = np.zeros(n)
    for i in range(n):
        if not movable[i]:
            continue
        j = leader[i]
        if j == NO_CAR:
            a = idm_scalar(vx[i], v_des[i], time_headway[i], s_min[i], a_max[i], d_cmf[i], delta[i], np.inf, 0.0, False)
        else:
            a = idm_scalar(vx[i], v_des[i], time_headway[i], s_min[i], a_max[i], d_cmf[i], delta[i], x[j] - x[i] - length, vx[j], True)
        a_lon[i] = max(a, -max_brake)
        a_lat[i] = pd_lateral_accel(y[i], vy[i], lane_centres[target_lanes[i]], kp, kd)
        lateral_error[i] = lane_centres[target_lanes[i]] - y[i]
    integrate(x, y, vx, vy, heading, steering, a_lon, a_lat, dt, wheelbase, max_steering, max_steering_rate, max_heading,
              lateral_error, settle_factor)
    n_lanes = lane_centres.shape[0]
    for i in range(n):
        lane = int(np.floor((y[i] - road_y_min) / lane_width))
        lanes[i] = min(max(lane, 0), n_lanes - 1)
