"""Statistics over training seeds in the evaluation's design: seeds crossed with shared episodes.

The design:

- A *seed* is one training seed (one independent curriculum). Every seed's policy plays the same
  evaluation episodes, so seeds and episodes are *crossed*: outcome ``y[s, j]`` of seed ``s`` in episode
  ``j``. A *block* is one set of shared episodes (a matrix cell, one outcome of it, a level's own
  evaluation): an ``(n_seeds, n_episodes)`` array of 0/1 outcomes. Different blocks hold different episodes.
- The *crossed bootstrap* (:func:`crossed_replicates`) resamples both factors as the design has them:
  each replicate draws ``n_seeds`` training seeds with replacement, as whole units and the same seeds in
  every block (so a statistic over several blocks, e.g. a row of the matrix, keeps each seed's scores
  together, and two levels stay paired by training seed), and, in each block, ``n_episodes`` episodes with
  replacement, one draw shared by all seeds. The episode draw is made exactly as multinomial counts of the
  block's distinct outcome patterns across seeds (the law of resampling whole episodes), block by block
  independently; a statistic may combine blocks but never two outcomes of one cell drawn as two blocks.
- Intervals are bootstrap *percentile* intervals: the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2``
  quantiles (numpy's linear interpolation) of the replicated statistic; the point estimate is the
  statistic on the data as given. With few seeds a percentile interval cannot reach beyond the range of the
  seeds' own scores and undercovers where the seeds differ much (docs/statistics.md); the verdicts use the
  exact tests below.
- Tests over training seeds are exact *sign-flip* tests (:func:`sign_flip_p`): per-seed differences of
  two paired levels (or of a level and a threshold), all ``2**n`` sign assignments enumerated. They take the
  evaluated episodes as fixed. The smallest attainable p is ``2**-n`` one-sided, ``2**(1 - n)`` two-sided.
- Randomness comes only from ``rng``: an int seed (default 0) or a ``np.random.Generator`` (consumed), so
  every result is reproducible. Replicates are vectorised with numpy, block-wise in memory.

Pure numpy; imports nothing from :mod:`levelk_sumo`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass
from statistics import NormalDist
from typing import Any

import numpy as np

__all__ = [
    "CROSSED",
    "Estimate",
    "crossed_bootstrap",
    "crossed_mean_ci",
    "crossed_replicates",
    "interquartile_mean",
    "mann_whitney",
    "probability_of_improvement",
    "seeds_needed",
    "sign_flip_p",
    "tost_p",
]

RngLike = int | np.random.Generator | np.random.SeedSequence | None

#: What the crossed bootstrap resamples, as the intervals' labels say it.
CROSSED = "training seeds (whole units) and shared episodes (one draw for all seeds)"

# Upper bound on the elements of one block of replicates held in memory at once.
_BLOCK_ELEMENTS = 4_000_000
# Sign-flip tests enumerate every assignment up to this many seeds (2**20 assignments).
_EXACT_SEEDS = 20


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its percentile interval ``[lo, hi]``; ``n_seeds`` training seeds, ``n_episodes``
    shared episodes per seed."""

    mean: float
    lo: float
    hi: float
    n_seeds: int
    n_episodes: int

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


def _percentile_interval(replicates: np.ndarray, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    """Elementwise percentile interval over the leading replicate axis."""
    alpha = 1.0 - confidence
    lo, hi = np.quantile(replicates, [alpha / 2, 1 - alpha / 2], axis=0)
    return lo, hi


# ---------------------------------------------------------------------------------------------- IQM


def interquartile_mean(x: Any, axis: int | None = None) -> float | np.ndarray:
    """The interquartile mean: the 25 % trimmed mean, as ``scipy.stats.trim_mean(x, 0.25, axis)``.

    Sorts along ``axis`` (``None``: the flattened array, rliable's ``aggregate_iqm``), drops ``int(0.25 * n)``
    values from each end and averages the rest. E.g. 1..8 -> mean(3..6) = 4.5; five values -> mean of the
    middle three; three values -> their mean (nothing trimmed). A float where the result is a scalar.
    """
    a = _as_float_array(x, "interquartile_mean input")
    if axis is None:
        a, axis = a.reshape(-1), 0
    elif not -a.ndim <= axis < a.ndim:
        raise ValueError(
            f"interquartile_mean: axis {axis} out of range for an array of {a.ndim} dimension(s)"
        )
    n = a.shape[axis]
    cut = int(0.25 * n)
    kept = np.take(np.sort(a, axis=axis), np.arange(cut, n - cut), axis=axis)
    out = kept.mean(axis=axis)
    return float(out) if out.ndim == 0 else out


# ---------------------------------------------------------------------------------------------- crossed bootstrap


def _blocks(blocks: Sequence[Any]) -> list[np.ndarray]:
    """Each block as a (n_seeds, n_episodes) 0/1 float array; every block has the same seeds."""
    if isinstance(blocks, np.ndarray) or not isinstance(blocks, (list, tuple)) or not blocks:
        raise ValueError("blocks must be a non-empty list of (n_seeds, n_episodes) 0/1 arrays")
    arrays = []
    for k, b in enumerate(blocks):
        a = _as_float_array(b, f"blocks[{k}]")
        if a.ndim != 2:
            raise ValueError(f"blocks[{k}] must be 2-D (n_seeds, n_episodes); got shape {a.shape}")
        if not np.isin(a, (0.0, 1.0)).all():
            raise ValueError(f"blocks[{k}] must hold only 0/1 outcomes")
        arrays.append(a)
    seeds = sorted({len(a) for a in arrays})
    if len(seeds) > 1:
        raise ValueError(f"blocks differ in their number of training seeds ({seeds}); the seeds are crossed")
    return arrays


def _patterns(block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The block's distinct outcome patterns across seeds, (K, n_seeds), and each one's share of episodes."""
    patterns, counts = np.unique(block.T, axis=0, return_counts=True)
    return patterns, counts / block.shape[1]


def _multinomial(gen: np.random.Generator, n: np.ndarray, probs: np.ndarray, reps: int) -> np.ndarray:
    """(reps, M, K) multinomial counts, ``n[m]`` draws over the K categories of ``probs[m]`` (rows summing to
    1, zero-padded), as one binomial draw per category conditioned on the earlier ones, over all rows at once."""
    mass = np.cumsum(probs[:, ::-1], axis=1)[:, ::-1]  # mass[m, k]: the probability of categories k..K-1
    left = np.broadcast_to(n, (reps, len(n))).astype(np.int64)
    out = np.empty((reps, *probs.shape), dtype=np.int64)
    for k in range(probs.shape[1]):
        p = np.divide(probs[:, k], mass[:, k], out=np.zeros(len(n)), where=mass[:, k] > 0).clip(0.0, 1.0)
        out[:, :, k] = gen.binomial(left, p)
        left = left - out[:, :, k]
    return out


def crossed_replicates(
    blocks: Sequence[Any], reps: int, rng: RngLike = 0, block_size: int | None = None
) -> Iterator[np.ndarray]:
    """Replicates of every seed's rate in every block under the crossed bootstrap (module docstring).

    ``blocks``: a list of (n_seeds, n_episodes_k) 0/1 arrays, seed ``s`` the same training seed in each.
    Yields arrays (b, n_seeds, n_blocks), ``reps`` replicates in all: entry ``[r, i, k]`` is the rate in block
    ``k`` of the i-th seed drawn in replicate ``r`` over that replicate's episode draw of block ``k``.
    """
    arrays, reps, gen = _blocks(blocks), _check_reps(reps), _rng(rng)
    n_seeds, n_blocks = len(arrays[0]), len(arrays)
    found = [_patterns(a) for a in arrays]
    width = max(len(p) for p, _ in found)
    patterns = np.zeros((n_blocks, width, n_seeds))
    probs = np.zeros((n_blocks, width))
    for k, (p, share) in enumerate(found):
        patterns[k, : len(p)], probs[k, : len(p)] = p, share
    episodes = np.array([a.shape[1] for a in arrays])
    size = block_size or max(1, _BLOCK_ELEMENTS // (n_blocks * max(width, n_seeds)))
    for start in range(0, reps, size):
        b = min(size, reps - start)
        chosen = gen.integers(0, n_seeds, size=(b, n_seeds))  # the seeds of each replicate, whole units
        counts = _multinomial(gen, episodes, probs, b)  # (b, n_blocks, width): episodes drawn per pattern
        rates = np.einsum("rkp,kps->rsk", counts, patterns) / episodes  # (b, n_seeds, n_blocks)
        yield np.take_along_axis(rates, chosen[:, :, None], axis=1)


def crossed_bootstrap(
    blocks: Sequence[Any],
    statistic: Callable[[np.ndarray], np.ndarray],
    reps: int = 10_000,
    confidence: float = 0.95,
    rng: RngLike = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point estimates and percentile intervals of ``statistic`` under the crossed bootstrap.

    ``statistic`` maps per-seed rates with a leading replicate axis, (b, n_seeds, n_blocks), to an array
    (b, ...) of one or more statistics; it is applied to the data (b = 1) for the point estimates and to
    every block of replicates. Returns (point, lo, hi), each of the statistic's shape without its b axis.
    """
    arrays, confidence = _blocks(blocks), _check_confidence(confidence)
    observed = np.stack([a.mean(axis=1) for a in arrays], axis=1)[None]  # (1, n_seeds, n_blocks)
    point = np.asarray(statistic(observed), dtype=float)
    if point.shape[:1] != (1,):
        raise ValueError(f"statistic must keep the leading replicate axis; got shape {point.shape}")
    values = np.concatenate(
        [np.asarray(statistic(r), dtype=float) for r in crossed_replicates(arrays, reps, rng)]
    )
    if values.shape != (reps, *point.shape[1:]):
        raise ValueError(f"statistic gave shape {values.shape[1:]} on replicates, {point.shape[1:]} on data")
    lo, hi = _percentile_interval(values, confidence)
    return point[0], lo, hi


def crossed_mean_ci(
    outcomes: Any, reps: int = 10_000, confidence: float = 0.95, rng: RngLike = 0
) -> Estimate:
    """The mean over seeds of each seed's rate, with its crossed-bootstrap interval; ``outcomes``: one
    block, (n_seeds, n_episodes) 0/1, every seed on the same episodes."""
    (block,) = _blocks([outcomes])
    point, lo, hi = crossed_bootstrap([block], lambda r: r.mean(axis=1), reps, confidence, rng)
    return Estimate(
        float(point[0]), float(lo[0]), float(hi[0]), n_seeds=len(block), n_episodes=block.shape[1]
    )


# ---------------------------------------------------------------------------------------------- P(X > Y)


def mann_whitney(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) averaged over tasks: ``x`` (..., n_x, n_tasks), ``y`` (..., n_y, n_tasks) -> (...). Per task
    the probability that a random run of X beats a random run of Y, ties counting 1/2 (rliable's)."""
    gt = (x[..., :, None, :] > y[..., None, :, :]).mean(axis=(-3, -2))
    eq = (x[..., :, None, :] == y[..., None, :, :]).mean(axis=(-3, -2))
    return (gt + 0.5 * eq).mean(axis=-1)


def probability_of_improvement(x: Any, y: Any) -> float:
    """rliable's probability of improvement of scores ``x`` (n_runs_x, n_tasks) over ``y`` (n_runs_y, n_tasks)."""
    x, y = _as_float_array(x, "x"), _as_float_array(y, "y")
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(
            f"x and y must be 2-D (n_runs, n_tasks) with the same tasks; got {x.shape}, {y.shape}"
        )
    return float(mann_whitney(x, y))


# ---------------------------------------------------------------------------------------------- exact tests

_ALTERNATIVES = ("two-sided", "greater", "less")


def _signs(n: int) -> np.ndarray:
    return np.array(list(itertools.product((1.0, -1.0), repeat=n)))


def sign_flip_p(differences: Any, alternative: str = "two-sided") -> float:
    """Exact sign-flip (paired permutation) test of per-seed ``differences`` centred on 0.

    Statistic: the mean difference. Under the null every seed's difference is as likely negative as
    positive; p is the share of the ``2**n`` sign assignments whose mean is at least as extreme as the
    observed one (``greater``: as large, ``less``: as small, ``two-sided``: as large in absolute value).
    """
    d = _as_float_array(differences, "differences")
    if d.ndim != 1:
        raise ValueError(f"differences must be 1-D over training seeds; got shape {d.shape}")
    if alternative not in _ALTERNATIVES:
        raise ValueError(f"alternative must be one of {_ALTERNATIVES}; got {alternative!r}")
    if len(d) > _EXACT_SEEDS:
        raise ValueError(f"the exact test enumerates at most {_EXACT_SEEDS} seeds; got {len(d)}")
    means = _signs(len(d)) @ d / len(d)
    observed, tol = d.mean(), 1e-12 * (1.0 + np.abs(d).sum())
    if alternative == "greater":
        hits = means >= observed - tol
    elif alternative == "less":
        hits = means <= observed + tol
    else:
        hits = np.abs(means) >= abs(observed) - tol
    return float(hits.mean())


def tost_p(differences: Any, margin: float) -> float:
    """Two one-sided sign-flip tests of equivalence within ``±margin``: the larger of the p-values of
    "mean difference > -margin" and "mean difference < +margin" (equivalent at level a if p < a)."""
    d = _as_float_array(differences, "differences")
    if not margin > 0:
        raise ValueError(f"margin must be positive; got {margin!r}")
    return max(sign_flip_p(d + margin, "greater"), sign_flip_p(d - margin, "less"))


def _spread_like(mean: float, sd: float, n: int) -> np.ndarray:
    """n differences with exactly the given mean and standard deviation, at the normal quantiles (i + 1/2) / n."""
    q = np.array([NormalDist().inv_cdf((i + 0.5) / n) for i in range(n)])
    q = q - q.mean()
    return mean + sd * q / q.std(ddof=1)


def _approximate_p(d: np.ndarray, alternative: str) -> float:
    """The sign-flip p of many seeds by its normal approximation: z = sum(d) / sqrt(sum(d**2))."""
    z = d.sum() / math.sqrt((d * d).sum()) if (d * d).sum() > 0 else 0.0
    upper = 0.5 * math.erfc(z / math.sqrt(2))
    return {"greater": upper, "less": 1 - upper, "two-sided": min(1.0, 2 * min(upper, 1 - upper))}[
        alternative
    ]


def seeds_needed(
    differences: Any,
    alternative: str = "greater",
    alpha: float = 0.05,
    margin: float | None = None,
    max_seeds: int = 1000,
) -> int | None:
    """The fewest training seeds at which differences like the measured ones reach p < ``alpha``.

    Method: n differences with the measured mean and standard deviation, placed at the normal quantiles
    (:func:`_spread_like`), tested as the verdict tests them: :func:`sign_flip_p` with ``alternative``, or
    with ``margin`` the equivalence test :func:`tost_p`; exact up to 16 seeds, by the normal approximation
    of the sign-flip distribution beyond. It is the seed count at which the measured effect, if it stayed
    as it is, would be significant (about an even chance for a new sample): a planning figure, not a power
    calculation. ``None``: not within ``max_seeds`` (e.g. no measured effect, or outside the margin).
    """
    d = _as_float_array(differences, "differences")
    mean, sd = float(d.mean()), (float(d.std(ddof=1)) if len(d) > 1 else 0.0)
    against = {"greater": mean <= 0, "less": mean >= 0, "two-sided": mean == 0}[alternative]
    if (margin is None and against) or (margin is not None and abs(mean) >= margin):
        return None  # no effect in the tested direction, or none inside the margin
    smallest = math.ceil(math.log2(1 / alpha)) + (alternative == "two-sided")  # 2**-n < alpha, or 2**(1-n)
    for n in range(max(2, smallest), max_seeds + 1):
        like = _spread_like(mean, sd, n)
        if margin is not None:
            p = max(_p(like + margin, "greater"), _p(like - margin, "less"))
        else:
            p = _p(like, alternative)
        if p < alpha:
            return n
    return None


def _p(d: np.ndarray, alternative: str) -> float:
    return sign_flip_p(d, alternative) if len(d) <= 16 else _approximate_p(d, alternative)
