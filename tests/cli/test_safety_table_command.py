"""``safety-table`` with the shielded levels' matrix: three variants on the same environments, and bad input
named before anything is written."""

from __future__ import annotations

import json

from levelk_sumo.cli.app import main
from levelk_sumo.evaluation.episodes import summarise
from levelk_sumo.schema import write_record
from tests.helpers import command_line, episode_results


def write_matrix(folder, outcomes):
    """A matrix of merging levels 1 and 3 in environments 0 and 1, every cell the episodes ``outcomes``."""
    s = summarise(episode_results(outcomes))
    cells = [{"policy": p, "env": e, "key": f"k{p}{e}", "first_seed": 0, **s} for p in (1, 3) for e in (0, 1)]
    record = {
        "rows": [1, 3], "columns": [0, 1], "episodes": len(outcomes), "base_seed": 3_000_000, "cells": cells,
        "config": {"scene": {"n_cars": [50, 50]}}, "wall_time_s": 1.0, "backend": "local", "cells_computed": [],
        "episodes_run": 0, "worker_time_s": 1.0,
    }  # fmt: skip
    write_record(folder / "matrix.json", record)
    return folder


def test_the_shielded_rows_come_beside_the_unmasked_and_masked_ones(tmp_path, capsys):
    unmasked = write_matrix(tmp_path / "u", ["success"] * 3 + ["collision"])
    masked = write_matrix(tmp_path / "m", ["success"] * 2 + ["timeout"] * 2)
    shielded = write_matrix(tmp_path / "s", ["success"] * 4)
    out = tmp_path / "comparison.json"
    args = command_line("safety-table --unmasked", unmasked, "--masked", masked, "--shielded", shielded)
    assert main([*args, "--shield-store", str(tmp_path / "shield"), "--out", str(out)]) == 0
    comparison = json.loads(out.read_text())
    assert comparison["variants"] == ["unmasked", "masked", "shielded"]
    assert comparison["by_level"]["3"]["pooled"]["shielded"]["success"]["count"] == 8
    assert "|  | shielded | 100.0 % (" in capsys.readouterr().out


def test_the_shielded_matrix_needs_its_store_and_a_section_of_its_own(tmp_path, capsys, monkeypatch):
    import levelk_sumo.cli.common as common

    monkeypatch.setattr(common, "OUTPUTS", tmp_path / "outputs")
    unmasked = write_matrix(tmp_path / "u", ["success"] * 4)
    args = command_line("safety-table --unmasked", unmasked, "--masked", unmasked, "--shielded", unmasked)
    assert main(args) == 2
    assert "--shielded (the shielded levels' matrix) and --shield-store (their store) go together" in (
        capsys.readouterr().err
    )
    assert main([*args, "--shield-store", str(tmp_path), "--update-readme"]) == 2
    assert "name the shielded one's section (e.g. --readme-section safety_shield)" in capsys.readouterr().err
    assert not (tmp_path / "outputs").exists()  # refused before anything was written
