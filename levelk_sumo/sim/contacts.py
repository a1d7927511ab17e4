"""Why two background cars came into contact (docs/model.md section 13).

A pair's cause is decided once, at the step its footprints first touch, from the poses before
and after that step.  The first rule that holds names it:

* ``spawn``: the pair touches at the episode's first step, in either geometry (the scene was drawn so);
* ``sumo_geometry``: later, SUMO reports the pair in contact, but the rotated footprints do not
  touch (SUMO's boxes along the lane; SUMO traffic only);
* ``turning``: the step's turn is needed for the contact: at the new centres with the old headings
  the footprints would not touch (a car turning about its centre swings its rear out);
* ``lateral_move``: the contact needs the step's lateral motion (at the new x's and the old y's
  the footprints would not touch) and not its longitudinal motion, or both and the lateral
  closing speed is the larger (per car width against per car length);
* ``follower``: otherwise, when the longitudinal motion made it: the car behind drove into a
  body occupying its path (for a level-0 car: it did not yield);
* ``other``: none of these (the footprints touched with neither motion alone needed).
"""

from __future__ import annotations

import numpy as np

from levelk_sumo.sim.collision import boxes_overlap

CAUSES = ("spawn", "turning", "lateral_move", "follower", "sumo_geometry", "other")
CAUSE_LABELS = {
    "spawn": "spawn",
    "turning": "turning or rear swing",
    "lateral_move": "a lateral move into a car",
    "follower": "a follower that did not yield",
    "sumo_geometry": "SUMO geometry only",
    "other": "other",
}


def contact_cause(
    i: int,
    j: int,
    before: tuple[np.ndarray, ...],
    after: tuple[np.ndarray, ...],
    length: float,
    width: float,
    first_step: bool,
    footprints_touch: bool = True,
) -> str:
    """The cause (one of :data:`CAUSES`) of the first contact of cars ``i`` and ``j``.

    ``before`` and ``after``: ``(x, y, heading)`` arrays (m, m, rad) of every car at the start and at
    the end of the step the contact began in; ``first_step``: it is the episode's first step;
    ``footprints_touch``: False for a pair only SUMO reports."""
    if first_step:
        return "spawn"
    if not footprints_touch:
        return "sumo_geometry"
    (x0, y0, h0), (x1, y1, h1) = before, after
    if not boxes_overlap(x1[i], y1[i], h0[i], x1[j], y1[j], h0[j], length, width):
        return "turning"
    needs_lateral = not boxes_overlap(x1[i], y0[i], h1[i], x1[j], y0[j], h1[j], length, width)
    needs_longitudinal = not boxes_overlap(x0[i], y1[i], h1[i], x0[j], y1[j], h1[j], length, width)
    if needs_lateral and needs_longitudinal:
        lateral = abs((y1[i] - y0[i]) - (y1[j] - y0[j])) / width
        longitudinal = abs((x1[i] - x0[i]) - (x1[j] - x0[j])) / length
        return "lateral_move" if lateral >= longitudinal else "follower"
    if needs_lateral:
        return "lateral_move"
    if needs_longitudinal:
        return "follower"
    return "other"


def count_causes(causes) -> dict[str, int]:
    """How many contacts had each cause (every cause of :data:`CAUSES`, in its order)."""
    causes = list(causes)
    return {cause: causes.count(cause) for cause in CAUSES}
