"""Where SUMO's step spends its time under SUMO traffic (``make bench``; docs/performance.md).

The SUMO-traffic env runs once with every call to SUMO recorded; the calls are then replayed on a
fresh SUMO as they were, and again with one part of SUMO's work taken away: its collision
detection, its sublane model (``--lateral-resolution``), its cars' lane changes (every car's
laneChangeMode 0), or the subscriptions the env reads every car back through.  Each variant drives
other traffic than the env's (that is what it measures), so only the times mean anything: the
share of a SUMO step each part costs.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from levelk_sumo.config import EnvConfig

VARIANTS = ("as run", "no collision detection", "no sublane model", "no lane changes", "no subscriptions")


def _without_lane_changes(calls: list[tuple[str, tuple, dict]]) -> list[tuple[str, tuple, dict]]:
    out = []
    for name, args, kwargs in calls:
        if name == "set_lane_change_mode":
            continue
        if name == "add_vehicles" and kwargs.get("lane_change_modes") is not None:
            kwargs = dict(kwargs, lane_change_modes=[0] * len(kwargs["lane_change_modes"]))
        out.append((name, args, kwargs))
    return out


def profile_sumo_step(config: EnvConfig, n_decisions: int, seed: int = 0, rounds: int = 3) -> dict[str, Any]:
    """SUMO's wall time (s) for the SUMO-traffic env's recorded calls, as run and without each part
    (:data:`VARIANTS`; the fastest of ``rounds`` replays each), and each part's share of it."""
    from levelk_sumo.performance.env_runs import env_and_limit
    from levelk_sumo.performance.sumo_limit import replay_sumo_work

    config = dataclasses.replace(config, traffic="sumo")
    recorded: dict[str, Any] = {}

    def keep(recorder):
        recorded["recorder"] = recorder
        return recorder

    _, limit = env_and_limit(config, n_decisions, seed, on_recorder=keep)
    rec = recorded["recorder"]
    options = rec.bridge_options
    variants = {
        "as run": (rec.calls, options),
        "no collision detection": (rec.calls, dict(options, collisions=False)),
        "no sublane model": (rec.calls, dict(options, lateral_resolution=None)),
        "no lane changes": (_without_lane_changes(rec.calls), options),
        "no subscriptions": (rec.calls, dict(options, subscribe=False)),
    }
    wall = {
        name: min(
            replay_sumo_work(limit["sumocfg"], calls, seed=seed, bridge_options=opts)["wall_s"]
            for _ in range(rounds)
        )
        for name, (calls, opts) in variants.items()
    }
    base = wall["as run"]
    return {
        "wall_s": wall,
        "share": {name: 1.0 - wall[name] / base for name in VARIANTS[1:]},
        "decisions": n_decisions,
        "lateral_resolution": config.sumo.lateral_resolution,
    }


def format_sumo_step(profile: dict[str, Any]) -> list[str]:
    """The printout's lines: each part's share of SUMO's step."""
    parts = ", ".join(
        f"{name.removeprefix('no ')} {100 * share:.0f} %" for name, share in profile["share"].items()
    )
    return [
        f"  SUMO's step, by replaying its calls without each part: {parts}"
        f" (of {profile['wall_s']['as run']:.2f} s for {profile['decisions']} decisions)"
    ]
