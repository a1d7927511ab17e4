"""One seeded episode, and the summary of many: outcome rates with 95 % Wilson intervals.

:mod:`levelk_sumo.evaluation.fanout` runs many of them over worker processes or Ray actors.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from levelk_sumo.config import EnvConfig
from levelk_sumo.rules import curriculum_population, require_own_population, task_of_level

OUTCOMES = ("success", "collision", "timeout")
UNAVOIDABLE = "unavoidable_at_spawn"  # the summaries' entry of the collisions no first action avoids (part of "collision")
Z_95 = 1.959963984540054
FAULT_NOT_RECORDED = "not_recorded"  # an episode's collision_fault in records from before the fault classes


@dataclass(frozen=True)
class EpisodeResult:
    seed: int
    outcome: str
    steps: int  # decisions
    time: float  # simulated s
    reward: float
    stopped_fraction: float  # of the decisions, ego slower than STOPPED_SPEED at their end
    background_collisions: int  # pairs of other cars (background and blocked car) that touched in the episode
    # a collision within the ego's first decision that each of its 6 first actions suffers too (docs/model.md
    # section 12)
    unavoidable_at_spawn: bool
    # those pairs by cause (levelk_sumo.sim.contacts.CAUSES, every cause a key, in its order); None: not recorded
    # (records of schema version 0 may lack them)
    background_contact_causes: dict[str, int] | None = None
    # SUMO traffic only: the counts of the env's ``sumo_cross_check`` at the episode's end (pairs SUMO reported,
    # sumo_only, footprint_only: numbers of pairs; ego_reported); None: not recorded (paper traffic)
    sumo_cross_check: dict[str, Any] | None = None
    # the fault class of the ego's collision (levelk_sumo.sim.fault.FAULTS), None without one;
    # FAULT_NOT_RECORDED in records made before the classes were recorded
    collision_fault: str | None = FAULT_NOT_RECORDED
    # safety.mode shield only: did the ego's fail-safe manoeuvre from the spawn pass the shield's check? None:
    # no shield (or not recorded)
    shield_start_verified: bool | None = None
    # safety.mode shield only: the assumption the ego's ego-at-fault collision breaks
    # (levelk_sumo.sim.shield.BREACHES); None without one (or not recorded)
    shield_breach: str | None = None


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
            float(np.mean([r.stopped_fraction for r in results if r.outcome == name])) if k else 0.0
        )
    k = sum(r.outcome == "collision" and r.unavoidable_at_spawn for r in results)
    lo, hi = wilson_interval(k, n)
    out[UNAVOIDABLE] = {"count": k, "rate": k / n if n else 0.0, "ci95": [lo, hi]}  # a part of the collisions
    out["mean_reward"] = float(np.mean([r.reward for r in results])) if n else 0.0
    out["mean_time"] = float(np.mean([r.time for r in results])) if n else 0.0
    out["background_collisions"] = background_collision_summary(results)
    if n and all(r.background_contact_causes is not None for r in results):
        out["background_contact_causes"] = contact_cause_summary(results)
    if n and all(r.sumo_cross_check is not None for r in results):
        out["sumo_cross_check"] = cross_check_summary(results)
    if n and faults_recorded(results):
        out["collision_faults"] = fault_summary(results)
    if n and all(r.shield_start_verified is not None for r in results):
        out["shield_starts"] = shield_start_summary(results)
    return out


def shield_start_summary(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """The shielded episodes whose ego had no verified fail-safe manoeuvre from the spawn (count, rate, 95 %
    Wilson interval), and how many of them ended in a collision the ego caused (``ego_at_fault``)."""
    n = len(results)
    unverified = [r for r in results if not r.shield_start_verified]
    k = len(unverified)
    return {
        "unverified": {"count": k, "rate": k / n, "ci95": list(wilson_interval(k, n))},
        "ego_at_fault_after_unverified": sum(
            r.outcome == "collision" and r.collision_fault == "ego_at_fault" for r in unverified
        ),
        "ego_at_fault_breaches": breach_counts(results),
    }


def breach_counts(results: Sequence[EpisodeResult]) -> dict[str, int]:
    """The ego-at-fault collisions of shielded episodes per assumption they break
    (:data:`~levelk_sumo.sim.shield.BREACHES`, every one a key in its order; "not_recorded": records
    from before the breaches were recorded)."""
    from levelk_sumo.sim.shield import (
        BREACHES,  # here: the sim package loads numba, which --help does without
    )

    ego = [r for r in results if r.outcome == "collision" and r.collision_fault == "ego_at_fault"]
    counts = {b: sum(r.shield_breach == b for r in ego) for b in BREACHES}
    missing = sum(r.shield_breach is None for r in ego)
    return counts | ({FAULT_NOT_RECORDED: missing} if missing else {})


def faults_recorded(results: Sequence[EpisodeResult]) -> bool:
    """Does every collision among ``results`` have its fault class (records from before the classes lack them)?"""
    return all(
        r.collision_fault not in (None, FAULT_NOT_RECORDED) for r in results if r.outcome == "collision"
    ) and all(r.collision_fault != FAULT_NOT_RECORDED for r in results)


def fault_summary(results: Sequence[EpisodeResult]) -> dict[str, dict[str, Any]]:
    """Per fault class of the ego's collisions (every class of :data:`~levelk_sumo.sim.fault.FAULTS`, in
    its order): the episodes whose collision has it (count, rate over all episodes, 95 % Wilson interval)."""
    from levelk_sumo.sim.fault import FAULTS  # here: the sim package loads numba, which --help does without

    n = len(results)
    out = {}
    for fault in FAULTS:
        k = sum(r.outcome == "collision" and r.collision_fault == fault for r in results)
        out[fault] = {"count": k, "rate": k / n, "ci95": list(wilson_interval(k, n))}
    return out


def background_collision_summary(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Episodes in which two other cars touched (count, rate, 95 % Wilson interval) and the pairs in all."""
    n = len(results)
    k = sum(r.background_collisions > 0 for r in results)
    lo, hi = wilson_interval(k, n)
    pairs = int(sum(r.background_collisions for r in results))
    return {
        "count": k,
        "rate": k / n if n else 0.0,
        "ci95": [lo, hi],
        "pairs": pairs,
        "mean_pairs": pairs / max(1, n),
    }


def contact_cause_summary(results: Sequence[EpisodeResult]) -> dict[str, dict[str, Any]]:
    """Per cause of contact between two other cars (every cause of :data:`CAUSES`, in its order): the pairs
    with that cause in all, the episodes with at least one (count, rate, 95 % Wilson interval)."""
    from levelk_sumo.sim.contacts import (
        CAUSES,  # here: the sim package loads numba, which --help does without
    )

    n = len(results)
    out = {}
    for cause in CAUSES:
        counts = [int(r.background_contact_causes.get(cause, 0)) for r in results]
        k = sum(c > 0 for c in counts)
        lo, hi = wilson_interval(k, n)
        out[cause] = {"pairs": sum(counts), "episodes": k, "rate": k / n, "ci95": [lo, hi]}
    return out


def cross_check_summary(results: Sequence[EpisodeResult]) -> dict[str, int]:
    """SUMO's collision reports beside the footprints, summed over the episodes: the pairs SUMO
    reported, those only SUMO reported, those only the footprints saw; the episodes with such a pair
    (``episodes_with_disagreement``), those in which SUMO reported the ego, and those in which SUMO's
    report of the ego and the episode's outcome (a collision or not) differ (``ego_disagreements``)."""
    checks = [(r.sumo_cross_check, r.outcome == "collision") for r in results]
    return {
        "pairs": sum(int(c["pairs"]) for c, _ in checks),
        "sumo_only": sum(int(c["sumo_only"]) for c, _ in checks),
        "footprint_only": sum(int(c["footprint_only"]) for c, _ in checks),
        "episodes_with_disagreement": sum(bool(c["sumo_only"] or c["footprint_only"]) for c, _ in checks),
        "ego_reported": sum(bool(c["ego_reported"]) for c, _ in checks),
        "ego_disagreements": sum(bool(c["ego_reported"]) != collided for c, collided in checks),
    }


def fault_sentence(faults: dict[str, dict[str, Any]]) -> str:
    """:func:`fault_summary`'s counts in words."""
    return "collisions by fault: " + ", ".join(
        f"{name.replace('_', ' ')} {f['count']}" for name, f in faults.items()
    )


def shield_start_sentence(starts: dict[str, Any]) -> str:
    """:func:`shield_start_summary` in words."""
    u = starts["unverified"]
    broken = [f"{b.replace('_', ' ')} {k}" for b, k in starts.get("ego_at_fault_breaches", {}).items() if k]
    return (
        f"shield: no verified fail-safe from the spawn in {u['count']} episodes ({100 * u['rate']:.1f} %), "
        f"{starts['ego_at_fault_after_unverified']} of them ending with the ego at fault"
        + (f"; ego-at-fault collisions by the assumption they break: {', '.join(broken)}" if broken else "")
    )


def cross_check_sentence(totals: dict[str, int]) -> str:
    """:func:`cross_check_summary`'s ``totals`` in words."""
    return (
        f"SUMO's collision reports beside the footprints: {totals['pairs']} pairs reported, "
        f"{totals['sumo_only']} by SUMO only, {totals['footprint_only']} by the footprints only "
        f"({totals['episodes_with_disagreement']} episodes disagree); SUMO reported the ego in "
        f"{totals['ego_reported']} episodes ({totals['ego_disagreements']} unlike their outcome)"
    )


def cross_check_counts(check: dict[str, Any]) -> dict[str, Any]:
    """The counts of an env's ``info["sumo_cross_check"]`` (its pair lists as their lengths)."""
    return {
        "pairs": int(check["pairs"]),
        "sumo_only": len(check["sumo_only"]),
        "footprint_only": len(check["footprint_only"]),
        "ego_reported": bool(check["ego_reported"]),
    }


# An ego controller maps the ego observation to an action.
EgoController = Callable[[np.ndarray], int]


def rule_based_ego(config: EnvConfig) -> EnvConfig:
    """The config whose ego is driven by the level-0 rule-based driver (actions ignored)."""
    return dataclasses.replace(config, ego_driver="level0")


def population_level(level: int, env_level: int | None) -> int:
    """The curriculum level whose training population a level-``level`` policy meets in a level-``env_level``
    environment (cars of levels 0..env_level; default: its own training population)."""
    return level if env_level is None else env_level + 1


def evaluation_env_config(level: int, env_level: int | None, base: EnvConfig) -> EnvConfig:
    """The env a level-``level`` policy is evaluated in: its task, and the population of a
    level-``env_level`` environment (:func:`population_level`)."""
    population = curriculum_population(population_level(level, env_level))
    task = dataclasses.replace(base.task, task=task_of_level(level) if level > 0 else base.task.task)
    return dataclasses.replace(base, task=task, population=population)


def own_population_config(level: int, env_level: int | None, base: EnvConfig, what: str) -> EnvConfig:
    """:func:`evaluation_env_config`, for ``what`` (a command) that puts the level in a curriculum population:
    a ``base`` that sets another population (a config file's) is refused by name, not dropped."""
    require_own_population(base.population, population_level(level, env_level), what)
    return evaluation_env_config(level, env_level, base)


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
            causes = info.get("background_contact_causes")
            check = info.get("sumo_cross_check")
            return EpisodeResult(
                seed=int(seed),
                outcome=info["outcome"],
                steps=steps,
                time=info["time"],
                reward=total,
                stopped_fraction=stopped / steps,
                background_collisions=int(info.get("background_collisions", 0)),
                unavoidable_at_spawn=bool(info.get("unavoidable_at_spawn", False)),
                background_contact_causes=None if causes is None else {c: int(k) for c, k in causes.items()},
                sumo_cross_check=None if check is None else cross_check_counts(check),
                collision_fault=info.get("collision_fault", FAULT_NOT_RECORDED)
                if info["outcome"] == "collision"
                else None,
                shield_start_verified=info.get("shield_start_verified"),
                shield_breach=info.get("shield_breach"),
            )


def format_summary(summary: dict[str, Any]) -> str:
    """One line per outcome: rate and 95 % interval; then, where the summary has them, the background
    collisions, their causes (the causes seen, most episodes first) and SUMO's cross-check."""
    lines = [f"episodes: {summary['episodes']}"]
    for name in OUTCOMES:
        s = summary[name]
        stood = (
            f"; ego standing (< {STOPPED_SPEED} m/s) in {100 * s['mean_stopped_fraction']:.0f} % of their decisions"
            if s.get("count") and "mean_stopped_fraction" in s
            else ""
        )
        lines.append(
            f"{name:>9}: {100 * s['rate']:5.1f} %  (95 % CI {100 * s['ci95'][0]:.1f}-{100 * s['ci95'][1]:.1f} %, "
            f"n={s['count']}{stood})"
        )
        if name == "collision":
            u = summary[UNAVOIDABLE]
            lines.append(
                f"{'of which unavoidable at spawn':>9}: {100 * u['rate']:.1f} %  (95 % CI {100 * u['ci95'][0]:.1f}-"
                f"{100 * u['ci95'][1]:.1f} %, n={u['count']})"
            )
    b = summary["background_collisions"]
    lines.append(
        f"background collisions (two other cars touching): in {100 * b['rate']:.1f} % of the episodes "
        f"(95 % CI {100 * b['ci95'][0]:.1f}-{100 * b['ci95'][1]:.1f} %, n={b['count']}), {b['pairs']} pairs in all"
    )
    causes = summary.get("background_contact_causes")
    if causes is not None:
        ranked = sorted(
            (c for c in causes.items() if c[1]["pairs"]), key=lambda c: -c[1]["episodes"]
        )  # ties: CAUSES order
        seen = [
            f"{name} {c['episodes']} episode{'s' if c['episodes'] != 1 else ''} ({c['pairs']} pair{'s' if c['pairs'] != 1 else ''})"
            for name, c in ranked
        ]
        lines.append(f"background contacts by cause: {', '.join(seen) if seen else 'none'}")
    for key, sentence in (
        ("collision_faults", fault_sentence),
        ("shield_starts", shield_start_sentence),
        ("sumo_cross_check", cross_check_sentence),
    ):
        if summary.get(key) is not None:
            lines.append(sentence(summary[key]))
    return "\n".join(lines)
