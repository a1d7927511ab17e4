"""What ``--update-readme`` may publish where: a shipped level's docs section only from the shipped
level's own evaluation (else ``--readme-section`` names the section), the footers that name the
command, and the sections an evaluation over seeds rewrites.  No episode runs here."""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import pytest

import levelk_sumo.cli.app as app
import levelk_sumo.cli.common as common
import levelk_sumo.cli.headroom_command as headroom_command
import levelk_sumo.cli.publishing as publishing
from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.cli.app import build_parser, main
from levelk_sumo.cli.publishing import check_publishing
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.episodes import EpisodeResult
from levelk_sumo.schema import write_record
from tests.helpers import command_line


def no_episodes(*args, **kwargs):
    pytest.fail("an episode ran before the command was refused")


def episodes(n: int = 4) -> list[EpisodeResult]:
    return [
        EpisodeResult(
            i,
            "success" if i % 2 else "collision",
            5,
            2.0,
            1.0,
            0.0,
            background_collisions=0,
            unavoidable_at_spawn=False,
        )
        for i in range(n)
    ]


#: Options that make a run another than the shipped one ({tmp}: the test's tmp_path); the refusal names them.
ANOTHER_RUN = [["--store", "{tmp}"], ["--set", "scene.n_cars=[10,10]"], ["--env-level", "0"]]


@pytest.mark.parametrize(
    "args", [*ANOTHER_RUN, ["--store", "experiments/masked/policies"], ["--config", "{tmp}/x.yaml"]]
)
def test_evaluate_level_refuses_to_fill_the_shipped_section_with_another_evaluation(
    args, tmp_path, monkeypatch, capsys
):
    monkeypatch.setattr(app, "run_batch", no_episodes)
    args = [a.format(tmp=tmp_path) for a in args]
    assert main(["evaluate-level", "--level", "1", "--episodes", "1", "--update-readme", *args]) == 2
    err = capsys.readouterr().err
    assert " ".join(args) in err and "level1" in err and "pass --readme-section NAME" in err


def test_the_shipped_evaluation_and_make_ablation_are_not_refused():
    parser = build_parser()
    for argv in (
        ["evaluate-level", "--level", "3", "--episodes", "500", "--update-readme"],  # make evaluate-level
        ["evaluate-level", "--level", "1", "--store", str(PolicyStore().root.parent), "--update-readme"],
        [
            "evaluate-level",
            "--level",
            "1",
            "--episodes",
            "500",
            "--store",
            "experiments/ablation/policies",
            "--readme-section",
            "ablation",
            "--update-readme",
        ],  # make ablation
        ["evaluate-level", "--level", "1", "--seeds", "all", "--update-readme"],  # the seeds section
        ["evaluate-level", "--level", "1", "--set", "scene.n_cars=[10,10]"],
    ):  # no --update-readme: nothing published
        ns = parser.parse_args(argv)
        check_publishing(ns)  # the one guard main runs first: nothing refused


def test_a_named_section_gets_the_other_evaluation_and_its_command(tmp_path, monkeypatch):
    store = PolicyStore(tmp_path / "store" / "seed0")
    shutil.copytree(PolicyStore().level_dir(1), store.level_dir(1))
    written = {}
    monkeypatch.setattr(app, "build_spec", lambda *a, **k: None)
    monkeypatch.setattr(app, "run_batch", lambda ns, spec, description, cells=None: (episodes(), 1.0))
    monkeypatch.setattr(publishing, "replace_section", lambda name, body: written.setdefault(name, body))
    monkeypatch.setattr(
        app, "refresh_claims_section", lambda *a: pytest.fail("the shipped claims were rewritten")
    )
    monkeypatch.setattr(publishing, "section_page", lambda name: tmp_path / "page.md")
    out = tmp_path / "mine.json"
    assert (
        main(
            command_line(
                "evaluate-level --level 1 --episodes 4 --store",
                tmp_path / "store",
                "--set scene.n_cars=[10,10] --readme-section mine --out",
                out,
                "--update-readme",
            )
        )
        == 0
    )
    assert list(written) == ["mine"] and json.loads(out.read_text())["episodes"] == 4
    assert (
        f"`python -m levelk_sumo.cli evaluate-level --level 1 --episodes 4 --store {tmp_path / 'store'} "
        f"--set 'scene.n_cars=[10,10]' --readme-section mine --out {out} --update-readme`" in written["mine"]
    )  # the command as it was run


def test_an_evaluation_over_seeds_rewrites_the_seeds_and_the_claims_sections(tmp_path, monkeypatch):
    monkeypatch.setattr(common, "SHIPPED_RESULTS", tmp_path / "results")
    monkeypatch.setattr(app, "evaluate_one_seed", lambda ns, level, store, cells=None: episodes())
    rewritten = []
    monkeypatch.setattr(publishing, "replace_section", lambda name, body: rewritten.append(name))
    monkeypatch.setattr(app, "refresh_claims_section", lambda *a: rewritten.append("claims"))
    assert (
        main(["evaluate-level", "--level", "1", "--seeds", "0,1", "--episodes", "4", "--update-readme"]) == 0
    )
    assert rewritten == ["seeds", "claims"]
    assert json.loads((tmp_path / "results" / "seeds" / "level1.json").read_text())["seeds"] == [0, 1]


def test_an_evaluation_over_seeds_of_another_store_fills_its_named_section_from_its_own_files(
    tmp_path, monkeypatch
):
    """E.g. the Merge-v1 levels: their table of level<k>.json beside the result, the command with
    ``--level k``, and the shipped seeds and claims sections left alone."""
    for seed in (0, 1):
        shutil.copytree(
            PolicyStore().level_dir(1), PolicyStore(tmp_path / "store" / f"seed{seed}").level_dir(1)
        )
    monkeypatch.setattr(common, "SHIPPED_RESULTS", tmp_path / "results")
    seed_outs = []

    def one_seed(ns, level, store, cells=None):  # its summary where the run puts it (a seed's own record)
        seed_outs.append(Path(ns.out))
        write_record(Path(ns.out), {"episodes": 4}, indent=2)
        return episodes()

    monkeypatch.setattr(app, "evaluate_one_seed", one_seed)
    written = {}
    monkeypatch.setattr(publishing, "replace_section", lambda name, body: written.setdefault(name, body))
    monkeypatch.setattr(publishing, "section_page", lambda name: tmp_path / "page.md")
    monkeypatch.setattr(
        app, "refresh_claims_section", lambda *a: pytest.fail("the shipped claims were rewritten")
    )
    args = command_line("evaluate-level --level 1 --seeds 0,1 --episodes 4 --store", tmp_path / "store")
    assert main([*args, "--readme-section", "seeds_mine", "--update-readme"]) == 0
    assert list(written) == ["seeds_mine"] and "| 1 | 0, 1 |" in written["seeds_mine"]
    assert (
        f"evaluate-level --level k --seeds 0,1 --episodes 4 --store {tmp_path / 'store'}"
        in written["seeds_mine"]
    )
    across = seed_outs[0].parent / "level1.json"  # each seed's summary beside the across-seed record,
    assert [p.name for p in seed_outs] == ["level1.seed0.json", "level1.seed1.json"]  # not in the table
    assert across.is_file() and across.parent.name == "seeds_mine"


def test_each_seeds_summary_is_noted_as_an_output_of_the_command_over_seeds(tmp_path):
    ns = argparse.Namespace(out=None)
    seed_ns = app._with_seed_out(ns, 1, tmp_path / "level3.json")
    assert seed_ns.out == str(tmp_path / "level3.seed1.json")
    common.wrote(seed_ns, Path(seed_ns.out))  # what the seed's evaluation notes ...
    assert ns.outputs == [tmp_path / "level3.seed1.json"]  # ... the command records


@pytest.mark.parametrize("args", [*ANOTHER_RUN, ["--training-seed", "1"], ["--seed", "5"]])
def test_headroom_refuses_to_overwrite_the_shipped_verdicts_with_another_search(
    args, tmp_path, monkeypatch, capsys
):
    monkeypatch.setattr(headroom_command, "headroom", no_episodes)
    monkeypatch.setattr(headroom_command, "results_dir", lambda ns: tmp_path / "results")
    args = [a.format(tmp=tmp_path) for a in args]
    assert main(["headroom", "--level", "1", "--episodes", "1", "--update-readme", *args]) == 2
    err = capsys.readouterr().err
    assert " ".join(args) in err and "headroom1" in err and "pass --readme-section NAME" in err
    assert not (tmp_path / "results").exists()


def fake_headroom(env, policy, seeds, rollouts):
    n = len(seeds)
    return {
        "episodes": n,
        "success": 0.5,
        "failures": {"collision": n // 2},
        "unavoidable_rate": 0.25,
        "unavoidable_ci95": [0.1, 0.5],
        "reachable_success_bound": 0.75,
        "verdicts": [],
    }


class FakeStore:
    root = PolicyStore().root

    def load(self, level, expect_task=None):
        return None


class FakeEnv:
    def __init__(self, config, background_policies=None):
        self.config = config

    def close(self):
        pass


def test_a_named_headroom_section_gets_its_own_file_and_its_whole_command(tmp_path, monkeypatch):
    written = {}
    monkeypatch.setattr(headroom_command, "results_dir", lambda ns: tmp_path / "results")
    monkeypatch.setattr(publishing, "section_page", lambda name: tmp_path / "page.md")
    monkeypatch.setattr(headroom_command, "headroom", fake_headroom)
    monkeypatch.setattr(headroom_command, "store_of", lambda ns: FakeStore())
    monkeypatch.setattr("levelk_sumo.envs.merge_env.LevelKMergeEnv", FakeEnv)  # imported by the command
    monkeypatch.setattr(headroom_command, "load_background_policies", lambda config, root: {})
    monkeypatch.setattr(publishing, "replace_section", lambda name, body: written.setdefault(name, body))
    assert (
        main(
            command_line(
                "headroom --level 1 --episodes 4 --rollouts 3 --seed 7 --store experiments/masked/policies",
                "--env-level 0 --set scene.n_cars=[10,10] --readme-section headroom_masked1 --update-readme",
            )
        )
        == 0
    )
    assert json.loads((tmp_path / "results" / "headroom_masked1.json").read_text())["episodes"] == 4
    assert list(written) == ["headroom_masked1"]
    assert (
        "`python -m levelk_sumo.cli headroom --level 1 --episodes 4 --rollouts 3 --seed 7 --store experiments/masked/policies "
        "--env-level 0 --set 'scene.n_cars=[10,10]' --readme-section headroom_masked1 --update-readme`"
    ) in written["headroom_masked1"]
    assert not (tmp_path / "results" / "headroom_level1.json").exists()
    out = tmp_path / "elsewhere.json"
    assert (
        main(["headroom", "--level", "1", "--episodes", "2", "--rollouts", "3", "--out", str(out)]) == 0
    )  # no publishing
    assert out.is_file() and list(written) == ["headroom_masked1"]


def test_traffic_table_refuses_a_traffic_of_the_user(capsys):
    assert main(["traffic-table", "--level", "1", "--episodes", "1", "--set", "traffic=sumo"]) == 2
    assert "traffic-table sets the traffic of each cell itself" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args",
    [["--store", "experiments/masked/policies"], ["--set", "scene.n_cars=[10,10]"], ["--env-level", "0"]],
)
def test_an_evaluation_over_seeds_publishes_the_seeds_file_only_for_the_shipped_levels(
    args, monkeypatch, capsys
):
    monkeypatch.setattr(app, "run_batch", no_episodes)
    assert (
        main(["evaluate-level", "--level", "1", "--episodes", "1", "--seeds", "0", "--update-readme", *args])
        == 2
    )
    assert "would fill the docs section 'seeds' of the default run" in capsys.readouterr().err


def test_a_matrix_section_of_its_own_needs_the_matrix_over_seeds_and_a_matrix_seeds_name(monkeypatch, capsys):
    monkeypatch.setattr(app, "run_batch", no_episodes)
    assert main(["evaluate", "--episodes", "1", "--readme-section", "matrix_seeds_v1"]) == 2
    assert "names the section of a matrix over training seeds: add --seeds" in capsys.readouterr().err
    assert main(["evaluate", "--seeds", "0", "--readme-section", "claims_v1", "--update-readme"]) == 2
    assert "this command fills sections named matrix_seeds..." in capsys.readouterr().err


def test_claims_on_another_matrix_over_seeds_take_its_evaluations_and_name_their_section(capsys):
    from levelk_sumo.cli.claims_section import claims_sources

    assert main(["claims", "--evaluations", "experiments/merge_v1/results/seeds"]) == 2
    assert "go with --matrix .../matrix_seeds.json" in capsys.readouterr().err
    assert main(["claims", "--matrix", "x/matrix_seeds.json", "--update-readme"]) == 2
    assert "would fill the docs section 'claims' of the default run" in capsys.readouterr().err
    ns = build_parser().parse_args(
        ["claims", "--matrix", "m/matrix_seeds.json", "--evaluations", "e", "--readme-section", "claims_v1"]
    )
    matrix, evaluations, footer, section = claims_sources(ns)
    assert (str(matrix), str(evaluations), section) == ("m/matrix_seeds.json", "e", "claims_v1")
    assert (
        "claims --matrix m/matrix_seeds.json --evaluations e --readme-section claims_v1 --update-readme"
        in footer
    )


def test_claims_beside_the_shipped_ones_give_each_claim_the_shipped_verdict_too(capsys):
    """``--beside-shipped``: the v1 claims beside the v0 ones; here the shipped results beside themselves, so
    every row's last verdict is its own."""
    from levelk_sumo.cli.claims_section import claims_section_body

    assert main(["claims", "--beside-shipped"]) == 2
    assert "it needs --matrix" in capsys.readouterr().err
    args = [
        "claims",
        "--matrix",
        "experiments/curriculum/results/matrix_seeds/matrix_seeds.json",
        "--evaluations",
        "experiments/curriculum/results/seeds",
        "--beside-shipped",
        "--readme-section",
        "claims_v1",
    ]
    assert main(args) == 0
    printed = capsys.readouterr().out
    section, body = claims_section_body(build_parser().parse_args(args))
    assert section == "claims_v1" and "| verdict, v0: the shipped curriculum |" in body.splitlines()[0]
    rows = [line for line in body.splitlines() if line.startswith("| ") and "(section V)" not in line]
    assert len(rows) == 8
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[3] == cells[-1]  # the same results: the same verdict beside
    assert "--beside-shipped --readme-section claims_v1 --update-readme" in body
    assert printed.splitlines()[0] == body.splitlines()[0]


def test_the_beside_column_holds_the_other_results_verdicts_and_needs_the_same_claims(capsys):
    import dataclasses

    from levelk_sumo.cli.claims_section import claims_sources, shipped_claims_beside
    from levelk_sumo.evaluation.claims import check_claims, read_claim_results
    from levelk_sumo.reporting.tables import claims_table

    claims = check_claims(*read_claim_results(*claims_sources(None)[:2]))
    other = [dataclasses.replace(c, verdict=f"other {k}") for k, c in enumerate(claims)]
    rows = claims_table(claims, ("elsewhere", other)).splitlines()
    assert rows[0].endswith("| verdict, elsewhere |")
    assert [r.rsplit("|", 2)[1].strip() for r in rows[2:]] == [f"other {k}" for k in range(len(claims))]
    with pytest.raises(ValueError, match="not the same claims"):
        claims_table(claims, ("elsewhere", other[:-1]))
    ns = build_parser().parse_args(["claims", "--matrix", "m/matrix_seeds.json", "--beside-shipped"])
    with pytest.raises(ConfigError, match="needs --matrix .* and --evaluations"):
        shipped_claims_beside(ns)
    assert (
        main(["claims", "--matrix", "experiments/curriculum/results/matrix/matrix.json", "--beside-shipped"])
        == 2
    )
    assert "and --evaluations" in capsys.readouterr().err


def test_the_merge_v1_page_names_the_matrix_folder_evaluate_writes_for_its_config():
    """experiments/merge_v1/README.md's claims and contacts commands read the folder that `evaluate --config
    experiments/merge_v1/env.yaml --seeds ...` writes: its name follows the config's hash."""
    import argparse

    from levelk_sumo.cli.common import env_config_from_args
    from levelk_sumo.cli.matrix_commands import results_tag
    from levelk_sumo.resources import CHECKOUT

    ns = argparse.Namespace(config=str(CHECKOUT / "experiments/merge_v1/env.yaml"), set=None)
    tag = results_tag(env_config_from_args(ns, {"scene.n_cars": "[50,50]"}))
    page = (CHECKOUT / "experiments/merge_v1/README.md").read_text()
    assert page.count(f"experiments/merge_v1/results/matrix_seeds{tag}") == 2
