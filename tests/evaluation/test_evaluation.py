"""One seeded episode and the summary of many: outcome rates, intervals, how long the ego stood."""

import pytest

from levelk_sumo.config import EnvConfig, SceneParams, TaskParams
from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.evaluation.episodes import STOPPED_SPEED, run_episode, summarise, wilson_interval
from tests.helpers import episode_results

pytestmark = [pytest.mark.sumo]  # starts SUMO

STAY_0, STAY_5 = 0, 2


def test_stopped_fraction_counts_the_decisions_the_ego_stands():
    env = LevelKMergeEnv(EnvConfig(scene=SceneParams(n_cars=(0, 0)), task=TaskParams(task="merge")))
    try:
        waiting = run_episode(
            env, lambda obs: STAY_0, seed=3
        )  # wants 0 m/s in the blocked lane: stands, times out
        infos = []
        env.reset(seed=3)
        while True:  # the same episode by hand: the fraction is the share of decisions ending below 0.2 m/s
            *_, term, trunc, info = env.step(STAY_0)
            infos.append(info)
            if term or trunc:
                break
        assert waiting.outcome == "timeout" and waiting.steps == len(infos)
        assert waiting.stopped_fraction == pytest.approx(
            sum(i["ego_speed"] < STOPPED_SPEED for i in infos) / len(infos)
        )
        assert waiting.stopped_fraction > 0.8
        moving = run_episode(
            env, lambda obs: STAY_5, seed=3
        )  # drives up to the blocked car, then stands behind it
        assert moving.stopped_fraction < waiting.stopped_fraction
    finally:
        env.close()


def test_summary_rates_intervals_and_standing_per_outcome():
    results = episode_results(
        ["success", "success", "timeout", "timeout"], stopped_fractions=[0.0, 0.2, 0.9, 0.5]
    )
    summary = summarise(results)
    assert summary["success"]["count"] == 2 and summary["success"]["rate"] == 0.5
    assert summary["success"]["ci95"] == pytest.approx(list(wilson_interval(2, 4)))
    assert summary["success"]["mean_stopped_fraction"] == pytest.approx(0.1)
    assert summary["timeout"]["mean_stopped_fraction"] == pytest.approx(0.7)
    assert summary["collision"]["count"] == 0 and summary["collision"]["mean_stopped_fraction"] == 0.0
    lo, hi = wilson_interval(45, 50)  # the Wilson score interval, by its formula
    assert lo == pytest.approx(0.7864, abs=1e-4) and hi == pytest.approx(0.9565, abs=1e-4)


def test_an_episode_result_carries_the_causes_of_its_background_contacts():
    """Paper traffic (no SUMO started): every cause counted, none but SUMO traffic's cross-check."""
    from levelk_sumo.sim.contacts import CAUSES

    env = LevelKMergeEnv(EnvConfig(scene=SceneParams(n_cars=(10, 10))))
    try:
        results = [run_episode(env, lambda obs: STAY_5, seed=seed) for seed in (0, 1)]
    finally:
        env.close()
    for r in results:
        assert list(r.background_contact_causes) == list(CAUSES) and r.sumo_cross_check is None
        assert sum(r.background_contact_causes.values()) == r.background_collisions
    summary = summarise(results)
    assert list(summary["background_contact_causes"]) == list(CAUSES) and "sumo_cross_check" not in summary
