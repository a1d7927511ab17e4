"""A level's provenance: the hashes of the levels it was built on, checked whenever the store loads it, and
recorded once afterwards for the levels trained before they were."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from levelk_sumo.agents.provenance import PROVENANCE_FIELDS, backfill_level, file_sha256
from levelk_sumo.agents.store import PolicyStore, seed_store
from levelk_sumo.errors import PolicyError

REPO_ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(p.parent for p in (REPO_ROOT / "experiments").glob("*/policies/seed*/level*/model.zip"))


def store_and_level(folder: Path) -> tuple[PolicyStore, int]:
    return PolicyStore(folder.parent), int(folder.name.removeprefix("level"))


def population_levels(meta) -> list[int]:
    population = meta["env_config"]["population"]
    return sorted({lv for lv in population["bottom_levels"] + population["top_levels"] if lv > 0})


@pytest.mark.parametrize("folder", SHIPPED, ids=lambda p: p.relative_to(REPO_ROOT).as_posix())
def test_every_shipped_level_records_what_it_was_built_on_and_its_store_holds_those_files(folder):
    store, level = store_and_level(folder)
    meta = store.metadata(level)
    assert all(key in meta for key in PROVENANCE_FIELDS), folder
    assert sorted(map(int, meta["lower_level_hashes"])) == population_levels(meta)
    assert meta["sessions"] and len(meta["sessions"]) == meta["resumes"] + 1
    assert meta["sessions"][-1]["git_commit"] == meta["git_revision"].removesuffix("+dirty")
    if folder.match("curriculum/policies/seed2/level2"):  # the one start its commit message names
        assert (
            meta["sessions"][0]["git_commit"].startswith("337912d")
            and "0d69495" in meta["provenance_recorded"]
        )
    # recorded by the trainer, or (levels trained before it recorded them) backfilled once afterwards
    assert meta["provenance_recorded"] == "at training" or meta["provenance_recorded"].startswith(
        "backfilled "
    )
    store.check(level)  # its recorded hashes are its store's files
    if "copied_from" in meta:  # a byte copy of a level of another store: that level's records, named
        origin = REPO_ROOT / meta["copied_from"]
        assert file_sha256(origin / "model.zip") == file_sha256(folder / "model.zip")
        origin_meta = json.loads((origin / "metadata.json").read_text())
        assert {k: meta[k] for k in PROVENANCE_FIELDS} == {k: origin_meta[k] for k in PROVENANCE_FIELDS}
    else:
        for lower, sha in meta["lower_level_hashes"].items():
            assert file_sha256(store.level_dir(int(lower)) / "model.zip") == sha


def shipped_copy(tmp_path: Path, seed: int = 0) -> PolicyStore:
    shutil.copytree(seed_store(None, seed).root, tmp_path / f"seed{seed}")
    return PolicyStore(tmp_path / f"seed{seed}")


def test_a_level_whose_lower_level_file_was_replaced_is_refused_naming_the_level_the_file_and_both_hashes(
    tmp_path,
):
    store = shipped_copy(tmp_path)
    store.load(3)
    recorded = store.metadata(3)["lower_level_hashes"]["2"]
    replaced = store.level_dir(2) / "model.zip"
    shutil.copyfile(seed_store(None, 1).level_dir(2) / "model.zip", replaced)  # seed 1's level 2, same name
    other = file_sha256(replaced)
    for load in (store.load, store.load_model):
        with pytest.raises(PolicyError) as refused:
            load(3)
        message = str(refused.value)
        assert f"level 3 in {store.level_dir(3)}" in message and "lower level 2" in message
        assert recorded in message and other in message and str(replaced) in message
    store.load(
        2
    )  # level 2 itself records only level 1, which is unchanged: the folder name alone says nothing


def test_a_changed_warm_start_source_is_refused(tmp_path):
    store = shipped_copy(tmp_path)
    meta_file = store.level_dir(5) / "metadata.json"
    meta = json.loads(meta_file.read_text())
    meta["warm_start_source"]["sha256"] = "0" * 64
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(PolicyError, match=r"level 5 .* warm-start source with sha256 0{64}"):
        store.load(5)


def strip_provenance(folder: Path) -> dict:
    """Make ``folder``'s metadata what the code before the records wrote; returns the stripped records."""
    meta_file = folder / "metadata.json"
    meta = json.loads(meta_file.read_text())
    stripped = {key: meta.pop(key) for key in PROVENANCE_FIELDS}
    meta_file.write_text(json.dumps(meta, indent=2))
    return stripped


def test_a_level_trained_before_the_records_is_refused_until_they_are_recorded_once(tmp_path, capsys):
    from levelk_sumo.cli.app import main

    store = shipped_copy(tmp_path, seed=1)
    committed = {level: strip_provenance(store.level_dir(level)) for level in (1, 2)}
    store.load(1)  # level 1 trains against the rule-based level 0 only: nothing to check
    with pytest.raises(PolicyError, match=r"level 2 .* records no hashes .* record-hashes .*level2"):
        store.load(2)
    assert main(["record-hashes", str(store.level_dir(2))]) == 0
    assert "match the files" in capsys.readouterr().out
    meta = store.metadata(2)
    assert meta["lower_level_hashes"] == committed[2]["lower_level_hashes"]
    assert meta["sessions"] == committed[2]["sessions"]  # one session, of the recorded git revision
    assert [(s["event"], s["git_commit"]) for s in meta["sessions"]] == [("start", meta["git_revision"])]
    assert meta["provenance_recorded"].startswith("backfilled ")
    store.load(2)
    before = (store.level_dir(2) / "metadata.json").read_bytes()
    assert not backfill_level(store.root, 2)  # once: a record is never overwritten
    assert (store.level_dir(2) / "metadata.json").read_bytes() == before


def test_a_level_copied_from_where_it_trained_is_recorded_from_those_files_and_checked_here(tmp_path, capsys):
    """The merge-v1 case: a level trained by older code in another store, copied into an experiment."""
    from levelk_sumo.cli.app import main

    trained_in = shipped_copy(tmp_path / "trained", seed=0)
    strip_provenance(trained_in.level_dir(2))
    here = PolicyStore(tmp_path / "experiment" / "seed0")
    for level in (1, 2):
        shutil.copytree(trained_in.level_dir(level), here.level_dir(level))
    shutil.copyfile(seed_store(None, 1).level_dir(1) / "model.zip", here.level_dir(1) / "model.zip")
    args = ["record-hashes", str(here.level_dir(2)), "--trained-in", str(trained_in.root)]
    assert main(args) == 2  # recorded from the files it trained against, which this store does not hold
    assert "lower level 1" in capsys.readouterr().err
    shutil.copyfile(trained_in.level_dir(1) / "model.zip", here.level_dir(1) / "model.zip")
    here.load(2)
    note = json.loads((here.level_dir(2) / "metadata.json").read_text())["provenance_recorded"]
    assert (
        str(tmp_path) not in note and "outside the checkout" in note
    )  # a committed record names no machine path
