"""The fault classes of an ego collision (levelk_sumo.sim.fault) on hand-built scenes."""

from __future__ import annotations

import numpy as np

from levelk_sumo.sim.collision import boxes_overlap
from levelk_sumo.sim.fault import (
    ENTERED_BY_EGO,
    ENTERED_BY_OTHER,
    FOLLOWS,
    LEADS,
    SAFE_START,
    episode_fault,
    stopping_room,
    update_relations,
)

L, W = 4.0, 1.8
TIMING = np.array([0.1, 0.2, 4.0, 8.0, 8.0])  # dt, follower reaction, follower brake, ego brake, lead brake


def relations(x, y, vx, lanes, last_lanes=None, first=False, relation=None, origin=None):
    n = len(x)
    relation = np.zeros(n, dtype=np.int64) if relation is None else relation
    origin = np.zeros(n, dtype=np.int64) if origin is None else origin
    last = np.asarray(lanes if last_lanes is None else last_lanes, dtype=np.int64)
    update_relations(
        0,
        np.asarray(x, float),
        np.asarray(y, float),
        np.asarray(vx, float),
        np.zeros(n),
        np.asarray(lanes, dtype=np.int64),
        last,
        first,
        relation,
        origin,
        L,
        W,
        TIMING,
    )
    return relation, origin


def fault(before, after, relation, origin, touched=(1,)):
    poses = lambda xy: (np.array([p[0] for p in xy]), np.array([p[1] for p in xy]), np.zeros(len(xy)))  # noqa: E731
    return episode_fault(0, list(touched), poses(before), poses(after), relation, origin, L, W)


def test_stopping_room_is_the_braking_distances():
    # 5 m/s behind, 0.2 s reaction, 4 m/s^2: 1 + 3.125 m; the leader at 5 m/s braking at 8 m/s^2: 1.5625 m
    assert stopping_room(2.57, 5.0, 5.0, 0.2, 4.0, 8.0)
    assert not stopping_room(2.55, 5.0, 5.0, 0.2, 4.0, 8.0)


def test_the_ego_driving_into_its_leader_is_at_fault():
    relation, origin = relations([100.0, 110.0], [1.5, 1.5], [5.0, 0.0], [0, 0], first=True)
    assert relation[1] == LEADS and origin[1] == SAFE_START
    assert (
        fault([(105.0, 1.5), (109.2, 1.5)], [(105.6, 1.5), (109.2, 1.5)], relation, origin) == "ego_at_fault"
    )


def test_a_follower_that_had_room_and_ran_into_the_standing_ego_struck_it():
    relation, origin = relations([100.0, 80.0], [1.5, 1.5], [0.0, 5.0], [0, 0], first=True)
    assert relation[1] == FOLLOWS and origin[1] == SAFE_START
    assert fault([(100.0, 1.5), (95.7, 1.5)], [(100.0, 1.5), (96.2, 1.5)], relation, origin) == "struck"


def test_cutting_in_front_of_a_follower_without_room_is_the_ego_s_fault():
    # the ego's centre enters the top lane 1 m (bumper) ahead of a top-lane car at 5 m/s
    relation, origin = relations([100.0, 95.0], [3.1, 4.5], [2.0, 5.0], [1, 1], last_lanes=[0, 1])
    assert relation[1] == FOLLOWS and origin[1] == ENTERED_BY_EGO
    assert fault([(100.2, 3.2), (95.7, 4.5)], [(100.4, 3.3), (96.2, 4.5)], relation, origin) == "ego_at_fault"


def test_a_car_cutting_in_ahead_without_room_is_at_fault():
    relation, origin = relations([100.0, 105.0], [4.5, 3.1], [5.0, 1.0], [1, 1], last_lanes=[1, 0])
    assert relation[1] == LEADS and origin[1] == ENTERED_BY_OTHER
    assert (
        fault([(100.5, 4.5), (104.7, 3.4)], [(101.0, 4.5), (104.8, 3.5)], relation, origin)
        == "other_at_fault"
    )


def test_a_leader_swinging_its_rear_into_the_standing_ego_is_at_fault():
    """A car just ahead, mostly in the ego's lane (it leads the ego), turns about its centre and its rear
    corner swings into the standing ego: the ego did not drive into it, unless the ego had cut in behind
    it without room.  The same contact made by the ego moving forward is the ego's."""
    ego, leader_before, leader_after = (100.0, 1.5, 0.0), (104.0, 2.45, 0.02), (104.0, 2.45, 0.07)
    assert not boxes_overlap(*ego, *leader_before, L, W) and boxes_overlap(*ego, *leader_after, L, W)
    relation, origin = np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int64)
    update_relations(
        0, np.array([100.0, 104.0]), np.array([1.5, 2.45]), np.array([0.0, 0.2]), np.array([0.0, 0.02]),
        np.array([0, 0]), np.array([0, 0]), True, relation, origin, L, W, TIMING,
    )  # fmt: skip
    assert relation[1] == LEADS
    poses = lambda a, b: tuple(np.array([a[i], b[i]]) for i in range(3))  # noqa: E731
    before, after = poses(ego, leader_before), poses(ego, leader_after)
    assert episode_fault(0, [1], before, after, relation, origin, L, W) == "other_at_fault"
    cut_in = np.array([0, ENTERED_BY_EGO])
    assert episode_fault(0, [1], before, after, relation, cut_in, L, W) == "ego_at_fault"
    ego_before = (99.0, 1.5, 0.0)  # the leader standing turned, the ego moving into its rear corner
    assert not boxes_overlap(*ego_before, *leader_after, L, W)
    before, after = poses(ego_before, leader_after), poses(ego, leader_after)
    assert episode_fault(0, [1], before, after, relation, origin, L, W) == "ego_at_fault"


def test_a_car_of_the_other_lane_moving_sideways_into_the_ego_is_at_fault():
    # beside the ego, not overlapping it across the road until it moves over
    relation, origin = relations([100.0, 100.5], [1.5, 3.4], [0.0, 1.0], [0, 1], first=True)
    assert relation[1] == 0
    assert (
        fault([(100.0, 1.5), (100.5, 3.35)], [(100.0, 1.5), (100.6, 3.25)], relation, origin)
        == "other_at_fault"
    )


def test_the_ego_moving_sideways_into_a_car_is_at_fault():
    relation, origin = relations([100.0, 100.5], [1.5, 4.5], [1.0, 0.0], [0, 1], first=True)
    assert (
        fault([(100.0, 2.65), (100.5, 4.5)], [(100.1, 2.75), (100.5, 4.5)], relation, origin)
        == "ego_at_fault"
    )


def test_the_ego_s_fault_wins_among_several_cars():
    relation, origin = relations(
        [100.0, 80.0, 110.0], [1.5, 1.5, 1.5], [0.0, 5.0, 0.0], [0, 0, 0], first=True
    )
    before = [(100.0, 1.5), (95.7, 1.5), (104.05, 1.5)]
    after = [(100.0, 1.5), (96.2, 1.5), (104.05, 1.5)]
    assert fault(before, after, relation, origin, touched=(1, 2)) == "ego_at_fault"
    assert fault(before, after, relation, origin, touched=(1,)) == "struck"
