"""Collision detection between oriented rectangles (separating-axis test), vectorised over pairs."""

from __future__ import annotations

import numpy as np


def rectangle_corners(x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: float, width: float) -> np.ndarray:
    """Corners (..., 4, 2) of cars centred at (x, y) with the given heading (rad), length and width (m)."""
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = 0.5 * length, 0.5 * width
    local = np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]])
    cx = x[..., None] + local[:, 0] * c[..., None] - local[:, 1] * s[..., None]
    cy = y[..., None] + local[:, 0] * s[..., None] + local[:, 1] * c[..., None]
    return np.stack([cx, cy], axis=-1)


def rectangles_overlap(
    xa: np.ndarray, ya: np.ndarray, ha: np.ndarray, xb: np.ndarray, yb: np.ndarray, hb: np.ndarray, length: float, width: float
) -> np.ndarray:
    """Element-wise: does rectangle a overlap rectangle b?  Touching edges count as overlap.

    Separating-axis theorem: two convex boxes are disjoint iff their projections are disjoint
    on one of the four edge normals.
    """
    ca = rectangle_corners(xa, ya, ha, length, width)
    cb = rectangle_corners(xb, yb, hb, length, width)
    axes = np.stack(
        [np.cos(ha), np.sin(ha), -np.sin(ha), np.cos(ha), np.cos(hb), np.sin(hb), -np.sin(hb), np.cos(hb)], axis=-1
    ).reshape(*np.shape(ha), 4, 2)
    pa = np.einsum("...kc,...ac->...ak", ca, axes)  # (..., axis, corner)
    pb = np.einsum("...kc,...ac->...ak", cb, axes)
    separated = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return ~separated.any(-1)


def collisions_with(
    index: int, x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: float, width: float
) -> np.ndarray:
    """Indices of the cars whose footprint overlaps car ``index``'s (broad phase on centre distance)."""
    reach = np.hypot(length, width)  # two boxes further apart than one diagonal never touch
    near = np.flatnonzero((np.abs(x - x[index]) < reach) & (np.abs(y - y[index]) < reach))
    near = near[near != index]
    if near.size == 0:
        return near
    n = near.size
    hit = rectangles_overlap(
        np.full(n, x[index]), np.full(n, y[index]), np.full(n, heading[index]), x[near], y[near], heading[near], length, width
    )
    return near[hit]


def overlapping_pairs(x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: float, width: float) -> np.ndarray:
    """All pairs (k, 2) with i < j whose footprints overlap."""
    reach = np.hypot(length, width)
    i, j = np.triu_indices(len(x), k=1)
    near = (np.abs(x[i] - x[j]) < reach) & (np.abs(y[i] - y[j]) < reach)
    i, j = i[near], j[near]
    if i.size == 0:
        return np.empty((0, 2), dtype=int)
    hit = rectangles_overlap(x[i], y[i], heading[i], x[j], y[j], heading[j], length, width)
    return np.stack([i[hit], j[hit]], axis=1)
