"""Statistics over training seeds, after Agarwal et al. 2021 (the ``rliable`` library).

Conventions:

- A *run* is one training seed; a *task* is one evaluation setting (an environment, a matrix cell).
  Score matrices have shape ``(n_runs, n_tasks)``.
- Episode outcomes are 0/1 per episode: one array per seed, over the same evaluation episodes.
- Intervals are bootstrap *percentile* intervals: the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2``
  quantiles (numpy's linear interpolation) of the replicated statistic; the point estimate is the
  statistic on the data as given.
- Randomness comes only from ``rng``: an int seed (default 0) or a ``np.random.Generator`` (consumed), so
  every result is reproducible. Replicates are vectorised with numpy.

Pure numpy; imports nothing from :mod:`levelk_sumo`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = [
    "Estimate",
    "Improvement",
    "interquartile_mean",
    "stratified_bootstrap_ci",
    "seed_episode_bootstrap_ci",
    "probability_of_improvement",
]

RngLike = int | np.random.Generator | np.random.SeedSequence | None

# Upper bound on the elements of one block of bootstrap samples held in memory at once.
_BLOCK_ELEMENTS = 4_000_000


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its percentile interval ``[lo, hi]``.

    ``n_seeds``: runs (training seeds) per task, the smallest where tasks differ; ``n_episodes``: episodes per
    seed, ``None`` for score matrices.
    """

    mean: float
    lo: float
    hi: float
    n_seeds: int
    n_episodes: int | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Improvement:
    """P(X > Y) averaged over tasks, with its percentile interval ``[lo, hi]``."""

    mean: float
    lo: float
    hi: float
    n_runs_x: int
    n_runs_y: int
    n_tasks: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---------------------------------------------------------------------------------------------- checks


def _rng(rng: RngLike) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    seedlike = rng is None or isinstance(rng, (int, np.integer, np.random.SeedSequence))
    if isinstance(rng, (bool, np.bool_)) or not seedlike:
        raise ValueError(
            f"rng must be an int seed, a np.random.Generator, a SeedSequence or None; got {rng!r}"
        )
    return np.random.default_rng(rng)


def _check_confidence(confidence: float) -> float:
    try:
        c = float(confidence)
    except (TypeError, ValueError):
        raise ValueError(f"confidence must be a number in (0, 1); got {confidence!r}") from None
    if not 0.0 < c < 1.0:
        raise ValueError(f"confidence must lie strictly between 0 and 1; got {confidence!r}")
    return c


def _check_reps(reps: int) -> int:
    if isinstance(reps, (bool, np.bool_)) or not isinstance(reps, (int, np.integer)) or reps < 1:
        raise ValueError(f"reps must be a positive integer; got {reps!r}")
    return int(reps)


def _as_float_array(x: Any, name: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be numeric and rectangular: {err}") from None
    if a.size == 0:
        raise ValueError(f"{name} is empty (shape {a.shape})")
    if np.isnan(a).any():
        raise ValueError(f"{name} contains NaN")
    return a


def _percentile_interval(replicates: np.ndarray, confidence: float) -> tuple[float, float]:
    alpha = 1.0 - confidence
    lo, hi = np.quantile(replicates, [alpha / 2, 1 - alpha / 2])
    return float(lo), float(hi)


# ---------------------------------------------------------------------------------------------- IQM


def interquartile_mean(x: Any, axis: int | tuple[int, ...] | None = None) -> float | np.ndarray:
    """The interquartile mean: the 25 % trimmed mean, as ``scipy.stats.trim_mean(x, 0.25, axis)``.

    Sorts along ``axis`` (``None``: the flattened array, rliable's ``aggregate_iqm``; a tuple: those axes
    pooled), drops ``int(0.25 * n)`` values from each end and averages the rest. E.g. 1..8 -> mean(3..6) = 4.5;
    five values -> mean of the middle three. Returns a float where the result is a scalar, else an array.
    """
    a = _as_float_array(x, "interquartile_mean input")
    if axis is None:
        a, axis = a.reshape(-1), 0
    elif isinstance(axis, tuple):
        if not axis or any(not -a.ndim <= ax < a.ndim for ax in axis):
            raise ValueError(f"interquartile_mean: axes {axis} invalid for an array of {a.ndim} dimension(s)")
        axes = tuple(ax % a.ndim for ax in axis)
        if len(set(axes)) != len(axes):
            raise ValueError(f"interquartile_mean: repeated axis in {axis}")
        rest = [ax for ax in range(a.ndim) if ax not in axes]
        a = np.transpose(a, rest + list(axes)).reshape([a.shape[ax] for ax in rest] + [-1])
        axis = a.ndim - 1
    elif not -a.ndim <= axis < a.ndim:
        raise ValueError(
            f"interquartile_mean: axis {axis} out of range for an array of {a.ndim} dimension(s)"
        )
    n = a.shape[axis]
    cut = int(0.25 * n)
    kept = np.take(np.sort(a, axis=axis), np.arange(cut, n - cut), axis=axis)
    out = kept.mean(axis=axis)
    return float(out) if out.ndim == 0 else out


def _batched_iqm(batch: np.ndarray) -> np.ndarray:
    return interquartile_mean(batch.reshape(len(batch), -1), axis=1)


def _batched_mean(batch: np.ndarray) -> np.ndarray:
    return batch.reshape(len(batch), -1).mean(axis=1)


def _batched_median(batch: np.ndarray) -> np.ndarray:
    return np.median(batch.reshape(len(batch), -1), axis=1)


# Statistics known to pool all scores, with their vectorised form over a leading replicate axis.
_KNOWN_BATCHED: tuple[tuple[Callable[..., Any], Callable[[np.ndarray], np.ndarray]], ...] = (
    (interquartile_mean, _batched_iqm),
    (np.mean, _batched_mean),
    (np.median, _batched_median),
)


def _known_batched(statistic: Callable[..., Any]) -> Callable[[np.ndarray], np.ndarray] | None:
    return next((fast for known, fast in _KNOWN_BATCHED if known is statistic), None)


# ---------------------------------------------------------------------------------------------- bootstrap


def _strata(scores: Any) -> list[np.ndarray]:
    """Per-task arrays of shape (n_runs_k, ...) from a (runs x tasks) matrix or a list over tasks."""
    if isinstance(scores, np.ndarray) or not isinstance(scores, (list, tuple)):
        m = _as_float_array(scores, "scores")
        if m.ndim != 2:
            raise ValueError(
                f"scores must be a 2-D (n_runs, n_tasks) array or a list over tasks; got shape {m.shape}"
            )
        return [m[:, k] for k in range(m.shape[1])]
    if len(scores) == 0:
        raise ValueError("scores is an empty list of tasks")
    strata = []
    for k, s in enumerate(scores):
        a = _as_float_array(s, f"scores[{k}]")
        if a.ndim == 0:
            raise ValueError(f"scores[{k}] must have a leading runs axis; got a scalar")
        strata.append(a)
    if len({a.shape[1:] for a in strata}) > 1:
        raise ValueError(f"tasks differ in their per-run shape: {sorted({a.shape[1:] for a in strata})}")
    return strata


def stratified_bootstrap_ci(
    scores: np.ndarray | Sequence[np.ndarray],
    statistic: Callable[[Any], Any] = interquartile_mean,
    reps: int = 2000,
    confidence: float = 0.95,
    rng: RngLike = 0,
    *,
    batched: bool = False,
) -> Estimate:
    """Point estimate and percentile interval of ``statistic`` under a bootstrap stratified by task.

    ``scores``: a ``(n_runs, n_tasks)`` array, or a list over tasks of arrays ``(n_runs_k, ...)``. Each replicate
    resamples runs with replacement, independently within each task, keeping each task's run count.
    ``statistic`` receives the resampled ``(n_runs, n_tasks, ...)`` matrix (a list over tasks of
    ``(n_runs_k, ...)`` arrays where run counts differ) and returns a scalar. With ``batched=True`` it instead
    receives all replicates of a block at once, with a leading replicate axis, and returns one value per
    replicate. ``interquartile_mean``, ``np.mean`` and ``np.median`` (all scores pooled) are vectorised
    automatically; other statistics are called once per replicate unless batched.
    """
    strata = _strata(scores)
    reps, confidence, gen = _check_reps(reps), _check_confidence(confidence), _rng(rng)
    runs = [len(a) for a in strata]
    uniform = len(set(runs)) == 1
    fast = None if batched else _known_batched(statistic)

    def matrix(
        parts: list[np.ndarray], axis: int
    ) -> Any:  # the statistic's input: stacked, or a list if ragged
        return np.stack(parts, axis=axis) if uniform else list(parts)

    def pooled(parts: list[np.ndarray]) -> np.ndarray:  # (b, all scores of a replicate) for a known statistic
        return np.concatenate([p.reshape(len(p), -1) for p in parts], axis=1)

    if batched:  # the data as a block of one replicate
        point = np.asarray(statistic(matrix([a[None] for a in strata], 2)), dtype=float)
        if point.shape != (1,):
            raise ValueError(
                f"batched statistic must give one scalar per replicate, shape (1,); got {point.shape}"
            )
        point = point[0]
    elif fast is not None:
        point = fast(pooled([a[None] for a in strata]))[0]
    else:
        point = np.asarray(statistic(matrix(strata, 1)), dtype=float)
        if point.ndim != 0:
            raise ValueError(f"statistic must return a scalar; got shape {point.shape}")

    per_rep = sum(a.size for a in strata)
    block = max(1, min(reps, _BLOCK_ELEMENTS // per_rep))
    values = np.empty(reps)
    for start in range(0, reps, block):
        b = min(block, reps - start)
        parts = [a[gen.integers(0, len(a), size=(b, len(a)))] for a in strata]  # (b, n_runs_k, ...)
        if batched:
            out = np.asarray(statistic(matrix(parts, 2)), dtype=float)
        elif fast is not None:
            out = fast(pooled(parts))
        else:
            out = np.array([statistic(matrix([p[r] for p in parts], 1)) for r in range(b)], dtype=float)
        if out.shape != (b,):
            raise ValueError(f"statistic must give one scalar per replicate, shape ({b},); got {out.shape}")
        values[start : start + b] = out
    lo, hi = _percentile_interval(values, confidence)
    return Estimate(float(point), lo, hi, n_seeds=min(runs), n_episodes=None)


def seed_episode_bootstrap_ci(
    outcomes_per_seed: Sequence[Any] | np.ndarray,
    reps: int = 2000,
    confidence: float = 0.95,
    rng: RngLike = 0,
) -> Estimate:
    """Mean success rate over seeds, with a two-level bootstrap interval.

    ``outcomes_per_seed``: one 0/1 array per seed over the same evaluation episodes (or a
    ``(n_seeds, n_episodes)`` array); all seeds must have the same episode count. Estimate: the mean over seeds
    of each seed's success rate. Each replicate resamples seeds with replacement, then the episodes of each
    chosen seed with replacement (seeds are the strata of the inner resampling). The inner resampling is drawn
    exactly, as Binomial(n_episodes, seed rate) / n_episodes, the law of the mean of resampled 0/1 episodes.
    """
    if isinstance(outcomes_per_seed, np.ndarray):
        if outcomes_per_seed.ndim != 2:
            raise ValueError(
                "outcomes_per_seed as an array must be 2-D (n_seeds, n_episodes); "
                f"got shape {outcomes_per_seed.shape}"
            )
        seeds = list(outcomes_per_seed)
    elif isinstance(outcomes_per_seed, (list, tuple)):
        seeds = list(outcomes_per_seed)
    else:
        raise ValueError(
            f"outcomes_per_seed must be a list of per-seed 0/1 arrays; got {type(outcomes_per_seed).__name__}"
        )
    if not seeds:
        raise ValueError("outcomes_per_seed is empty: no seeds")
    arrays = []
    for s, o in enumerate(seeds):
        a = _as_float_array(o, f"outcomes_per_seed[{s}]")
        if a.ndim != 1:
            raise ValueError(f"outcomes_per_seed[{s}] must be 1-D over episodes; got shape {a.shape}")
        if not np.isin(a, (0.0, 1.0)).all():
            raise ValueError(f"outcomes_per_seed[{s}] must hold only 0/1 outcomes")
        arrays.append(a)
    counts = sorted({len(a) for a in arrays})
    if len(counts) > 1:
        raise ValueError(
            f"seeds differ in their episode count ({counts}); they must share the same evaluation episodes"
        )
    reps, confidence, gen = _check_reps(reps), _check_confidence(confidence), _rng(rng)
    n_seeds, n_episodes = len(arrays), counts[0]
    rates = np.array([a.mean() for a in arrays])
    chosen = gen.integers(0, n_seeds, size=(reps, n_seeds))
    successes = gen.binomial(n_episodes, rates[chosen])
    values = successes.mean(axis=1) / n_episodes
    lo, hi = _percentile_interval(values, confidence)
    return Estimate(float(rates.mean()), lo, hi, n_seeds=n_seeds, n_episodes=n_episodes)


# ---------------------------------------------------------------------------------------------- P(X > Y)


def _score_matrix(a: Any, name: str) -> np.ndarray:
    m = _as_float_array(a, name)
    if m.ndim != 2:
        raise ValueError(f"{name} must be 2-D (n_runs, n_tasks); got shape {m.shape}")
    return m


def _multinomial_counts(gen: np.random.Generator, n: int, reps: int) -> np.ndarray:
    """How often each of n runs is drawn when n are drawn with replacement, per replicate: (reps, n)."""
    idx = gen.integers(0, n, size=(reps, n)) + n * np.arange(reps)[:, None]
    return np.bincount(idx.ravel(), minlength=reps * n).reshape(reps, n)


def probability_of_improvement(
    x: np.ndarray,
    y: np.ndarray,
    reps: int = 2000,
    confidence: float = 0.95,
    rng: RngLike = 0,
) -> Improvement:
    """P(X > Y), rliable's probability of improvement, with a stratified bootstrap interval.

    ``x``: ``(n_runs_x, n_tasks)``, ``y``: ``(n_runs_y, n_tasks)``. Per task, the Mann-Whitney probability that a
    random run of X beats a random run of Y, ties counting 1/2; then the mean over tasks. Each replicate
    resamples the runs of x and, independently, those of y, with replacement within each task.
    """
    x, y = _score_matrix(x, "x"), _score_matrix(y, "y")
    if x.shape[1] != y.shape[1]:
        raise ValueError(
            f"x and y must have the same number of tasks; x has {x.shape[1]}, y has {y.shape[1]}"
        )
    reps, confidence, gen = _check_reps(reps), _check_confidence(confidence), _rng(rng)
    (nx, n_tasks), ny = x.shape, y.shape[0]
    # wins[k, i, j]: 1 if run i of X beats run j of Y on task k, 1/2 on a tie, else 0
    wins = ((x.T[:, :, None] > y.T[:, None, :]) + 0.5 * (x.T[:, :, None] == y.T[:, None, :])).astype(float)
    point = float(wins.mean(axis=(1, 2)).mean())
    values = np.zeros(reps)
    block = max(1, min(reps, _BLOCK_ELEMENTS // (nx + ny + nx * ny)))
    for k in range(n_tasks):
        for start in range(0, reps, block):
            b = min(block, reps - start)
            wx, wy = _multinomial_counts(gen, nx, b), _multinomial_counts(gen, ny, b)
            values[start : start + b] += np.einsum("ri,ij,rj->r", wx, wins[k], wy) / (nx * ny)
    values /= n_tasks
    lo, hi = _percentile_interval(values, confidence)
    return Improvement(point, lo, hi, n_runs_x=nx, n_runs_y=ny, n_tasks=n_tasks)
