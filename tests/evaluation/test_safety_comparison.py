"""Masked rows against the shipped environments (evaluate --policy-store), the comparison of two matrices
and of each level in its own training population."""

import json
import shutil
from pathlib import Path

import pytest

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.episodes import UNAVOIDABLE
from levelk_sumo.evaluation.fanout import LocalBackend
from levelk_sumo.evaluation.matrix import make_spec, run_matrix, standard_config
from tests.helpers import command_line, episode_results


def masked_copy(tmp_path, level=1):
    """A store holding the shipped level as if it had been trained with the mask."""
    root = tmp_path / "experiments/masked/policies" / "seed0"
    shutil.copytree(PolicyStore().level_dir(level), root / f"level{level}")
    meta_file = root / f"level{level}" / "metadata.json"
    meta = json.loads(meta_file.read_text())
    meta["config"]["agent"]["safety"] = "mask"
    meta_file.write_text(json.dumps(meta))
    return PolicyStore(root)


def test_a_row_from_another_store_gets_its_own_key_and_the_shipped_keys_stay(tmp_path):
    masked = masked_copy(tmp_path)
    shipped = make_spec(1, 1, standard_config(), PolicyStore(), 10, 3_000_000)
    spec = make_spec(1, 1, standard_config(), PolicyStore(), 10, 3_000_000, policy_store=masked)
    assert shipped.ego_policy is None and spec.ego_policy is not None
    assert [lv for lv, _, _ in spec.policies] == [1]  # the environment's level-1 cars: the shipped level 1
    assert spec.key != shipped.key and spec.env_key != shipped.env_key
    assert (
        make_spec(1, 1, standard_config(), PolicyStore(), 10, 3_000_000, policy_store=PolicyStore()).key
        == shipped.key
    )


@pytest.mark.sumo
def test_masked_rows_play_the_same_environments(tmp_path):
    masked = masked_copy(tmp_path)
    base = standard_config()
    first = 3_000_048  # the cell's episodes 4000048.. hold two collisions unavoidable at spawn (the shipped matrix's)

    def level_1_in_level_0(out, **kw):
        """The one cell (level 1 in environment level 0) of 6 episodes from ``first``, into ``tmp_path / out``."""
        return run_matrix(
            base,
            PolicyStore(),
            tmp_path / out,
            rows=[1],
            cols=[0],
            episodes=6,
            base_seed=first,
            backend=LocalBackend(1),
            progress=False,
            say=lambda _: None,
            **kw,
        )

    plain = level_1_in_level_0("plain")
    rows = level_1_in_level_0("rows", policy_store=masked)
    assert rows["policy_store"] == str(masked.root) and UNAVOIDABLE in rows["cells"][0]
    assert rows["cells"][0]["first_seed"] == plain["cells"][0]["first_seed"]  # the same episodes ...
    assert rows["cells"][0]["key"] != plain["cells"][0]["key"]  # ... of another ego
    assert plain["cells"][0][UNAVOIDABLE]["count"] >= 1


def test_own_population_counts_spawn_collisions_apart_and_pairs_the_episodes():
    from levelk_sumo.evaluation.safety import AVOIDABLE, own_population_comparison, paired_difference

    unmasked = episode_results(["success"] * 6 + ["collision"] * 3 + ["timeout"], unavoidable={6})
    masked = episode_results(["success"] * 8 + ["collision"] + ["timeout"], unavoidable={8})
    comparison = own_population_comparison({3: {"unmasked": unmasked, "masked": masked}})
    entry = comparison["by_level"]["3"]
    assert entry["unmasked"]["collision"]["count"] == 3 and entry["unmasked"][UNAVOIDABLE]["count"] == 1
    assert entry["unmasked"][AVOIDABLE]["count"] == 2
    assert entry["masked"][AVOIDABLE]["count"] == 0 and entry["masked"][UNAVOIDABLE]["count"] == 1
    assert entry["avoidable_under_target"] and entry["success_no_lower"]  # 0 % < 1 %; 80 % >= 60 %
    d = entry["success_difference"]
    assert d["mean"] == pytest.approx(0.2) and d["ci95"][0] <= 0.2 <= d["ci95"][1]
    same = paired_difference(unmasked, unmasked, "success")
    assert same == {"mean": 0.0, "ci95": [0.0, 0.0]}  # identical episodes: no difference, no spread
    worse = own_population_comparison({1: {"unmasked": masked, "masked": unmasked}})["by_level"]["1"]
    assert not worse["avoidable_under_target"] and not worse["success_no_lower"]
    with pytest.raises(ConfigError, match="other episodes"):
        paired_difference(masked[:5], unmasked, "success")


def with_faults(outcomes, faults):
    """EpisodeResults of ``outcomes`` whose collisions have the fault classes ``faults``, in order."""
    import dataclasses

    classes = iter(faults)
    return [
        dataclasses.replace(r, collision_fault=next(classes) if r.outcome == "collision" else None)
        for r in episode_results(outcomes)
    ]


def test_the_shielded_variant_gets_its_paired_differences_and_the_shield_s_bar_in_three_states():
    from levelk_sumo.evaluation.safety import FAILS, HOLDS, UNDETERMINED, own_population_comparison
    from levelk_sumo.reporting.tables import own_population_table

    unmasked = with_faults(["success"] * 6 + ["collision"] * 3 + ["timeout"], ["ego_at_fault"] * 3)
    masked = with_faults(["success"] * 7 + ["collision"] + ["timeout"] * 2, ["ego_at_fault"])
    clean = with_faults(["success"] * 9 + ["collision"], ["other_at_fault"])
    comparison = own_population_comparison({1: {"unmasked": unmasked, "masked": masked, "shielded": clean}})
    entry = comparison["by_level"]["1"]
    assert (
        entry["shielded"]["ego_at_fault"]["count"] == 0 and entry["shielded"]["other_at_fault"]["count"] == 1
    )
    assert entry["shielded_success_difference"]["mean"] == pytest.approx(0.3)
    assert entry["shielded_minus_masked_success"]["mean"] == pytest.approx(0.2)
    bar = entry["shield_bar"]
    assert bar["no_ego_at_fault"] == UNDETERMINED  # none, but in 10 episodes, not 2000
    assert bar["success_not_lower"] == HOLDS  # shielded succeeds wherever unmasked does: the interval is >= 0
    at_fault = with_faults(["success"] * 4 + ["collision"] * 6, ["ego_at_fault"] + ["other_at_fault"] * 5)
    import dataclasses

    at_fault = [
        dataclasses.replace(
            r,
            shield_start_verified=True,
            shield_breach="changed_target_lane" if r.collision_fault == "ego_at_fault" else None,
        )
        for r in at_fault
    ]
    worse = own_population_comparison({1: {"unmasked": unmasked, "masked": masked, "shielded": at_fault}})
    bar = worse["by_level"]["1"]["shield_bar"]
    assert bar["ego_at_fault"] == 1 and bar["no_ego_at_fault"] == FAILS
    assert bar["breaches"]["changed_target_lane"] == 1
    assert "(by the assumption they break: changed target lane 1)" in own_population_table(worse)
    assert bar["success_not_lower"] == UNDETERMINED  # 2 of 10 fewer successes: the interval reaches 0
    same = own_population_comparison({1: {"unmasked": unmasked, "masked": masked, "shielded": unmasked}})
    assert same["by_level"]["1"]["shield_bar"]["success_not_lower"] == HOLDS  # identical: [0, 0]
    table = own_population_table(comparison)
    assert "|  | shielded |" in table and "ego at fault" in table.splitlines()[0]
    assert "Level 1, shielded: 0 ego-at-fault collisions in 10 episodes" in table
    assert "undetermined" in table and "The shield's bar:" in table
    # without a shielded variant the table is the two-variant one
    two = own_population_table(own_population_comparison({1: {"unmasked": unmasked, "masked": masked}}))
    assert "shielded" not in two and "The shield's bar" not in two


def test_the_shield_s_bar_needs_the_fault_classes():
    from levelk_sumo.evaluation.safety import own_population_comparison

    unmasked = episode_results(["success", "collision"])
    with pytest.raises(ConfigError, match="record no fault classes"):
        own_population_comparison({1: {"unmasked": unmasked, "masked": unmasked, "shielded": unmasked}})


def shielded_copy(tmp_path, level=1):
    """A store holding the shipped level as if it had been trained with the fail-safe shield."""
    root = tmp_path / "experiments/shield/policies" / "seed0"
    shutil.copytree(PolicyStore().level_dir(level), root / f"level{level}")
    meta_file = root / f"level{level}" / "metadata.json"
    meta = json.loads(meta_file.read_text())
    meta["config"].setdefault("env", {}).setdefault("safety", {})["mode"] = "shield"
    meta["env_config"]["safety"] = {"mode": "shield", "shield_failsafe_brakes": [8.0, 4.0]}
    meta_file.write_text(json.dumps(meta))
    return PolicyStore(root)


def test_a_shielded_variant_is_evaluated_with_the_shield_it_was_trained_with(tmp_path):
    """The shielded variant's ego is shielded with the level's trained shield settings, which every variant
    takes (the fault classes' timing); the command's other settings stay."""
    import dataclasses

    from levelk_sumo.config import EnvConfig
    from levelk_sumo.evaluation.safety import own_population_specs

    shielded, masked = shielded_copy(tmp_path), masked_copy(tmp_path)
    stores = {"unmasked": PolicyStore(), "masked": masked, "shielded": shielded}
    base = EnvConfig()
    base = dataclasses.replace(base, safety=dataclasses.replace(base.safety, horizon=4.0))
    specs = own_population_specs(1, base, stores, 2, 100)
    assert list(specs) == ["unmasked", "masked", "shielded"]
    assert specs["shielded"].config.safety.mode == "shield"
    assert specs["unmasked"].config.safety.mode == specs["masked"].config.safety.mode == "none"
    assert {s.config.safety.shield_failsafe_brakes for s in specs.values()} == {(8.0, 4.0)}
    assert {s.config.safety.horizon for s in specs.values()} == {4.0}
    assert {s.first_seed for s in specs.values()} == {100}


def test_the_verdicts_three_states_at_their_edges():
    from levelk_sumo.evaluation.safety import (
        FAILS,
        HOLDS,
        SHIELD_BAR_EPISODES,
        UNDETERMINED,
        interval_verdict,
        shield_bar,
    )

    assert interval_verdict([0.0, 0.0]) == HOLDS and interval_verdict([0.01, 0.2]) == HOLDS
    assert interval_verdict([-0.01, 0.0]) == UNDETERMINED and interval_verdict([-0.1, 0.1]) == UNDETERMINED
    assert interval_verdict([-0.2, -1e-9]) == FAILS
    diff = {"mean": 0.0, "ci95": [0.0, 0.0]}

    def entry(n, ego):
        return {"episodes": n, "ego_at_fault": {"count": ego}}

    assert shield_bar(entry(SHIELD_BAR_EPISODES, 0), diff)["no_ego_at_fault"] == HOLDS
    assert shield_bar(entry(SHIELD_BAR_EPISODES - 1, 0), diff)["no_ego_at_fault"] == UNDETERMINED
    assert shield_bar(entry(SHIELD_BAR_EPISODES, 1), diff)["no_ego_at_fault"] == FAILS


def test_safety_own_with_a_shield_store_refuses_its_shield_settings_and_the_default_section(tmp_path, capsys):
    from levelk_sumo.cli.app import main

    shielded, masked = shielded_copy(tmp_path), masked_copy(tmp_path)
    args = command_line(
        "safety-own --policy-store",
        masked.root.parent,
        "--shield-store",
        shielded.root.parent,
        "--episodes 1",
    )
    assert main(args + ["--set", "safety.shield_horizon=7.0"]) == 2
    assert "safety.shield_horizon=7.0: with --shield-store" in capsys.readouterr().err
    assert main(args + ["--update-readme"]) == 2
    assert "would fill the docs section 'safety_own' of the default run" in capsys.readouterr().err


@pytest.mark.sumo
def test_safety_own_plays_both_variants_on_the_same_episodes_and_names_bad_input(tmp_path, capsys):
    from levelk_sumo.cli.app import main

    masked = masked_copy(tmp_path)
    args = command_line(
        "safety-own --policy-store", masked.root.parent, "--episodes 3 --workers 1 --set scene.n_cars=[10,10]"
    )
    assert main(args + ["--out", str(tmp_path / "own")]) == 0
    saved = json.loads((tmp_path / "own" / "own_population.json").read_text())
    assert list(saved["by_level"]) == ["1"] and saved["episodes"] == 3
    # the shipped store, relative to the repository
    assert saved["stores"]["unmasked"] == "experiments/curriculum/policies/seed0"
    for variant in ("unmasked", "masked"):
        e = saved["by_level"]["1"][variant]
        assert e["episodes"] == 3 and sum(e[o]["count"] for o in ("success", "collision", "timeout")) == 3
    out = capsys.readouterr().out
    assert "| 1 | unmasked |" in out and "Level 1: collisions with spawn collisions apart" in out
    # run again: both cells read back, none computed
    assert main(args + ["--out", str(tmp_path / "own")]) == 0
    assert json.loads((tmp_path / "own" / "own_population.json").read_text())["cells_computed"] == []
    assert main(args + ["--levels", "2"]) == 2
    assert "not merging levels" in capsys.readouterr().err
    shielded = shielded_copy(tmp_path)
    assert main(args + ["--shield-store", str(shielded.root.parent), "--out", str(tmp_path / "three")]) == 0
    three = json.loads((tmp_path / "three" / "own_population.json").read_text())
    assert three["by_level"]["1"]["shielded"]["episodes"] == 3 and "shield_bar" in three["by_level"]["1"]
    assert "|  | shielded |" in capsys.readouterr().out
    assert main(args + ["--shield-store", str(masked.root.parent)]) == 2
    assert "was not trained with the fail-safe shield" in capsys.readouterr().err
    assert main(["safety-own", "--policy-store", str(PolicyStore().root.parent), "--levels", "1"]) == 2
    assert "was not trained with the safety layer" in capsys.readouterr().err
    assert main(args + ["--update-readme"]) == 2
    assert "would fill the docs section 'safety_own' of the default run" in capsys.readouterr().err
    assert main(args + ["--readme-section", "safety_causes"]) == 2
    assert "fills sections named safety_own" in capsys.readouterr().err
    assert main(args + ["--update-readme", "--readme-section", "safety_own_nowhere"]) == 2
    assert (
        "no page of README.md, docs/ or experiments/ holds a section 'safety_own_nowhere'"
        in capsys.readouterr().err
    )


def test_the_safety_section_embeds_the_heat_maps_beside_its_matrices(tmp_path, monkeypatch):
    from levelk_sumo.cli import safety_command

    monkeypatch.setattr(safety_command, "CHECKOUT", tmp_path)
    dense = tmp_path / "experiments" / "masked" / "results" / "matrix_dense"
    dense.mkdir(parents=True)
    (dense / "matrix.png").write_bytes(b"png")
    links = safety_command.matrix_figures(
        {
            "unmasked": str(tmp_path / "experiments" / "curriculum" / "results" / "matrix"),
            "masked": str(dense),
        }
    )
    assert (
        links.strip() == "![the masked levels' matrix](../experiments/masked/results/matrix_dense/matrix.png)"
    )
    assert (
        safety_command.matrix_figures(
            {"unmasked": str(tmp_path / "elsewhere"), "masked": str(tmp_path / "x")}
        )
        == ""
    )


def test_the_safety_section_names_its_matrices_and_the_recorded_command():
    from levelk_sumo.cli import safety_command

    comparison = json.loads(
        (
            safety_command.CHECKOUT
            / "experiments"
            / "masked"
            / "results"
            / "safety"
            / "comparison_dense.json"
        ).read_text()
    )
    text = safety_command.safety_section(
        comparison, Path("experiments/masked/results/safety/comparison_dense.json")
    )
    assert f"by `{comparison['command']}`" in text
    assert "unmasked: `experiments/masked/results/matrix_dense_unmasked`" in text
    assert safety_command.default_comparison_name("safety") == "comparison.json"
    assert safety_command.default_comparison_name("safety_dense") == "comparison_dense.json"


def _matrix(background):
    cell = {
        "policy": 1,
        "env": 0,
        "episodes": 10,
        "success": {"count": 7},
        "collision": {"count": 2},
        UNAVOIDABLE: {"count": 1},
        "timeout": {"count": 1},
        "background_collisions": {"count": background},
    }
    return {"rows": [1], "columns": [0], "episodes": 10, "base_seed": 3_000_000, "cells": [cell]}


def test_the_comparison_reports_background_collisions():
    from levelk_sumo.evaluation.safety import compare
    from levelk_sumo.reporting.tables import safety_tables

    both = compare(_matrix(background=4), _matrix(background=6))
    pooled = both["by_level"]["1"]["pooled"]
    assert (
        pooled["unmasked"]["background_collisions"]["rate"] == 0.4
        and pooled["masked"]["background_collisions"]["count"] == 6
    )
    assert "background collisions (95 % CI)" in safety_tables(both)


def test_a_masked_level_evaluated_under_other_safety_settings_is_warned_about():
    import dataclasses
    import warnings

    from levelk_sumo.config import EnvConfig, SafetyParams
    from levelk_sumo.evaluation.episodes import evaluation_env_config
    from levelk_sumo.evaluation.fanout import build_spec, other_safety

    masked = PolicyStore(
        "experiments/masked/policies/seed0"
    )  # the committed masked level 1, trained with the default 2 s horizon
    own = evaluation_env_config(1, None, EnvConfig())
    longer = dataclasses.replace(own, safety=SafetyParams(horizon=4.0))
    assert other_safety(masked.metadata(1), own) == {}
    assert other_safety(masked.metadata(1), longer) == {"horizon": (2.0, 4.0)}
    assert other_safety(PolicyStore().metadata(1), longer) == {}  # an unmasked level has no mask to differ
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        build_spec(1, "own", own, masked, 0, 1, check=False)
        assert not caught
        build_spec(1, "longer", longer, masked, 0, 1, check=False)
    assert len(caught) == 1 and "--set safety.horizon=2.0 evaluates it with its own" in str(caught[0].message)
