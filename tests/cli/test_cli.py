"""The command line: results, README sections, and errors that name the problem."""

import json
import shutil
from pathlib import Path

import pytest

from levelk_sumo.cli.app import main
from levelk_sumo.reporting.documents import replace_section
from levelk_sumo.resources import scenario_root

pytestmark = [pytest.mark.sumo]  # starts SUMO


def test_baseline_runs_and_writes_summary(tmp_path, capsys):
    out = tmp_path / "baseline.json"
    code = main(
        [
            "baseline",
            "--episodes",
            "2",
            "--workers",
            "1",
            "--no-progress",
            "--set",
            "scene.n_cars=[10,10]",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    summary = json.loads(out.read_text())
    assert summary["episodes"] == 2
    assert sum(summary[k]["count"] for k in ("success", "collision", "timeout")) == 2
    assert (tmp_path / "baseline.config.yaml").is_file()
    assert "success" in capsys.readouterr().out


def test_config_typo_is_a_clear_error(capsys):
    assert main(["baseline", "--episodes", "1", "--set", "scene.n_carz=[1,1]"]) == 2
    assert "unknown config key 'scene.n_carz'" in capsys.readouterr().err
    assert main(["baseline", "--episodes", "1", "--set", "scene.n_cars=[10,400]"]) == 2
    assert "cannot fit" in capsys.readouterr().err
    assert (
        main(["baseline", "--episodes", "1", "--set", "scene.n_cars=[10,10"]) == 2
    )  # malformed: named, no traceback
    assert "scene.n_cars: '[10,10' is not a list" in capsys.readouterr().err


@pytest.mark.parametrize("command", [["baseline"], ["evaluate-level", "--level", "1"], ["safety-causes"]])
def test_zero_workers_is_refused_not_read_as_all_cores(command, capsys):
    with pytest.raises(SystemExit) as stop:
        main([*command, "--workers", "0"])
    assert stop.value.code == 2 and "--workers: must be at least 1, got 0" in capsys.readouterr().err


def test_unknown_level_and_missing_policy(tmp_path, capsys):
    assert main(["evaluate-level", "--level", "9", "--episodes", "1"]) == 2
    assert "unknown level 9" in capsys.readouterr().err
    assert main(["evaluate-level", "--level", "3", "--episodes", "1", "--store", str(tmp_path)]) == 2
    assert "missing trained level(s) [3]" in capsys.readouterr().err
    assert main(["headroom", "--level", "3", "--episodes", "1", "--store", str(tmp_path)]) == 2
    assert "missing trained level(s) [3]" in capsys.readouterr().err


def test_a_population_a_command_would_ignore_is_refused(tmp_path, capsys):
    """Commands that put a level in its own population name a population they would drop, from --set or a file."""
    for command in (["evaluate-level", "--level", "3"], ["headroom", "--level", "3"], ["safety-own"]):
        assert main([*command, "--episodes", "1", "--set", "population.bottom_levels=[0]"]) == 2
        err = capsys.readouterr().err
        assert "own training population, so --set population.bottom_levels=[0] would be ignored" in err
    mix = tmp_path / "mix.yaml"
    mix.write_text("population:\n  bottom_levels: [0, 5]\n")
    assert main(["evaluate-level", "--level", "3", "--episodes", "1", "--config", str(mix)]) == 2
    err = capsys.readouterr().err
    assert "uses level 3's training population (bottom_levels [0, 1], top_levels [0, 2])" in err
    assert "would ignore the config's population (bottom_levels [0, 5]" in err
    assert (
        main(["evaluate-level", "--level", "3", "--env-level", "1", "--episodes", "1", "--config", str(mix)])
        == 2
    )
    assert "uses level 2's training population" in capsys.readouterr().err  # a level-1 environment's
    train = [
        "train-level",
        "--level",
        "1",
        "--store",
        str(tmp_path / "store"),
        "--runs",
        str(tmp_path / "runs"),
    ]
    assert main([*train, "--set", "env.population.top_levels=[0,2]"]) == 2
    assert "train-level puts each level in its own training population" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()  # refused before a run began


def test_publishing_results_of_another_road_is_refused(tmp_path, monkeypatch, capsys):
    road = shutil.copytree(scenario_root() / "merge", tmp_path / "roads" / "merge")
    (road / "merge.view.xml").write_text((road / "merge.view.xml").read_text() + "<!-- another view -->\n")
    monkeypatch.setenv("LEVELK_SUMO_SCENARIOS", str(tmp_path / "roads"))
    assert main(["evaluate-level", "--level", "1", "--episodes", "1", "--update-readme"]) == 2
    err = capsys.readouterr().err
    assert f"LEVELK_SUMO_SCENARIOS={tmp_path / 'roads'} holds other files" in err


def test_readme_section_replacement(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("a\n<!-- x:start -->\nold\n<!-- x:end -->\nb\n")
    assert replace_section("x", "new table", tmp_path) == readme
    assert readme.read_text() == "a\n<!-- x:start -->\nnew table\n<!-- x:end -->\nb\n"
    assert replace_section("missing", "t", tmp_path) is None


def test_a_run_records_the_command_line_it_was_given(monkeypatch):
    import levelk_sumo.cli.app as cli

    seen = {}
    monkeypatch.setattr(cli, "cmd_claims", lambda ns: seen.setdefault("line", ns.command_line) and 0)
    parser = cli.build_parser()
    parser._subparsers._group_actions[0].choices["claims"].set_defaults(func=cli.cmd_claims)  # the stand-in
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    from levelk_sumo.cli.common import SHIPPED_RESULTS

    assert cli.main(["claims", "--matrix", str(SHIPPED_RESULTS / "matrix" / "matrix.json")]) == 0
    assert seen["line"] == (
        "python -m levelk_sumo.cli claims --matrix experiments/curriculum/results/matrix/matrix.json"
    )  # as typed, the checkout's absolute path made relative


def test_an_evaluation_in_other_traffic_never_overwrites_the_shipped_one(tmp_path, monkeypatch):
    import argparse
    import shutil

    import levelk_sumo.cli.app as cli
    import levelk_sumo.cli.common as common
    from levelk_sumo.agents.store import PolicyStore
    from levelk_sumo.config import EnvConfig

    monkeypatch.setattr(common, "SHIPPED_RESULTS", tmp_path / "results")
    monkeypatch.setattr(common, "OUTPUTS", tmp_path / "outputs")
    shipped, other = PolicyStore(), PolicyStore(tmp_path / "store")
    shutil.copytree(shipped.level_dir(1), other.level_dir(1))
    own = argparse.Namespace(
        out=None, env_level=None, set=None, config=None, update_readme=False, training_seed=0
    )
    quick_look = cli._evaluation_path(own, shipped, 1, EnvConfig())  # no flag: never the shipped file
    assert quick_look.parent == tmp_path / "outputs" / "evaluate_level" and quick_look.name.startswith(
        "level1-"
    )
    published = argparse.Namespace(**{**vars(own), "update_readme": True})
    assert (
        cli._evaluation_path(published, shipped, 1, EnvConfig()) == shipped.level_dir(1) / "evaluation.json"
    )
    assert (
        cli._evaluation_path(own, other, 1, EnvConfig()) == other.level_dir(1) / "evaluation.json"
    )  # a user's store
    varied = argparse.Namespace(**{**vars(published), "set": ["learned_after_passing=policy"]})
    as_policy = EnvConfig(learned_after_passing="policy")
    path = cli._evaluation_path(varied, shipped, 1, as_policy)
    assert path.parent == tmp_path / "results" / "evaluate_level" and path.name.startswith("level1-")
    assert cli._evaluation_path(varied, shipped, 1, EnvConfig()) != path  # another config, another file
    (other.level_dir(1) / "model.zip").write_bytes(b"another policy")
    assert cli._evaluation_path(varied, other, 1, as_policy) != path  # another policy, another file
    assert cli._evaluation_path(
        argparse.Namespace(**{**vars(varied), "out": "x.json"}), shipped, 1, as_policy
    ) == Path("x.json")


def test_claims_of_another_matrix_are_the_matrix_claims_alone(tmp_path, capsys):
    from tests.evaluation.test_claims import matrix_of, paper_like

    assert main(["claims", "--matrix", str(tmp_path / "nope.json")]) == 2
    assert f"the claims need results that are missing: {tmp_path / 'nope.json'}" in capsys.readouterr().err
    (tmp_path / "matrix.json").write_text(json.dumps(matrix_of(paper_like, lambda p, e: 0.03)))
    assert main(["claims", "--matrix", str(tmp_path / "matrix.json")]) == 0
    table = capsys.readouterr().out
    assert (
        "… regardless of the environment" in table and "own training population" not in table
    )  # not the store's


def test_an_evaluation_over_seeds_keeps_a_level_s_own_evaluation_of_other_episodes(tmp_path):
    import argparse
    import shutil

    import levelk_sumo.cli.app as cli
    from levelk_sumo.agents.store import PolicyStore
    from levelk_sumo.config import EnvConfig
    from levelk_sumo.schema import stamped

    store = PolicyStore(tmp_path / "store" / "seed0")
    shutil.copytree(PolicyStore().level_dir(1), store.level_dir(1))
    (store.level_dir(1) / "evaluation.json").write_text(
        json.dumps(stamped({"episodes": 2000, "first_seed": 2_000_000}))  # the part of it that counts here
    )
    ns = argparse.Namespace(
        out=None,
        env_level=None,
        set=None,
        config=None,
        update_readme=True,
        training_seed=0,
        seeds="all",
        episodes=500,
        seed=2_000_000,
    )
    kept = cli._evaluation_path(ns, store, 1, EnvConfig())
    assert kept != store.level_dir(1) / "evaluation.json" and kept.parent.name == "evaluate_level"
    same = argparse.Namespace(**{**vars(ns), "episodes": 2000})
    assert cli._evaluation_path(same, store, 1, EnvConfig()) == store.level_dir(1) / "evaluation.json"
    single = argparse.Namespace(
        **{**vars(ns), "seeds": None}
    )  # one level on purpose: it replaces its own file
    assert cli._evaluation_path(single, store, 1, EnvConfig()) == store.level_dir(1) / "evaluation.json"
