"""The ``env-table`` command's publishing: it names its docs section, and ``publish`` renders the section of a
recorded run from its record."""

from __future__ import annotations

from levelk_sumo.cli.app import main
from levelk_sumo.cli.publish_command import renderer_of
from levelk_sumo.experiments import CLI
from levelk_sumo.reporting.tables import env_table_body
from levelk_sumo.schema import write_record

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
