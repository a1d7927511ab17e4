"""Across-seed estimates: the mean over training seeds, its bootstrap interval, the IQM, and P(X > Y)."""

from __future__ import annotations

import numpy as np
import pytest

from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.across_seeds import improvement, outcome_matrix, summarise_across_seeds
from levelk_sumo.evaluation.episodes import EpisodeResult


def results(outcomes: str, first: int = 100) -> list[EpisodeResult]:
    names = {"s": "success", "c": "collision", "t": "timeout"}
    return [
        EpisodeResult(
            first + i,
            names[o],
            10,
            5.0,
            0.0,
            stopped_fraction=0.0,
            background_collisions=0,
            unavoidable_at_spawn=False,
        )
        for i, o in enumerate(outcomes)
    ]


def test_the_mean_is_over_seeds_and_each_seed_is_reported():
    by_seed = {0: results("ssss"), 1: results("sstc"), 2: results("sssc")}
    a = summarise_across_seeds(by_seed, reps=500)
    assert a["seeds"] == [0, 1, 2] and a["episodes"] == 4
    assert a["success"]["mean"] == pytest.approx((1.0 + 0.5 + 0.75) / 3)
    assert a["success"]["per_seed"] == {"0": 1.0, "1": 0.5, "2": 0.75}
    assert a["success"]["iqm"] == pytest.approx(0.75)  # 3 seeds: nothing trimmed
    lo, hi = a["success"]["ci95"]
    assert lo <= a["success"]["mean"] <= hi and hi - lo > 0
    assert sum(a[o]["mean"] for o in ("success", "collision", "timeout")) == pytest.approx(1.0)
    assert summarise_across_seeds(by_seed, reps=500) == a  # deterministic


def test_identical_seeds_give_an_episode_only_interval_that_narrows_with_episodes():
    few = summarise_across_seeds({s: results("st" * 10) for s in range(3)}, reps=1000)["success"]
    many = summarise_across_seeds({s: results("st" * 200) for s in range(3)}, reps=1000)["success"]
    assert few["mean"] == many["mean"] == 0.5
    assert many["ci95"][1] - many["ci95"][0] < few["ci95"][1] - few["ci95"][0]


def test_seeds_on_different_episodes_are_refused():
    with pytest.raises(ConfigError, match="same episodes"):
        outcome_matrix({0: results("ss"), 1: results("ss", first=7)}, "success")


def test_probability_of_improvement_of_a_dominating_level():
    better = np.array([[0.9, 0.8], [0.85, 0.9], [0.95, 0.85]])
    worse = better - 0.3
    p = improvement(better, worse, reps=500)
    assert p["probability"] == 1.0 and p["ci95"] == [1.0, 1.0]
    same = improvement(better, better, reps=500)
    assert same["probability"] == pytest.approx(0.5) and same["ci95"][0] < 0.5 < same["ci95"][1]


def test_the_seeds_table_renders_each_level_with_its_compute(tmp_path):
    import json

    from levelk_sumo.reporting.tables import seeds_table

    a = summarise_across_seeds({0: results("ssst"), 1: results("sstt")}, reps=200)
    a.update({"level": 3, "training_wall_time_s": {"0": 2313.8, "1": 1800.0}})
    (tmp_path / "level3.json").write_text(json.dumps(a))
    table = seeds_table(tmp_path)
    assert "| 3 | 0, 1 | 62.5 % (" in table and "| 75.0, 50.0 | 39, 30 |" in table
