"""``contact-causes``: the table of a hand-made matrix's background contacts by cause (a row per cell
and the totals), the cells computed without causes, one evaluation summary, and
publishing into a named docs section.  No episode runs here."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import levelk_sumo.cli.contact_causes_command as command
from levelk_sumo.cli.app import main
from levelk_sumo.evaluation.episodes import EpisodeResult, summarise
from levelk_sumo.evaluation.matrix import write_matrix
from levelk_sumo.sim.contacts import CAUSE_LABELS, CAUSES


def episodes(with_causes: bool = True, sumo: bool = False) -> list[EpisodeResult]:
    """Four episodes: no contact, a turning pair, a spawn and a follower pair, a turning pair."""
    counts = [{}, {"turning": 1}, {"spawn": 1, "follower": 1}, {"turning": 1}]
    return [
        EpisodeResult(
            seed=i,
            outcome="success",
            steps=10,
            time=5.0,
            reward=1.0,
            stopped_fraction=0.0,
            background_collisions=sum(c.values()),
            unavoidable_at_spawn=False,
            background_contact_causes={k: c.get(k, 0) for k in CAUSES} if with_causes else None,
            sumo_cross_check={
                "pairs": sum(c.values()),
                "sumo_only": 0,
                "footprint_only": int(i == 2),
                "ego_reported": False,
            }
            if sumo
            else None,
        )
        for i, c in enumerate(counts)
    ]


def matrix_folder(folder: Path, cells: dict[tuple[int, int], list[EpisodeResult]]) -> Path:
    """``folder/matrix.json`` (and matrix.csv) of cells with these episodes, as ``evaluate`` writes them."""
    write_matrix(
        {
            "rows": sorted({p for p, _ in cells}),
            "columns": sorted({e for _, e in cells}),
            "episodes": 4,
            "base_seed": 0,
            "cells": [
                {"policy": p, "env": e, "first_seed": 0, "key": "k", **summarise(rs)}
                for (p, e), rs in cells.items()
            ],
        },
        folder,
    )
    return folder


def test_a_matrix_prints_a_row_per_cell_and_the_totals(tmp_path, capsys):
    folder = matrix_folder(tmp_path, {(0, 0): episodes(), (1, 0): episodes()[:2]})
    assert main(["contact-causes", str(folder)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert (
        lines[0]
        == "| policy level | env level | episodes | any contact | "
        + " | ".join(CAUSE_LABELS[c] for c in CAUSES)
        + " |"
    )
    assert (
        lines[2]
        == "| 0 | 0 | 4 | 3 (75.0 %) | 1 (25.0 %) | 2 (50.0 %) | 0 (0.0 %) | 1 (25.0 %) | 0 (0.0 %) | 0 (0.0 %) |"
    )
    assert (
        lines[3]
        == "| 1 | 0 | 2 | 1 (50.0 %) | 0 (0.0 %) | 1 (50.0 %) | 0 (0.0 %) | 0 (0.0 %) | 0 (0.0 %) | 0 (0.0 %) |"
    )
    assert lines[4].startswith("| **all** | | 6 | 4 (66.7 %) | 1 (16.7 %) | 3 (50.0 %) |")
    text = "\n".join(lines)
    assert (
        f"{CAUSE_LABELS['turning']} 3" in text
        and "before the causes" not in text
        and "collision reports" not in text
    )


def test_the_cells_computed_without_causes_are_named(tmp_path, capsys):
    folder = matrix_folder(tmp_path, {(0, 0): episodes(), (0, 1): episodes(with_causes=False)})
    assert main(["contact-causes", str(folder / "matrix.json")]) == 0
    out = capsys.readouterr().out
    assert "| 0 | 1 | 4 | 3 (75.0 %) | – | – |" in out  # its contacts were counted, their causes not
    assert "| **1 cells** | | 4 |" in out
    assert (
        "Computed without the causes of background contacts (none recorded; left out of the totals): p0_e1."
        in out
    )


def test_a_matrix_without_causes_is_an_error_that_names_its_cells(tmp_path, capsys):
    folder = matrix_folder(
        tmp_path, {(0, 0): episodes(with_causes=False), (2, 1): episodes(with_causes=False)}
    )
    assert main(["contact-causes", str(folder)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert (
        captured.err.startswith("error: ")
        and "computed without the causes of background contacts" in captured.err
    )
    assert "(p0_e0, p2_e1)" in captured.err


def test_one_evaluation_summary_prints_its_row_and_a_sumo_cross_check(tmp_path, capsys):
    path = tmp_path / "level1.json"
    path.write_text(
        json.dumps(summarise(episodes(sumo=True)) | {"level": 1, "overrides": {"env_level": None}})
    )
    assert main(["contact-causes", str(path)]) == 0
    out = capsys.readouterr().out
    assert "| 1 | own | 4 | 3 (75.0 %) |" in out and "**all**" not in out
    assert "4 pairs reported, 0 by SUMO only, 1 by the footprints only (1 episodes disagree)" in out


def test_publishing_needs_a_named_section_that_a_page_holds(tmp_path, monkeypatch, capsys):
    folder = matrix_folder(tmp_path, {(0, 0): episodes()})
    assert main(["contact-causes", str(folder), "--update-readme"]) == 2
    assert "--update-readme needs --readme-section NAME" in capsys.readouterr().err
    assert (
        main(["contact-causes", str(folder), "--update-readme", "--readme-section", "no_such_section"]) == 2
    )
    assert (
        "no page of README.md, docs/ or experiments/ holds a section 'no_such_section'"
        in capsys.readouterr().err
    )
    written = {}
    from levelk_sumo.cli import publishing

    monkeypatch.setattr(publishing, "section_page", lambda name: tmp_path / "page.md")
    monkeypatch.setattr(publishing, "replace_section", lambda name, body: written.setdefault(name, body))
    assert main(["contact-causes", str(folder), "--update-readme", "--readme-section", "contacts"]) == 0
    assert list(written) == ["contacts"] and written["contacts"].startswith("| policy level | env level |")
    assert (
        f"by `python -m levelk_sumo.cli contact-causes {folder} --update-readme --readme-section contacts`"
        in written["contacts"]
    )


def test_a_real_section_is_filled_in_place(tmp_path):
    from levelk_sumo.evaluation.contact_causes import read_contact_causes
    from levelk_sumo.reporting.documents import replace_section

    page = tmp_path / "README.md"
    page.write_text("intro\n<!-- contacts:start -->\nnot yet\n<!-- contacts:end -->\nrest\n")
    report = read_contact_causes(matrix_folder(tmp_path / "m", {(0, 0): episodes()}))
    assert (
        replace_section(
            "contacts", command.contact_causes_section(report, "contacts"), tmp_path, say=lambda _: None
        )
        == page
    )
    text = page.read_text()
    assert (
        "not yet" not in text
        and "| 0 | 0 | 4 | 3 (75.0 %) |" in text
        and text.endswith("<!-- contacts:end -->\nrest\n")
    )


@pytest.mark.parametrize("argv", [["contact-causes"], ["contact-causes", "a", "b"]])
def test_the_source_is_one_argument(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and "usage: levelk-sumo" in capsys.readouterr().err
