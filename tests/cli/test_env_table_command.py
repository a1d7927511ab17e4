"""The ``env-table`` command: its publishing (it names its docs section, and ``publish`` renders the section of
a recorded run from its record) and the cells it reuses from other commands."""

from __future__ import annotations

from argparse import Namespace

import pytest

from levelk_sumo.cli.app import main
from levelk_sumo.cli.env_table_command import column_configs, default_out, rows_results
from levelk_sumo.cli.publish_command import renderer_of
from levelk_sumo.evaluation.env_table import run_env_table
from levelk_sumo.experiments import CLI
from levelk_sumo.reporting.tables import env_table_body
from levelk_sumo.resources import CHECKOUT
from levelk_sumo.schema import read_record, write_record
from tests.helpers import command_line

ARGS = ["env-table", "--row", "v0=experiments/curriculum/policies", "--column", "v0=", "--episodes", "1"]


def test_publishing_needs_a_named_section_that_a_page_holds(capsys):
    assert main([*ARGS, "--update-readme"]) == 2
    assert "--update-readme needs --readme-section NAME" in capsys.readouterr().err
    assert main([*ARGS, "--update-readme", "--readme-section", "no_such_env_table"]) == 2
    assert "holds a section 'no_such_env_table'" in capsys.readouterr().err


def test_publish_renders_a_recorded_env_table_from_its_record(tmp_path):
    cell = {"rate": 0.5, "ci95": [0.25, 0.75]}
    table = {
        "levels": [1],
        "episodes": 4,
        "first_seed": 10,
        "training_seeds": [0],
        "rows": {"v0": "experiments/curriculum/policies"},
        "columns": {"v0": {"scene": {"n_cars": [50, 50]}}},
        "column_files": {"v0": None},
        "cells": [{"level": 1, "row": "v0", "column": "v0", "seed": 0, "success": cell, "collision": cell}],
    }
    write_record(tmp_path / "env_table.json", table)
    command = f"{CLI} env-table --row v0=experiments/curriculum/policies --column v0= --update-readme"
    render = renderer_of(command, "some_section")
    assert render is not None
    body = render(tmp_path, command, "some_section")
    assert body.startswith("| level | policies \\ evaluated in | v0 |")
    assert f"written by `{command}`" in body
    assert body.split("; `")[0] == env_table_body(table, command, "x").split("; `")[0]


def test_the_rows_cells_come_from_the_results_of_the_experiments_holding_their_stores():
    rows = {
        "v1": "experiments/merge_v1/policies",
        "v0": "experiments/curriculum/policies",
        "again": "experiments/merge_v1/policies",
    }
    assert rows_results(rows) == [
        CHECKOUT / "experiments" / "merge_v1" / "results",
        CHECKOUT / "experiments" / "curriculum" / "results",
    ]
    assert rows_results({"shipped": None}) == [CHECKOUT / "experiments" / "curriculum" / "results"]


@pytest.mark.sumo
def test_an_evaluation_over_seeds_keeps_its_episodes_and_an_env_table_of_the_same_episodes_reuses_them(
    tmp_path,
):
    """``evaluate-level --seeds`` keeps each seed's episodes in ``cells/`` beside its record and reads them
    back when run again; an env table of the same level, stores, env and episodes copies them in (the same
    key: the same episodes) instead of running them, and gets the same across-seed estimate."""
    own = tmp_path / "own"
    args = command_line(
        "evaluate-level --level 1 --seeds 0,1 --episodes 2 --workers 1 --no-progress --out",
        own / "level1.json",
    )
    assert main(args) == 0
    cells = sorted((own / "level1.episodes" / "cells").glob("*.json"))
    assert [c.name.rsplit("-", 1)[0] for c in cells] == ["level1_seed0", "level1_seed1"]
    written = [c.stat().st_mtime_ns for c in cells]
    assert main(args) == 0
    assert [c.stat().st_mtime_ns for c in cells] == written  # read back, not run again
    evaluation = read_record(own / "level1.seeds.json", "across_seeds")
    table = run_env_table(
        [1],
        {"v0": str(CHECKOUT / "experiments" / "curriculum" / "policies")},
        column_configs({"v0": None}, None),
        seeds=(0, 1),
        episodes=2,
        out=tmp_path / "table",
        progress=False,
        reuse_from=[own],
    )
    assert table["cells_computed"] == [] and len(table["cells_reused"]) == 2
    assert table["across_seeds"][0]["success"] == evaluation["success"]
    assert sorted(c["label"] for c in table["cells"]) == ["level1_v0_seed0_in_v0", "level1_v0_seed1_in_v0"]


def test_a_published_table_lands_in_its_experiment_in_a_folder_named_as_its_section():
    rows = {"v1": "experiments/merge_v1/policies"}
    published = Namespace(update_readme=True, readme_section="env_table_v0_v1")
    assert default_out(published, rows) == CHECKOUT / "experiments/merge_v1/results/env_table_v0_v1"
    other = Namespace(update_readme=True, readme_section="mine")
    assert default_out(other, rows).name == "env_table_mine"
    assert default_out(Namespace(update_readme=False, readme_section=None), rows).name == "env_table"
