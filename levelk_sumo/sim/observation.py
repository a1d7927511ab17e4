"""Observation encoder (paper section III-B), for any observer car and many observers at once.

Layout of one observation (float32, every entry clipped to ``[-OBS_BOUND, OBS_BOUND]``)::

    [ego features (EGO_DIM)] + n_slots x [presence, dx, dy, dvx, dvy]

Ego features, in order: distance to the blocked car ahead (m / blocked_distance_scale),
lateral offset from the own lane's centre (m / lane width), lateral position on the road
(lane units: 0 = bottom lane centre), longitudinal and lateral speed (m/s / speed_scale),
heading (rad), steering angle (rad / max steering), target-lane flag (1 if the car is
tracking the task's top lane).

Slots hold the ``n_slots`` closest cars (Euclidean distance between centres) within
``radius`` metres in the own and ``lane_reach`` neighbouring lanes, nearest first, relative
to the observer: dx, dvx scaled by ``position_scale`` / ``speed_scale``, dy by
``lateral_scale``.  Empty slots hold ``ABSENT_SLOT``: presence 0, dx = +1 (the edge of the
field of view), everything else 0.
"""

from __future__ import annotations

import numpy as np

from levelk_sumo.config import ObservationParams
from levelk_sumo.sim.kernels import njit  # numba's, with the first-run compilation notice
from levelk_sumo.sim.physics import CarArrays

EGO_DIM = 8
SLOT_DIM = 5
OBS_BOUND = 5.0
ABSENT_SLOT = np.array([0.0, 1.0, 0.0, 0.0, 0.0], dtype=np.float32)
EGO_FEATURES = (
    "blocked_distance",
    "lane_offset",
    "road_position",
    "speed_lon",
    "speed_lat",
    "heading",
    "steering",
    "tracking_top_lane",
)


def observation_size(params: ObservationParams) -> int:
    return EGO_DIM + params.n_slots * SLOT_DIM


def encode_observations(
    observers: np.ndarray,
    cars: CarArrays,
    *,
    lane_centres: np.ndarray,
    lane_width: float,
    blocked_x: float,
    top_lane: int,
    max_steering: float,
    params: ObservationParams,
    visible: np.ndarray | None = None,
) -> np.ndarray:
    """Observations (M, obs_dim) of the cars ``observers`` (indices into ``cars``, every car's state).

    ``visible`` (bool over cars) excludes cars from everyone's view (e.g. not yet spawned).
    """
    n = len(cars.x)
    seen_mask = np.ones(n, dtype=np.bool_) if visible is None else np.asarray(visible, dtype=np.bool_)
    return _encode(
        np.asarray(observers, dtype=np.int64),
        cars.with_int_lanes(),
        seen_mask,
        np.asarray(lane_centres, dtype=np.float64),
        float(lane_width),
        float(blocked_x),
        int(top_lane),
        float(max_steering),
        int(params.n_slots),
        float(params.radius),
        int(params.lane_reach),
        float(params.position_scale),
        float(params.lateral_scale),
        float(params.speed_scale),
        float(params.blocked_distance_scale),
    )


@njit(cache=True)
def _encode(
    observers,
    cars,
    visible,
    lane_centres,
    lane_width,
    blocked_x,
    top_lane,
    max_steering,
    n_slots,
    radius,
    lane_reach,
    position_scale,
    lateral_scale,
    speed_scale,
    blocked_distance_scale,
):
    x, y, vx, vy, heading, steering, lanes, target_lanes = cars
    m, n = observers.shape[0], x.shape[0]
    out = np.empty((m, EGO_DIM + n_slots * SLOT_DIM), dtype=np.float32)
    best_d = np.empty(n_slots)
    best_j = np.empty(n_slots, dtype=np.int64)
    for r in range(m):
        o = observers[r]
        ego = out[r]
        ego[0] = (blocked_x - x[o]) / blocked_distance_scale
        ego[1] = (y[o] - lane_centres[lanes[o]]) / lane_width
        ego[2] = (y[o] - lane_centres[0]) / lane_width
        ego[3] = vx[o] / speed_scale
        ego[4] = vy[o] / speed_scale
        ego[5] = heading[o]
        ego[6] = steering[o] / max_steering
        ego[7] = 1.0 if target_lanes[o] == top_lane else 0.0
        found = 0  # the nearest cars seen so far, kept sorted (ties: lower index first)
        for j in range(n):
            if j == o or not visible[j] or abs(lanes[j] - lanes[o]) > lane_reach:
                continue
            d = np.hypot(x[j] - x[o], y[j] - y[o])
            if d > radius or (found == n_slots and d >= best_d[found - 1]):
                continue
            k = found if found < n_slots else n_slots - 1
            while k > 0 and best_d[k - 1] > d:
                best_d[k], best_j[k] = best_d[k - 1], best_j[k - 1]
                k -= 1
            best_d[k], best_j[k] = d, j
            if found < n_slots:
                found += 1
        for k in range(n_slots):
            base = EGO_DIM + k * SLOT_DIM
            if k < found:
                j = best_j[k]
                out[r, base] = 1.0
                out[r, base + 1] = (x[j] - x[o]) / position_scale
                out[r, base + 2] = (y[j] - y[o]) / lateral_scale
                out[r, base + 3] = (vx[j] - vx[o]) / speed_scale
                out[r, base + 4] = (vy[j] - vy[o]) / speed_scale
            else:
                for f in range(SLOT_DIM):
                    out[r, base + f] = ABSENT_SLOT[f]
        for f in range(out.shape[1]):
            out[r, f] = min(max(out[r, f], -OBS_BOUND), OBS_BOUND)
    return out
