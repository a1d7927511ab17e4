"""Initial scene of an episode: the blocked car, the ego and a dense jam (docs/model.md section 1).

Layout along the road (x grows to the right, lane 0 is the blocked bottom lane):

* the broken-down car stands still in the bottom lane at ``blocked_x``;
* the top-lane jam starts ``top_lane_ahead`` m past the blocked car and runs backwards;
* a merging ego stands in the bottom lane behind the blocked car at a bumper gap drawn from
  ``ego_gap_to_blocked``; the rest of the bottom-lane jam queues behind it (bottom-lane cars
  ahead of the blocked car do not exist);
* a keep-lane ego takes the place of the top-lane car nearest to
  ``blocked_x + U(keep_lane_start_offset)``.

Consecutive cars of a lane keep a bumper gap drawn from ``gap``; every car gets an initial
speed, lateral offset and heading from Table II.  Cars of neighbouring lanes whose rotated
footprints would overlap at spawn have their offset and heading redrawn.  With a spawn
clearance (``physics.spawn_clearance``, docs/model.md section 13) every car closer than it to
another one is redrawn, in the rotated footprint and, for SUMO traffic, in SUMO's lane box too
(a box along the lane at the car's lateral position, its front bumper where the env places it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from levelk_sumo.config import SceneParams, TaskParams, VehicleParams
from levelk_sumo.errors import ConfigError
from levelk_sumo.sim.collision import overlapping_pairs
from levelk_sumo.sim.road import RoadGeometry

EGO = 0
BLOCKED = 1
FIRST_BACKGROUND = 2
MAX_REDRAWS = 50


@dataclass
class Scene:
    """Initial state of all cars: ego at index 0, blocked car at 1, background from 2."""

    x: np.ndarray
    y: np.ndarray
    speed: np.ndarray
    heading: np.ndarray
    lanes: np.ndarray  # lane each car starts (and, for background cars, belongs to)

    @property
    def n_background(self) -> int:
        return len(self.x) - FIRST_BACKGROUND


def lane_counts(n_background: int) -> tuple[int, int]:
    """(bottom, top) split of the background cars: half each, the top lane takes the odd one."""
    bottom = n_background // 2
    return bottom, n_background - bottom


def check_capacity(scene: SceneParams, vehicle: VehicleParams, road: RoadGeometry) -> None:
    """Raise ConfigError if the largest jam the config can draw does not fit on the road."""
    n_max = scene.n_cars[1]
    bottom, top = lane_counts(n_max)
    pitch = vehicle.length + scene.gap[1]
    tail_bottom = scene.blocked_x - vehicle.length - scene.ego_gap_to_blocked[1] - bottom * pitch
    tail_top = scene.blocked_x + scene.top_lane_ahead - (top - 1) * pitch
    start = road.x_min + vehicle.length
    if min(tail_bottom, tail_top) < start:
        room_bottom = int((scene.blocked_x - vehicle.length - scene.ego_gap_to_blocked[1] - start) // pitch)
        room_top = int((scene.blocked_x + scene.top_lane_ahead - start) // pitch) + 1
        raise ConfigError(
            f"scene.n_cars={n_max} cannot fit: with gaps up to {scene.gap[1]} m the road holds at most "
            f"{2 * min(room_bottom, room_top)} background cars behind scene.blocked_x={scene.blocked_x} m "
            f"(road starts at x={road.x_min} m); lower scene.n_cars or move scene.blocked_x"
        )
    if scene.blocked_x + scene.top_lane_ahead + vehicle.length > road.x_max:
        raise ConfigError(f"scene.blocked_x={scene.blocked_x} m is past the end of the road ({road.x_max} m)")
    for lane in (scene.merging_lane, scene.target_lane):
        if not 0 <= lane < road.n_lanes:
            raise ConfigError(f"lane {lane} does not exist: the road has {road.n_lanes} lanes")


def _queue_backwards(
    rng: np.random.Generator, front_x: float, count: int, length: float, gap: tuple[float, float]
) -> np.ndarray:
    """Centres of ``count`` cars queued behind a car centred at ``front_x`` (first entry is behind it)."""
    pitch = length + rng.uniform(*gap, size=count)
    return front_x - np.cumsum(pitch)


def lane_box_pairs(
    x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: float, width: float, clearance: float = 0.0
) -> np.ndarray:
    """Pairs (k, 2), i < j, whose SUMO lane boxes come closer than ``clearance`` (m; 0: touch).

    SUMO's box of a car the env places (``lane_box``) runs along the lane, ``length`` back from the
    front bumper ``x + length/2 cos(heading)``, ``width`` wide about ``y``."""
    front = x + 0.5 * length * np.cos(heading)
    i, j = np.triu_indices(len(x), k=1)
    apart_x = np.abs(front[i] - front[j]) - length  # < 0: the boxes overlap along the road
    apart_y = np.abs(y[i] - y[j]) - width
    close = (apart_x < clearance) & (apart_y < clearance)
    return np.stack([i[close], j[close]], axis=1)


def too_close_pairs(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    length: float,
    width: float,
    clearance: float | None,
    lane_box: bool,
) -> np.ndarray:
    """Pairs (k, 2) of cars too close at spawn: overlapping rotated footprints (``clearance`` None), or
    footprints grown by ``clearance / 2`` (m) on every side overlapping, and with ``lane_box`` also
    SUMO's lane boxes closer than ``clearance``."""
    if clearance is None:
        return overlapping_pairs(x, y, heading, length, width)
    pairs = overlapping_pairs(x, y, heading, length + clearance, width + clearance)
    if lane_box:
        pairs = np.concatenate(
            [pairs.reshape(-1, 2), lane_box_pairs(x, y, heading, length, width, clearance)]
        )
    return pairs.astype(np.int64).reshape(-1, 2)


def spawn_scene(
    rng: np.random.Generator,
    n_background: int,
    scene: SceneParams,
    task: TaskParams,
    vehicle: VehicleParams,
    road: RoadGeometry,
    clearance: float | None = None,
    lane_box: bool = False,
) -> Scene:
    """Draw an initial scene from ``rng`` (all randomness of the layout comes from it).

    ``clearance`` (m, None: the reproduction's draw) and ``lane_box``: see :func:`too_close_pairs`; a
    draw too close is drawn again from ``rng``, and a car still too close after ``MAX_REDRAWS`` rounds
    goes to its lane centre with heading 0."""
    length = vehicle.length
    bottom, top = lane_counts(n_background)
    low, high = scene.merging_lane, scene.target_lane
    top_front = scene.blocked_x + scene.top_lane_ahead
    top_x = (
        np.concatenate([[top_front], _queue_backwards(rng, top_front, top - 1, length, scene.gap)])
        if top
        else np.empty(0)
    )

    if task.task == "merge":
        ego_x = scene.blocked_x - length - rng.uniform(*scene.ego_gap_to_blocked)
        ego_lane = low
        bottom_x = _queue_backwards(rng, ego_x, bottom, length, scene.gap)
    else:
        ego_lane = high
        want = scene.blocked_x + rng.uniform(*task.keep_lane_start_offset)
        if top:
            take = int(np.argmin(np.abs(top_x - want)))
            ego_x = float(top_x[take])
            top_x = np.delete(top_x, take)
            bottom += 1  # the background keeps n_background cars: the bottom lane takes the freed one
        else:
            ego_x = want
        bottom_x = _queue_backwards(rng, scene.blocked_x, bottom, length, scene.gap)

    x = np.concatenate([[ego_x, scene.blocked_x], bottom_x, top_x])
    lanes = np.concatenate([[ego_lane, low], np.full(len(bottom_x), low), np.full(len(top_x), high)]).astype(
        np.int64
    )
    n = len(x)
    if x.min() - length / 2 < road.x_min:
        raise ConfigError(f"{n_background} background cars do not fit on the road; lower scene.n_cars")
    speed = rng.uniform(*scene.v0, size=n)
    offset = rng.uniform(*scene.lateral_offset, size=n)
    heading = rng.uniform(*scene.heading, size=n)
    speed[BLOCKED], offset[BLOCKED], heading[BLOCKED] = 0.0, 0.0, 0.0
    centres = np.asarray(road.lane_centres_y)[lanes]
    y = centres + offset
    for _ in range(MAX_REDRAWS):
        pairs = too_close_pairs(x, y, heading, length, vehicle.width, clearance, lane_box)
        if len(pairs) == 0:
            break
        if clearance is None:
            redraw = np.unique(pairs[:, 1])  # the later car of each pair (never the blocked car)
        else:  # the later car of each pair, or the other one where that is the blocked car
            redraw = np.unique(np.where(pairs[:, 1] == BLOCKED, pairs[:, 0], pairs[:, 1]))
        redraw = redraw[redraw != BLOCKED]
        y[redraw] = centres[redraw] + rng.uniform(*scene.lateral_offset, size=len(redraw))
        heading[redraw] = rng.uniform(*scene.heading, size=len(redraw))
    else:  # fall back to lane centres for the few that still touch
        pairs = too_close_pairs(x, y, heading, length, vehicle.width, clearance, lane_box)
        fix = np.unique(pairs)
        fix = fix[fix != BLOCKED]
        y[fix], heading[fix] = centres[fix], 0.0
    return Scene(x=x, y=y, speed=speed, heading=heading, lanes=lanes)
