"""The curriculum x environment table (``env-table``): every cell on the same episodes, identical stores give
identical cells, finished cells read back, bad input named before any episode runs, and its record and
table."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from levelk_sumo.cli.app import main
from levelk_sumo.evaluation import env_table as env_table_module
from levelk_sumo.evaluation.env_table import RECORD
from levelk_sumo.reporting.tables import env_table, env_table_body
from levelk_sumo.resources import CHECKOUT
from levelk_sumo.schema import migrate, read_record

STORE = CHECKOUT / "experiments" / "curriculum" / "policies"
EPISODES = 2


def command(out: Path, column_file: Path, *extra: str) -> list[str]:
    return [
        "env-table",
        "--row",
        f"first={STORE}",
        "--row",
        f"again={STORE}",
        "--column",
        "v0=",
        "--column",
        f"rear={column_file}",
        "--levels",
        "1",
        "--training-seeds",
        "0",
        "--episodes",
        str(EPISODES),
        "--workers",
        "1",
        "--no-progress",
        "--out",
        str(out),
        *extra,
    ]


@pytest.fixture(scope="module")
def column_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("columns") / "rear.yaml"
    path.write_text("physics:\n  reference_point: rear_axle\n")
    return path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, column_file):
    """Level 1 of the shipped store under two names, in the default env and a physics variant (paper traffic)."""
    out = tmp_path_factory.mktemp("env_table")
    assert main(command(out, column_file)) == 0
    return out, read_record(out / RECORD, "env_table")


@pytest.mark.sumo
def test_every_cell_plays_the_same_episodes_and_identical_stores_agree(tiny):
    out, table = tiny
    assert table["levels"] == [1] and table["training_seeds"] == [0] and table["episodes"] == EPISODES
    assert sorted((c["row"], c["column"]) for c in table["cells"]) == [
        ("again", "rear"),
        ("again", "v0"),
        ("first", "rear"),
        ("first", "v0"),
    ]
    assert len(table["cells_computed"]) == 4
    assert all(c["level"] == 1 and c["seed"] == 0 and "results" not in c for c in table["cells"])
    assert table["rows"] == {
        "first": "experiments/curriculum/policies",
        "again": "experiments/curriculum/policies",
    }
    assert table["columns"]["rear"]["physics"]["reference_point"] == "rear_axle"
    assert "physics" not in table["columns"]["v0"]  # the default env: no physics departures in its identity
    assert all(c["scene"]["n_cars"] == [50, 50] for c in table["columns"].values())
    episodes = {}
    for cell in table["cells"]:
        record = read_record(out / "cells" / f"{cell['label']}-{cell['key']}.json", "batch")
        episodes[cell["row"], cell["column"]] = record["results"]
        assert [r["seed"] for r in record["results"]] == list(
            range(table["first_seed"], table["first_seed"] + 2)
        )
    for column in ("v0", "rear"):
        assert episodes["first", column] == episodes["again", column]  # the same store: the same outcomes
        first, again = (
            next(c for c in table["cells"] if (c["row"], c["column"]) == (row, column))
            for row in ("first", "again")
        )
        assert (first["success"], first["collision"]) == (again["success"], again["collision"])


@pytest.mark.sumo
def test_a_second_run_reads_every_cell_back(tiny, column_file, capsys):
    out, table = tiny
    assert main(command(out, column_file)) == 0
    again = read_record(out / RECORD, "env_table")
    assert again["cells_computed"] == [] and "0 cell(s) computed" in capsys.readouterr().out
    assert again["cells"] == table["cells"]


@pytest.mark.sumo
def test_the_markdown_table_has_a_row_per_level_and_store_and_a_column_per_env(tiny):
    _, table = tiny
    lines = env_table(table).splitlines()
    assert lines[0] == "| level | policies \\ evaluated in | v0 | rear |"
    assert [line.split(" | ")[1] for line in lines[2:]] == ["first", "again"]
    assert all(line.count("success ") == 2 and line.count("collision ") == 2 for line in lines[2:])
    body = env_table_body(
        table, "python -m levelk_sumo.cli env-table ...", "outputs/env_table/env_table.json"
    )
    assert f"{EPISODES} episodes" in body and "Wilson" in body and "training seed 0 alone" in body
    assert "`python -m levelk_sumo.cli env-table ...`" in body and "v0 the default env" in body


def test_a_table_over_seeds_shows_the_across_seed_estimate_and_says_what_was_resampled():
    estimate = {"mean": 0.5, "ci95": [0.25, 0.75]}
    table = {
        "levels": [1, 3],
        "episodes": 10,
        "first_seed": 100,
        "training_seeds": [0, 1, 2],
        "rows": {"v0": "experiments/curriculum/policies"},
        "columns": {"v0": {"scene": {"n_cars": [50, 50]}}, "v1": {"scene": {"n_cars": [50, 50]}}},
        "column_files": {"v0": None, "v1": "experiments/merge_v1/env.yaml"},
        "bootstrap": {
            "reps": 10_000,
            "rng": 0,
            "kind": "percentile",
            "resamples": "training seeds x episodes",
        },
        "cells": [],
        "across_seeds": [
            {"level": lv, "row": "v0", "column": c, "success": estimate, "collision": estimate}
            for lv in (1, 3)
            for c in ("v0", "v1")
        ],
    }
    lines = env_table(table).splitlines()
    assert lines[2] == (
        "| 1 | v0 | success 50.0 % (25.0–75.0), collision 50.0 % | success 50.0 % (25.0–75.0), collision 50.0 % |"
    )
    assert len(lines) == 4
    body = env_table_body(table, "cmd", "src")
    assert "over training seeds x episodes" in body and "mean over training seeds" in body
    assert "v1 `experiments/merge_v1/env.yaml`" in body and "training seeds 0, 1, 2" in body


@pytest.fixture
def no_episodes(monkeypatch):
    """Fails the test if any episode would run."""

    def refuse(*args, **kwargs):
        raise AssertionError("an episode ran before the bad input was named")

    monkeypatch.setattr(env_table_module, "run_specs", refuse)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--row", "v0", "--column", "v0="], "--row 'v0' must look like NAME=STORE_ROOT"),
        (
            ["--row", f"v0={STORE}", "--column", "=x.yaml"],
            "--column '=x.yaml' must look like NAME=CONFIG_YAML",
        ),
        (["--row", f"v0={STORE}", "--column", "v0=", "--levels", "9"], "unknown level 9"),
        (["--row", f"v0={STORE}", "--column", "v0=", "--levels", "1,x"], "--levels is a comma-separated"),
        (["--row", f"v0={STORE}", "--column", "v1=no/such/env.yaml"], "--column v1: config file not found"),
        (
            ["--row", f"v0={STORE}", "--row", f"v0={STORE}", "--column", "v0="],
            "--row 'v0' given more than once",
        ),
        (["--row", f"v0={STORE}", "--column", "v0=", "--set", "scene.n_carz=[1,1]"], "scene.n_carz"),
        (["--column", "v0="], "at least one --row"),
        (["--row", "a/b=x", "--column", "v0="], "row name 'a/b'"),
    ],
)
def test_bad_input_is_named_before_any_episode_runs(args, message, no_episodes, capsys):
    assert main(["env-table", "--episodes", "1", *args]) == 2
    assert message in capsys.readouterr().err


def test_a_level_a_row_lacks_is_named_with_the_row(tmp_path, no_episodes, capsys):
    (tmp_path / "seed0").mkdir()
    args = ["--row", f"v0={STORE}", "--row", f"empty={tmp_path}", "--column", "v0=", "--levels", "1,3"]
    assert main(["env-table", "--episodes", "1", *args]) == 2
    err = capsys.readouterr().err
    assert "row 'empty'" in err and "missing trained level(s) [1, 3]" in err
    assert main(["env-table", "--episodes", "1", *args[:2], "--column", "v0=", "--training-seeds", "7"]) == 2
    err = capsys.readouterr().err
    assert "row 'v0'" in err and "seed7" in err  # training seed 7 is not in the store


def test_the_record_loads_through_the_migration(tmp_path):
    record = {"schema_version": 1, "levels": [1], "cells": [], "rows": {}, "columns": {}}
    assert migrate(record, "env_table") == {k: v for k, v in record.items() if k != "schema_version"}
    path = tmp_path / RECORD
    path.write_text(json.dumps(record))
    assert read_record(path, "env_table")["levels"] == [1]
