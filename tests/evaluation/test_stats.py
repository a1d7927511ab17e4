"""Statistics over training seeds (levelk_sumo.evaluation.stats): IQM, the crossed bootstrap (seeds as whole
units, shared episodes), the probability of improvement, the exact sign-flip tests and the seeds a measured
effect would need; known values, what the resampling keeps together, determinism, input errors."""

import itertools
from math import comb

import numpy as np
import pytest

from levelk_sumo.evaluation.stats import (
    Estimate,
    crossed_bootstrap,
    crossed_mean_ci,
    crossed_replicates,
    interquartile_mean,
    mann_whitney,
    probability_of_improvement,
    seeds_needed,
    sign_flip_p,
    tost_p,
)

REPS = 4000


# ------------------------------------------------------------------------------------------------ IQM


@pytest.mark.parametrize(
    "values, expected",
    [
        (range(1, 9), 4.5),  # n=8: cut 2 each end, mean(3, 4, 5, 6)
        ([5, 1, 4, 2, 3], 3.0),  # n=5: cut 1 each end, mean(2, 3, 4)
        ([1, 2, 3, 4, 100], 3.0),  # the outlier is trimmed
        ([1, 2, 3, 10], 2.5),  # n=4: mean(2, 3)
        ([1, 2, 9], 4.0),  # n=3: int(0.75) = 0, nothing cut: the mean
        ([[1, 2, 3, 4], [5, 6, 7, 8]], 4.5),  # a matrix is pooled, as rliable's aggregate_iqm
    ],
)
def test_interquartile_mean_known_values(values, expected):
    assert interquartile_mean(values) == pytest.approx(expected)
    assert isinstance(interquartile_mean(values), float)


def test_interquartile_mean_along_an_axis():
    m = np.array([[1.0, 10], [2, 20], [3, 20], [4, 20], [100, 30]])
    np.testing.assert_allclose(interquartile_mean(m, axis=0), [3.0, 20.0])
    np.testing.assert_allclose(interquartile_mean(m.T, axis=-1), [3.0, 20.0])


# ------------------------------------------------------------------------------------------------ crossed bootstrap


def _binomial_quantile(q: float, n: int, p: float) -> int:
    cdf = 0.0
    for k in range(n + 1):
        cdf += comb(n, k) * p**k * (1 - p) ** (n - k)
        if cdf >= q:
            return k
    return n


def test_one_seed_is_the_plain_episode_bootstrap():
    outcomes = np.array([[1] * 70 + [0] * 30])
    est = crossed_mean_ci(outcomes, reps=REPS, rng=0)
    assert (est.mean, est.n_seeds, est.n_episodes) == (0.7, 1, 100)
    assert est.lo == pytest.approx(_binomial_quantile(0.025, 100, 0.7) / 100, abs=0.011)
    assert est.hi == pytest.approx(_binomial_quantile(0.975, 100, 0.7) / 100, abs=0.011)


def test_shared_episodes_are_one_draw_for_every_seed():
    """Seeds that agree episode by episode add no information: the interval is one seed's, not narrower
    by sqrt(3) as if each seed had played its own episodes."""
    one = np.array([[1] * 60 + [0] * 40])
    alone = crossed_mean_ci(one, reps=REPS, rng=0)
    three = crossed_mean_ci(np.repeat(one, 3, axis=0), reps=REPS, rng=0)
    assert three.hi - three.lo == pytest.approx(alone.hi - alone.lo, abs=0.02)
    for r in crossed_replicates([np.repeat(one, 3, axis=0)], reps=200, rng=1):
        assert (r == r[:, :1]).all()  # every seed's rate is the same in each replicate: the same episodes


def test_seeds_are_whole_units_in_every_block():
    """A seed drawn in a replicate brings its rates in every block: two blocks in which each seed has the
    same outcomes give the same replicated rates, so their difference never moves."""
    rng = np.random.default_rng(3)
    seeds = (rng.random((4, 1)) < np.array([[0.2], [0.5], [0.7], [0.9]])).astype(float)
    block = np.repeat(seeds, 50, axis=1)  # each seed's outcome is its own, in every episode
    for r in crossed_replicates([block, block.copy()], reps=300, rng=2):
        np.testing.assert_array_equal(r[:, :, 0], r[:, :, 1])
    point, lo, hi = crossed_bootstrap([block, block], lambda r: r[:, :, 0].mean(1) - r[:, :, 1].mean(1), 500)
    assert (point, lo, hi) == (0.0, 0.0, 0.0)


def test_seed_spread_widens_the_interval():
    alike = np.array([[1] * 55 + [0] * 45] * 4)
    apart = np.array([[1] * 20 + [0] * 80, [1] * 90 + [0] * 10] * 2)
    a, b = crossed_mean_ci(alike, reps=REPS, rng=0), crossed_mean_ci(apart, reps=REPS, rng=0)
    assert a.mean == b.mean == pytest.approx(0.55)
    assert b.hi - b.lo > 2 * (a.hi - a.lo)


def test_the_bootstrap_is_deterministic_and_its_statistics_vectorised():
    many = (np.random.default_rng(8).random((3, 200)) < 0.6).astype(float)
    assert crossed_mean_ci(many, rng=5) == crossed_mean_ci(many, rng=5)
    assert crossed_mean_ci(many, reps=300, rng=5) != crossed_mean_ci(many, reps=300, rng=6)
    point, lo, hi = crossed_bootstrap(
        [many, 1 - many], lambda r: np.stack([r.mean(1)[:, 0], r.mean(1)[:, 1]], axis=1), reps=500
    )
    assert point.shape == lo.shape == hi.shape == (2,)
    assert point[0] + point[1] == pytest.approx(1.0) and (lo <= point).all() and (point <= hi).all()


def test_estimate_is_frozen_with_a_plain_dict():
    est = Estimate(0.5, 0.25, 0.75, n_seeds=3, n_episodes=10)
    assert est.as_dict() == {"mean": 0.5, "lo": 0.25, "hi": 0.75, "n_seeds": 3, "n_episodes": 10}
    with pytest.raises(AttributeError):
        est.mean = 1.0


# ------------------------------------------------------------------------------------------------ P(X > Y)


@pytest.mark.parametrize(
    "x, y, expected",
    [
        ([[1], [3]], [[2], [2]], 0.5),
        ([[1], [2]], [[2], [0]], 0.625),  # pairs: 0, 1, 1/2 (tie), 1
        ([[1], [2], [3]], [[2]], 0.5),  # 0, 1/2, 1
        ([[1, 5], [3, 5]], [[2, 1], [2, 1]], 0.75),  # task 0: 1/2, task 1: 1
    ],
)
def test_probability_of_improvement_hand_cases(x, y, expected):
    assert probability_of_improvement(x, y) == expected


def test_mann_whitney_keeps_a_leading_replicate_axis():
    rng = np.random.default_rng(4)
    x, y = rng.random((5, 3, 2)), rng.random((5, 4, 2))
    np.testing.assert_allclose(mann_whitney(x, y), [probability_of_improvement(a, b) for a, b in zip(x, y)])


def test_point_estimates_match_rliable():
    rliable_metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(21)
    x, y = rng.normal(size=(7, 5)), rng.normal(0.3, 1.0, size=(9, 5))
    for m in (x, y):
        assert interquartile_mean(m) == pytest.approx(rliable_metrics.aggregate_iqm(m))
    for a, b in ((x, y), (y, x), (x, x)):
        assert probability_of_improvement(a, b) == pytest.approx(
            rliable_metrics.probability_of_improvement(a, b)
        )


# ------------------------------------------------------------------------------------------------ exact tests


def test_sign_flip_p_on_a_known_case():
    """Three positive differences: of the 8 sign assignments only +++ (and, two-sided, ---) is as extreme."""
    assert sign_flip_p([1.0, 2.0, 3.0], "greater") == 1 / 8
    assert sign_flip_p([1.0, 2.0, 3.0]) == 2 / 8
    assert sign_flip_p([1.0, 2.0, 3.0], "less") == 1.0
    # 1, -2, 3 (mean 2/3): six of the eight sums (2, -4, 6, -6, 4, -2) are at least as far from 0
    d = np.array([1.0, -2.0, 3.0])
    means = [np.dot(s, d) / 3 for s in itertools.product((1, -1), repeat=3)]
    assert sign_flip_p(d) == sum(abs(m) >= 2 / 3 - 1e-12 for m in means) / 8 == 0.75


def test_sign_flip_p_matches_scipy_s_exact_paired_permutation_test():
    stats = pytest.importorskip("scipy.stats")
    d = np.random.default_rng(5).normal(0.4, 1.0, size=7)
    for alternative in ("two-sided", "greater", "less"):
        ref = stats.permutation_test(
            (d,), np.mean, permutation_type="samples", alternative=alternative, n_resamples=np.inf
        ).pvalue
        assert sign_flip_p(d, alternative) == pytest.approx(ref)


def test_the_smallest_attainable_p_is_two_to_the_minus_n():
    for n in (3, 5, 6):
        assert sign_flip_p(np.ones(n), "greater") == 2.0**-n
        assert sign_flip_p(np.ones(n)) == 2.0 ** (1 - n)


def test_tost_p_is_the_larger_one_sided_p():
    close = np.array([0.5, -1.0, 1.0, 0.2, -0.4, 0.8])  # well inside ±3
    assert tost_p(close, 3.0) == 2.0**-6
    assert tost_p(close + 5.0, 3.0) == 1.0  # outside the margin
    assert tost_p(close[:3], 3.0) == 1 / 8  # three seeds cannot show equivalence at 5 %


def test_seeds_needed_follows_the_attainable_p_and_the_spread():
    assert seeds_needed([4.0, 4.0, 4.0]) == 5  # no spread: the smallest n with 2**-n < 0.05
    assert seeds_needed([4.0, 4.0, 4.0], "two-sided") == 6
    noisy = seeds_needed([1.0, -2.0, 3.0])
    assert noisy is not None and noisy > seeds_needed([4.0, 5.0, 6.0]) >= 5
    assert seeds_needed([-1.0, -2.0, -3.0]) is None  # the effect points the other way
    assert seeds_needed([2.0]) == 5  # one seed: no spread to plan with, as if there were none
    assert seeds_needed([0.5, -0.5, 1.0], margin=3.0) == 5
    assert seeds_needed([4.0, 5.0, 3.0], margin=3.0) is None  # the measured difference lies beyond the margin
    # the planning figure is what the test says at that many seeds: differences like the measured ones
    n = seeds_needed([2.0, 6.0, 1.0])
    assert n is not None and n <= 16
    from levelk_sumo.evaluation.stats import _spread_like

    assert sign_flip_p(_spread_like(3.0, float(np.std([2.0, 6.0, 1.0], ddof=1)), n), "greater") < 0.05
    assert sign_flip_p(_spread_like(3.0, float(np.std([2.0, 6.0, 1.0], ddof=1)), n - 1), "greater") >= 0.05


# ------------------------------------------------------------------------------------------------ errors

GOOD = np.ones((3, 4))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: interquartile_mean([]), "empty"),
        (lambda: interquartile_mean([1.0, np.nan]), "NaN"),
        (lambda: interquartile_mean(GOOD, axis=2), "axis"),
        (lambda: crossed_mean_ci(np.ones(5)), "2-D"),
        (lambda: crossed_mean_ci(np.array([[0, 1, 2]])), "0/1"),
        (lambda: crossed_mean_ci(GOOD, confidence=1.5), "confidence"),
        (lambda: crossed_mean_ci(GOOD, reps=0), "reps"),
        (lambda: crossed_mean_ci(GOOD, rng="seed"), "rng"),
        (lambda: crossed_bootstrap([GOOD, np.ones((2, 4))], lambda r: r.mean(1)), "training seeds"),
        (lambda: crossed_bootstrap([], lambda r: r.mean(1)), "non-empty"),
        (lambda: crossed_bootstrap([GOOD], lambda r: r.mean()), "leading replicate axis"),
        (lambda: probability_of_improvement(np.ones((3, 2)), np.ones((3, 3))), "same tasks"),
        (lambda: sign_flip_p(GOOD), "1-D"),
        (lambda: sign_flip_p([1.0], "up"), "alternative"),
        (lambda: sign_flip_p(np.ones(21)), "at most 20"),
        (lambda: tost_p([1.0], 0.0), "margin"),
    ],
)
def test_bad_input_is_named(call, match):
    with pytest.raises(ValueError, match=match):
        call()
