"""How much of a policy's failure could any driver avoid?  (``python -m levelk_sumo.cli headroom``)

For each seeded episode the policy fails, perturbed copies of the policy replay the same
episode (same seed: the same traffic until the ego acts differently): at every decision,
with probability ``eps``, a random action or the previous one replaces the policy's.  A
failure is *avoidable* if some perturbed rollout succeeds.  Failures no rollout turns into
a success are a lower bound on what the scenario itself costs (spawned into a trap, hit
before the first decision matters); the rest is what a better policy could still gain.
"""

from __future__ import annotations

import collections
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from levelk_sumo.evaluation.episodes import wilson_interval

EPSILONS = (0.1, 0.25, 0.5, 1.0)  # perturbation strengths, cycled over the rollouts of a seed


@dataclass(frozen=True)
class SeedVerdict:
    seed: int
    outcome: str  # the policy's own outcome
    avoidable: bool | None  # None when the policy succeeded
    rollouts: int  # perturbed rollouts played (up to the first success)


def play(env, policy: Callable[[np.ndarray], int], seed: int, eps: float, rng: np.random.Generator) -> str:
    """One episode of ``policy`` with seed ``seed``, each action replaced with probability ``eps``."""
    obs, info = env.reset(seed=int(seed))
    previous = 0
    masked = bool(getattr(policy, "masked", False))  # a level trained with the safety layer acts on its masks
    while True:
        action = policy(obs, env.unwrapped.action_masks()) if masked else policy(obs)
        if eps > 0 and rng.random() < eps:
            action = int(rng.integers(env.action_space.n)) if rng.random() < 0.5 else previous
        previous = int(action)
        obs, _, terminated, truncated, info = env.step(previous)
        if terminated or truncated:
            return info["outcome"]


def judge_seed(env, policy, seed: int, rollouts: int, rng: np.random.Generator) -> SeedVerdict:
    outcome = play(env, policy, seed, 0.0, rng)
    if outcome == "success":
        return SeedVerdict(seed, outcome, None, 0)
    for k in range(rollouts):
        if play(env, policy, seed, EPSILONS[k % len(EPSILONS)], rng) == "success":
            return SeedVerdict(seed, outcome, True, k + 1)
    return SeedVerdict(seed, outcome, False, rollouts)


def headroom(env, policy, seeds, rollouts: int = 60, search_seed: int = 0, say=print) -> dict:
    """Verdicts over ``seeds`` and their summary: success rate, and how many failures are avoidable."""
    rng = np.random.default_rng(search_seed)
    verdicts, t0 = [], time.perf_counter()
    for seed in seeds:
        verdicts.append(judge_seed(env, policy, seed, rollouts, rng))
        v = verdicts[-1]
        if v.avoidable is not None:
            say(
                f"seed {v.seed}: {v.outcome}, {'avoidable after' if v.avoidable else 'no success in'} {v.rollouts} rollouts"
                f" ({time.perf_counter() - t0:.0f} s)"
            )
    n = len(verdicts)
    counts = collections.Counter((v.outcome, v.avoidable) for v in verdicts)
    unavoidable = sum(1 for v in verdicts if v.avoidable is False)
    return {
        "episodes": n,
        "rollouts_per_failure": rollouts,
        "success": counts["success", None] / n,
        "failures": {
            f"{o} ({'avoidable' if a else 'none found'})": c
            for (o, a), c in sorted(counts.items(), key=str)
            if a is not None
        },
        "unavoidable_rate": unavoidable / n,
        "unavoidable_ci95": list(wilson_interval(unavoidable, n)),
        "reachable_success_bound": 1 - unavoidable / n,
        "verdicts": [v.__dict__ for v in verdicts],
    }
