"""Experiments as folders of data: recorded commands, their files, and the layout of the checkout."""

import json
import re
import subprocess
from pathlib import Path

import pytest
import yaml

from levelk_sumo.errors import ConfigError
from levelk_sumo.experiments import (
    experiment_commands,
    experiment_names,
    read_commands,
    record_outputs,
    record_sections,
    recorded_command,
)
from levelk_sumo.resources import CHECKOUT, experiment_of

REPO = Path(__file__).resolve().parents[1]


def test_a_recorded_command_is_the_typed_one_with_checkout_paths_made_relative(tmp_path):
    command = recorded_command(
        [
            "evaluate",
            "--out",
            str(tmp_path / "experiments" / "x" / "results" / "m"),
            "--set",
            "scene.gap=[1, 2]",
        ],
        root=tmp_path,
    )
    assert (
        command == "python -m levelk_sumo.cli evaluate --out experiments/x/results/m --set 'scene.gap=[1, 2]'"
    )
    assert recorded_command(["train-level", "--store=/elsewhere/s"], root=tmp_path).endswith(
        "--store=/elsewhere/s"
    )


def test_outputs_inside_an_experiment_record_their_command_and_others_do_not(tmp_path):
    experiment = tmp_path / "experiments" / "demo"
    (experiment / "results").mkdir(parents=True)
    assert experiment_of(experiment / "results" / "a.json", tmp_path) == experiment
    assert experiment_of(tmp_path / "outputs" / "a.json", tmp_path) is None
    written = record_outputs(
        [experiment / "results" / "a.json", tmp_path / "outputs" / "b.json"],
        "python -m levelk_sumo.cli x",
        tmp_path,
    )
    assert written == [experiment / "commands.yaml"]
    assert read_commands(experiment)["outputs"] == {"results/a.json": "python -m levelk_sumo.cli x"}
    assert record_outputs([experiment / "results" / "a.json"], "python -m levelk_sumo.cli x", tmp_path) == []
    record_outputs(
        [experiment / "results" / "a.json"], "python -m levelk_sumo.cli y", tmp_path
    )  # a rerun replaces
    record_sections([(experiment, "demo_section")], "python -m levelk_sumo.cli z")
    outputs = read_commands(experiment)["outputs"]
    assert outputs == {
        "results/a.json": "python -m levelk_sumo.cli y",
        "section:demo_section": "python -m levelk_sumo.cli z",
    }
    assert experiment_commands("demo", tmp_path) == list(outputs.items())
    with pytest.raises(ConfigError, match="no experiment 'nope'"):
        experiment_commands("nope", tmp_path)


def test_a_broken_commands_file_is_named(tmp_path):
    experiment = tmp_path / "experiments" / "demo"
    experiment.mkdir(parents=True)
    (experiment / "commands.yaml").write_text("outputs: [1, 2")
    with pytest.raises(ConfigError, match="commands.yaml is not valid YAML"):
        read_commands(experiment)
    (experiment / "commands.yaml").write_text("outputs: [1, 2]")
    with pytest.raises(ConfigError, match="'outputs' mapping"):
        read_commands(experiment)


def test_every_experiment_records_the_commands_of_what_it_holds():
    """Each committed experiment's commands.yaml is readable, every command is a CLI command, and every
    policy store and result folder it holds is named by a recorded output (or lies inside one)."""
    assert {"curriculum", "masked", "masked_h4", "sumo_traffic", "ablation", "merge_v1"} <= set(
        experiment_names()
    )
    for name in experiment_names():
        outputs = read_commands(REPO / "experiments" / name)["outputs"]
        assert outputs, name
        for output, command in outputs.items():
            assert command.startswith("python -m levelk_sumo.cli "), (name, output)
            assert "/work/" not in command and not re.search(r" /(?!elsewhere)", command), (name, command)
        recorded = [o for o in outputs if not o.startswith("section:")]
        folder = REPO / "experiments" / name
        held = [p.relative_to(folder).as_posix() for p in folder.glob("results/*")]
        held += [p.relative_to(folder).as_posix() for p in folder.glob("policies/seed*/level*")]
        for path in held:
            assert any(path == o or path.startswith(o + "/") or o.startswith(path + "/") for o in recorded), (
                name,
                path,
            )


def _tracked() -> list[str]:
    return subprocess.run(
        ["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout.split()


ALLOWED_TOP_LEVEL = {"levelk_sumo", "tests", "docs", "configs", "sumo_scenarios", "docker", "experiments"}


def test_no_top_level_folder_but_the_allowed_ones_holds_results_or_policies():
    files = _tracked()
    if not files:
        pytest.skip("not a git checkout")
    for path in files:
        top = path.split("/", 1)[0]
        is_result = (
            path.endswith(("model.zip", "evaluation.json", "matrix.json", "metadata.json"))
            or "/cells/" in path
        )
        if is_result:
            assert top in ALLOWED_TOP_LEVEL, path
            assert top == "experiments", f"{path}: results and policies live in an experiment's folder"


def test_no_committed_result_names_an_absolute_path():
    files = [f for f in _tracked() if f.startswith("experiments/") and f.endswith((".json", ".yaml", ".csv"))]
    if not files:
        pytest.skip("not a git checkout")
    absolute = re.compile(
        r'"(/(?:work|home|root|tmp|Users|mnt|srv)/[^"]*)"|^\s*-?\s*[\w.]*:?\s*(/(?:work|home|root|tmp)/\S*)',
        re.M,
    )
    found = []
    for f in files:
        text = (REPO / f).read_text(errors="replace")
        found += [(f, m.group(0)[:80]) for m in absolute.finditer(text)]
    assert not found, found[:10]


def test_the_experiment_command_lists_and_dry_runs(capsys):
    from levelk_sumo.cli import main

    assert main(["experiment"]) == 0
    assert "masked:" in capsys.readouterr().out
    assert main(["experiment", "masked", "--dry-run", "--only", "results/safety/safety_causes_idm.json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out == [
        "results/safety/safety_causes_idm.json: python -m levelk_sumo.cli safety-causes --episodes 500 --seed "
        "2000000 --set safety.neighbour_front=idm --readme-section safety_causes_idm --update-readme"
    ]
    assert main(["experiment", "nope"]) == 2
    assert "no experiment 'nope'" in capsys.readouterr().err
    assert main(["experiment", "masked", "--only", "results/none"]) == 2


def test_commands_files_are_plain_yaml():
    for name in experiment_names():
        record = yaml.safe_load((CHECKOUT / "experiments" / name / "commands.yaml").read_text())
        assert set(record) <= {"outputs", "notes"}, name
        json.dumps(record)  # nothing but strings, lists and mappings
