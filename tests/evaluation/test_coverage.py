"""The crossed bootstrap's coverage on simulated data with a known truth, in the committed design: 3 training
seeds x 500 shared episodes, outcomes Bernoulli(logistic(theta + seed effect + episode effect)).

The regime: theta = 2 (about 80 % success), seed effects N(0, 0.2) and episode effects N(0, 1.5) on the
logit scale, so that one episode's outcomes correlate across seeds as in the shipped matrix (about 0.4 for
success).  Data sets and resamples are few to keep the check fast (about 30 s on one busy core): 300 data sets
of 400 resamples for the mean, 200 of 400 for P(improvement).  With 300 data sets the Monte Carlo standard
error of a 95 % coverage is 1.3 points; the tolerance is 91-99 % (the crossed bootstrap counts the
seed x episode interaction twice, so it errs wide).  With 200 null data sets that of a 5 % rejection rate is
1.5 points; the tolerance is 1-9 %.  The resampling of the earlier intervals (each seed's episodes on their
own; runs per environment without episodes) fails both checks here: that is what the checks can detect.

The regime is where 3 seeds suffice: where the seeds differ much more than the episodes (seed effects of 0.3
over six environments), a percentile interval over 3 seeds cannot reach beyond their range and undercovers
(docs/statistics.md); the claims are judged by exact tests for that reason.
"""

import numpy as np

from levelk_sumo.evaluation.stats import crossed_bootstrap, crossed_mean_ci, mann_whitney

SEEDS, EPISODES, THETA, SEED_SD, EPISODE_SD = 3, 500, 2.0, 0.2, 1.5
RESAMPLES = 400


def _outcomes(rng, seed_effects: np.ndarray) -> np.ndarray:
    """One block: every seed on the same episodes (the episode effects are shared)."""
    logit = THETA + seed_effects[:, None] + rng.normal(0, EPISODE_SD, EPISODES)[None, :]
    return (rng.random((len(seed_effects), EPISODES)) < 1 / (1 + np.exp(-logit))).astype(float)


def _truth() -> float:
    z = THETA + np.random.default_rng(99).normal(0, np.hypot(SEED_SD, EPISODE_SD), 2_000_000)
    return float((1 / (1 + np.exp(-z))).mean())


def _nested_interval(block: np.ndarray, rng) -> tuple[float, float]:
    """The earlier resampling: seeds, then each chosen seed's episodes on their own (binomial)."""
    rates = block.mean(axis=1)
    chosen = rng.integers(0, len(rates), size=(RESAMPLES, len(rates)))
    values = rng.binomial(EPISODES, rates[chosen]).mean(axis=1) / EPISODES
    return tuple(np.quantile(values, [0.025, 0.975]))


def test_the_95_percent_interval_of_a_cell_covers_the_truth_at_its_nominal_rate():
    truth, rng, datasets = _truth(), np.random.default_rng(1), 300
    crossed = nested = 0
    for _ in range(datasets):
        block = _outcomes(rng, rng.normal(0, SEED_SD, SEEDS))
        est = crossed_mean_ci(block, reps=RESAMPLES, rng=rng)
        crossed += est.lo <= truth <= est.hi
        lo, hi = _nested_interval(block, rng)
        nested += lo <= truth <= hi
    assert 0.91 <= crossed / datasets <= 0.99, crossed / datasets
    assert nested / datasets < 0.91, nested / datasets  # the earlier resampling undercovers


def _old_improvement_interval(x: np.ndarray, y: np.ndarray, rng) -> tuple[float, float]:
    """The earlier resampling: the runs of x and of y, independently per environment, no episodes."""
    values = np.zeros(RESAMPLES)
    for k in range(x.shape[1]):
        xs = x[rng.integers(0, SEEDS, (RESAMPLES, SEEDS)), k][:, :, None]
        ys = y[rng.integers(0, SEEDS, (RESAMPLES, SEEDS)), k][:, :, None]
        values += mann_whitney(xs, ys)
    return tuple(np.quantile(values / x.shape[1], [0.025, 0.975]))


def test_p_improvement_excludes_one_half_about_5_percent_of_the_time_under_the_null():
    """Two levels of the same law over two environments (as 4 and 5), each seed's effect shared by them."""
    rng, datasets, envs = np.random.default_rng(2), 200, 2
    crossed = nested = 0
    for _ in range(datasets):
        a, b = rng.normal(0, SEED_SD, SEEDS), rng.normal(0, SEED_SD, SEEDS)
        blocks = [_outcomes(rng, a) for _ in range(envs)] + [_outcomes(rng, b) for _ in range(envs)]
        _, lo, hi = crossed_bootstrap(
            blocks, lambda r: mann_whitney(r[:, :, :envs], r[:, :, envs:]), reps=RESAMPLES, rng=rng
        )
        crossed += not lo <= 0.5 <= hi
        rates = np.stack([blk.mean(axis=1) for blk in blocks], axis=1)
        lo, hi = _old_improvement_interval(rates[:, :envs], rates[:, envs:], rng)
        nested += not lo <= 0.5 <= hi
    assert 0.01 <= crossed / datasets <= 0.09, crossed / datasets
    assert nested / datasets > 0.09, nested / datasets  # the earlier resampling fires too often
