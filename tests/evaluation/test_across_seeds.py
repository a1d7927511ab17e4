"""Across-seed estimates: the mean over training seeds, its crossed-bootstrap interval, the per-episode
outcomes kept beside them, and the statistics of a matrix over seeds (row IQM, P(X > Y), sign-flip p)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.across_seeds import (
    NAMES,
    decode_outcomes,
    matrix_statistics,
    outcome_blocks,
    outcome_matrix,
    resummarise_record,
    summarise_across_seeds,
)
from levelk_sumo.evaluation.episodes import EpisodeResult
from levelk_sumo.resources import CHECKOUT


def results(outcomes: str, first: int = 100) -> list[EpisodeResult]:
    """One episode per letter: s, c, t; u a collision unavoidable at spawn; upper case: two other cars touched."""
    names = {"s": "success", "c": "collision", "u": "collision", "t": "timeout"}
    return [
        EpisodeResult(
            first + i,
            names[o.lower()],
            10,
            5.0,
            0.0,
            stopped_fraction=0.0,
            background_collisions=int(o.isupper()),
            unavoidable_at_spawn=o.lower() == "u",
        )
        for i, o in enumerate(outcomes)
    ]


def test_the_mean_is_over_seeds_and_each_seed_is_reported():
    by_seed = {0: results("ssss"), 1: results("sstc"), 2: results("sssc")}
    a = summarise_across_seeds(by_seed, reps=500)
    assert a["seeds"] == [0, 1, 2] and a["episodes"] == 4
    assert a["success"]["mean"] == pytest.approx((1.0 + 0.5 + 0.75) / 3)
    assert a["success"]["per_seed"] == {"0": 1.0, "1": 0.5, "2": 0.75}
    assert "iqm" not in a["success"]  # the IQM of three rates is their mean
    lo, hi = a["success"]["ci95"]
    assert lo <= a["success"]["mean"] <= hi and hi - lo > 0
    assert sum(a[o]["mean"] for o in ("success", "collision", "timeout")) == pytest.approx(1.0)
    assert a["bootstrap"]["resamples"].startswith("training seeds (whole units) and shared episodes")
    assert summarise_across_seeds(by_seed, reps=500) == a  # deterministic


def test_the_per_episode_outcomes_are_kept_and_give_the_same_estimates_again(tmp_path):
    by_seed = {0: results("ssuTcS"), 1: results("sStcUs")}
    a = summarise_across_seeds(by_seed, reps=300)
    assert a["episode_outcomes"]["by_seed"] == {"0": "ssuTcS", "1": "sStcUs"}
    assert a["episode_outcomes"]["first_seed"] == 100
    blocks = decode_outcomes(a["episode_outcomes"])
    for name in NAMES:
        np.testing.assert_array_equal(blocks[name], outcome_matrix(by_seed, name))
    assert blocks["collision"][0].tolist() == [0, 0, 1, 0, 1, 0]  # unavoidable ones are collisions too
    again = resummarise_record(json.loads(json.dumps(a)), tmp_path / "level3.json", reps=300)
    assert all(again[name] == a[name] for name in NAMES)


def test_a_counts_only_record_is_refused_by_name():
    """A record of counts only (as written before the outcomes were kept): the shipped one without them."""
    path = CHECKOUT / "experiments" / "curriculum" / "results" / "seeds" / "level3.json"
    record = json.loads(path.read_text())
    del record["episode_outcomes"]
    with pytest.raises(
        ConfigError, match=r"experiments/curriculum/results/seeds/level3.json keeps counts only"
    ):
        resummarise_record(record, path)


def test_identical_seeds_give_an_episode_only_interval_that_narrows_with_episodes():
    few = summarise_across_seeds({s: results("st" * 10) for s in range(3)}, reps=1000)["success"]
    many = summarise_across_seeds({s: results("st" * 200) for s in range(3)}, reps=1000)["success"]
    assert few["mean"] == many["mean"] == 0.5
    assert many["ci95"][1] - many["ci95"][0] < few["ci95"][1] - few["ci95"][0]


def test_seeds_on_different_episodes_are_refused():
    with pytest.raises(ConfigError, match="same episodes"):
        outcome_matrix({0: results("ss"), 1: results("ss", first=7)}, "success")


def _matrix_blocks(rates: dict[int, list[str]]) -> dict:
    """Cells (row, env 0/1) whose seeds play the given letters."""
    return {
        (p, e): outcome_blocks({s: results(letters[e]) for s, letters in enumerate(seeds)})
        for p, seeds in rates.items()
        for e in (0, 1)
    }


def test_matrix_statistics_pair_levels_by_training_seed():
    """Level 3 beats level 1 for every seed in both environments: P(improvement) and its interval near 1;
    the sign-flip p of 3 seeds is its smallest, 0.25; the identical rows are 0.5 with p = 1."""
    good, bad = "ssssssssst" * 5, "sssssstttt" * 5
    blocks = _matrix_blocks({1: [[bad, bad]] * 3, 3: [[good, good]] * 3, 5: [[bad, bad]] * 3})
    stats = matrix_statistics(
        blocks, [1, 3, 5], [0, 1], [0, 1, 2], [(3, 1, [0, 1]), (5, 1, [0, 1])], reps=500
    )
    (better, same) = stats["probability_of_improvement"]
    assert better["probability"] == 1.0 and better["ci95"][0] > 0.9
    assert better["per_seed_difference"] == pytest.approx({"0": 30.0, "1": 30.0, "2": 30.0})
    assert better["sign_flip_p"] == 0.25 and better["environments"] == [0, 1]
    assert same["probability"] == 0.5 and same["sign_flip_p"] == 1.0
    assert stats["row_success_iqm"]["3"]["iqm"] == pytest.approx(0.9)
    assert stats["cells"][3, 0]["success"]["per_seed"] == {"0": 0.9, "1": 0.9, "2": 0.9}


def test_the_seeds_table_renders_each_level_with_its_interval_label(tmp_path):
    from levelk_sumo.reporting.tables import seeds_table

    a = summarise_across_seeds({0: results("ssst"), 1: results("sstt")}, reps=200)
    a.update({"level": 3, "training_wall_time_s": {"0": 2313.8, "1": 1800.0}})
    (tmp_path / "level3.json").write_text(json.dumps(a))
    table = seeds_table(Path(tmp_path))
    assert "| 3 | 0, 1 | 62.5 % (" in table and "| 75.0, 50.0 | 39, 30 |" in table
    assert "training seeds (whole units) and shared episodes" in table
