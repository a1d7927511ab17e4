"""The evaluation matrix: per-cell seeds, backends agree, finished cells kept, missing levels named, figures."""

import json
from pathlib import Path

import numpy as np
import pytest

from levelk_sumo.agents.provenance import level_hashes
from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.cli.app import main
from levelk_sumo.config import EnvConfig, load_config
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.evaluation.fanout import run_specs
from levelk_sumo.evaluation.matrix import (
    CUSTOM,
    LocalBackend,
    cell_seed,
    make_spec,
    run_matrix,
    select_cells,
)
from levelk_sumo.rules import task_of_level

pytestmark = [pytest.mark.sumo, pytest.mark.slow]  # starts SUMO (and takes a while)

EPISODES = 2


def small_config(**overrides) -> EnvConfig:
    return load_config(EnvConfig, None, {"scene.n_cars": "[10,10]", **overrides})


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> PolicyStore:
    """Untrained levels 1 (merge) and 2 (keep lane): a throw-away store, no training."""
    from levelk_sumo.envs.merge_env import LevelKMergeEnv
    from levelk_sumo.training.trainer import TrainConfig, build_model

    root = tmp_path_factory.mktemp("store") / "seed0"  # seed 0 of a store root
    for level in (1, 2):
        config = load_config(
            TrainConfig,
            None,
            {
                "level": str(level),
                "warm_start": "false",
                "agent.buffer_size": "1000",
                "env.scene.n_cars": "[10,10]",
            },
        )
        env = LevelKMergeEnv(config.env)
        (root / f"level{level}").mkdir(parents=True)
        build_model(config, env, PolicyStore(root), root).save(root / f"level{level}" / "model.zip")
        evaluations = [
            {
                "timesteps": t,
                "episodes": 20,
                "success": 0.3 + 0.1 * level + t / 4000,
                "collision": 0.1,
                "timeout": 0.0,
            }
            for t in (0, 500, 1000, 1500)
        ]
        (root / f"level{level}" / "metadata.json").write_text(
            json.dumps(
                {
                    "level": level,
                    "task": task_of_level(level),
                    "evaluations": evaluations,
                    "lower_level_hashes": level_hashes(
                        root, range(1, level)
                    ),  # the level-1 file, for level 2
                }
            )
        )
    return PolicyStore(root)


@pytest.fixture(scope="module")
def reference(store, tmp_path_factory):
    """Cells (0..1) x (0..1), one worker in this process, saved to a results folder."""
    out = tmp_path_factory.mktemp("matrix")
    matrix = run_matrix(
        small_config(), store, out, [0, 1], [0, 1], EPISODES, backend=LocalBackend(1), progress=False
    )
    return out, matrix


def episodes_of(out: Path) -> dict[str, list]:
    return {p.name: json.loads(p.read_text())["results"] for p in sorted((out / "cells").glob("*.json"))}


class CountingBackend(LocalBackend):
    """Counts the episodes it runs; optionally interrupted (Ctrl-C) after ``stop_after`` chunks."""

    def __init__(self, workers=1, stop_after=None):
        super().__init__(workers)
        self.episodes, self.stop_after = 0, stop_after

    def map(self, tasks):
        for i, (name, results, seconds) in enumerate(super().map(tasks)):
            self.episodes += len(results)
            yield name, results, seconds
            if self.stop_after == i + 1:
                raise KeyboardInterrupt


def test_cell_seeds_are_distinct_and_each_cell_reproducible_on_its_own(store, reference):
    assert cell_seed(3_000_000, 2, 4) == 3_000_000 + 2_000_000 + 400_000
    firsts = [cell_seed(0, p, e) for p in range(6) for e in [*range(6), CUSTOM]]
    assert len(set(firsts)) == len(firsts) and min(np.diff(sorted(firsts))) >= 100_000
    out, matrix = reference
    assert [(c["policy"], c["env"], c["first_seed"]) for c in matrix["cells"]] == [
        (p, e, cell_seed(matrix["base_seed"], p, e)) for p in (0, 1) for e in (0, 1)
    ]
    assert all(c["episodes"] == EPISODES for c in matrix["cells"])
    # one cell alone, in a fresh runner, gives the same episodes as inside the matrix
    spec = make_spec(1, 1, small_config(), store, EPISODES, matrix["base_seed"])
    alone, _ = run_specs([spec], LocalBackend(1), out=None, progress=False)
    assert alone[spec.name]["results"] == episodes_of(out)[f"{spec.name}-{spec.key}.json"]
    # the key changes with what the numbers depend on
    assert make_spec(1, 1, small_config(), store, EPISODES + 1, matrix["base_seed"]).key != spec.key
    assert make_spec(1, 1, small_config(), store, EPISODES, matrix["base_seed"] + 1).key != spec.key
    assert (
        make_spec(1, 1, small_config(driver_set="lineage_headway"), store, EPISODES, matrix["base_seed"]).key
        != spec.key
    )


def test_one_and_two_local_workers_agree(store, reference, tmp_path):
    out, matrix = reference
    two = run_matrix(
        small_config(), store, tmp_path, [0, 1], [0, 1], EPISODES, backend=LocalBackend(2), progress=False
    )
    assert episodes_of(tmp_path) == episodes_of(out)
    strip = lambda cells: [{k: v for k, v in c.items() if k != "worker_time_s"} for c in cells]  # noqa: E731
    assert strip(two["cells"]) == strip(matrix["cells"]) and two["backend"].startswith("local, 2 worker")


@pytest.mark.ray
def test_ray_local_instance_agrees_with_local(store, reference, tmp_path):
    ray = pytest.importorskip("ray")
    from levelk_sumo.evaluation.fanout import RayBackend

    out, _ = reference
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        matrix = run_matrix(
            small_config(),
            store,
            tmp_path,
            [0, 1],
            [1],
            EPISODES,
            backend=RayBackend(workers=2),
            progress=False,
        )
    finally:
        ray.shutdown()
    assert matrix["backend"] == "ray, 2 actors"
    ours = episodes_of(tmp_path)
    assert len(ours) == 2 and all(episodes_of(out)[name] == results for name, results in ours.items())


def test_finished_cells_survive_interruption_and_are_not_recomputed(store, reference, tmp_path):
    config = small_config()
    # interrupted after 2 one-episode chunks: the first cell is finished and on disk, the second is not
    with pytest.raises(KeyboardInterrupt):
        run_matrix(
            config,
            store,
            tmp_path,
            [0],
            [0, 1],
            EPISODES,
            backend=CountingBackend(stop_after=2),
            progress=False,
        )
    assert [p.name.split("-")[0] for p in (tmp_path / "cells").glob("*.json")] == ["p0_e0"]
    again = CountingBackend()
    matrix = run_matrix(config, store, tmp_path, [0], [0, 1], EPISODES, backend=again, progress=False)
    assert again.episodes == EPISODES and matrix["cells_computed"] == ["p0_e1"]
    rerun = CountingBackend()
    matrix = run_matrix(config, store, tmp_path, [0], [0, 1], EPISODES, backend=rerun, progress=False)
    assert rerun.episodes == 0 and matrix["episodes_run"] == 0 and matrix["cells_computed"] == []
    ref_out, _ = reference
    assert all(episodes_of(ref_out)[name] == results for name, results in episodes_of(tmp_path).items())
    saved = json.loads((tmp_path / "matrix.json").read_text())
    assert (
        saved["rows"] == [0]
        and saved["columns"] == [0, 1]
        and (tmp_path / "matrix.csv").read_text().count("\n") == 3
    )


def test_a_cell_written_before_background_collisions_were_counted_is_computed_again(
    store, reference, tmp_path
):
    config = small_config()
    run_matrix(config, store, tmp_path, [0], [0], EPISODES, backend=CountingBackend(), progress=False)
    (cell,) = (tmp_path / "cells").glob("*.json")
    record = json.loads(cell.read_text())
    del record["schema_version"]  # a record of schema version 0 ...
    for r in record["results"]:
        del r["background_collisions"]  # ... from before background collisions were counted: stale
    cell.write_text(json.dumps(record))
    again = CountingBackend()
    matrix = run_matrix(config, store, tmp_path, [0], [0], EPISODES, backend=again, progress=False)
    assert again.episodes == EPISODES and matrix["cells_computed"] == ["p0_e0"]
    assert "background_collisions" in matrix["cells"][0]
    assert all(r["background_collisions"] is not None for r in json.loads(cell.read_text())["results"])


def test_missing_levels_are_skipped_by_default_and_named_when_asked_for(store, capsys):
    said = []
    rows, cols = select_cells(store, small_config(), None, None, say=said.append)
    assert rows == [0, 1, 2] and cols == [0, 1, 2]
    assert "skipping policy rows [3, 4, 5]" in said[0] and "skipping environment columns [3, 4, 5]" in said[1]
    with pytest.raises(PolicyError, match=r"missing trained level\(s\) \[3\]"):
        select_cells(store, small_config(), [0, 3], None)
    with pytest.raises(PolicyError, match=r"environment level 4 .* level\(s\) \[3, 4\] are missing"):
        select_cells(store, small_config(), None, [0, 4])
    assert main(["evaluate", "--levels", "5", "--store", str(store.root.parent), "--no-progress"]) == 2
    assert "missing trained level(s) [5]" in capsys.readouterr().err
    # a held-out population replaces the env-level columns by one custom column, and needs its levels
    rows, cols = select_cells(store, small_config(**{"population.bottom_levels": "[0,1]"}), [0], None)
    assert cols == [CUSTOM]
    with pytest.raises(PolicyError, match=r"\[3\]"):
        select_cells(store, small_config(**{"population.top_levels": "[0,3]"}), [0], None)


def test_ray_asked_for_but_not_installed_is_named(monkeypatch):
    import sys

    from levelk_sumo.evaluation.fanout import make_backend

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(ConfigError, match=r"ray is not installed.*\[ray\]"):
        make_backend(ray_address="auto")
    monkeypatch.setenv("RAY_ADDRESS", "auto")
    with pytest.raises(ConfigError, match="ray is not installed"):
        make_backend()
    monkeypatch.delenv("RAY_ADDRESS")
    assert make_backend(workers=1).label == "local, 1 worker process"


def test_held_out_population_through_the_cli(store, tmp_path, monkeypatch):
    args = [
        "evaluate",
        "--episodes",
        "1",
        "--levels",
        "0,1",
        "--workers",
        "1",
        "--store",
        str(store.root.parent),
        "--set",
        "scene.n_cars=[10,10]",
        "--set",
        "driver_set=lineage_headway",
        "--set",
        "population.bottom_levels=[0,1]",
        "--out",
        str(tmp_path),
        "--figures",
        str(tmp_path),
        "--no-progress",
        "--speedup-episodes",
        "5",
    ]
    code = main(args)
    assert code == 0
    matrix = json.loads((tmp_path / "matrix.json").read_text())
    assert matrix["columns"] == [CUSTOM] and matrix["config"]["driver_set"] == "lineage_headway"
    # the last cell timed again with 1 and 2 workers (no more episodes than a cell has), and said so
    speedup = matrix["speedup"]
    assert speedup["cell"] == "p1_custom" and speedup["episodes"] == 1 and speedup["speedup"] > 0
    assert speedup["speedup"] == pytest.approx(speedup["wall_1_s"] / speedup["wall_2_s"], rel=1e-2)
    from levelk_sumo.reporting.tables import wall_note

    assert "Speed-up from 1 to 2 worker processes on cell p1_custom" in wall_note(matrix)
    assert [c["first_seed"] for c in matrix["cells"]] == [
        cell_seed(matrix["base_seed"], p, CUSTOM) for p in (0, 1)
    ]
    assert (tmp_path / "matrix.png").is_file()
    # run again, every cell read back: nothing is timed, and the first run's timing is kept
    from levelk_sumo.cli import matrix_commands

    monkeypatch.setattr(
        matrix_commands, "measure_speedup", lambda spec: pytest.fail("timed a matrix it did not compute")
    )
    assert main(args) == 0
    again = json.loads((tmp_path / "matrix.json").read_text())
    assert again["cells_computed"] == [] and again["speedup"] == speedup
    # a timing of another spec (another config written into the same folder, say) is not kept
    again["speedup"]["spec_key"] = "another"
    (tmp_path / "matrix.json").write_text(json.dumps(again))
    assert main(args) == 0
    assert "speedup" not in json.loads((tmp_path / "matrix.json").read_text())


def test_figures_from_a_saved_matrix(store, reference, tmp_path):
    import matplotlib.pyplot as plt

    out, _ = reference
    assert (
        main(
            [
                "plots",
                "--matrix",
                str(out / "matrix.json"),
                "--store",
                str(store.root.parent),
                "--figures",
                str(tmp_path),
            ]
        )
        == 0
    )
    for name, (min_h, min_w) in {"matrix.png": (250, 800), "training_curves.png": (300, 500)}.items():
        image = plt.imread(tmp_path / name)
        assert image.shape[0] >= min_h and image.shape[1] >= min_w, name
        assert image[..., :3].std() > 0.05 and len(np.unique(image[..., :3].reshape(-1, 3), axis=0)) > 20, (
            name
        )
    assert main(["plots", "--matrix", str(tmp_path / "absent.json")]) == 2


def test_readme_section_is_filled(reference, tmp_path):
    from levelk_sumo.reporting.documents import replace_section
    from levelk_sumo.reporting.tables import readme_body

    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- matrix:start -->\nnot yet\n<!-- matrix:end -->\nrest\n")
    assert replace_section("matrix", readme_body(reference[1], "make evaluate"), tmp_path) == readme
    text = readme.read_text()
    assert (
        "| policy \\ env | 0 | 1 |" in text
        and "not yet" not in text
        and text.endswith("<!-- matrix:end -->\nrest\n")
    )
    assert text.count("| 1 | ") == 1 and f"over {EPISODES} episodes" in text


@pytest.mark.parametrize("level", [1, 2, 3, 4, 5])
def test_the_shipped_matrix_reproduces_from_the_shipped_policies(level):
    """The first episodes of each level's own-population cell of experiments/curriculum/results/matrix/ come out the same
    when run again now: a changed default, env or policy file that silently invalidates the
    committed results fails here."""
    from levelk_sumo.evaluation.fanout import LocalBackend, run_spec
    from levelk_sumo.evaluation.matrix import DEFAULT_BASE_SEED, make_spec, standard_config

    root = Path(__file__).resolve().parents[2] / "experiments" / "curriculum" / "results" / "matrix"
    matrix = json.loads((root / "matrix.json").read_text())
    cell = next(c for c in matrix["cells"] if (c["policy"], c["env"]) == (level, level - 1))
    stored = json.loads((root / "cells" / f"p{level}_e{level - 1}-{cell['key']}.json").read_text())[
        "results"
    ][:3]
    spec = make_spec(level, level - 1, standard_config(), PolicyStore(), 3, matrix["base_seed"])
    assert matrix["base_seed"] == DEFAULT_BASE_SEED and spec.first_seed == stored[0]["seed"]
    again = run_spec(spec, LocalBackend(1), progress=False)
    assert [(r.seed, r.outcome, r.steps) for r in again] == [
        (s["seed"], s["outcome"], s["steps"]) for s in stored
    ]
