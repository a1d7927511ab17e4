"""The part of a car's body inside a neighbouring lane (the ghost's box under traffic: sumo)."""

import numpy as np
import pytest

from levelk_sumo.sim.collision import rectangle_corners
from levelk_sumo.sim.intrusion import NO_LANE, ghost_boxes, lane_intrusions

LOW, HIGH = np.array([0.0, 3.0]), np.array([3.0, 6.0])
L, W = 4.0, 1.8


def intrusions(x, y, heading, lanes):
    return lane_intrusions(
        np.asarray(x, float),
        np.asarray(y, float),
        np.asarray(heading, float),
        np.asarray(lanes, np.int64),
        L,
        W,
        LOW,
        HIGH,
    )


@pytest.mark.parametrize("depth", [0.3, 0.6, 0.9])
def test_a_straight_car_reaching_over_the_line_by_depth(depth):
    lane, d, rear, front = intrusions([100.0], [3.0 - W / 2 + depth], [0.0], [0])
    assert (
        lane.tolist() == [1]
        and d[0] == pytest.approx(depth)
        and (rear[0], front[0]) == pytest.approx((98.0, 102.0))
    )
    lane, d, rear, front = intrusions(
        [100.0], [3.0 + W / 2 - depth], [0.0], [1]
    )  # from above, into the bottom lane
    assert lane.tolist() == [0] and d[0] == pytest.approx(depth)


def test_inside_its_lane_or_towards_no_lane_is_no_intrusion():
    lane, d, _, _ = intrusions([0.0, 0.0, 0.0], [1.5, 0.5, 5.5], [0.0, 0.0, 0.0], [0, 0, 1])
    assert lane.tolist() == [NO_LANE] * 3 and d.tolist() == [0.0] * 3  # the outer borders lead to no lane


def test_a_turned_car_reaches_over_with_its_front_corner_only():
    x, y, h = 50.0, 2.0, 0.3
    lane, d, rear, front = intrusions([x], [y], [h], [0])
    corners = rectangle_corners(np.array([x]), np.array([y]), np.array([h]), L, W)[0]
    assert lane[0] == 1 and d[0] == pytest.approx(corners[:, 1].max() - 3.0)
    # the body sampled densely: the x-range of its points over the line
    u, v = np.meshgrid(np.linspace(-L / 2, L / 2, 801), np.linspace(-W / 2, W / 2, 361))
    px, py = x + u * np.cos(h) - v * np.sin(h), y + u * np.sin(h) + v * np.cos(h)
    over = px[py > 3.0]
    assert (rear[0], front[0]) == pytest.approx((over.min(), over.max()), abs=0.01)
    assert x < rear[0] < front[0]  # only the front part is over the line


def test_ghost_boxes_span_from_the_border_to_the_depth():
    x, y = np.array([100.0, 200.0, 300.0]), np.array([3.0 - W / 2 + 0.6, 3.0 + W / 2 - 0.4, 1.5])
    active, lane, rear, front, low, high = ghost_boxes(
        x, y, np.zeros(3), np.array([0, 1, 0]), L, W, LOW, HIGH
    )
    assert active.tolist() == [True, True, False] and lane[:2].tolist() == [1, 0]
    assert (low[0], high[0]) == pytest.approx((3.0, 3.6)) and (low[1], high[1]) == pytest.approx((2.6, 3.0))
    assert (rear[0], front[0]) == pytest.approx((98.0, 102.0)) and front[2] == pytest.approx(
        302.0
    )  # parked at its front
