"""Statistics over training seeds (levelk_sumo.evaluation.stats): IQM, stratified bootstrap, two-level seed/episode
bootstrap, probability of improvement; known values, sanity of the intervals, determinism, input errors."""

from math import comb

import numpy as np
import pytest

from levelk_sumo.evaluation.stats import (
    Estimate,
    Improvement,
    interquartile_mean,
    probability_of_improvement,
    seed_episode_bootstrap_ci,
    stratified_bootstrap_ci,
)

REPS = 2000


# ------------------------------------------------------------------------------------------------ IQM


@pytest.mark.parametrize(
    "values, expected",
    [
        (range(1, 9), 4.5),  # n=8: cut 2 each end, mean(3, 4, 5, 6)
        ([5, 1, 4, 2, 3], 3.0),  # n=5: cut 1 each end, mean(2, 3, 4)
        ([1, 2, 3, 4, 100], 3.0),  # the outlier is trimmed
        ([0, 0, 1, 10, 10], 11 / 3),  # mean(0, 1, 10)
        ([1, 2, 3, 10], 2.5),  # n=4: mean(2, 3)
        ([1, 2, 9], 4.0),  # n=3: int(0.75) = 0, nothing cut
        ([7], 7.0),
        ([[1, 2, 3, 4], [5, 6, 7, 8]], 4.5),  # a matrix is pooled, as rliable's aggregate_iqm
    ],
)
def test_iqm_known_values(values, expected):
    assert interquartile_mean(values) == pytest.approx(expected)
    assert isinstance(interquartile_mean(values), float)


def test_iqm_along_axes():
    m = np.array([[1, 10], [2, 40], [3, 20], [4, 30], [100, 0]], dtype=float)  # 5 runs x 2 tasks
    np.testing.assert_allclose(interquartile_mean(m, axis=0), [3.0, 20.0])
    np.testing.assert_allclose(interquartile_mean(m.T, axis=-1), [3.0, 20.0])
    cube = np.arange(24.0).reshape(2, 3, 4)
    pooled = [interquartile_mean(cube[:, j, :]) for j in range(3)]
    np.testing.assert_allclose(interquartile_mean(cube, axis=(0, 2)), pooled)
    rng = np.random.default_rng(3)
    x = rng.normal(size=(9, 4))
    assert interquartile_mean(x) == pytest.approx(interquartile_mean(rng.permutation(x.ravel())))


# ------------------------------------------------------------------------------------------------ stratified bootstrap


@pytest.mark.parametrize("statistic", [interquartile_mean, np.mean, np.median, lambda m: float(m.max())])
def test_bootstrap_of_constant_matrix_is_degenerate(statistic):
    est = stratified_bootstrap_ci(np.full((6, 4), 0.8), statistic, reps=200, rng=1)
    assert (est.mean, est.lo, est.hi) == pytest.approx((0.8, 0.8, 0.8))
    assert (est.n_seeds, est.n_episodes) == (6, None)


def test_bootstrap_is_stratified_by_task():
    # constant within each task: resampling runs within tasks never changes the mean; pooling runs across tasks would
    m = np.tile([0.0, 10.0, 4.0], (5, 1))
    est = stratified_bootstrap_ci(m, np.mean, reps=500, rng=2)
    assert (est.mean, est.lo, est.hi) == pytest.approx((14 / 3, 14 / 3, 14 / 3))


@pytest.mark.parametrize("seed", range(5))
def test_interval_contains_point_estimate(seed):
    m = np.random.default_rng(seed).normal(size=(10, 5))
    for statistic in (interquartile_mean, np.mean):
        est = stratified_bootstrap_ci(m, statistic, reps=REPS, rng=seed)
        assert est.lo <= est.mean <= est.hi
        assert est.lo < est.hi


def test_interval_narrows_as_runs_grow():
    rng = np.random.default_rng(11)
    widths = []
    for n_runs in (5, 20, 80):
        est = stratified_bootstrap_ci(rng.normal(0.5, 0.2, size=(n_runs, 3)), reps=REPS, rng=0)
        widths.append(est.hi - est.lo)
    assert widths[0] > 1.4 * widths[1] > 1.4**2 * widths[2]  # ~ 1/sqrt(n): a factor 2 per step


def test_interval_of_a_mean_matches_the_normal_approximation():
    x = np.random.default_rng(5).normal(size=(400, 1))
    est = stratified_bootstrap_ci(x, np.mean, reps=REPS, rng=0)
    half = 1.959964 * x.std() / np.sqrt(len(x))
    assert est.mean == pytest.approx(x.mean())
    assert est.lo == pytest.approx(x.mean() - half, abs=0.15 * half)
    assert est.hi == pytest.approx(x.mean() + half, abs=0.15 * half)


def test_vectorised_loop_and_batched_statistics_agree_exactly():
    m = np.random.default_rng(7).normal(size=(8, 4))
    fast = stratified_bootstrap_ci(m, interquartile_mean, reps=300, rng=4)
    looped = stratified_bootstrap_ci(m, lambda s: interquartile_mean(s), reps=300, rng=4)
    batched = stratified_bootstrap_ci(
        m, lambda b: interquartile_mean(b.reshape(len(b), -1), axis=1), reps=300, rng=4, batched=True
    )
    assert fast == looped == batched


def test_bootstrap_of_tasks_with_different_run_counts():
    tasks = [np.array([1.0, 2.0, 3.0]), np.array([10.0, 20.0, 30.0, 40.0, 50.0])]
    est = stratified_bootstrap_ci(tasks, np.mean, reps=REPS, rng=0)
    assert est.mean == pytest.approx(np.mean(np.concatenate(tasks)))
    assert est.n_seeds == 3 and est.lo <= est.mean <= est.hi
    seen = []

    def per_task_means(parts):  # a list over tasks, each keeping its run count
        seen.append([len(p) for p in parts])
        return float(np.mean([p.mean() for p in parts]))

    est = stratified_bootstrap_ci(tasks, per_task_means, reps=50, rng=0)
    assert est.mean == pytest.approx(16.0) and seen[-1] == [3, 5]


def test_bootstrap_is_deterministic():
    m = np.random.default_rng(9).normal(size=(7, 3))
    assert stratified_bootstrap_ci(m, rng=13) == stratified_bootstrap_ci(m, rng=13)
    assert stratified_bootstrap_ci(m, rng=np.random.default_rng(13)) == stratified_bootstrap_ci(
        m, rng=np.random.default_rng(13)
    )
    assert stratified_bootstrap_ci(m, rng=13) != stratified_bootstrap_ci(m, rng=14)
    assert stratified_bootstrap_ci(m) == stratified_bootstrap_ci(m)  # the default seed is fixed


# ------------------------------------------------------------------------------------------------ seeds x episodes


def _binomial_quantile(q: float, n: int, p: float) -> int:
    cdf = 0.0
    for k in range(n + 1):
        cdf += comb(n, k) * p**k * (1 - p) ** (n - k)
        if cdf >= q:
            return k
    return n


def test_seed_episode_mean_is_the_mean_of_seed_means():
    rng = np.random.default_rng(0)
    outcomes = [rng.random(50) < p for p in (0.3, 0.6, 0.9, 0.75)]
    est = seed_episode_bootstrap_ci(outcomes, reps=REPS, rng=0)
    assert est.mean == pytest.approx(np.mean([o.mean() for o in outcomes]))
    assert (est.n_seeds, est.n_episodes) == (4, 50)
    assert est.lo <= est.mean <= est.hi
    assert (
        seed_episode_bootstrap_ci(np.array(outcomes, dtype=int), reps=REPS, rng=0) == est
    )  # a 2-D array too


def test_one_seed_matches_an_episode_only_bootstrap():
    outcomes = np.array([1] * 70 + [0] * 30)
    est = seed_episode_bootstrap_ci([outcomes], reps=4000, rng=0)
    rng = np.random.default_rng(1)  # the plain bootstrap over episodes, resampling indices
    plain = outcomes[rng.integers(0, len(outcomes), size=(4000, len(outcomes)))].mean(axis=1)
    lo, hi = np.quantile(plain, [0.025, 0.975])
    assert est.mean == 0.7
    assert est.lo == pytest.approx(lo, abs=0.011) and est.hi == pytest.approx(hi, abs=0.011)
    # and both sit at the exact quantiles of Binomial(100, 0.7) / 100
    assert est.lo == pytest.approx(_binomial_quantile(0.025, 100, 0.7) / 100, abs=0.011)
    assert est.hi == pytest.approx(_binomial_quantile(0.975, 100, 0.7) / 100, abs=0.011)


def test_seed_spread_widens_the_interval():
    alike = [np.array([1] * 55 + [0] * 45)] * 4
    apart = [np.array([1] * 20 + [0] * 80), np.array([1] * 90 + [0] * 10)] * 2
    a = seed_episode_bootstrap_ci(alike, reps=REPS, rng=0)
    b = seed_episode_bootstrap_ci(apart, reps=REPS, rng=0)
    assert a.mean == b.mean == pytest.approx(0.55)
    assert b.hi - b.lo > 2 * (a.hi - a.lo)


def test_seed_episode_degenerate_and_deterministic():
    est = seed_episode_bootstrap_ci([np.ones(20)] * 3, reps=200, rng=0)
    assert (est.mean, est.lo, est.hi) == (1.0, 1.0, 1.0)
    outcomes = [[1, 0, 1, 1, 0, 1], [0, 0, 1, 0, 1, 1], [True, True, True, False, True, True]]
    assert seed_episode_bootstrap_ci(outcomes, rng=5) == seed_episode_bootstrap_ci(outcomes, rng=5)
    assert seed_episode_bootstrap_ci(outcomes, rng=np.random.default_rng(5)) == seed_episode_bootstrap_ci(
        outcomes, rng=np.random.default_rng(5)
    )
    many = np.random.default_rng(8).random((5, 37)) < 0.6  # fine-grained enough for the quantiles to move
    assert seed_episode_bootstrap_ci(many, reps=200, rng=5) != seed_episode_bootstrap_ci(
        many, reps=200, rng=6
    )


def test_estimate_is_frozen_with_a_plain_dict():
    est = Estimate(0.5, 0.25, 0.75, n_seeds=3, n_episodes=10)
    assert est.as_dict() == {"mean": 0.5, "lo": 0.25, "hi": 0.75, "n_seeds": 3, "n_episodes": 10}
    with pytest.raises(AttributeError):
        est.mean = 1.0
    assert set(Improvement(0.5, 0.4, 0.6, 2, 3, 1).as_dict()) == {
        "mean",
        "lo",
        "hi",
        "n_runs_x",
        "n_runs_y",
        "n_tasks",
    }


# ------------------------------------------------------------------------------------------------ P(X > Y)


def test_probability_of_improvement_under_dominance():
    rng = np.random.default_rng(0)
    y = rng.random((6, 4))
    x = 2.0 + rng.random((5, 4))
    up = probability_of_improvement(x, y, reps=500, rng=0)
    assert (up.mean, up.lo, up.hi) == (1.0, 1.0, 1.0)
    assert (up.n_runs_x, up.n_runs_y, up.n_tasks) == (5, 6, 4)
    down = probability_of_improvement(y, x, reps=500, rng=0)
    assert (down.mean, down.lo, down.hi) == (0.0, 0.0, 0.0)


def test_probability_of_improvement_of_identical_scores_and_ties():
    x = np.random.default_rng(1).normal(size=(8, 3))
    same = probability_of_improvement(x, x.copy(), reps=REPS, rng=0)
    assert same.mean == 0.5 and same.lo < 0.5 < same.hi
    tie = probability_of_improvement(np.full((4, 2), 3.0), np.full((7, 2), 3.0), reps=200, rng=0)
    assert (tie.mean, tie.lo, tie.hi) == (0.5, 0.5, 0.5)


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
    assert (
        probability_of_improvement(np.array(x, float), np.array(y, float), reps=100, rng=0).mean == expected
    )


def test_probability_of_improvement_interval():
    rng = np.random.default_rng(2)
    x, y = rng.normal(0.5, 1, size=(10, 5)), rng.normal(0.0, 1, size=(8, 5))
    est = probability_of_improvement(x, y, reps=REPS, rng=0)
    assert est.lo <= est.mean <= est.hi
    assert probability_of_improvement(y, x, reps=10, rng=0).mean == pytest.approx(1 - est.mean)
    assert probability_of_improvement(x, y, reps=REPS, rng=0) == est
    # the interval of a plain bootstrap that resamples run indices of x and of y within each task
    draws = np.random.default_rng(3)
    values = np.zeros(REPS)
    for k in range(5):
        xs = x[draws.integers(0, 10, size=(REPS, 10)), k]
        ys = y[draws.integers(0, 8, size=(REPS, 8)), k]
        values += ((xs[:, :, None] > ys[:, None, :]) + 0.5 * (xs[:, :, None] == ys[:, None, :])).mean(
            axis=(1, 2)
        )
    lo, hi = np.quantile(values / 5, [0.025, 0.975])
    assert est.lo == pytest.approx(lo, abs=0.02) and est.hi == pytest.approx(hi, abs=0.02)


# ------------------------------------------------------------------------------------------------ errors

GOOD = np.ones((3, 2))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: interquartile_mean([]), "empty"),
        (lambda: interquartile_mean([1.0, np.nan]), "NaN"),
        (lambda: interquartile_mean(GOOD, axis=2), "axis"),
        (lambda: stratified_bootstrap_ci(np.ones((0, 3))), "empty"),
        (lambda: stratified_bootstrap_ci([]), "empty list of tasks"),
        (lambda: stratified_bootstrap_ci([np.ones(3), np.array([])]), r"scores\[1\] is empty"),
        (lambda: stratified_bootstrap_ci(np.ones(4)), "2-D"),
        (lambda: stratified_bootstrap_ci([np.ones((3, 2)), np.ones((3, 4))]), "per-run shape"),
        (lambda: stratified_bootstrap_ci(GOOD, confidence=0.0), "confidence"),
        (lambda: stratified_bootstrap_ci(GOOD, confidence=1.0), "confidence"),
        (lambda: stratified_bootstrap_ci(GOOD, confidence=95), "confidence"),
        (lambda: stratified_bootstrap_ci(GOOD, reps=0), "reps"),
        (lambda: stratified_bootstrap_ci(GOOD, lambda m: m.mean(axis=0)), "scalar"),
        (lambda: stratified_bootstrap_ci(GOOD, rng="seed"), "rng"),
        (
            lambda: probability_of_improvement(np.ones((3, 2)), np.ones((3, 3))),
            "same number of tasks; x has 2, y has 3",
        ),
        (lambda: probability_of_improvement(np.ones((0, 2)), np.ones((3, 2))), "x is empty"),
        (lambda: probability_of_improvement(np.ones(3), np.ones(3)), "2-D"),
        (lambda: probability_of_improvement(GOOD, GOOD, confidence=-0.1), "confidence"),
        (lambda: seed_episode_bootstrap_ci([]), "no seeds"),
        (lambda: seed_episode_bootstrap_ci([np.ones(10), np.ones(9)]), "episode count"),
        (lambda: seed_episode_bootstrap_ci([np.ones(3), np.array([])]), "empty"),
        (lambda: seed_episode_bootstrap_ci([np.array([0, 1, 2])]), "0/1"),
        (lambda: seed_episode_bootstrap_ci(np.ones(5)), "2-D"),
        (lambda: seed_episode_bootstrap_ci([np.ones(5)], confidence=1.5), "confidence"),
    ],
)
def test_bad_input_is_named(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# ------------------------------------------------------------------------------------------------ against rliable


def test_point_estimates_match_rliable():
    rliable_metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(21)
    x = rng.normal(size=(7, 5))
    y = rng.normal(0.3, 1.0, size=(9, 5))
    tied_x, tied_y = (
        rng.integers(0, 4, size=(6, 3)).astype(float),
        rng.integers(0, 4, size=(5, 3)).astype(float),
    )
    for m in (x, y, tied_x):
        assert interquartile_mean(m) == pytest.approx(rliable_metrics.aggregate_iqm(m))
    for a, b in ((x, y), (y, x), (tied_x, tied_y), (x, x)):
        assert probability_of_improvement(a, b, reps=10).mean == pytest.approx(
            rliable_metrics.probability_of_improvement(a, b)
        )
