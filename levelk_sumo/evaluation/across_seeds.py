"""Outcome rates over several training seeds: every seed's policy plays the same evaluation
episodes, and each rate is reported as the mean over seeds with a 95 % stratified bootstrap
interval over seeds and episodes (:mod:`levelk_sumo.evaluation.stats`), beside each seed's own rate
and the interquartile mean of the per-seed rates.

The interval covers training noise (which seed) and episode noise (which episodes) together,
unlike a Wilson interval of one run, which covers episode noise only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.episodes import OUTCOMES, UNAVOIDABLE, EpisodeResult
from levelk_sumo.evaluation.stats import (
    interquartile_mean,
    probability_of_improvement,
    seed_episode_bootstrap_ci,
)

BOOTSTRAP_REPS = 2000
BOOTSTRAP_SEED = 0  # the bootstrap's own RNG: the same results give the same intervals


def outcome_matrix(results_by_seed: Mapping[int, Sequence[EpisodeResult]], outcome: str) -> np.ndarray:
    """(n_seeds, n_episodes) 0/1 array of ``outcome`` (or of ``UNAVOIDABLE``, the collisions unavoidable at
    spawn); every seed must have played the same episodes."""
    seeds = sorted(results_by_seed)
    episodes = [tuple(r.seed for r in results_by_seed[s]) for s in seeds]
    if not seeds or any(e != episodes[0] for e in episodes):
        raise ConfigError("an across-seed estimate needs every training seed evaluated on the same episodes")
    if outcome == UNAVOIDABLE:
        return np.array(
            [
                [r.outcome == "collision" and r.unavoidable_at_spawn for r in results_by_seed[s]]
                for s in seeds
            ],
            dtype=float,
        )
    return np.array([[r.outcome == outcome for r in results_by_seed[s]] for s in seeds], dtype=float)


def summarise_across_seeds(
    results_by_seed: Mapping[int, Sequence[EpisodeResult]],
    reps: int = BOOTSTRAP_REPS,
    rng: int = BOOTSTRAP_SEED,
) -> dict[str, Any]:
    """Per outcome: mean over seeds, 95 % CI over seeds and episodes, IQM of the seeds' rates, each seed's rate."""
    seeds = sorted(results_by_seed)
    out: dict[str, Any] = {
        "seeds": seeds,
        "episodes": len(results_by_seed[seeds[0]]) if seeds else 0,
        "bootstrap": {
            "reps": reps,
            "rng": rng,
            "kind": "stratified over seeds, then episodes within each seed",
        },
    }
    for name in OUTCOMES + (UNAVOIDABLE,):
        matrix = outcome_matrix(results_by_seed, name)
        est = seed_episode_bootstrap_ci(list(matrix), reps=reps, rng=rng)
        per_seed = matrix.mean(axis=1)
        out[name] = {
            "mean": est.mean,
            "ci95": [est.lo, est.hi],
            "iqm": float(interquartile_mean(per_seed)),
            "per_seed": {str(s): float(r) for s, r in zip(seeds, per_seed)},
        }
    # the episodes in which two other cars touched
    matrix = np.array([[r.background_collisions > 0 for r in results_by_seed[s]] for s in seeds], dtype=float)
    est = seed_episode_bootstrap_ci(list(matrix), reps=reps, rng=rng)
    per_seed = matrix.mean(axis=1)
    out["background_collisions"] = {
        "mean": est.mean,
        "ci95": [est.lo, est.hi],
        "iqm": float(interquartile_mean(per_seed)),
        "per_seed": {str(s): float(r) for s, r in zip(seeds, per_seed)},
    }
    return out


def improvement(
    x_rates: np.ndarray, y_rates: np.ndarray, reps: int = BOOTSTRAP_REPS, rng: int = BOOTSTRAP_SEED
) -> dict[str, float]:
    """P(X > Y) of two policies' success rates, (n_seeds, n_tasks) each (tasks: e.g. environments),
    with its 95 % stratified bootstrap interval."""
    est = probability_of_improvement(
        np.asarray(x_rates, dtype=float), np.asarray(y_rates, dtype=float), reps=reps, rng=rng
    )
    return {"probability": est.mean, "ci95": [est.lo, est.hi]}
