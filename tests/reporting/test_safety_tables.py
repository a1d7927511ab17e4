"""Collisions unavoidable at spawn in the summaries and every outcome table, and the masked-against-unmasked
comparison.  (A record without the counts is of schema version 0 and stale: tests/test_schema.py.)"""

import copy
import dataclasses

import pytest

from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.across_seeds import summarise_across_seeds
from levelk_sumo.evaluation.episodes import UNAVOIDABLE, EpisodeResult, format_summary, summarise
from levelk_sumo.evaluation.safety import compare
from levelk_sumo.reporting.tables import (
    MATRIX_LEGEND,
    format_across_seeds,
    markdown_table,
    outcome_table,
    readme_body,
    safety_tables,
    traffic_table,
)


def episode(seed, outcome, steps, time, reward, unavoidable=False, pairs=0):
    return EpisodeResult(seed, outcome, steps, time, reward, 0.0, pairs, unavoidable)


def results():
    out = [episode(i, "success", 20, 10.0, 1.0) for i in range(16)]
    out += [
        episode(16, "collision", 1, 0.2, -1.0, unavoidable=True),
        episode(17, "collision", 9, 4.5, -1.0, pairs=2),
        episode(18, "timeout", 80, 40.0, 0.0),
        episode(19, "collision", 2, 0.6, -1.0),
    ]
    return out


def test_the_summary_counts_the_unavoidable_collisions_apart():
    s = summarise(results())
    assert s["collision"]["count"] == 3 and s[UNAVOIDABLE]["count"] == 1
    assert (
        s[UNAVOIDABLE]["rate"] == pytest.approx(0.05)
        and s[UNAVOIDABLE]["ci95"][0] < 0.05 < s[UNAVOIDABLE]["ci95"][1]
    )
    assert "of which unavoidable at spawn: 5.0 %" in format_summary(s)


def test_outcome_tables_show_the_column_beside_the_collisions_and_the_background_collisions_below():
    s = summarise(results())
    table = outcome_table(s).splitlines()
    assert table[0].endswith("| unavoidable at spawn (95 % CI) |") and table[1] == "|---|---|---|---|---|"
    assert table[3].startswith("| collision | 15.0 % |") and table[3].endswith(" 5.0 % (0.9–23.6 %) |")
    assert table[2].endswith(" – |") and table[4].endswith(" – |")
    assert table[5].startswith("| two other cars touching (any outcome; 2 pairs) | 5.0 % |")
    assert all(line.count("|") == 6 for line in table)


def test_the_traffic_table_shows_them_beside_the_collisions():
    s = summarise(results())
    cells = [{"trained_in": t, "traffic": e, **s} for t in ("paper", "sumo") for e in ("paper", "sumo")]
    rows = traffic_table({"level": 1, "cells": cells}).splitlines()
    assert len(rows) == 4 and all(row.count("|") == 4 for row in rows)
    assert "collision 15.0 % (5.2–36.0) (unavoidable at spawn 5.0 % (0.9–23.6)); time-out" in rows[2]
    assert rows[2].endswith("background collisions in 5.0 % (0.9–23.6) of the episodes |")


def matrix(rows=(1, 3), masked=False):
    cells = []
    for p in rows:
        for e in (0, 1):
            s = summarise(results())
            if masked:  # the masked level: the avoidable collisions turned into successes
                s = summarise(
                    [
                        dataclasses.replace(r, outcome="success")
                        if r.outcome == "collision" and not r.unavoidable_at_spawn
                        else r
                        for r in results()
                    ]
                )
            cells.append({"policy": p, "env": e, "key": f"k{p}{e}", "first_seed": 0, **s})
    return {
        "rows": list(rows),
        "columns": [0, 1],
        "episodes": 20,
        "base_seed": 3_000_000,
        "cells": cells,
        "config": {"scene": {"n_cars": [50, 50]}},
        "wall_time_s": 60.0,
        "backend": "local",
        "cells_computed": [],
        "episodes_run": 0,
        "worker_time_s": 60.0,
    }


def test_the_matrix_table_puts_the_unavoidable_collisions_in_parentheses_and_the_background_in_brackets():
    assert markdown_table(matrix()).splitlines()[2] == "| 1 | 80 / 15 (5) / 5 [5] | 80 / 15 (5) / 5 [5] |"
    assert MATRIX_LEGEND.startswith(
        "success / collision (of which unavoidable at spawn) / time-out; in brackets"
    )
    assert f"Each cell: {MATRIX_LEGEND} rate (%)" in readme_body(matrix(), "make evaluate")


def test_the_across_seed_estimate_has_them_too():
    across = summarise_across_seeds({0: results(), 1: results()}, reps=50)
    assert across[UNAVOIDABLE]["mean"] == pytest.approx(0.05)
    assert "unavoidable_at_spawn" in format_across_seeds(across)


def test_masked_against_unmasked_per_level_pooled_and_by_environment():
    comparison = compare(matrix(), matrix(masked=True))
    assert comparison["levels"] == [1, 3] and comparison["columns"] == [0, 1]
    pooled = comparison["by_level"]["1"]["pooled"]
    assert pooled["unmasked"]["episodes"] == 40 and pooled["unmasked"]["collision"]["count"] == 6
    assert pooled["masked"]["collision"]["count"] == pooled["masked"][UNAVOIDABLE]["count"] == 2
    assert pooled["masked"]["success"]["count"] == 36
    text = safety_tables(comparison)
    assert text.startswith("**Level 1**") and "**Level 3**" in text
    assert "| all 2 (pooled) | unmasked | 80.0 % (" in text and "|  | masked | 90.0 % (" in text
    assert "unavoidable at spawn (95 % CI)" in text.splitlines()[2]


def with_faults(m, faults):
    """Matrix ``m`` whose every cell records the collisions' fault classes ``faults`` (class: count)."""
    out = copy.deepcopy(m)
    for c in out["cells"]:
        c["collision_faults"] = {
            f: {"count": faults.get(f, 0)} for f in ("ego_at_fault", "struck", "other_at_fault")
        }
    return out


def test_shielded_rows_beside_the_other_two_with_the_fault_classes_where_every_cell_has_them():
    shielded = with_faults(matrix(masked=True), {"struck": 1})
    comparison = compare(matrix(), matrix(masked=True), shielded=shielded)
    assert comparison["variants"] == ["unmasked", "masked", "shielded"]
    pooled = comparison["by_level"]["1"]["pooled"]
    assert "ego_at_fault" in pooled["shielded"] and "ego_at_fault" not in pooled["unmasked"]
    row = next(line for line in safety_tables(comparison).splitlines() if "| unmasked |" in line)
    assert row.count("| – ") == 3  # the unmasked cells predate the fault classes
    faults = compare(
        with_faults(matrix(), {"ego_at_fault": 2}), with_faults(matrix(masked=True), {}), shielded=shielded
    )
    pooled = faults["by_level"]["3"]["pooled"]
    assert pooled["unmasked"]["ego_at_fault"]["count"] == 4 and pooled["shielded"]["struck"]["count"] == 2
    text = safety_tables(faults)
    assert "|  | shielded | 90.0 % (" in text and "ego at fault (95 % CI)" in text.splitlines()[2]
    assert text.splitlines()[2].endswith("| other at fault (95 % CI) | background collisions (95 % CI) |")
    with pytest.raises(ConfigError, match="no merging level"):
        compare(matrix(), matrix(masked=True), shielded=matrix(rows=(5,)))
    with pytest.raises(ConfigError, match="other episodes"):
        compare(matrix(), matrix(masked=True), shielded=dict(shielded, episodes=7))


def test_a_comparison_needs_the_same_episodes():
    with pytest.raises(ConfigError, match="other episodes"):
        compare(matrix(), dict(matrix(masked=True), base_seed=1))
    with pytest.raises(ConfigError, match="no merging level"):
        compare(matrix(rows=(2,)), matrix(rows=(2,)))
    assert compare(matrix(), copy.deepcopy(matrix()), levels=[3])["levels"] == [3]
