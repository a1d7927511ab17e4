"""Who is at fault in a collision of the ego (docs/model.md section 12, "Fault in every collision").

Every 0.1 s step, before the cars move, :func:`update_relations` notes which cars follow the ego
(behind it, their bodies overlapping across the road: the ego is, partly or wholly, in the
follower's lane) and which lead it (ahead of it so), and when a relation begins, how: at a distance from which the car behind can stop behind the one ahead braking
as hard as it may (:func:`stopping_room`), or else created by the ego's lane change, by the other
car's, or by neither (the spawn).  At the ego's first contact, :func:`contact_fault` classifies each
car it touches from the poses before and after that step:

* ``ego_at_fault``: the car led the ego (the ego drove into its leader) unless that car cut in ahead
  of it within its stopping room, or its own body moved into the ego (a rear swinging out) where the ego
  had not cut in behind it without room; or the ego's footprint moved into the car (its new footprint covers
  the car's old one, the car's new one not the ego's old one); or a follower the ego cut in front of
  within the follower's stopping room ran into it; or neither motion alone made the contact;
* ``struck``: a follower ran into the ego (its new footprint covers the ego's old one, not the other
  way round) when it could have stopped: the relation began with room to stop;
* ``other_at_fault``: another car moved into the ego otherwise (a car of the other lane, a leader
  that cut in or swung its rear into the ego, a follower that cut in behind it or followed it too closely from the spawn).

The env reports the class of the episode's collision, ``unavoidable_at_spawn`` taking precedence.
"""

from __future__ import annotations

import numpy as np

from levelk_sumo.sim.collision import boxes_overlap
from levelk_sumo.sim.drivers import lateral_half_extent
from levelk_sumo.sim.kernels import njit  # numba's, with the first-run compilation notice

__all__ = [
    "ENTERED_BY_EGO",
    "ENTERED_BY_OTHER",
    "FAULTS",
    "FOLLOWS",
    "LEADS",
    "NO_RELATION",
    "SAFE_START",
    "UNSAFE_START",
    "contact_fault",
    "episode_fault",
    "stopping_room",
    "update_relations",
]

#: The classes of an ego collision, in the order the first one found among several touched cars wins.
FAULTS = ("ego_at_fault", "struck", "other_at_fault", "unavoidable_at_spawn")
NO_RELATION, FOLLOWS, LEADS = 0, 1, 2  # a car's relation to the ego (its centre in the ego's lane)
# how a relation began: with room to stop, or without, made by the ego's lane change, the other's, or neither
SAFE_START, ENTERED_BY_EGO, ENTERED_BY_OTHER, UNSAFE_START = 0, 1, 2, 3


@njit(cache=True)
def stopping_room(gap, v_behind, v_ahead, reaction, brake_behind, brake_ahead):
    """Can a car ``gap`` (m, bumper to bumper) behind another stop behind it, reacting after
    ``reaction`` (s) and then braking at ``brake_behind`` while the one ahead brakes at ``brake_ahead``
    (m/s^2)?  Speeds in m/s along the road."""
    v_b, v_a = max(v_behind, 0.0), max(v_ahead, 0.0)
    return gap >= v_b * reaction + v_b * v_b / (2.0 * brake_behind) - v_a * v_a / (2.0 * brake_ahead)


@njit(cache=True)
def update_relations(
    ego, x, y, vx, heading, lanes, last_lanes, first, relation, origin, length, width, timing
):
    """Before a step: each car's relation to the ego (``relation``, int64 per car, in place) and, for a
    relation that begins now, how (``origin``).  A car follows (leads) the ego when it is behind (ahead
    of) it and their bodies overlap across the road (rotated half extents): the ego is, partly or
    wholly, in its lane.  ``lanes``: the lanes of the centres now, ``last_lanes``: at the last update
    (ignored with ``first``, the episode's first step), telling whose lane change began a relation;
    ``timing``: (dt, follower reaction s, follower brake, ego brake, other cars' hardest brake m/s^2).
    The ego reacts within a step."""
    dt, reaction, follower_brake, ego_brake, lead_brake = (
        timing[0],
        timing[1],
        timing[2],
        timing[3],
        timing[4],
    )
    ego_half = lateral_half_extent(heading[ego], length, width)
    for j in range(x.shape[0]):
        if j == ego:
            continue
        rel = NO_RELATION
        if abs(y[j] - y[ego]) < ego_half + lateral_half_extent(heading[j], length, width):
            rel = FOLLOWS if x[j] < x[ego] else LEADS
        if rel != NO_RELATION and rel != relation[j]:
            if rel == FOLLOWS:
                room = stopping_room(
                    x[ego] - x[j] - length, vx[j], vx[ego], reaction, follower_brake, ego_brake
                )
            else:
                room = stopping_room(x[j] - x[ego] - length, vx[ego], vx[j], dt, ego_brake, lead_brake)
            if room:
                origin[j] = SAFE_START
            elif not first and lanes[ego] != last_lanes[ego]:
                origin[j] = ENTERED_BY_EGO
            elif not first and lanes[j] != last_lanes[j]:
                origin[j] = ENTERED_BY_OTHER
            else:
                origin[j] = UNSAFE_START
        relation[j] = rel


@njit(cache=True)
def contact_fault(ego, j, before, after, relation, origin, length, width):
    """The class (an index of :data:`FAULTS`) of the ego's contact with car ``j``: ``before``, ``after``
    (3, n: x, y, heading) the poses at the start and the end of the step it began in; ``relation``,
    ``origin``: :func:`update_relations` at the start of that step."""
    ego_in = boxes_overlap(
        after[0, ego], after[1, ego], after[2, ego], before[0, j], before[1, j], before[2, j], length, width
    )
    other_in = boxes_overlap(
        after[0, j], after[1, j], after[2, j], before[0, ego], before[1, ego], before[2, ego], length, width
    )
    # the ego drove into its leader, unless that one cut in without room or moved into the ego
    if relation[j] == LEADS:
        if origin[j] == ENTERED_BY_OTHER or (origin[j] != ENTERED_BY_EGO and other_in and not ego_in):
            return 2
        return 0
    if relation[j] == FOLLOWS and other_in and not ego_in:
        if origin[j] == SAFE_START:
            return 1
        return 0 if origin[j] == ENTERED_BY_EGO else 2
    if other_in and not ego_in:
        return 2
    return 0  # the ego's footprint moved into the car, or neither motion alone made it


def episode_fault(ego: int, touched, before, after, relation, origin, length: float, width: float) -> str:
    """The class of the ego's collision with the cars ``touched``: the first of :data:`FAULTS` among
    theirs (see :func:`contact_fault`; ``before``, ``after``: (x, y, heading) arrays)."""
    b, a = np.asarray(before, dtype=np.float64), np.asarray(after, dtype=np.float64)
    codes = [contact_fault(ego, int(j), b, a, relation, origin, length, width) for j in touched]
    return FAULTS[min(codes)] if codes else FAULTS[0]
