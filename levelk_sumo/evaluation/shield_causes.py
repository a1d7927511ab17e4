"""The shielded levels' collisions by circumstance (docs/model.md section 12, "The fail-safe shield").

A shielded ego that causes no collision can still be hit, and every collision ends an episode
unsuccessfully. This module plays a shielded level's episodes and tells, for each collision, the
circumstance it came in (:data:`CIRCUMSTANCES`, the first that applies):

* ``unavoidable_at_spawn``: as in every outcome table;
* ``ego_at_fault``: the collision's fault class (the shield's bar counts them), with the assumption
  it breaks (``info["shield_breach"]``);
* ``before_a_verified_start``: the ego had no verified fail-safe manoeuvre yet (its start from the
  spawn did not pass, and no step since has);
* ``standing_across_its_lane_line``: the ego stood (slower than ``STOPPED_SPEED``), its body reaching
  over a border of the lane its centre is in: a merge given up, the fail-safe having stopped it before
  it was back in its lane;
* ``standing_in_its_lane``: it stood wholly inside its lane;
* ``moving``: any other.

Each collision also names the car touched: its driver (level 0 or a learned level), whether it was
in another lane than the ego's centre, and a level-0 car's cooperation c (the probability that it
yields to a car reaching into its lane).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from levelk_sumo.evaluation.episodes import STOPPED_SPEED, wilson_interval

__all__ = [
    "CIRCUMSTANCES",
    "across_lane_line",
    "circumstance_of",
    "collision_circumstances",
    "reach_over_lane_line",
    "run_shield_causes",
    "summarise_circumstances",
]

CIRCUMSTANCES = (
    "unavoidable_at_spawn",
    "ego_at_fault",
    "before_a_verified_start",
    "standing_across_its_lane_line",
    "standing_in_its_lane",
    "moving",
)
CIRCUMSTANCES_VERSION = 1  # bump when the classification changes: a report of another version is stale


def reach_over_lane_line(
    y: float, heading: float, length: float, width: float, low: float, high: float
) -> float:
    """How far (m) a car at lateral position ``y`` (m) with ``heading`` (rad) reaches over a border of the
    lane [``low``, ``high``) (m) its centre is in (0 if it is wholly inside); its half extent across the
    road is that of its rotated footprint (``length`` x ``width``, m)."""
    from levelk_sumo.sim.drivers import lateral_half_extent

    half = float(lateral_half_extent(heading, length, width))
    return max(y + half - high, low - (y - half), 0.0)


def across_lane_line(y: float, heading: float, length: float, width: float, low: float, high: float) -> bool:
    """Does a car at ``y`` (m) with ``heading`` (rad) reach over a border of its lane [``low``, ``high``)?
    (:func:`reach_over_lane_line`)"""
    return reach_over_lane_line(y, heading, length, width, low, high) > 0.0


def circumstance_of(facts: dict[str, Any]) -> str:
    """The circumstance (:data:`CIRCUMSTANCES`) of a collision from its facts: ``fault`` (the episode's
    ``collision_fault``), ``verified`` (the ego was on a verified manoeuvre), ``ego_speed`` (m/s) and
    ``across_lane_line`` at the contact."""
    if facts["fault"] == "unavoidable_at_spawn":
        return "unavoidable_at_spawn"
    if facts["fault"] == "ego_at_fault":
        return "ego_at_fault"
    if not facts["verified"]:
        return "before_a_verified_start"
    if facts["ego_speed"] < STOPPED_SPEED:
        return "standing_across_its_lane_line" if facts["across_lane_line"] else "standing_in_its_lane"
    return "moving"


def collision_circumstances(env, controller, seed: int) -> dict[str, Any]:
    """One episode of a shielded ``env`` (``safety.mode: shield``) with the ego driven by ``controller``:
    its outcome and, for a collision, its facts and circumstance (:func:`circumstance_of`).  A worker's
    ``play`` (``fanout.map_episodes``)."""
    from levelk_sumo.evaluation.collision_causes import driver_name
    from levelk_sumo.sim.collision import collisions_with
    from levelk_sumo.sim.spawn import EGO

    u = env.unwrapped
    shield = u.shield
    if shield is None:
        from levelk_sumo.errors import ConfigError

        raise ConfigError(
            "collision circumstances are those of a shielded ego: the env needs safety.mode shield"
        )
    obs, info = env.reset(seed=int(seed))
    masked = bool(getattr(controller, "masked", False))
    while True:
        action = controller(obs, u.action_masks()) if masked else controller(obs)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    out: dict[str, Any] = {"seed": int(seed), "outcome": info["outcome"]}
    if info["outcome"] != "collision":
        return out
    s, veh, road = u.state, u.config.vehicle, u.road
    lane = int(road.lane_of(s.y[EGO]))
    low = road.y_min + lane * road.lane_width
    touched = collisions_with(EGO, s.x, s.y, s.heading, veh.length, veh.width).tolist()
    facts: dict[str, Any] = {
        "time": round(float(info["time"]), 1),
        "fault": info.get("collision_fault"),
        "breach": info.get("shield_breach"),
        "verified": bool(shield.verified),
        "ego_speed": round(float(s.speed[EGO]), 2),
    }
    reach = reach_over_lane_line(
        float(s.y[EGO]), float(s.heading[EGO]), veh.length, veh.width, low, low + road.lane_width
    )
    facts |= {"across_lane_line": reach > 0.0, "reach_over_lane_line_m": round(reach, 2)}
    if touched:
        j = int(touched[0])
        facts |= {
            "partner_driver": driver_name(u.driver[j]),
            "partner_in_another_lane": bool(int(u.lanes[j]) != lane),
            "partner_cooperation": round(float(u.cooperation[j]), 3) if int(u.driver[j]) == 0 else None,
        }
    return out | {"collision": facts | {"circumstance": circumstance_of(facts)}}


def summarise_circumstances(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts and 95 % Wilson intervals (over all episodes) of each circumstance; for the ego standing
    across its lane line, how many partners were level-0 cars of another lane and their mean c."""
    n = len(episodes)
    collisions = sorted((e["collision"] for e in episodes if e.get("collision")), key=lambda c: c["time"])
    counts = {c: sum(x["circumstance"] == c for x in collisions) for c in CIRCUMSTANCES}
    across = [x for x in collisions if x["circumstance"] == "standing_across_its_lane_line"]
    level0_other = [
        x for x in across if x.get("partner_driver") == "level 0" and x.get("partner_in_another_lane")
    ]
    return {
        "episodes": n,
        "collisions": len(collisions),
        "by_circumstance": {
            c: {"count": k, "rate": k / n if n else 0.0, "ci95": list(wilson_interval(k, n))}
            for c, k in counts.items()
        },
        "across_by_level0_of_another_lane": len(level0_other),
        "across_partner_mean_cooperation": (
            float(np.mean([x["partner_cooperation"] for x in level0_other])) if level0_other else None
        ),
        "collision_episodes": sorted(
            ({"seed": e["seed"], **e["collision"]} for e in episodes if e.get("collision")),
            key=lambda c: c["seed"],
        ),
    }


def run_shield_causes(spec, backend, progress: bool = True) -> dict[str, Any]:
    """Every episode of a shielded level's ``spec`` on ``backend``, its collisions by circumstance
    (:func:`summarise_circumstances`)."""
    from levelk_sumo.evaluation.fanout import map_episodes

    episodes = map_episodes(spec, collision_circumstances, backend, progress=progress, description=spec.label)
    return summarise_circumstances(sorted(episodes, key=lambda e: e["seed"]))
