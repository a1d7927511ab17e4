"""Initial scene: the jam of docs/model.md section 1 and Table II, drawn from the seeded RNG."""

import dataclasses

import numpy as np
import pytest

from levelk_sumo.config import SceneParams, TaskParams, VehicleParams
from levelk_sumo.errors import ConfigError
from levelk_sumo.sim.collision import overlapping_pairs
from levelk_sumo.sim.road import RoadGeometry
from levelk_sumo.sim.spawn import BLOCKED, EGO, FIRST_BACKGROUND, check_capacity, spawn_scene

ROAD = RoadGeometry(edge_id="road", x_min=0.0, x_max=1000.0, lane_width=3.0, lane_centres_y=(1.5, 4.5))
VEH, SCENE = VehicleParams(), SceneParams()


def scene(seed, n=50, task="merge", **kw):
    return spawn_scene(np.random.default_rng(seed), n, SCENE, TaskParams(task=task), VEH, ROAD, **kw)


@pytest.mark.parametrize("seed", range(20))
def test_merge_layout(seed):
    s = scene(seed)
    assert s.n_background == 50
    assert s.lanes[EGO] == 0 and s.lanes[BLOCKED] == 0 and s.speed[BLOCKED] == 0
    gap_to_blocked = s.x[BLOCKED] - s.x[EGO] - VEH.length
    assert 5.0 <= gap_to_blocked <= 40.0
    bottom = np.flatnonzero(s.lanes == 0)
    assert np.all(s.x[bottom] <= s.x[BLOCKED])  # nothing ahead of the blocked car in its lane
    for lane in (0, 1):
        xs = np.sort(s.x[s.lanes == lane])
        gaps = np.diff(xs) - VEH.length
        if lane == 0:
            gaps = gaps[:-2]  # ego -> blocked gap is the ego's own draw
        assert np.all((gaps >= 1.0 - 1e-9) & (gaps <= 6.0 + 1e-9))
    bg = slice(FIRST_BACKGROUND, None)
    offset = s.y - np.array(ROAD.lane_centres_y)[s.lanes]
    assert np.all(np.abs(offset[bg]) <= 0.75) and np.all(np.abs(s.heading) <= 0.1)
    assert np.all((s.speed[bg] >= 1.0) & (s.speed[bg] <= 2.0))
    assert len(overlapping_pairs(s.x, s.y, s.heading, VEH.length, VEH.width)) == 0


def test_keep_lane_ego_in_top_lane_near_blocked_car():
    for seed in range(10):
        s = scene(seed, task="keep_lane")
        assert s.lanes[EGO] == 1 and s.n_background == 50
        assert abs(s.x[EGO] - s.x[BLOCKED]) < 40.0


def test_same_seed_same_scene_and_lane_split():
    a, b = scene(3, n=31), scene(3, n=31)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.y, b.y)
    assert (a.lanes[FIRST_BACKGROUND:] == 0).sum() == 15 and (a.lanes[FIRST_BACKGROUND:] == 1).sum() == 16


def test_impossible_number_of_cars_is_named():
    too_many = dataclasses.replace(SCENE, n_cars=(10, 200))
    with pytest.raises(ConfigError, match="n_cars=200 cannot fit"):
        check_capacity(too_many, VEH, ROAD)
    check_capacity(SCENE, VEH, ROAD)  # the default fits


@pytest.mark.slow
@pytest.mark.parametrize("lane_box", [False, True])
def test_spawns_with_a_clearance_keep_it_in_every_geometry(lane_box):
    """10 000 spawns of 50 cars per traffic: no two footprints closer than the clearance, rotated, and under
    SUMO traffic (``lane_box``, Merge-v1's) none in SUMO's lane boxes either; each drawn from its seed alone."""
    from levelk_sumo.sim.spawn import lane_box_pairs, too_close_pairs

    clearance = 0.3
    for seed in range(10_000):
        s = scene(seed, task="merge" if seed % 2 else "keep_lane", clearance=clearance, lane_box=lane_box)
        assert len(overlapping_pairs(s.x, s.y, s.heading, VEH.length, VEH.width)) == 0
        assert len(too_close_pairs(s.x, s.y, s.heading, VEH.length, VEH.width, clearance, lane_box)) == 0
        if lane_box:
            assert len(lane_box_pairs(s.x, s.y, s.heading, VEH.length, VEH.width)) == 0
    again, first = (scene(seed, clearance=clearance, lane_box=lane_box) for _ in range(2))
    assert np.array_equal(again.y, first.y) and np.array_equal(again.heading, first.heading)


def test_lane_boxes_that_overlap_where_rotated_footprints_clear():
    """Two cars of neighbouring lanes, offset towards each other and turned apart: their rotated
    footprints clear, SUMO's boxes along the lane overlap; with the lane box the spawn draws them again."""
    from levelk_sumo.sim.spawn import lane_box_pairs

    x, y, h = np.array([100.0, 103.0]), np.array([2.3, 4.0]), np.array([-0.1, -0.1])
    assert len(overlapping_pairs(x, y, h, VEH.length, VEH.width)) == 0
    assert lane_box_pairs(x, y, h, VEH.length, VEH.width).tolist() == [[0, 1]]
