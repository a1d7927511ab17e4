"""The matrix over training seeds: every seed's cells on the same episodes, the across-seed cells,
the row IQMs and the probabilities of improvement, through the CLI."""

from __future__ import annotations

import json

import pytest

from levelk_sumo.agents.provenance import level_hashes
from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.cli.app import main
from levelk_sumo.config import EnvConfig, load_config
from levelk_sumo.evaluation.matrix import run_matrix_over_seeds
from levelk_sumo.rules import task_of_level
from tests.helpers import command_line

pytestmark = [pytest.mark.sumo, pytest.mark.slow]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """Untrained levels 1 and 2 for training seeds 0 and 1 (different networks): no training."""
    from levelk_sumo.envs.merge_env import LevelKMergeEnv
    from levelk_sumo.training.trainer import TrainConfig, build_model

    base = tmp_path_factory.mktemp("stores")
    for seed in (0, 1):
        store = base / f"seed{seed}"
        for level in (1, 2):
            config = load_config(
                TrainConfig,
                None,
                {
                    "level": str(level),
                    "seed": str(seed),
                    "warm_start": "false",
                    "agent.buffer_size": "1000",
                    "env.scene.n_cars": "[10,10]",
                },
            )
            (store / f"level{level}").mkdir(parents=True)
            build_model(config, LevelKMergeEnv(config.env), PolicyStore(store), store).save(
                store / f"level{level}" / "model.zip"
            )
            (store / f"level{level}" / "metadata.json").write_text(
                json.dumps(
                    {
                        "level": level,
                        "task": task_of_level(level),
                        "config": {"seed": seed},
                        "lower_level_hashes": level_hashes(store, range(1, level)),
                        "evaluations": [
                            {"timesteps": t, "episodes": 20, "success": 0.2 + 0.1 * seed + t / 4000}
                            for t in (0, 500, 1000)
                        ],
                    }
                )
            )
    return base


def test_every_seed_plays_the_same_episodes_and_the_cells_are_across_seed(root, tmp_path):
    stores = {s: PolicyStore(root / f"seed{s}") for s in (0, 1)}
    config = load_config(EnvConfig, None, {"scene.n_cars": "[10,10]"})
    matrix = run_matrix_over_seeds(
        config, stores, tmp_path, [0, 1], [0, 1], episodes=3, progress=False, say=lambda line: None
    )
    assert matrix["training_seeds"] == [0, 1] and len(matrix["cells"]) == 4
    seed_cells = [json.loads((tmp_path / f"seed{s}" / "matrix.json").read_text())["cells"] for s in (0, 1)]
    assert [c["first_seed"] for c in seed_cells[0]] == [
        c["first_seed"] for c in seed_cells[1]
    ]  # the same episodes
    for cell in matrix["cells"]:
        per_seed = cell["success"]["per_seed"]
        assert set(per_seed) == {"0", "1"}
        assert cell["success"]["rate"] == pytest.approx(sum(per_seed.values()) / 2)
        lo, hi = cell["success"]["ci95"]
        assert lo <= cell["success"]["rate"] <= hi
    assert set(matrix["row_success_iqm"]) == {"0", "1"}
    assert matrix["probability_of_improvement"] == []  # levels 3 and 5 are not in these stores
    assert json.loads((tmp_path / "matrix_seeds.json").read_text())["cells"] == matrix["cells"]


def test_seed_0s_cells_of_the_same_episodes_are_read_from_its_own_matrix(root, tmp_path):
    from levelk_sumo.evaluation.matrix import run_matrix

    stores = {s: PolicyStore(root / f"seed{s}") for s in (0, 1)}
    config = load_config(EnvConfig, None, {"scene.n_cars": "[10,10]"})
    own = run_matrix(
        config, stores[0], tmp_path / "own", [0, 1], [0], episodes=2, progress=False, say=lambda line: None
    )
    said = []
    matrix = run_matrix_over_seeds(
        config,
        stores,
        tmp_path / "seeds",
        [0, 1],
        [0],
        episodes=2,
        progress=False,
        say=said.append,
        reuse={0: tmp_path / "own"},
    )
    assert any("seed 0: every cell read from" in line for line in said)
    assert not (tmp_path / "seeds" / "seed0").exists()  # read in place: no copy of seed 0's cells
    seed1 = json.loads((tmp_path / "seeds" / "seed1" / "matrix.json").read_text())
    assert len(seed1["cells_computed"]) == 2  # seed 0 read back, seed 1 run
    assert matrix["cells_computed"] == [f"seed1/{c}" for c in seed1["cells_computed"]]
    assert {c["policy"]: c["success"]["per_seed"]["0"] for c in matrix["cells"]} == {
        c["policy"]: c["success"]["rate"] for c in own["cells"]
    }


def test_the_cli_writes_the_across_seed_matrix_and_its_figures(root, tmp_path, capsys):
    code = main(
        command_line(
            "evaluate --seeds all --store",
            root,
            "--episodes 2 --levels 0,1 --env-levels 0 --workers 1 --set scene.n_cars=[10,10] --out",
            tmp_path,
            "--no-progress",
        )
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "mean over training seeds [0, 1]" in out and "P(improvement)" in out
    assert (tmp_path / "matrix_seeds.png").is_file() and (tmp_path / "training_curves_seeds.png").is_file()
    assert (
        main(
            command_line(
                "evaluate --seeds 0,7 --store",
                root,
                "--episodes 2 --no-progress --set scene.n_cars=[10,10] --out",
                tmp_path,
            )
        )
        == 2
    )
    assert "training seed(s) [7] have no trained level" in capsys.readouterr().err


def test_evaluate_level_over_seeds_writes_each_seed_and_the_estimate(root, tmp_path, capsys):
    out = tmp_path / "level1.json"
    code = main(
        command_line(
            "evaluate-level --level 1 --seeds all --store",
            root,
            "--episodes 3 --workers 1 --set scene.n_cars=[10,10] --out",
            out,
            "--no-progress",
        )
    )
    assert code == 0
    across = json.loads((tmp_path / "level1.seeds.json").read_text())
    assert across["seeds"] == [0, 1] and across["episodes"] == 3
    for s in (0, 1):
        own = json.loads((tmp_path / f"level1.seed{s}.json").read_text())
        assert across["success"]["per_seed"][str(s)] == own["success"]["rate"]
        codes = across["episode_outcomes"]["by_seed"][str(s)]  # every episode's outcome, kept beside
        assert len(codes) == 3 and codes.lower().count("s") == own["success"]["count"]
    assert "over training seeds [0, 1]" in capsys.readouterr().out
    assert (
        main(["evaluate-level", "--level", "3", "--seeds", "all", "--store", str(root), "--no-progress"]) == 2
    )
    assert "no trained seeds of level 3" in capsys.readouterr().err
