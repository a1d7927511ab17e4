"""Top-down RGB image of a scene, drawn with numpy (the env's ``rgb_array`` mode)."""

from __future__ import annotations

import numpy as np

from levelk_sumo.config import VehicleParams
from levelk_sumo.sim.collision import rectangle_corners
from levelk_sumo.sim.road import RoadGeometry

ROAD = np.array([90, 90, 90], dtype=np.uint8)
GRASS = np.array([60, 110, 60], dtype=np.uint8)
MARKING = np.array([240, 240, 240], dtype=np.uint8)


def draw_scene(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    colours: np.ndarray,
    road: RoadGeometry,
    vehicle: VehicleParams,
    centre_x: float,
    view_length: float = 80.0,
    pixels_per_metre: float = 8.0,
    margin: float = 2.0,
) -> np.ndarray:
    """(H, W, 3) uint8 image of ``view_length`` m of road centred on ``centre_x`` (m)."""
    y_low = road.lane_centres_y[0] - road.lane_width / 2
    y_high = road.lane_centres_y[-1] + road.lane_width / 2
    width = int(view_length * pixels_per_metre)
    height = int((y_high - y_low + 2 * margin) * pixels_per_metre)
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[:] = GRASS
    rows_y = y_high + margin - (np.arange(height) + 0.5) / pixels_per_metre  # world y of each pixel row
    cols_x = centre_x - view_length / 2 + (np.arange(width) + 0.5) / pixels_per_metre
    on_road = (rows_y >= y_low) & (rows_y <= y_high)
    img[on_road] = ROAD
    for k in range(1, road.n_lanes):  # dashed lane markings
        boundary = road.lane_centres_y[k] - road.lane_width / 2
        row = np.argmin(np.abs(rows_y - boundary))
        dashes = (np.floor(cols_x / 3.0) % 2) == 0
        img[row, dashes] = MARKING
    corners = rectangle_corners(x, y, heading, vehicle.length, vehicle.width)
    reach = np.hypot(vehicle.length, vehicle.width) / 2
    visible = np.flatnonzero(np.abs(x - centre_x) < view_length / 2 + reach)
    for i in visible:  # a handful of cars in view; each fills its own bounding box
        c = corners[i]
        cmask = (cols_x >= c[:, 0].min()) & (cols_x <= c[:, 0].max())
        rmask = (rows_y >= c[:, 1].min()) & (rows_y <= c[:, 1].max())
        if not cmask.any() or not rmask.any():
            continue
        px, py = np.meshgrid(cols_x[cmask], rows_y[rmask])
        inside = np.ones(px.shape, dtype=bool)
        for k in range(4):  # point inside a convex polygon: same side of all edges
            a, b = c[k], c[(k + 1) % 4]
            inside &= (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]) <= 0
        block = img[np.ix_(np.flatnonzero(rmask), np.flatnonzero(cmask))]
        block[inside] = colours[i, :3]
        img[np.ix_(np.flatnonzero(rmask), np.flatnonzero(cmask))] = block
    return img
