"""What the collisions of a masked level are (``python -m levelk_sumo.cli safety-causes``).

Each episode is played with the masked policy (paper traffic); at every decision the env's state,
the safety layer's mask and whether the mask was a fallback (no action predicted free of contact)
are kept.  A collision episode gets one cause:

* ``unavoidable_at_spawn``: the env's own criterion (docs/model.md section 12).
* ``trapped_from_the_start``: every decision of the episode was a fallback, yet the spawn search
  did not judge it unavoidable (it collided after the spawn window, the search found a sequence of
  actions that escapes, or it ran out of budget).
* ``contact_within_the_horizon``: at the last decision with a safe action, the action the policy
  chose, played out from that very state (then "stay", as the prediction assumes; with
  ``continuation: any``, each of the 6 actions held after it, and every one of them), touches a car
  within the horizon although the prediction saw none: a neighbour left the bounds the prediction
  gave it (it sped up beyond them, or chose another lane at a later decision), or the ego's own
  predicted path (behind its leader's rear bound) differed from the one it drove.
* ``beyond_the_horizon``: that play-out is free of contact over the horizon but touches a car
  later (up to the collision itself), and at the next decision every action was predicted to touch:
  the horizon was too short to see the trap.
* ``left_the_plan_in_fallback``: that play-out touches nothing up to the collision either;
  the next decisions' predictions (their neighbours' bounds wider than what happened) saw contact
  for every action, and the fallback's choices among them led to the collision.

For each one the car touched (its driver, whether it changed its target lane in the window, how
far it got ahead of its constant-speed travel) and, for ``beyond_the_horizon``, the time of the
first contact when the play-out goes on past the horizon (up to ``LOOK_PAST_THE_COLLISION_S`` after
the collision's time).

The episodes run on the project's fan-out backends (``fanout.map_episodes``: local processes or
Ray actors), each worker classifying its own collisions, since they need the worker's env.
"""

from __future__ import annotations

import collections
import math
from typing import Any

import numpy as np

from levelk_sumo.evaluation.episodes import wilson_interval
from levelk_sumo.sim.collision import collisions_with
from levelk_sumo.sim.safety import safe_actions

CAUSES = (
    "unavoidable_at_spawn",
    "trapped_from_the_start",
    "contact_within_the_horizon",
    "beyond_the_horizon",
    "left_the_plan_in_fallback",
)
LOOK_PAST_THE_COLLISION_S = (
    0.5  # s, how far past the episode's collision a beyond-the-horizon play-out goes on
)
#: Raised whenever the classification changes, so that a report's levels are not read back across it.
CAUSES_VERSION = 1


def causes_key(spec) -> str:
    """What a level's causes depend on: its episodes (the spec's key: env, policies, seeds) and the classification."""
    return f"{spec.key}-causes{CAUSES_VERSION}"


def driver_name(code: int) -> str:
    """A driver code of the env (``env.driver``) as a name."""
    from levelk_sumo.envs.population import AGENT, STATIC

    names = {STATIC: "blocked car", AGENT: "ego", 0: "level 0"}
    return names.get(int(code), f"level {int(code)}")


def play_recorded(env, controller, seed: int) -> dict[str, Any]:
    """One episode of the masked ``controller``, with every decision's state, mask, fallback flag and action."""
    u = env.unwrapped
    obs, info = env.reset(seed=int(seed))
    n_steps = u.safety_horizon_steps
    decisions = []
    while True:
        state = u.decision_state()
        allowed, contacts = u.compute_masks(np.array([0]))
        mask = allowed[0]
        action = int(controller(obs, mask))
        decisions.append(
            {
                "state": state,
                "fallback": bool(not safe_actions(contacts[0, :, 0], n_steps).any()),
                "action": action,
                "time": float(u.time),
                "target_lanes": u.target_lanes.copy(),
                "x": u.state.x.copy(),
                "speed": u.state.speed.copy(),
            }
        )
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            s, veh = u.state, u.config.vehicle
            touched = (
                collisions_with(0, s.x, s.y, s.heading, veh.length, veh.width).tolist()
                if info["outcome"] == "collision"
                else []
            )
            return {
                "seed": int(seed),
                "outcome": info["outcome"],
                "time": float(info["time"]),
                "unavoidable_at_spawn": bool(info.get("unavoidable_at_spawn", False)),
                "decisions": decisions,
                "touched": touched,
                "final_x": s.x.copy(),
                "final_target_lanes": u.target_lanes.copy(),
            }


def classify(env, episode: dict[str, Any]) -> dict[str, Any]:
    """The cause of a collision episode (:data:`CAUSES`) and what the car touched did."""
    u = env.unwrapped
    cfg = u.config
    horizon_steps = u.safety_horizon_steps
    decisions = episode["decisions"]
    out = {"seed": episode["seed"], "time": episode["time"]}
    if episode["unavoidable_at_spawn"]:
        return out | {"cause": "unavoidable_at_spawn"}
    safe = [i for i, d in enumerate(decisions) if not d["fallback"]]
    if not safe:
        return out | {"cause": "trapped_from_the_start"} | partner_facts(u, episode, decisions[0])
    entry = safe[-1]
    d = decisions[entry]
    # the action for one decision, then the prediction's continuation: "stay" at its speed, or (continuation: any)
    # each of the 6 actions held; the plans among them free of contact over the horizon
    continuations = range(6) if cfg.safety.continuation == "any" else [d["action"] % 3]
    plans = [[d["action"], c] for c in continuations]
    free = [plan for plan in plans if u.play_out(d["state"], plan, horizon_steps)[0] is None]
    cause = "contact_within_the_horizon" if not free else "beyond_the_horizon"
    out |= {"cause": cause, "entry_time": d["time"], "fallback_decisions_after": len(decisions) - 1 - entry}
    if free:
        to_the_collision = int(
            math.ceil((episode["time"] - d["time"] + LOOK_PAST_THE_COLLISION_S) / cfg.sim_step - 1e-9)
        )
        steps = [u.play_out(d["state"], plan, max(horizon_steps, to_the_collision))[0] for plan in free]
        step = None if None in steps else max(steps)  # the plan that stays free longest
        out["contact_after_s"] = None if step is None else round(step * cfg.sim_step, 1)
        if step is None:
            out["cause"] = "left_the_plan_in_fallback"
    return out | partner_facts(u, episode, d)


def partner_facts(u, episode: dict[str, Any], d: dict[str, Any]) -> dict[str, Any]:
    """What the car the ego touched did from decision ``d`` to the collision."""
    if not episode["touched"]:
        return {}
    j = int(episode["touched"][0])
    later = [e for e in episode["decisions"] if e["time"] > d["time"] + 1e-9]
    return {
        "partner_driver": driver_name(u.driver[j]),
        "partner_behind": bool(d["x"][j] < d["x"][0]),
        "partner_changed_lane": bool(
            any(e["target_lanes"][j] != d["target_lanes"][j] for e in later)
            or episode["final_target_lanes"][j] != d["target_lanes"][j]
        ),
        "partner_speed_at_entry": round(float(d["speed"][j]), 2),
        # how much further than at its speed at d it drove up to the collision (m)
        "partner_gain_m": round(
            float(episode["final_x"][j] - d["x"][j] - d["speed"][j] * (episode["time"] - d["time"])), 2
        ),
    }


def cause_of_episode(env, controller, seed: int) -> dict[str, Any]:
    """One episode of a masked ``controller``: its outcome and, for a collision, its cause
    (:func:`classify`).  A worker's ``play`` (``fanout.map_episodes``)."""
    if not getattr(controller, "masked", False):
        from levelk_sumo.errors import PolicyError

        raise PolicyError(
            f"level {getattr(controller, 'level', '?')} was not trained with the safety layer: its collisions "
            "have no mask to explain them"
        )
    episode = play_recorded(env, controller, seed)
    collision = classify(env, episode) if episode["outcome"] == "collision" else None
    return {"seed": int(seed), "outcome": episode["outcome"], "collision": collision}


def summarise_causes(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts, rates and 95 % Wilson intervals per cause over the episodes of :func:`cause_of_episode`."""
    episodes = sorted(
        episodes, key=lambda e: e["seed"]
    )  # in whatever order the workers finished: the same summary
    n = len(episodes)
    rows = [e["collision"] for e in episodes if e["collision"] is not None]
    outcomes = collections.Counter(e["outcome"] for e in episodes)
    counts = collections.Counter(r["cause"] for r in rows)
    causes = {
        c: {"count": counts[c], "rate": counts[c] / n, "ci95": list(wilson_interval(counts[c], n))}
        for c in CAUSES
    }
    policy = [r for r in rows if r["cause"] != "unavoidable_at_spawn"]
    return {
        "episodes": n,
        "outcomes": dict(outcomes),
        "causes": causes,
        "beyond_the_horizon_contact_after_s": sorted(
            r["contact_after_s"] for r in rows if r.get("contact_after_s") is not None
        ),
        "partners": dict(collections.Counter(r.get("partner_driver", "none") for r in policy)),
        "partner_behind": sum(bool(r.get("partner_behind")) for r in policy),
        "collisions": rows,
    }


def run_collision_causes(spec, backend, progress: bool = True) -> dict[str, Any]:
    """:func:`summarise_causes` of ``spec``'s episodes (seeds ``first_seed`` ..), played on the backend's
    workers (local processes or Ray actors, ``fanout.make_backend``); the backend is closed afterwards."""
    from levelk_sumo.evaluation.fanout import map_episodes

    return summarise_causes(
        map_episodes(spec, cause_of_episode, backend, progress, description=f"{spec.label} causes")
    )
