"""How far a car's body reaches into a neighbouring lane, and where along the road (docs/traffic.md).

Under ``traffic: sumo`` SUMO does not register an externally placed car on a lane its centre is
not in (the car only nudges into it), so the env stands an invisible SUMO car in for the part
of its body inside that lane; this module computes that part from the car's rotated footprint.
"""

from __future__ import annotations

import numpy as np

from levelk_sumo.sim.kernels import njit  # numba's, with the first-run compilation notice

NO_LANE = -1


@njit(cache=True)
def _corners(x, y, heading, length, width):
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = 0.5 * length, 0.5 * width
    cx = np.empty(4)
    cy = np.empty(4)
    for k, (a, b) in enumerate(((hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw))):
        cx[k] = x + a * c - b * s
        cy[k] = y + a * s + b * c
    return cx, cy


@njit(cache=True)
def lane_intrusions(x, y, heading, lanes, length, width, lane_low, lane_high):
    """For each car, the neighbouring lane its body reaches into and the part of it inside that lane.

    Returns ``(lane, depth, x_rear, x_front)``: the lane (``NO_LANE`` if the body stays in its own
    lane ``lanes[i]``), how far the body reaches past the border (m), and the x-range (m) of the
    part beyond it: the corners past the border and the points where the edges cross it.  A body
    reaching over both borders (very steep headings) reports the deeper side.
    """
    n = x.shape[0]
    n_lanes = lane_low.shape[0]
    lane = np.full(n, NO_LANE, dtype=np.int64)
    depth = np.zeros(n)
    x_rear = np.zeros(n)
    x_front = np.zeros(n)
    for i in range(n):
        cx, cy = _corners(x[i], y[i], heading[i], length, width)
        own = lanes[i]
        best = 0.0
        for side in (1, -1):
            other = own + side
            if other < 0 or other >= n_lanes:
                continue
            border = lane_high[own] if side == 1 else lane_low[own]
            reach = (cy.max() - border) if side == 1 else (border - cy.min())
            if reach <= best:
                continue
            lo, hi = np.inf, -np.inf
            for k in range(4):
                if side * (cy[k] - border) > 0.0:
                    lo, hi = min(lo, cx[k]), max(hi, cx[k])
                m = (k + 1) % 4
                if (cy[k] - border) * (cy[m] - border) < 0.0:
                    xc = cx[k] + (border - cy[k]) * (cx[m] - cx[k]) / (cy[m] - cy[k])
                    lo, hi = min(lo, xc), max(hi, xc)
            best = reach
            lane[i], depth[i], x_rear[i], x_front[i] = other, reach, lo, hi
    return lane, depth, x_rear, x_front


@njit(cache=True)
def ghost_boxes(x, y, heading, lanes, length, width, lane_low, lane_high):
    """The box each car's ghost covers: ``(active, lane, x_rear, x_front, y_low, y_high)`` (m), the
    part of its body inside a neighbouring lane (:func:`lane_intrusions`) as a box between that
    lane's border and the depth reached; inactive cars get ``x_front`` at their front bumper."""
    lane, depth, x_rear, x_front = lane_intrusions(x, y, heading, lanes, length, width, lane_low, lane_high)
    n = x.shape[0]
    active = lane != NO_LANE
    into = np.zeros(n, dtype=np.int64)
    y_low = np.zeros(n)
    y_high = np.zeros(n)
    for i in range(n):
        if not active[i]:
            x_front[i] = x[i] + 0.5 * length
            continue
        into[i] = lane[i]
        if lane[i] > lanes[i]:  # into the lane above: from its lower border up
            y_low[i], y_high[i] = lane_low[lane[i]], lane_low[lane[i]] + depth[i]
        else:
            y_low[i], y_high[i] = lane_high[lane[i]] - depth[i], lane_high[lane[i]]
    return active, into, x_rear, x_front, y_low, y_high
