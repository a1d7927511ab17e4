"""Collision detection between oriented rectangles (separating-axis test), vectorised over pairs."""

from __future__ import annotations

import numpy as np

from levelk_sumo.sim.kernels import njit  # numba's, with the first-run compilation notice


def rectangle_corners(
    x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: float, width: float
) -> np.ndarray:
    """Corners (..., 4, 2) of cars centred at (x, y) with the given heading (rad), length and width (m)."""
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = 0.5 * length, 0.5 * width
    local = np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]])
    cx = x[..., None] + local[:, 0] * c[..., None] - local[:, 1] * s[..., None]
    cy = y[..., None] + local[:, 0] * s[..., None] + local[:, 1] * c[..., None]
    return np.stack([cx, cy], axis=-1)


@njit(cache=True)
def boxes_overlap(xa, ya, ha, xb, yb, hb, length, width):
    """Does box a overlap box b (equal sizes, m and rad)?  Touching edges count as overlap.

    Separating-axis theorem: two boxes are disjoint iff on one of the four edge normals the
    centre distance exceeds the sum of the projected half-extents, e.g. on a's long axis
    ``|d . u_a| > l + l |cos D| + w |sin D|`` with ``D = h_b - h_a`` and half sizes ``l``, ``w``.
    """
    hl, hw = 0.5 * length, 0.5 * width
    dx, dy = xb - xa, yb - ya
    if dx * dx + dy * dy > length * length + width * width:  # further apart than a diagonal
        return False
    ca, sa, cb, sb = np.cos(ha), np.sin(ha), np.cos(hb), np.sin(hb)
    c = abs(ca * cb + sa * sb)  # |cos D|
    s = abs(sa * cb - ca * sb)  # |sin D|
    reach_long = hl + hl * c + hw * s
    reach_lat = hw + hl * s + hw * c
    return (
        abs(dx * ca + dy * sa) <= reach_long
        and abs(dy * ca - dx * sa) <= reach_lat
        and abs(dx * cb + dy * sb) <= reach_long
        and abs(dy * cb - dx * sb) <= reach_lat
    )


@njit(cache=True)
def _overlap_many(xa, ya, ha, xb, yb, hb, length, width):
    out = np.empty(xa.shape[0], dtype=np.bool_)
    for k in range(xa.shape[0]):
        out[k] = boxes_overlap(xa[k], ya[k], ha[k], xb[k], yb[k], hb[k], length, width)
    return out


def rectangles_overlap(xa, ya, ha, xb, yb, hb, length: float, width: float) -> np.ndarray:
    """Element-wise (broadcasting) :func:`boxes_overlap` over arrays of poses."""
    arrays = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (xa, ya, ha, xb, yb, hb)))
    shape = arrays[0].shape
    flat = [np.ascontiguousarray(a.ravel()) for a in arrays]
    return _overlap_many(*flat, float(length), float(width)).reshape(shape)


@njit(cache=True)
def collisions_with(index, x, y, heading, length, width):
    """Indices of the cars whose footprint overlaps car ``index``'s."""
    hits = []
    for j in range(x.shape[0]):
        if j != index and boxes_overlap(
            x[index], y[index], heading[index], x[j], y[j], heading[j], length, width
        ):
            hits.append(j)
    return np.array(hits, dtype=np.int64)


def overlapping_pairs(
    x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: float, width: float
) -> np.ndarray:
    """All pairs (k, 2) with i < j whose footprints overlap."""
    reach = np.hypot(length, width)
    i, j = np.triu_indices(len(x), k=1)
    near = (np.abs(x[i] - x[j]) < reach) & (np.abs(y[i] - y[j]) < reach)
    i, j = i[near], j[near]
    if i.size == 0:
        return np.empty((0, 2), dtype=int)
    hit = rectangles_overlap(x[i], y[i], heading[i], x[j], y[j], heading[j], length, width)
    return np.stack([i[hit], j[hit]], axis=1)


@njit(cache=True)
def touching_pairs(x, y, heading, length, width, skip):
    """All pairs (k, 2) of cars i < j, neither of them ``skip``, whose footprints overlap (touching counts).

    One compiled pass over the pairs, rejecting those further apart along x than a diagonal
    before the separating-axis test (``skip = -1`` checks every car; the env passes the ego,
    whose own collisions it checks apart).
    """
    n = x.shape[0]
    reach = np.sqrt(length * length + width * width)
    hits = []
    for i in range(n):
        if i == skip:
            continue
        for j in range(i + 1, n):
            if j == skip or abs(x[j] - x[i]) > reach or abs(y[j] - y[i]) > reach:
                continue
            if boxes_overlap(x[i], y[i], heading[i], x[j], y[j], heading[j], length, width):
                hits.append((i, j))
    out = np.empty((len(hits), 2), dtype=np.int64)
    for k in range(len(hits)):
        out[k, 0], out[k, 1] = hits[k]
    return out
