"""The causes of background contacts in results, summaries and matrix cells: summarised per cause,
kept in a cell's record and read back, records of schema version 0 without them loading (and not stale),
and read back from a matrix or an evaluation summary by ``contact-causes``.  No episode runs here."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.contact_causes import read_contact_causes
from levelk_sumo.evaluation.episodes import EpisodeResult, format_summary, summarise, wilson_interval
from levelk_sumo.evaluation.fanout import batch_record, episode_results
from levelk_sumo.schema import migrate, read_record
from levelk_sumo.sim.contacts import CAUSES

REPO = Path(__file__).resolve().parents[2]
NEW_FIELDS = ("background_contact_causes", "sumo_cross_check")


def causes(**counts) -> dict[str, int]:
    return {c: counts.get(c, 0) for c in CAUSES}


def check(pairs=0, sumo_only=0, footprint_only=0, ego_reported=False) -> dict:
    return {
        "pairs": pairs,
        "sumo_only": sumo_only,
        "footprint_only": footprint_only,
        "ego_reported": ego_reported,
    }


def results(cross_check: bool = False) -> list[EpisodeResult]:
    """Four episodes: no contact; two turning pairs; a spawn pair and a turning pair; one follower pair."""
    per_episode = [causes(), causes(turning=2), causes(spawn=1, turning=1), causes(follower=1)]
    checks = [
        check(),
        check(2, footprint_only=0),
        check(2, sumo_only=1, footprint_only=1),
        check(1, ego_reported=True),
    ]
    outcomes = ["success", "timeout", "success", "collision"]
    return [
        EpisodeResult(
            seed=i,
            outcome=outcomes[i],
            steps=10 + i,
            time=5.0,
            reward=1.0 - i,
            stopped_fraction=0.1 * i,
            background_collisions=sum(c.values()),
            unavoidable_at_spawn=False,
            background_contact_causes=c,
            sumo_cross_check=checks[i] if cross_check else None,
        )
        for i, c in enumerate(per_episode)
    ]


def without_new_fields(rs: list[EpisodeResult]) -> list[EpisodeResult]:
    return [dataclasses.replace(r, background_contact_causes=None, sumo_cross_check=None) for r in rs]


def test_the_summary_counts_pairs_and_episodes_per_cause_in_their_order():
    summary = summarise(results())
    by_cause = summary["background_contact_causes"]
    assert list(by_cause) == list(CAUSES)
    assert by_cause["turning"] == {
        "pairs": 3,
        "episodes": 2,
        "rate": 0.5,
        "ci95": list(wilson_interval(2, 4)),
    }
    assert (by_cause["spawn"]["pairs"], by_cause["spawn"]["episodes"]) == (1, 1)
    assert (
        by_cause["follower"]["pairs"],
        by_cause["follower"]["episodes"],
        by_cause["follower"]["rate"],
    ) == (1, 1, 0.25)
    assert by_cause["other"] == {"pairs": 0, "episodes": 0, "rate": 0.0, "ci95": list(wilson_interval(0, 4))}
    assert sum(c["pairs"] for c in by_cause.values()) == summary["background_collisions"]["pairs"] == 5
    assert "sumo_cross_check" not in summary  # paper traffic: no SUMO reports


def test_the_old_summary_keys_and_values_stay_as_they_were():
    new, old = summarise(results(cross_check=True)), summarise(without_new_fields(results(cross_check=True)))
    assert set(new) - set(old) == set(NEW_FIELDS)
    assert {k: v for k, v in new.items() if k not in NEW_FIELDS} == old
    mixed = results()[:2] + without_new_fields(results())[2:]  # one result without causes: no cause summary
    assert "background_contact_causes" not in summarise(mixed)


def test_the_cross_check_sums_the_counts_and_the_episodes_that_disagree():
    x = summarise(results(cross_check=True))["sumo_cross_check"]
    assert x == {
        "pairs": 5,
        "sumo_only": 1,
        "footprint_only": 1,
        "episodes_with_disagreement": 1,
        "ego_reported": 1,
        "ego_disagreements": 0,
    }
    rs = results(cross_check=True)
    rs[0] = dataclasses.replace(
        rs[0], sumo_cross_check=check(ego_reported=True)
    )  # SUMO saw the ego hit; a success
    assert summarise(rs)["sumo_cross_check"]["ego_disagreements"] == 1


def test_the_printed_summary_lists_the_causes_seen_and_the_cross_check():
    text = format_summary(summarise(results(cross_check=True)))
    line = next(t for t in text.splitlines() if t.startswith("background contacts by cause"))
    assert (
        line
        == "background contacts by cause: turning 2 episodes (3 pairs), spawn 1 episode (1 pair), follower 1 episode (1 pair)"
    )
    assert "5 pairs reported, 1 by SUMO only, 1 by the footprints only (1 episodes disagree)" in text
    old = format_summary(summarise(without_new_fields(results())))
    assert "by cause" not in old and "SUMO" not in old
    quiet = [
        dataclasses.replace(r, background_contact_causes=causes(), background_collisions=0) for r in results()
    ]
    assert "background contacts by cause: none" in format_summary(summarise(quiet))


def record_of(rs: list[EpisodeResult]) -> dict:
    """A cell's record as ``run_specs`` writes it (through JSON)."""
    spec = SimpleNamespace(policy=1, label="p1_e0", first_seed=0, key="0123456789abcdef")
    return json.loads(json.dumps(batch_record(spec, rs, 1.0)))


def test_a_cell_record_keeps_the_causes_and_reads_them_back():
    rs = results(cross_check=True)
    record = record_of(rs)
    assert record["results"][2]["background_contact_causes"] == causes(spawn=1, turning=1)
    assert record["results"][2]["sumo_cross_check"] == check(2, sumo_only=1, footprint_only=1)
    assert episode_results(migrate(record, "batch")) == rs
    assert record["background_contact_causes"] == json.loads(
        json.dumps(summarise(rs)["background_contact_causes"])
    )


def test_a_schema_0_record_without_the_causes_loads_and_is_not_stale():
    record = record_of(results())
    for r in record["results"]:
        for name in NEW_FIELDS:
            del r[name]  # as the committed cells were written
    loaded = episode_results(migrate(record, "batch"))  # not stale: not run again for them
    assert all(r.background_contact_causes is None and r.sumo_cross_check is None for r in loaded)
    assert not set(NEW_FIELDS) & set(summarise(loaded))


def test_the_committed_cells_load_and_summarise_as_they_were_written():
    for path in sorted((REPO / "experiments" / "curriculum" / "results" / "matrix" / "cells").glob("*.json"))[
        :6
    ]:
        record = read_record(path, "batch")
        loaded = episode_results(record)
        assert all(r.background_contact_causes is None for r in loaded)
        again = json.loads(json.dumps(summarise(loaded)))
        assert again == {
            k: v
            for k, v in record.items()
            if k not in ("policy", "label", "first_seed", "key", "worker_time_s", "results")
        }, path.name


def matrix_cell(policy: int, env: int, rs: list[EpisodeResult]) -> dict:
    return {
        "policy": policy,
        "env": env,
        "first_seed": 1000 * policy + 100 * env,
        "key": "k",
        **summarise(rs),
    }


def write_matrix_folder(folder: Path, cells: list[dict]) -> Path:
    from levelk_sumo.evaluation.matrix import write_matrix

    matrix = {
        "rows": sorted({c["policy"] for c in cells}),
        "columns": sorted({c["env"] for c in cells}),
        "episodes": 4,
        "base_seed": 0,
        "cells": cells,
    }
    write_matrix(matrix, folder)
    return folder


def test_a_matrix_is_read_back_cell_by_cell_with_its_totals(tmp_path):
    folder = write_matrix_folder(tmp_path, [matrix_cell(0, 0, results()), matrix_cell(1, 0, results()[:2])])
    report = read_contact_causes(folder)
    assert report["kind"] == "matrix" and report["without_causes"] == []
    assert [(r["name"], r["episodes"], r["any"]["episodes"]) for r in report["rows"]] == [
        ("p0_e0", 4, 3),
        ("p1_e0", 2, 1),
    ]
    totals = report["totals"]
    assert totals["episodes"] == 6 and totals["any"]["episodes"] == 4 and totals["any"]["pairs"] == 7
    assert totals["causes"]["turning"]["episodes"] == 3 and totals["causes"]["turning"]["pairs"] == 5
    assert (
        totals["causes"]["turning"]["ci95"] == list(wilson_interval(3, 6))
        and "sumo_cross_check" not in totals
    )
    assert read_contact_causes(folder / "matrix.json")["rows"] == report["rows"]
    header = (folder / "matrix.csv").read_text().splitlines()[0].split(",")
    assert header[-2 * len(CAUSES) :] == [f"contact_{c}_{f}" for c in CAUSES for f in ("episodes", "pairs")]


def test_cells_without_causes_are_named_and_left_out_of_the_totals(tmp_path):
    folder = write_matrix_folder(
        tmp_path, [matrix_cell(0, 0, results()), matrix_cell(0, 1, without_new_fields(results()))]
    )
    report = read_contact_causes(folder)
    assert (
        report["without_causes"] == ["p0_e1"]
        and report["totals"]["episodes"] == 4
        and report["totals"]["cells"] == 1
    )


def test_a_matrix_without_any_causes_is_refused_by_name(tmp_path):
    folder = write_matrix_folder(
        tmp_path, [matrix_cell(p, e, without_new_fields(results())) for p in (0, 1) for e in (0, 1)]
    )
    with pytest.raises(ConfigError, match=r"computed without the causes .* \(p0_e0, p0_e1, p1_e0, p1_e1\)"):
        read_contact_causes(folder)
    with pytest.raises(ConfigError, match="computed without the causes"):
        read_contact_causes(
            REPO / "experiments" / "curriculum" / "results" / "matrix"
        )  # the committed matrix recorded none


def test_an_across_seed_matrix_pools_each_cell_over_the_seeds_matrices(tmp_path):
    """Seed 0's matrix in a folder of its own (as matrix_seeds.json names it), seed 1's beside the record."""
    own = write_matrix_folder(
        tmp_path / "matrix", [matrix_cell(0, 0, results()), matrix_cell(1, 0, results()[:2])]
    )
    write_matrix_folder(
        tmp_path / "seeds" / "seed1", [matrix_cell(0, 0, results()[1:]), matrix_cell(1, 0, results())]
    )
    record = {
        "training_seeds": [0, 1], "seed_matrices": {"0": str(own)}, "rows": [0, 1], "columns": [0], "episodes": 4,
        "cells": [],
    }  # fmt: skip
    (tmp_path / "seeds" / "matrix_seeds.json").write_text(json.dumps(record))
    report = read_contact_causes(tmp_path / "seeds")
    assert [(r["name"], r["episodes"], r["any"]["episodes"]) for r in report["rows"]] == [
        ("p0_e0", 7, 6),
        ("p1_e0", 6, 4),
    ]
    assert report["rows"][0]["causes"]["turning"]["pairs"] == 6 and report["totals"]["episodes"] == 13
    del record["seed_matrices"]  # seed 0 looked for beside the record: missing, and named
    (tmp_path / "seeds" / "matrix_seeds.json").write_text(json.dumps(record))
    with pytest.raises(ConfigError, match="training seed 0's matrix is missing"):
        read_contact_causes(tmp_path / "seeds" / "matrix_seeds.json")


def test_one_evaluation_summary_is_one_row(tmp_path):
    summary = summarise(results()) | {
        "level": 2,
        "first_seed": 0,
        "overrides": {"env_level": 1, "config": None, "set": []},
    }
    path = tmp_path / "level2.json"
    path.write_text(json.dumps(summary))
    report = read_contact_causes(path)
    (row,) = report["rows"]
    assert report["kind"] == "summary" and (row["policy"], row["env"], row["episodes"]) == (2, 1, 4)
    assert row["causes"]["turning"]["episodes"] == 2
    own = tmp_path / "own.json"
    own.write_text(json.dumps(summary | {"overrides": {"env_level": None}}))
    assert read_contact_causes(own)["rows"][0]["env"] == "own"
    cell = tmp_path / "p3_e2-abc.json"
    cell.write_text(json.dumps(record_of(results()) | {"policy": 3, "label": "p3_e2"}))
    assert (read_contact_causes(cell)["rows"][0]["policy"], read_contact_causes(cell)["rows"][0]["env"]) == (
        3,
        2,
    )


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "no matrix folder or summary JSON"),
        ("not json", "is not a JSON file"),
        ('{"rows": []}', "neither a matrix nor an evaluation summary"),
        ('{"training_seeds": [0, 1], "cells": []}', "training seed 0's matrix is missing"),
        (
            '{"cells": [{"trained_in": "paper", "traffic": "sumo"}]}',
            "not a matrix of policy and environment levels",
        ),
    ],
)
def test_what_is_not_a_matrix_or_summary_is_named(tmp_path, content, message):
    path = tmp_path / "x.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(ConfigError, match=message):
        read_contact_causes(path)


def test_a_folder_without_a_matrix_is_named(tmp_path):
    with pytest.raises(ConfigError, match="no matrix.json in"):
        read_contact_causes(tmp_path)
