"""The fault class of the ego's collisions in results, summaries, outcome tables and matrix cells: recorded by
``run_episode`` from the env's ``info``, counted per class, left out where older records lack them (so the
committed results summarise as they were written), and shown beside the outcomes; with the shield, the
episodes that started without a verified fail-safe.  No SUMO runs here."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np

from levelk_sumo.evaluation.episodes import (
    FAULT_NOT_RECORDED,
    EpisodeResult,
    format_summary,
    run_episode,
    summarise,
    wilson_interval,
)
from levelk_sumo.evaluation.fanout import batch_record, episode_results
from levelk_sumo.evaluation.matrix import write_matrix
from levelk_sumo.evaluation.safety import own_population_comparison
from levelk_sumo.reporting.tables import outcome_table, own_population_table
from levelk_sumo.schema import migrate
from levelk_sumo.sim.fault import FAULTS

# (outcome, fault) of six episodes: three collisions of three classes, one unavoidable at spawn
EPISODES = [
    ("success", None),
    ("collision", "ego_at_fault"),
    ("collision", "struck"),
    ("timeout", None),
    ("collision", "unavoidable_at_spawn"),
    ("success", None),
]


def results(episodes=EPISODES) -> list[EpisodeResult]:
    return [
        EpisodeResult(
            seed=i,
            outcome=outcome,
            steps=5,
            time=3.0,
            reward=0.0,
            stopped_fraction=0.0,
            background_collisions=0,
            unavoidable_at_spawn=fault == "unavoidable_at_spawn",
            collision_fault=fault,
        )
        for i, (outcome, fault) in enumerate(episodes)
    ]


def unrecorded(rs: list[EpisodeResult]) -> list[EpisodeResult]:
    return [dataclasses.replace(r, collision_fault=FAULT_NOT_RECORDED) for r in rs]


def test_a_summary_counts_each_fault_class_over_all_episodes():
    faults = summarise(results())["collision_faults"]
    assert list(faults) == list(FAULTS)
    assert {name: f["count"] for name, f in faults.items()} == {
        "ego_at_fault": 1,
        "struck": 1,
        "other_at_fault": 0,
        "unavoidable_at_spawn": 1,
    }
    assert faults["struck"]["rate"] == 1 / 6 and faults["struck"]["ci95"] == list(wilson_interval(1, 6))
    assert "collisions by fault: ego at fault 1, struck 1, other at fault 0" in format_summary(
        summarise(results())
    )


def test_records_from_before_the_classes_summarise_without_them():
    assert "collision_faults" not in summarise(unrecorded(results()))
    assert "collision_faults" not in summarise(results() + unrecorded(results())[:1])  # one unrecorded
    old = {k: v for k, v in dataclasses.asdict(results()[1]).items() if k != "collision_fault"}
    assert EpisodeResult(**old).collision_fault == FAULT_NOT_RECORDED  # a committed cell's episode


def test_a_cell_keeps_the_classes_and_reads_them_back():
    from types import SimpleNamespace

    spec = SimpleNamespace(policy=1, label="p1_e0", first_seed=0, key="k")
    record = json.loads(json.dumps(batch_record(spec, results(), 1.0)))
    assert [r["collision_fault"] for r in record["results"]] == [f for _, f in EPISODES]
    assert episode_results(migrate(record, "batch")) == results()
    assert record["collision_faults"]["ego_at_fault"]["count"] == 1


class _OneStepEnv:
    """An env whose every episode ends after one step with ``outcome`` and the env's fault class."""

    def __init__(self, outcome: str, info: dict):
        self.outcome, self.extra = outcome, info
        self.unwrapped = self

    def reset(self, seed=None):
        return np.zeros(3), {}

    def step(self, action):
        info = {"outcome": self.outcome, "time": 0.1, "ego_speed": 1.0, **self.extra}
        return np.zeros(3), 0.0, True, False, info


def test_run_episode_records_the_envs_class_of_a_collision_and_none_otherwise():
    assert run_episode(
        _OneStepEnv("collision", {"collision_fault": "struck"}), lambda o: 0, 7
    ).collision_fault == ("struck")
    assert (
        run_episode(_OneStepEnv("success", {"collision_fault": None}), lambda o: 0, 7).collision_fault is None
    )
    # an env that does not classify its collisions records them as not recorded, not as a class
    assert run_episode(_OneStepEnv("collision", {}), lambda o: 0, 7).collision_fault == FAULT_NOT_RECORDED


def test_shielded_episodes_count_the_starts_without_a_verified_fail_safe():
    verified = [True, False, True, True, False, True]  # episode 1 (ego at fault) and 4 started unverified
    rs = [dataclasses.replace(r, shield_start_verified=v) for r, v in zip(results(), verified)]
    starts = summarise(rs)["shield_starts"]
    assert starts["unverified"]["count"] == 2 and starts["unverified"]["ci95"] == list(wilson_interval(2, 6))
    assert starts["ego_at_fault_after_unverified"] == 1
    assert "no verified fail-safe from the spawn in 2 episodes (33.3 %), 1 of them" in format_summary(
        summarise(rs)
    )
    assert "shield_starts" not in summarise(results())  # unshielded episodes
    info = {"collision_fault": "struck", "shield_start_verified": False}
    assert run_episode(_OneStepEnv("collision", info), lambda o: 0, 7).shield_start_verified is False


def test_shielded_episodes_count_their_ego_at_fault_collisions_by_the_assumption_they_break():
    rs = [
        dataclasses.replace(
            r, shield_start_verified=True, shield_breach="left_occupancy_box" if i == 1 else None
        )
        for i, r in enumerate(results(EPISODES + [("collision", "ego_at_fault")]))
    ]
    breaches = summarise(rs)["shield_starts"]["ego_at_fault_breaches"]
    assert breaches["left_occupancy_box"] == 1 and breaches["none"] == 0
    assert breaches["not_recorded"] == 1  # the last ego-at-fault collision has no breach recorded
    assert "by the assumption they break: left occupancy box 1, not recorded 1" in format_summary(
        summarise(rs)
    )
    info = {"collision_fault": "ego_at_fault", "shield_start_verified": True, "shield_breach": "none"}
    assert run_episode(_OneStepEnv("collision", info), lambda o: 0, 7).shield_breach == "none"


def test_the_outcome_table_shows_the_classes_under_the_collisions_where_recorded():
    table = outcome_table(summarise(results()))
    rows = [line.split(" | ")[0].lstrip("| ") for line in table.splitlines()[2:]]
    assert rows[:5] == [
        "success",
        "collision",
        "collision: ego at fault",
        "collision: struck",
        "collision: other at fault",
    ]
    assert "| collision: ego at fault | 16.7 % |" in table
    assert "fault" not in outcome_table(summarise(unrecorded(results())))


def test_the_own_population_table_adds_the_fault_columns_only_where_every_entry_has_them():
    recorded = own_population_comparison({1: {"masked": results(), "unmasked": results()}})
    header = own_population_table(recorded).splitlines()[0]
    assert header.endswith("| ego at fault (95 % CI) | struck (95 % CI) | other at fault (95 % CI) |")
    assert recorded["by_level"]["1"]["masked"]["ego_at_fault"]["count"] == 1
    mixed = own_population_comparison({1: {"masked": results(), "unmasked": unrecorded(results())}})
    assert "fault" not in own_population_table(mixed).splitlines()[0]


def test_the_matrix_csv_has_the_classes_of_the_cells_that_recorded_them(tmp_path):
    cells = [{"policy": 1, "env": 0, "first_seed": 0, "key": "k", **summarise(results())}]
    write_matrix({"rows": [1], "columns": [0], "episodes": 6, "base_seed": 0, "cells": cells}, tmp_path)
    (row,) = csv.DictReader((tmp_path / "matrix.csv").open())
    assert row["fault_ego_at_fault_count"] == "1" and float(row["fault_struck_rate"]) == 1 / 6
    assert set(f"fault_{f}_count" for f in FAULTS) <= set(row)
    assert float(row["fault_struck_ci_high"]) == wilson_interval(1, 6)[1]
