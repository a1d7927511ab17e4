"""The records' schema: every shipped record loads through the migration, an old record comes forward to
the current one, a later version is refused by name, writers stamp the version, and a config's identity
keeps every committed key while a field added at its default renames nothing."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest
import yaml

from levelk_sumo import schema
from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.config import EnvConfig, from_dict, identity_dict, load_config, save_config, to_dict
from levelk_sumo.schema import (
    SCHEMA_VERSION,
    VERSION_KEY,
    SchemaError,
    StaleRecordError,
    migrate,
    read_record,
)
from levelk_sumo.training_config import TrainConfig, recorded_train_config

REPO = Path(__file__).resolve().parents[1]


def record_kind(path: str) -> str | None:
    """The kind of a committed file that is a record (None: an input, e.g. a training config to read)."""
    name, parts = Path(path).name, Path(path).parts
    if name.endswith(".yaml"):
        return (
            "train_config"
            if name == "config.yaml"
            else "env_config"
            if name.endswith(".config.yaml")
            else None
        )
    if "cells" in parts:
        return "batch"
    fixed = {
        "metadata.json": "policy_metadata",
        "evaluation.json": "summary",
        "matrix.json": "matrix",
        "matrix_seeds.json": "matrix_seeds",
        "traffic_table.json": "traffic_table",
        "env_table.json": "env_table",
        "own_population.json": "own_population",
        "lateral_resolution.json": "lateral_resolution",
    }
    if name in fixed:
        return fixed[name]
    prefixes = {
        "comparison": "safety_comparison",
        "safety_causes": "safety_causes",
        "headroom_level": "headroom",
        "baseline_level": "summary",
    }
    kind = next((k for prefix, k in prefixes.items() if name.startswith(prefix)), None)
    if kind is not None:
        return kind
    if "evaluate_level" in parts:
        return "summary"
    seeds_folder = any(
        p == "seeds" or p.startswith("seeds_") for p in parts[:-1]
    )  # seeds, or named: seeds_v1
    if seeds_folder and re.fullmatch(r"level\d+\.seed\d+\.json", name):
        return "summary"  # one training seed's summary beside the across-seed record
    if seeds_folder and name.startswith("level"):
        return "across_seeds"
    raise AssertionError(
        f"{path}: a committed JSON file of no known kind of record (add it here and to schema)"
    )


def shipped_records() -> list[tuple[str, str]]:
    """(path, kind) of every committed record outside tests/."""
    names = subprocess.run(
        ["git", "ls-files", "*.json", "*.yaml"], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout.split()
    found = [(n, record_kind(n)) for n in names if not n.startswith(("tests/", "configs/", "."))]
    return [(n, k) for n, k in found if k is not None]


@pytest.fixture(scope="module")
def records() -> list[tuple[str, str]]:
    if not (REPO / ".git").exists():
        pytest.skip("needs a git checkout")
    return shipped_records()


def test_every_shipped_record_loads_through_the_migration(records):
    kinds = {kind for _, kind in records}
    assert {"policy_metadata", "batch", "matrix", "summary", "train_config", "across_seeds"} <= kinds
    for name, kind in records:
        path = REPO / name
        if kind == "train_config":
            config = recorded_train_config(yaml.safe_load(path.read_text()), path)
            assert config.validate().env.learned_after_passing in ("policy", "cruise"), name
        elif kind == "env_config":
            assert from_dict(EnvConfig, migrate(yaml.safe_load(path.read_text()), kind, path)).validate()
        else:
            record = read_record(path, kind)
            assert VERSION_KEY not in record, name
            if kind == "policy_metadata":
                assert recorded_train_config(record["config"]).validate(), name
                assert from_dict(EnvConfig, record["env_config"]).validate(), name


def test_the_policy_store_reads_metadata_of_schema_0_as_the_current_schema():
    raw = json.loads((PolicyStore().level_dir(1) / "metadata.json").read_text())
    assert "learned_after_passing" not in raw["config"]["env"]  # trained before the field existed
    meta = PolicyStore().metadata(1)
    assert meta["config"]["env"]["learned_after_passing"] == meta["env_config"]["learned_after_passing"]
    assert meta["config"]["env"]["learned_after_passing"] == "policy"  # the behaviour it was trained under


def test_an_old_record_migrates_to_the_current_one_and_stays_as_it_was():
    current = to_dict(TrainConfig())
    old = json.loads(json.dumps(current))
    del old["env"]["learned_after_passing"]
    migrated = migrate(old, "train_config")
    assert "learned_after_passing" not in old["env"]  # the record itself is not changed
    assert migrated["env"]["learned_after_passing"] == "policy" and migrated != current
    assert to_dict(recorded_train_config(old)) == dict(
        current, env=dict(current["env"], learned_after_passing="policy")
    )
    assert migrate(schema.stamped(current), "train_config") == current  # a current record: only unstamped
    # a schema-0 run's kept models: a list of rows, or the one best model of a run before it kept several
    row = {"timesteps": 200, "success": 0.5, "collision": 0.1, "model": "best_model.200.zip"}
    assert migrate([row], "candidates") == {"candidates": [row]} == migrate(row, "candidates")


def test_a_later_version_is_refused_naming_the_file_and_the_version(tmp_path):
    path = tmp_path / "matrix.json"
    path.write_text(json.dumps({VERSION_KEY: SCHEMA_VERSION + 1, "cells": []}))
    with pytest.raises(
        SchemaError, match=rf"{path}.* schema version {SCHEMA_VERSION + 1}, newer than .* update"
    ):
        read_record(path, "matrix")
    with pytest.raises(SchemaError, match="no version"):
        migrate({VERSION_KEY: "one"}, "matrix", path)
    with pytest.raises(SchemaError, match="unknown kind"):
        migrate({}, "matrices")
    saved = tmp_path / "config.yaml"
    save_config(EnvConfig(), saved)
    saved.write_text(saved.read_text().replace(f"{VERSION_KEY}: {SCHEMA_VERSION}", f"{VERSION_KEY}: 9"))
    with pytest.raises(SchemaError, match=rf"{saved}.* schema version 9"):
        load_config(EnvConfig, saved)


def test_a_schema_0_summary_without_the_current_counts_is_stale_by_name(tmp_path):
    path = tmp_path / "evaluation.json"
    path.write_text(
        json.dumps({"episodes": 2, "success": {"count": 1}, "unavoidable_at_spawn": {"count": 0}})
    )
    with pytest.raises(StaleRecordError, match=rf"{path}: the summary .* before background collisions"):
        read_record(path, "summary")
    cell = {"episodes": 1, "unavoidable_at_spawn": {}, "background_collisions": {}, "results": [{"seed": 4}]}
    with pytest.raises(StaleRecordError, match="episode 4 .* unavoidable at spawn and background collisions"):
        migrate(cell, "batch", "p1_e0-k.json")


def test_writers_stamp_the_version_and_loaders_read_it_back(tmp_path):
    config = load_config(EnvConfig, None, {"scene.n_cars": "[20,30]"})
    save_config(config, tmp_path / "c.yaml")
    assert yaml.safe_load((tmp_path / "c.yaml").read_text())[VERSION_KEY] == SCHEMA_VERSION
    assert load_config(EnvConfig, tmp_path / "c.yaml") == config
    schema.write_record(tmp_path / "r.json", {"a": 1})
    assert json.loads((tmp_path / "r.json").read_text()) == {VERSION_KEY: SCHEMA_VERSION, "a": 1}
    assert read_record(tmp_path / "r.json", "headroom") == {"a": 1}


# ----------------------------------------------------------------------------- identity


def store_in_checkout(recorded: str) -> Path:
    """The store a matrix recorded (relative to the checkout, or an absolute path into a checkout), in this one."""
    parts = Path(recorded).parts[1 if Path(recorded).is_absolute() else 0 :]
    found = [REPO.joinpath(*parts[i:]) for i in range(len(parts)) if REPO.joinpath(*parts[i:]).is_dir()]
    assert found, f"the store {recorded} is in no folder of the checkout"
    return found[0]


def test_every_committed_cell_key_comes_out_unchanged(records):
    from levelk_sumo.evaluation.matrix import cell_name, make_spec

    checked = 0
    for name, kind in records:
        if kind != "matrix":
            continue
        matrix = read_record(REPO / name, kind)
        base = from_dict(EnvConfig, matrix["config"])
        store = PolicyStore(store_in_checkout(matrix["store"]))
        rows = PolicyStore(store_in_checkout(matrix["policy_store"])) if "policy_store" in matrix else None
        for cell in matrix["cells"]:
            spec = make_spec(
                cell["policy"],
                cell["env"],
                base,
                store,
                matrix["episodes"],
                matrix["base_seed"],
                policy_store=rows,
            )
            assert spec.key == cell["key"], f"{name}: cell {cell_name(cell['policy'], cell['env'])}"
            assert (REPO / name).parent.joinpath("cells", f"{spec.name}-{spec.key}.json").is_file()
            checked += 1
    assert checked > 200  # the cells of every committed matrix


def test_the_identity_of_the_defaults_is_the_frozen_one():
    tree = identity_dict(EnvConfig())
    assert list(tree) == list(schema.IDENTITY_COVERS)
    assert all(tuple(tree[k]) == v for k, v in schema.IDENTITY_COVERS.items() if v is not None)


def test_a_field_added_at_its_default_renames_nothing_and_counts_once_declared():
    tree, defaults = to_dict(EnvConfig()), to_dict(EnvConfig())
    before = schema.identity(tree, defaults)
    added = {**tree, "new_switch": False, "scene": {**tree["scene"], "new_margin": 0.0}}
    with_new = {**defaults, "new_switch": False, "scene": {**defaults["scene"], "new_margin": 0.0}}
    assert schema.identity(added, with_new) == before
    declared = {**added, "new_switch": True, "scene": {**added["scene"], "new_margin": 0.5}}
    out = schema.identity(declared, with_new)
    assert out["new_switch"] is True and out["scene"]["new_margin"] == 0.5


def test_unused_sections_stay_out_and_used_ones_count_whole():
    defaults = to_dict(EnvConfig())
    paper = schema.identity(defaults, defaults)
    assert {"traffic", "background_collisions", "sumo", "safety", "physics"}.isdisjoint(paper)
    sumo = identity_dict(load_config(EnvConfig, None, {"traffic": "sumo"}))
    assert (
        sumo["traffic"] == "sumo" and sumo["sumo"] == defaults["sumo"]
    )  # SUMO's settings under SUMO traffic
    unused = identity_dict(load_config(EnvConfig, None, {"sumo.lateral_resolution": "0.5"}))
    assert unused == paper  # ... and never in paper traffic
    horizon = identity_dict(load_config(EnvConfig, None, {"safety.horizon": "4"}))["safety"]
    assert tuple(horizon) == schema.IDENTITY_SECTIONS["safety"] and horizon["horizon"] == 4.0
    idm = identity_dict(load_config(EnvConfig, None, {"safety.neighbour_front": "idm"}))["safety"]
    assert idm["neighbour_front"] == "idm" and set(idm) == {
        *schema.IDENTITY_SECTIONS["safety"],
        "neighbour_front",
    }
