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
  over its lane line into a neighbouring lane: a merge given up, the fail-safe having stopped it before
  it was back in its lane;
* ``standing_in_its_lane``: it stood wholly inside its lane;
* ``moving``: any other.

Each collision also names a car it touched (one in the lane the ego reaches into, if any): its driver
(level 0 or a learned level), whether it is in that lane, and a level-0 car's cooperation c (the
probability that it yields to a car reaching into its lane).

Each time-out gets the place it ended in (:data:`TIMEOUT_PLACES`, the first that applies):

* ``at_the_blocked_car``: in the merging lane, its front within :data:`AT_THE_BLOCKED_CAR` car lengths
  of the blocked car's rear (centre x minus centre x minus a length: exact for cars along the road);
* ``behind_in_the_merging_lane``: in the merging lane, further back;
* ``in_another_lane``: anywhere else.

with the decisions of the episode in which the shield stepped in (``replaced``: the requested action was
not executed as asked, replaced by another verified action or by the fail-safe plan, for the decision or
from a refused step on) and, among them, those in which it verified no action at all
(``no_verified_action``: the ego on its fail-safe plan from the decision's start).

Each time-out also gets how it ended (:data:`TIMEOUT_ENDINGS`, :func:`timeout_ending`): over its last
:data:`TIMEOUT_TAIL` decisions, what the policy asked for and what the shield let through:

* ``shield_refused_a_move``: in one of them the policy asked for a move (an action of a desired speed
  above 0: forward in its lane or changing lanes) and the shield did not execute it as asked (it replaced
  it, or put a step of it on the fail-safe plan);
* ``stopped_with_moves_verified``: the policy asked for a stop (desired speed 0) in every one of them,
  and in every one the shield had verified a move (forward or a lane change);
* ``stopped_moves_refused``: it asked for a stop in every one, and in at least one the shield had verified
  no move;
* ``moved_as_asked``: it asked for a move in at least one, and the shield executed every move it asked for.

Beside another variant's episodes (:func:`endings_beside`, e.g. the unmasked level's on the same seeds from
``safety-own``), each shielded episode's ending (success, a time-out's ending, a collision's circumstance)
is counted by that variant's outcome on the same episode: where the shielded level's success is lost and
where it is gained.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from levelk_sumo.evaluation.episodes import OUTCOMES, STOPPED_SPEED, wilson_interval

__all__ = [
    "AT_THE_BLOCKED_CAR",
    "CIRCUMSTANCES",
    "CIRCUMSTANCES_VERSION",
    "TIMEOUT_ENDINGS",
    "TIMEOUT_PLACES",
    "TIMEOUT_TAIL",
    "circumstance_of",
    "circumstances_key",
    "collision_circumstances",
    "endings_beside",
    "lane_borders",
    "moving_actions",
    "reach_into_next_lane",
    "run_shield_causes",
    "summarise_circumstances",
    "timeout_ending",
    "timeout_place",
]

CIRCUMSTANCES = (
    "unavoidable_at_spawn",
    "ego_at_fault",
    "before_a_verified_start",
    "standing_across_its_lane_line",
    "standing_in_its_lane",
    "moving",
)
TIMEOUT_PLACES = ("at_the_blocked_car", "behind_in_the_merging_lane", "in_another_lane")
AT_THE_BLOCKED_CAR = 2.0  # car lengths: a gap to the blocked car at most this long counts as "at" it
TIMEOUT_ENDINGS = (
    "shield_refused_a_move",
    "stopped_with_moves_verified",
    "stopped_moves_refused",
    "moved_as_asked",
)
TIMEOUT_TAIL = (
    10  # decisions (5 s at the default 0.5 s decision period) at a time-out's end that tell how it ended
)
CIRCUMSTANCES_VERSION = 3  # bump when the classification changes: a report of another version is stale


def circumstances_key(spec) -> str:
    """What a level's circumstances depend on: its episodes (the spec's key: env, policies, seeds) and the
    classification."""
    return f"{spec.key}-circumstances{CIRCUMSTANCES_VERSION}"


def lane_borders(road) -> tuple[np.ndarray, np.ndarray]:
    """Each lane's lower and upper border (m) on ``road`` (a :class:`~levelk_sumo.sim.road.RoadGeometry`)."""
    centres = np.asarray(road.lane_centres_y, dtype=np.float64)
    return centres - 0.5 * road.lane_width, centres + 0.5 * road.lane_width


def reach_into_next_lane(x, y, heading, lane, length, width, low, high) -> tuple[int, float]:
    """(the neighbouring lane, how far in, m) that a car at ``x``, ``y`` (m) with ``heading`` (rad), its centre
    in ``lane``, reaches into with its rotated footprint (``length`` x ``width``, m), on lanes with borders
    ``low``, ``high`` (m, per lane); (-1, 0.0) if it stays in its lane (the road's outer edges are no lane
    line).  :func:`levelk_sumo.sim.intrusion.lane_intrusions`, for one car."""
    from levelk_sumo.sim.intrusion import NO_LANE, lane_intrusions

    into, depth, _, _ = lane_intrusions(
        np.array([x], dtype=np.float64),
        np.array([y], dtype=np.float64),
        np.array([heading], dtype=np.float64),
        np.array([lane], dtype=np.int64),
        float(length),
        float(width),
        np.asarray(low, dtype=np.float64),
        np.asarray(high, dtype=np.float64),
    )
    return (-1, 0.0) if into[0] == NO_LANE else (int(into[0]), float(depth[0]))


def timeout_place(lane: int, merging_lane: int, gap_to_blocked: float, length: float) -> str:
    """The place (:data:`TIMEOUT_PLACES`) a time-out ended in: the ego's ``lane`` at the end and its gap
    (m, front to rear along the road) to the blocked car, for cars ``length`` m long."""
    if lane != merging_lane:
        return "in_another_lane"
    return (
        "at_the_blocked_car"
        if gap_to_blocked <= AT_THE_BLOCKED_CAR * length
        else "behind_in_the_merging_lane"
    )


def moving_actions(config) -> np.ndarray:
    """bool (6,): the actions of a desired speed above 0 (``config.action_speeds``; actions 0-2 stay in lane,
    3-5 change lanes, each at speed ``a % 3``)."""
    return np.asarray(config.action_speeds, dtype=np.float64)[np.arange(6) % 3] > 0.0


def timeout_ending(
    requested: Sequence[int],
    masks: Sequence[np.ndarray],
    executed_as_asked: Sequence[bool],
    moves: np.ndarray,
) -> str:
    """How a time-out ended (:data:`TIMEOUT_ENDINGS`, see the module), from its last decisions: the action
    the policy asked for in each, the shield's mask of verified actions (bool (6,)) it was asked under,
    whether it was executed as asked (the shield did not step in); ``moves``: bool (6,), the actions of a
    desired speed above 0."""
    if any(moves[a] and not ok for a, ok in zip(requested, executed_as_asked, strict=True)):
        return "shield_refused_a_move"
    if not any(moves[a] for a in requested):
        verified_move = [bool(np.any(np.asarray(m) & moves)) for m in masks]
        return "stopped_with_moves_verified" if all(verified_move) else "stopped_moves_refused"
    return "moved_as_asked"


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
    its outcome and, for a collision, its facts (speeds in m/s, distances in m) and circumstance
    (:func:`circumstance_of`); for a time-out, where it ended (:func:`timeout_place`), its gap to the blocked
    car (m), its speed (m/s) and its decisions the shield stepped in (see the module).  A worker's ``play``
    (``fanout.map_episodes``)."""
    from levelk_sumo.envs.shield import FAILSAFE
    from levelk_sumo.evaluation.collision_causes import driver_name
    from levelk_sumo.sim.collision import collisions_with
    from levelk_sumo.sim.spawn import BLOCKED, EGO

    u = env.unwrapped
    shield = u.shield
    if shield is None:
        from levelk_sumo.errors import ConfigError

        raise ConfigError(
            "collision circumstances are those of a shielded ego: the env needs safety.mode shield"
        )
    obs, info = env.reset(seed=int(seed))
    masked = bool(getattr(controller, "masked", False))
    decisions = replaced = unverified = 0
    tail: deque = deque(maxlen=TIMEOUT_TAIL)  # (requested, mask it was asked under, executed as asked)
    while True:
        mask = info["action_mask"]  # verified for this decision at the last step's end (or the reset)
        action = controller(obs, u.action_masks()) if masked else controller(obs)
        obs, _, terminated, truncated, info = env.step(action)
        decisions += 1
        replaced += bool(shield.intervened)
        unverified += shield.executed == FAILSAFE
        tail.append((int(action), mask, not shield.intervened))
        if terminated or truncated:
            break
    out: dict[str, Any] = {"seed": int(seed), "outcome": info["outcome"]}
    s, veh = u.state, u.config.vehicle
    if info["outcome"] == "timeout":
        lane = int(u.road.lane_of(s.y[EGO]))
        gap = float(s.x[BLOCKED] - s.x[EGO] - veh.length)  # m, the ego's front to the blocked car's rear
        return out | {
            "timeout": {
                "place": timeout_place(lane, u.config.scene.merging_lane, gap, veh.length),
                "gap_to_blocked_m": round(gap, 2),
                "ego_speed": round(float(s.speed[EGO]), 2),
                "decisions": decisions,
                "replaced": replaced,
                "no_verified_action": int(unverified),
                "ending": timeout_ending(*zip(*tail, strict=True), moving_actions(u.config)),
            }
        }
    if info["outcome"] != "collision":
        return out
    lane = int(u.road.lane_of(s.y[EGO]))
    low, high = lane_borders(u.road)
    into, depth = reach_into_next_lane(
        s.x[EGO], s.y[EGO], s.heading[EGO], lane, veh.length, veh.width, low, high
    )
    touched = collisions_with(EGO, s.x, s.y, s.heading, veh.length, veh.width).tolist()
    facts: dict[str, Any] = {
        "time": round(float(info["time"]), 1),
        "fault": info.get("collision_fault"),
        "breach": info.get("shield_breach"),
        "verified": bool(shield.verified),
        "ego_speed": round(float(s.speed[EGO]), 2),
        "across_lane_line": into >= 0,
        "reach_into_next_lane_m": round(depth, 2),
        "cars_touched": len(touched),
    }
    if touched:  # the car touched that is in the lane the ego reaches into, if one is, else the first
        in_that_lane = [j for j in touched if into >= 0 and int(u.lanes[j]) == into]
        j = int((in_that_lane or touched)[0])
        facts |= {
            "partner_driver": driver_name(u.driver[j]),
            "partner_in_lane_reached_into": bool(in_that_lane),
            "partner_cooperation": round(float(u.cooperation[j]), 3) if int(u.driver[j]) == 0 else None,
        }
    return out | {"collision": facts | {"circumstance": circumstance_of(facts)}}


def _rates(counts: dict[str, int], n: int) -> dict[str, dict[str, Any]]:
    """Each class's count, rate of ``n`` episodes and 95 % Wilson interval."""
    return {
        c: {"count": k, "rate": k / n if n else 0.0, "ci95": list(wilson_interval(k, n))}
        for c, k in counts.items()
    }


def summarise_circumstances(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts and 95 % Wilson intervals (over all episodes) of each circumstance; for the ego standing
    across its lane line, how many were hit by a level-0 car of the lane it reached into, and their mean c;
    the time-outs by place, with the share of their decisions the shield stepped in and verified no action
    in, and the quartiles of the merging-lane time-outs' gap to the blocked car (m); the time-outs by how
    they ended (:func:`timeout_ending`)."""
    n = len(episodes)
    timeouts = [e["timeout"] for e in episodes if e.get("timeout")]
    places = {p: sum(t["place"] == p for t in timeouts) for p in TIMEOUT_PLACES}
    timeout_decisions = sum(t["decisions"] for t in timeouts)
    in_lane = [t for t in timeouts if t["place"] != "in_another_lane"]  # behind the blocked car: a gap

    def decision_share(key: str) -> float | None:  # of all the time-outs' decisions
        return sum(t[key] for t in timeouts) / timeout_decisions if timeout_decisions else None

    collisions = [e["collision"] for e in episodes if e.get("collision")]
    counts = {c: sum(x["circumstance"] == c for x in collisions) for c in CIRCUMSTANCES}
    across = [x for x in collisions if x["circumstance"] == "standing_across_its_lane_line"]
    level0_other = [
        x for x in across if x.get("partner_driver") == "level 0" and x.get("partner_in_lane_reached_into")
    ]
    return {
        "episodes": n,
        "collisions": len(collisions),
        "by_circumstance": _rates(counts, n),
        "across_hit_by_level0_of_the_lane_reached_into": len(level0_other),
        "across_partner_mean_cooperation": (
            float(np.mean([x["partner_cooperation"] for x in level0_other])) if level0_other else None
        ),
        "collision_episodes": sorted(
            ({"seed": e["seed"], **e["collision"]} for e in episodes if e.get("collision")),
            key=lambda c: c["seed"],
        ),
        "timeouts": len(timeouts),
        "timeouts_by_place": _rates(places, n),
        "timeout_decisions_replaced": decision_share("replaced"),
        "timeout_decisions_no_verified_action": decision_share("no_verified_action"),
        "timeout_gap_to_blocked_m_quartiles": (
            [
                round(float(q), 2)
                for q in np.percentile([t["gap_to_blocked_m"] for t in in_lane], [25, 50, 75])
            ]
            if in_lane
            else None
        ),
        "timeouts_by_ending": _rates(
            {e: sum(t.get("ending") == e for t in timeouts) for e in TIMEOUT_ENDINGS}, n
        ),
        "timeout_episodes": sorted(
            ({"seed": e["seed"], **e["timeout"]} for e in episodes if e.get("timeout")),
            key=lambda t: t["seed"],
        ),
    }


def endings_beside(
    entry: dict[str, Any], other: Sequence[dict[str, Any]], seeds: Sequence[int]
) -> dict[str, Any]:
    """The shielded level's episodes of ``entry`` (its level's report, played on ``seeds``) by their ending
    and by the outcome ``other`` (another variant's results: ``seed`` and ``outcome`` each) had on the
    same episode: ``by_ending`` (ending -> outcome -> count, every ending and outcome), ``lost`` (the
    other succeeded, the shielded did not), ``gained`` (the reverse) and ``episodes``.  A ValueError if
    ``other`` is not played on ``seeds``, or the report not on them."""
    outcome = {int(r["seed"]): r["outcome"] for r in other}
    ending_of = {t["seed"]: f"timeout:{t['ending']}" for t in entry["timeout_episodes"]} | {
        c["seed"]: f"collision:{c['circumstance']}" for c in entry["collision_episodes"]
    }
    expected = {int(s) for s in seeds}
    if set(outcome) != expected or len(other) != len(expected) or entry["episodes"] != len(expected):
        raise ValueError(
            f"the other variant's {len(other)} episodes are not the shielded level's {len(expected)}"
        )
    if not set(ending_of) <= expected:
        raise ValueError("the shielded level's report holds episodes of other seeds")
    endings = (
        ["success"] + [f"timeout:{e}" for e in TIMEOUT_ENDINGS] + [f"collision:{c}" for c in CIRCUMSTANCES]
    )
    by_ending = {e: dict.fromkeys(OUTCOMES, 0) for e in endings}
    for seed, theirs in outcome.items():
        by_ending[ending_of.get(seed, "success")][theirs] += 1
    lost = sum(c["success"] for e, c in by_ending.items() if e != "success")
    gained = sum(n for o, n in by_ending["success"].items() if o != "success")
    return {"episodes": len(outcome), "by_ending": by_ending, "lost": lost, "gained": gained}


def run_shield_causes(spec, backend, progress: bool = True) -> dict[str, Any]:
    """Every episode of a shielded level's ``spec`` on ``backend``, its collisions by circumstance
    (:func:`summarise_circumstances`)."""
    from levelk_sumo.evaluation.fanout import map_episodes

    episodes = map_episodes(spec, collision_circumstances, backend, progress=progress, description=spec.label)
    return summarise_circumstances(sorted(episodes, key=lambda e: e["seed"]))
