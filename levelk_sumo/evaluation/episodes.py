"""One seeded episode, and the summary of many: outcome rates with 95 % Wilson intervals.

:mod:`levelk_sumo.evaluation.fanout` runs many of them over worker processes or Ray actors.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from levelk_sumo.config import EnvConfig
from levelk_sumo.rules import curriculum_population, task_of_level

OUTCOMES = ("success", "collision", "timeout")
UNAVOIDABLE = "unavoidable_at_spawn"  # the summaries' entry of the collisions no first action avoids (part of "collision")
Z_95 = 1.959963984540054


@dataclass(frozen=True)
class EpisodeResult:
    seed: int
    outcome: str
    steps: int  # decisions
    time: float  # simulated s
    reward: float
    stopped_fraction: float = 0.0  # of the decisions, ego slower than STOPPED_SPEED at their end
    # pairs of other cars (background and blocked car) that touched during the episode; None in
    # results from before it was counted
    background_collisions: int | None = None
    # a collision within the ego's first decision that each of its 6 first actions suffers too (docs/model.md
    # section 12); results recorded before the criterion existed read as False
    unavoidable_at_spawn: bool = False


STOPPED_SPEED = 0.2  # m/s: the ego "stands" below this


def wilson_interval(k: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """95 % Wilson score interval of a rate k/n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarise(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Rates of each outcome with 95 % Wilson intervals, and mean episode figures."""
    n = len(results)
    out: dict[str, Any] = {"episodes": n}
    for name in OUTCOMES:
        k = sum(r.outcome == name for r in results)
        lo, hi = wilson_interval(k, n)
        out[name] = {"count": k, "rate": k / n if n else 0.0, "ci95": [lo, hi]}
        out[name]["mean_stopped_fraction"] = (
            float(np.mean([r.stopped_fraction for r in results if r.outcome == name])) if k else 0.0)
    k = sum(r.outcome == "collision" and r.unavoidable_at_spawn for r in results)
    lo, hi = wilson_interval(k, n)
    out[UNAVOIDABLE] = {"count": k, "rate": k / n if n else 0.0, "ci95": [lo, hi]}  # a part of the collisions
    out["mean_reward"] = float(np.mean([r.reward for r in results])) if n else 0.0
    out["mean_time"] = float(np.mean([r.time for r in results])) if n else 0.0
    if n and all(r.background_collisions is not None for r in results):
        out["background_collisions"] = background_collision_summary(results)
    return out


def background_collision_summary(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Episodes in which two other cars touched (count, rate, 95 % Wilson interval) and the pairs in all."""
    n = len(results)
    k = sum(r.background_collisions > 0 for r in results)
    lo, hi = wilson_interval(k, n)
    pairs = int(sum(r.background_collisions for r in results))
    return {"count": k, "rate": k / n, "ci95": [lo, hi], "pairs": pairs, "mean_pairs": pairs / n}


# An ego controller maps the ego observation to an action.
EgoController = Callable[[np.ndarray], int]


def rule_based_ego(config: EnvConfig) -> EnvConfig:
    """The config whose ego is driven by the level-0 rule-based driver (actions ignored)."""
    return dataclasses.replace(config, ego_driver="level0")


def evaluation_env_config(level: int, env_level: int | None, base: EnvConfig) -> EnvConfig:
    """The env a level-``level`` policy is evaluated in: its task, and the population of a
    level-``env_level`` environment (cars of levels 0..env_level; default: its own training population)."""
    population = curriculum_population(level) if env_level is None else curriculum_population(env_level + 1)
    task = dataclasses.replace(base.task, task=task_of_level(level) if level > 0 else base.task.task)
    return dataclasses.replace(base, task=task, population=population)


def run_episode(env, controller: EgoController, seed: int) -> EpisodeResult:
    """One episode of ``env`` reset with ``seed``, the ego driven by ``controller``; a controller with a
    true ``masked`` attribute (a level trained with the safety layer) is also handed the env's
    ``action_masks()`` and chooses among the allowed actions."""
    obs, info = env.reset(seed=int(seed))
    total, steps, stopped = 0.0, 0, 0
    masked = bool(getattr(controller, "masked", False))
    while True:
        action = controller(obs, env.unwrapped.action_masks()) if masked else controller(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        steps += 1
        stopped += info["ego_speed"] < STOPPED_SPEED
        if terminated or truncated:
            return EpisodeResult(seed=int(seed), outcome=info["outcome"], steps=steps, time=info["time"], reward=total,
                                 stopped_fraction=stopped / steps,
                                 background_collisions=int(info.get("background_collisions", 0)),
                                 unavoidable_at_spawn=bool(info.get("unavoidable_at_spawn", False)))


def format_summary(summary: dict[str, Any]) -> str:
    """One line per outcome: rate and 95 % interval."""
    lines = [f"episodes: {summary['episodes']}"]
    for name in OUTCOMES:
        s = summary[name]
        stood = f"; ego standing (< {STOPPED_SPEED} m/s) in {100 * s['mean_stopped_fraction']:.0f} % of their decisions" \
            if s.get("count") and "mean_stopped_fraction" in s else ""
        lines.append(f"{name:>9}: {100 * s['rate']:5.1f} %  (95 % CI {100 * s['ci95'][0]:.1f}-{100 * s['ci95'][1]:.1f} %, "
                     f"n={s['count']}{stood})")
        if name == "collision" and UNAVOIDABLE in summary:
            u = summary[UNAVOIDABLE]
            lines.append(f"{'of which unavoidable at spawn':>9}: {100 * u['rate']:.1f} %  (95 % CI {100 * u['ci95'][0]:.1f}-"
                         f"{100 * u['ci95'][1]:.1f} %, n={u['count']})")
    b = summary.get("background_collisions")
    if b is not None:
        lines.append(f"background collisions (two other cars touching): in {100 * b['rate']:.1f} % of the episodes "
                     f"(95 % CI {100 * b['ci95'][0]:.1f}-{100 * b['ci95'][1]:.1f} %, n={b['count']}), {b['pairs']} pairs in all")
    return "\n".join(lines)
