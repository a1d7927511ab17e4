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
    x: np.ndarray,
    y: np.ndarray,
    vx: np.ndarray,
    vy: np.ndarray,
    heading: np.ndarray,
    steering: np.ndarray,
    lanes: np.ndarray,
    target_lanes: np.ndarray,
    *,
    lane_centres: np.ndarray,
    lane_width: float,
    blocked_x: float,
    top_lane: int,
    max_steering: float,
    params: ObservationParams,
    visible: np.ndarray | None = None,
) -> np.ndarray:
    """Observations (M, obs_dim) of the cars ``observers`` (indices into the car arrays).

    ``visible`` (bool over cars) excludes cars from everyone's view (e.g. not yet spawned).
    """
    observers = np.asarray(observers)
    m = len(observers)
    ox, oy = x[observers], y[observers]
    olane = lanes[observers]
    ego = np.empty((m, EGO_DIM), dtype=np.float64)
    ego[:, 0] = (blocked_x - ox) / params.blocked_distance_scale
    ego[:, 1] = (oy - lane_centres[olane]) / lane_width
    ego[:, 2] = (oy - lane_centres[0]) / lane_width
    ego[:, 3] = vx[observers] / params.speed_scale
    ego[:, 4] = vy[observers] / params.speed_scale
    ego[:, 5] = heading[observers]
    ego[:, 6] = steering[observers] / max_steering
    ego[:, 7] = target_lanes[observers] == top_lane

    dx = x[None, :] - ox[:, None]
    dy = y[None, :] - oy[:, None]
    dist = np.hypot(dx, dy)
    seen = (np.abs(lanes[None, :] - olane[:, None]) <= params.lane_reach) & (dist <= params.radius)
    seen[np.arange(m), observers] = False
    if visible is not None:
        seen &= visible[None, :]
    k = params.n_slots
    n = len(x)
    ranked = np.where(seen, dist, np.inf)
    if n > k:
        nearest = np.argpartition(ranked, k - 1, axis=1)[:, :k]
    else:
        nearest = np.broadcast_to(np.arange(n), (m, n))
    order = np.argsort(np.take_along_axis(ranked, nearest, axis=1), axis=1, kind="stable")
    nearest = np.take_along_axis(nearest, order, axis=1)
    present = np.isfinite(np.take_along_axis(ranked, nearest, axis=1))
    slots = np.empty((m, nearest.shape[1], SLOT_DIM), dtype=np.float64)
    slots[..., 0] = 1.0
    slots[..., 1] = np.take_along_axis(dx, nearest, axis=1) / params.position_scale
    slots[..., 2] = np.take_along_axis(dy, nearest, axis=1) / params.lateral_scale
    slots[..., 3] = (vx[nearest] - vx[observers][:, None]) / params.speed_scale
    slots[..., 4] = (vy[nearest] - vy[observers][:, None]) / params.speed_scale
    slots[~present] = ABSENT_SLOT
    if slots.shape[1] < k:  # fewer cars in the scene than slots
        pad = np.broadcast_to(ABSENT_SLOT, (m, k - slots.shape[1], SLOT_DIM))
        slots = np.concatenate([slots, pad], axis=1)
    out = np.concatenate([ego, slots.reshape(m, -1)], axis=1)
    np.clip(out, -OBS_BOUND, OBS_BOUND, out=out)
    return out.astype(np.float32)
