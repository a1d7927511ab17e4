"""The cause of a background contact, decided from the poses before and after its first step."""

import numpy as np
import pytest

from levelk_sumo.sim.collision import boxes_overlap
from levelk_sumo.sim.contacts import CAUSE_LABELS, CAUSES, contact_cause, count_causes

L, W = 4.0, 1.8


def poses(*cars):
    return tuple(np.array(v, dtype=float) for v in zip(*cars))


def touch(after):
    x, y, h = after
    return boxes_overlap(x[0], y[0], h[0], x[1], y[1], h[1], L, W)


@pytest.mark.parametrize(
    "cause, before, after",
    [
        # the rear of a car settling from its spawn heading swings into the car beside it
        (
            "turning",
            poses((100.0, 2.3, 0.0), (103.0, 4.15, 0.0)),
            poses((100.3, 2.3, 0.0), (103.3, 4.15, 0.16)),
        ),
        # a car moving over (heading kept) into the car beside it
        (
            "lateral_move",
            poses((100.0, 2.2, 0.0), (100.5, 4.3, 0.0)),
            poses((100.1, 2.6, 0.0), (100.5, 4.3, 0.0)),
        ),
        # the same with a body turned at a steady heading: a lateral move still, no turn
        (
            "lateral_move",
            poses((100.0, 2.1, 0.1), (100.5, 4.3, 0.0)),
            poses((100.1, 2.4, 0.1), (100.5, 4.3, 0.0)),
        ),
        # the car behind drives into a body ahead that covers its path
        ("follower", poses((95.5, 4.5, 0.0), (100.0, 3.2, 0.0)), poses((96.2, 4.5, 0.0), (100.0, 3.2, 0.0))),
    ],
)
def test_each_cause_on_a_hand_built_contact(cause, before, after):
    assert not touch(before) and touch(after)
    assert contact_cause(0, 1, before, after, L, W, first_step=False) == cause


def test_spawn_and_sumo_geometry_come_first():
    before = poses((100.0, 2.2, 0.0), (100.5, 4.3, 0.0))
    after = poses((100.1, 2.6, 0.0), (100.5, 4.3, 0.0))
    assert contact_cause(0, 1, before, after, L, W, first_step=True) == "spawn"
    assert contact_cause(0, 1, before, after, L, W, first_step=True, footprints_touch=False) == "spawn"
    assert (
        contact_cause(0, 1, before, after, L, W, first_step=False, footprints_touch=False) == "sumo_geometry"
    )


def test_counts_name_every_cause_in_order():
    counts = count_causes(["turning", "spawn", "turning"])
    assert list(counts) == list(CAUSES) == list(CAUSE_LABELS)
    assert counts["turning"] == 2 and counts["spawn"] == 1 and sum(counts.values()) == 3
