"""Outcome rates over several training seeds: every seed's policy plays the same evaluation episodes
(seeds and episodes are crossed), and each rate is reported as the mean over seeds with a 95 %
percentile interval of the crossed bootstrap (:mod:`levelk_sumo.evaluation.stats`: training seeds as
whole units, one episode draw shared by all seeds), beside each seed's own rate.

The interval covers training noise (which seed) and episode noise (which episodes) together, unlike a
Wilson interval of one run, which covers episode noise only.  Every across-seed evaluation keeps its
per-episode outcomes (:func:`encode_outcomes`) so that its intervals can be computed again from the file.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.episodes import OUTCOMES, UNAVOIDABLE, EpisodeResult
from levelk_sumo.evaluation.stats import (
    CROSSED,
    crossed_bootstrap,
    interquartile_mean,
    mann_whitney,
    sign_flip_p,
)
from levelk_sumo.resources import shown_path

BOOTSTRAP_REPS = 10_000
BOOTSTRAP_SEED = 0  # the bootstrap's own RNG: the same results give the same intervals
BACKGROUND = "background_collisions"  # episodes in which two other cars touched
#: Every 0/1 quantity an across-seed estimate reports, in order.
NAMES = OUTCOMES + (UNAVOIDABLE, BACKGROUND)
#: One letter per episode: its outcome (u: a collision unavoidable at spawn), upper case where two other cars touched.
CODES = {"success": "s", "collision": "c", UNAVOIDABLE: "u", "timeout": "t"}
CODE_LEGEND = (
    "s success, c collision, u collision unavoidable at spawn, t time-out; upper case: two other cars touched"
)


def bootstrap_record(reps: int = BOOTSTRAP_REPS, rng: int = BOOTSTRAP_SEED) -> dict[str, Any]:
    """What an across-seed record says of its intervals."""
    return {"reps": reps, "rng": rng, "kind": "percentile", "resamples": CROSSED}


#: What the intervals of an across-seed evaluation made before the per-episode outcomes were kept resampled.
NESTED = (
    "training seeds, then each seed's episodes independently (recorded before per-episode outcomes were kept)"
)


def interval_label(record: Mapping[str, Any]) -> str:
    """What the intervals of an across-seed record resample, as the record says (its ``bootstrap``)."""
    b = record.get("bootstrap", {})
    reps = f"{b.get('reps', 2000):,}".replace(",", " ")
    return f"95 % percentile bootstrap over {b.get('resamples', NESTED)}, {reps} resamples"


def _check_same_episodes(results_by_seed: Mapping[int, Sequence[EpisodeResult]]) -> list[int]:
    seeds = sorted(results_by_seed)
    episodes = [tuple(r.seed for r in results_by_seed[s]) for s in seeds]
    if not seeds or any(e != episodes[0] for e in episodes):
        raise ConfigError("an across-seed estimate needs every training seed evaluated on the same episodes")
    return seeds


def _is(r: EpisodeResult, name: str) -> bool:
    if name == UNAVOIDABLE:
        return r.outcome == "collision" and r.unavoidable_at_spawn
    if name == BACKGROUND:
        return r.background_collisions > 0
    return r.outcome == name


def outcome_matrix(results_by_seed: Mapping[int, Sequence[EpisodeResult]], name: str) -> np.ndarray:
    """(n_seeds, n_episodes) 0/1 array of ``name`` (an outcome, ``UNAVOIDABLE`` or ``BACKGROUND``), seeds in
    order; every seed must have played the same episodes."""
    seeds = _check_same_episodes(results_by_seed)
    return np.array([[_is(r, name) for r in results_by_seed[s]] for s in seeds], dtype=float)


def encode_outcomes(results_by_seed: Mapping[int, Sequence[EpisodeResult]]) -> dict[str, Any]:
    """Every episode's outcome per seed, one letter each (``CODES``), episode i with seed ``first_seed + i``."""
    seeds = _check_same_episodes(results_by_seed)
    first = [r.seed for r in results_by_seed[seeds[0]]]
    if first != list(range(first[0], first[0] + len(first))):
        raise ConfigError("the per-episode codes need consecutive episode seeds")

    def code(r: EpisodeResult) -> str:
        letter = CODES[UNAVOIDABLE if _is(r, UNAVOIDABLE) else r.outcome]
        return letter.upper() if r.background_collisions > 0 else letter

    return {
        "first_seed": first[0],
        "code": CODE_LEGEND,
        "by_seed": {str(s): "".join(code(r) for r in results_by_seed[s]) for s in seeds},
    }


def decode_outcomes(episode_outcomes: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The (n_seeds, n_episodes) 0/1 array of each of ``NAMES`` from :func:`encode_outcomes`' record."""
    codes = [episode_outcomes["by_seed"][s] for s in sorted(episode_outcomes["by_seed"], key=int)]
    if len({len(c) for c in codes}) != 1:
        raise ConfigError("the seeds' per-episode codes differ in length: not the same episodes")
    letters = np.array([list(c) for c in codes])
    lower = np.char.lower(letters)
    blocks = {name: (lower == CODES[name]) for name in OUTCOMES}
    blocks["collision"] = blocks["collision"] | (lower == CODES[UNAVOIDABLE])
    blocks[UNAVOIDABLE] = lower == CODES[UNAVOIDABLE]
    blocks[BACKGROUND] = letters != lower
    return {name: blocks[name].astype(float) for name in NAMES}


def outcome_blocks(results_by_seed: Mapping[int, Sequence[EpisodeResult]]) -> dict[str, np.ndarray]:
    """The (n_seeds, n_episodes) 0/1 array of each of ``NAMES``."""
    return {name: outcome_matrix(results_by_seed, name) for name in NAMES}


def summarise_blocks(
    blocks: Mapping[str, np.ndarray],
    seeds: Sequence[int],
    reps: int = BOOTSTRAP_REPS,
    rng: int = BOOTSTRAP_SEED,
) -> dict[str, Any]:
    """Per quantity of ``NAMES``: the mean over seeds, its 95 % crossed-bootstrap interval, each seed's rate."""
    arrays = [blocks[name] for name in NAMES]
    point, lo, hi = crossed_bootstrap(arrays, lambda r: r.mean(axis=1), reps=reps, rng=rng)
    return {
        name: {
            "mean": float(point[k]),
            "ci95": [float(lo[k]), float(hi[k])],
            "per_seed": {str(s): float(x) for s, x in zip(seeds, arrays[k].mean(axis=1))},
        }
        for k, name in enumerate(NAMES)
    }


def summarise_across_seeds(
    results_by_seed: Mapping[int, Sequence[EpisodeResult]],
    reps: int = BOOTSTRAP_REPS,
    rng: int = BOOTSTRAP_SEED,
) -> dict[str, Any]:
    """Per outcome: the mean over seeds, its 95 % crossed-bootstrap interval and each seed's rate; and every
    episode's outcome per seed (``episode_outcomes``)."""
    seeds = _check_same_episodes(results_by_seed)
    return {
        "seeds": seeds,
        "episodes": len(results_by_seed[seeds[0]]),
        "bootstrap": bootstrap_record(reps, rng),
        **summarise_blocks(outcome_blocks(results_by_seed), seeds, reps, rng),
        "episode_outcomes": encode_outcomes(results_by_seed),
    }


def blocks_of_record(record: Mapping[str, Any], path: Path) -> dict[str, np.ndarray]:
    """The per-episode outcomes of an across-seed record read from ``path``; a record of counts only (made
    before the outcomes were kept) is refused by name: its design bootstrap cannot be computed."""
    if "episode_outcomes" not in record:
        raise ConfigError(
            f"{shown_path(path)} keeps counts only, no per-episode outcomes: the crossed bootstrap over seeds and "
            "shared episodes cannot be computed from it; evaluate again with `evaluate-level --seeds ...`"
        )
    return decode_outcomes(record["episode_outcomes"])


def resummarise_record(
    record: Mapping[str, Any], path: Path, reps: int = BOOTSTRAP_REPS, rng: int = BOOTSTRAP_SEED
) -> dict[str, Any]:
    """An across-seed record's estimates computed again from its per-episode outcomes (refused without them)."""
    blocks = blocks_of_record(record, path)
    return {"bootstrap": bootstrap_record(reps, rng), **summarise_blocks(blocks, record["seeds"], reps, rng)}


# ---------------------------------------------------------------------------------------------- a matrix over seeds


def matrix_statistics(
    blocks: Mapping[tuple[int, Any], Mapping[str, np.ndarray]],
    rows: Sequence[int],
    cols: Sequence[Any],
    seeds: Sequence[int],
    comparisons: Sequence[tuple[int, int, Sequence[Any]]],
    reps: int = BOOTSTRAP_REPS,
    rng: int = BOOTSTRAP_SEED,
) -> dict[str, Any]:
    """The across-seed statistics of a matrix, all from one set of crossed-bootstrap replicates.

    ``blocks[(p, e)][name]``: cell (p, e)'s (n_seeds, n_episodes) 0/1 array of each of ``NAMES``.  Returns
    ``cells`` (per cell and name: mean over seeds, 95 % interval, per-seed rates), ``row_success_iqm`` (per
    row: the IQM of success over its seed x environment scores) and ``probability_of_improvement`` (per
    ``(a, b, environments)``: P(success of row a > row b) over those environments, its interval, the
    per-seed differences of mean success in points and their exact two-sided sign-flip p).  Each replicate
    draws the training seeds once for every cell and row, so rows stay paired by training seed."""
    cells = [(p, e) for p in rows for e in cols]
    order = [(cell, name) for cell in cells for name in NAMES]
    column = {key: k for k, key in enumerate(order)}

    def success(p: int, envs: Sequence[Any]) -> list[int]:
        return [column[(p, e), "success"] for e in envs]

    def statistic(r: np.ndarray) -> np.ndarray:  # r: (b, n_seeds, n_blocks) -> (b, n_statistics)
        b = len(r)
        iqm = [interquartile_mean(r[:, :, success(p, cols)].reshape(b, -1), axis=1) for p in rows]
        better = [
            mann_whitney(r[:, :, success(a, envs)], r[:, :, success(c, envs)]) for a, c, envs in comparisons
        ]
        return np.column_stack([r.mean(axis=1), *iqm, *better])

    point, lo, hi = crossed_bootstrap([blocks[c][n] for c, n in order], statistic, reps=reps, rng=rng)
    n_blocks = len(order)
    out_cells = {
        cell: {
            name: {
                "rate": float(point[column[cell, name]]),
                "ci95": [float(lo[column[cell, name]]), float(hi[column[cell, name]])],
                "per_seed": {str(s): float(x) for s, x in zip(seeds, blocks[cell][name].mean(axis=1))},
            }
            for name in NAMES
        }
        for cell in cells
    }
    row_iqm = {
        str(p): {
            "iqm": float(point[n_blocks + i]),
            "ci95": [float(lo[n_blocks + i]), float(hi[n_blocks + i])],
        }
        for i, p in enumerate(rows)
    }
    found = []
    for j, (a, c, envs) in enumerate(comparisons):
        k = n_blocks + len(rows) + j
        d = np.mean(
            [blocks[a, e]["success"].mean(axis=1) - blocks[c, e]["success"].mean(axis=1) for e in envs],
            axis=0,
        )
        found.append(
            {
                "better": a,
                "than": c,
                "environments": list(envs),
                "probability": float(point[k]),
                "ci95": [float(lo[k]), float(hi[k])],
                "per_seed_difference": {str(s): float(100 * x) for s, x in zip(seeds, d)},
                "sign_flip_p": sign_flip_p(d),
            }
        )
    return {"cells": out_cells, "row_success_iqm": row_iqm, "probability_of_improvement": found}
