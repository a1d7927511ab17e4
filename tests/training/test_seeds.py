"""Training seeds: each seed its own curriculum (store seed<s>, runs seed<s>, TrainConfig.seed = s),
no level trained against another seed's levels, and the seeds fanned out on a local Ray instance."""

from __future__ import annotations

import json
import shutil

import pytest

from levelk_sumo.agents.store import PolicyStore, parse_seeds, seed_store, trained_seeds
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.rules import env_seed_base
from levelk_sumo.training.seeds import run_seeds, seed_plan
from levelk_sumo.training.trainer import train_level
from tests.training.test_training import tiny

pytestmark = [pytest.mark.sumo, pytest.mark.slow]


def test_seed_options_are_checked():
    assert parse_seeds(None) == [0] and parse_seeds("0,1,2") == [0, 1, 2]
    for bad in ("1,1", "-1", "a", ""):
        with pytest.raises(PolicyError, match="training seeds"):
            parse_seeds(bad)
    with pytest.raises(PolicyError, match="a training seed"):
        seed_store(None, -1)
    assert env_seed_base(0) == 0 and env_seed_base(2) - env_seed_base(1) == env_seed_base(1) > 10 * 7919 // 8


def test_a_plan_gives_every_level_its_seed_and_its_folders(tmp_path):
    plan = seed_plan(2, [tiny(), tiny(level="2")], tmp_path / "store", tmp_path / "runs", skip_trained=True)
    assert [c.seed for c in plan.configs] == [2, 2]
    assert plan.store_dir == tmp_path / "store" / "seed2" and plan.runs_dir == tmp_path / "runs" / "seed2"
    with pytest.raises(ConfigError, match="--seeds"):
        seed_plan(2, [tiny(seed="3")], tmp_path / "store", tmp_path / "runs", skip_trained=True)


def test_a_level_of_another_seed_is_refused(tmp_path):
    root, runs = tmp_path / "store", tmp_path / "runs"
    plan = seed_plan(1, [tiny()], root, runs, skip_trained=False)
    train_level(plan.configs[0], run_root=plan.runs_dir, store_root=plan.store_dir)  # seed 1's level 1
    with pytest.raises(PolicyError, match="the run's seed is 0"):  # seed 1's folder with seed 0's config
        train_level(tiny(level="2"), run_root=runs / "seed1", store_root=plan.store_dir)
    # seed 1's level 1 copied into seed 2's folder: seed 2's level 2 must not train against it
    shutil.copytree(seed_store(root, 1).level_dir(1), seed_store(root, 2).level_dir(1))
    level2 = seed_plan(2, [tiny(level="2")], root, runs, skip_trained=False)
    with pytest.raises(PolicyError, match="trained with training seed 1, not 2"):
        train_level(level2.configs[0], run_root=level2.runs_dir, store_root=level2.store_dir)
    with pytest.raises(PolicyError, match="seeds never mix"):
        seed_store(root, 2).load(1)


@pytest.mark.ray
def test_seeds_fan_out_as_ray_tasks_and_come_back(tmp_path):
    pytest.importorskip("ray")
    root, runs = tmp_path / "store", tmp_path / "runs"
    plans = [seed_plan(s, [tiny()], root, runs, skip_trained=True) for s in (0, 1)]
    said = []
    run_seeds(plans, ray_address="local", say=said.append)
    assert trained_seeds(root, level=1) == [0, 1]
    for s in (0, 1):
        meta = json.loads((seed_store(root, s).level_dir(1) / "metadata.json").read_text())
        assert meta["config"]["seed"] == s
        assert (runs / f"seed{s}" / "level1" / "evaluations.csv").is_file()  # the run's logs came back too
        assert not list((runs / f"seed{s}").rglob("replay_buffer*"))  # but not its replay buffer
    a, b = (PolicyStore(root / f"seed{s}").level_dir(1) / "model.zip" for s in (0, 1))
    assert a.read_bytes() != b.read_bytes()  # two independent runs
    assert any("seed 1: its store and runs are back" in line for line in said)


def test_seeds_run_in_parallel_local_processes(tmp_path):
    root, runs = tmp_path / "store", tmp_path / "runs"
    plans = [seed_plan(s, [tiny()], root, runs, skip_trained=True) for s in (3, 4)]
    said = []
    run_seeds(plans, parallel=2, say=said.append)
    assert trained_seeds(root, level=1) == [3, 4]
    assert [
        json.loads((seed_store(root, s).level_dir(1) / "metadata.json").read_text())["config"]["seed"]
        for s in (3, 4)
    ] == [3, 4]
    assert any(line.startswith("training seed 3: level(s) 1") for line in said)
