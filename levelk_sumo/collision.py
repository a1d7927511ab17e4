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

    Separating-axis theorem for two equal boxes (half sizes ``l``, ``w``): they are disjoint
    iff on one of the four edge normals the centre distance exceeds the sum of the
    projected half-extents, e.g. on a's long axis ``|d . u_a| > l + l |cos D| + w |sin D|``
    with ``D = h_b - h_a``.
    """
    hl, hw = 0.5 * length, 0.5 * width
    dx, dy = xb - xa, yb - ya
    ca, sa, cb, sb = np.cos(ha), np.sin(ha), np.cos(hb), np.sin(hb)
    c = np.abs(ca * cb + sa * sb)  # |cos D|
    s = np.abs(sa * cb - ca * sb)  # |sin D|
    reach_long = hl + hl * c + hw * s
    reach_lat = hw + hl * s + hw * c
    return (
        (np.abs(dx * ca + dy * sa) <= reach_long)
        & (np.abs(dy * ca - dx * sa) <= reach_lat)
        & (np.abs(dx * cb + dy * sb) <= reach_long)
        & (np.abs(dy * cb - dx * sb) <= reach_lat)
    )


def collisions_with(
    index: int, x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: float, width: float
) -> np.ndarray:
    """Indices of the cars whose footprint overlaps car ``index``'s."""
    hit = rectangles_overlap(x[index], y[index], heading[index], x, y, heading, length, width)
    hit[index] = False
    return np.flatnonzero(hit)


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
