"""The shipped policies load after the package was layered: SB3 pickled their class paths
(``levelk_sumo.training.LinearSchedule``, ``levelk_sumo.agents.networks``...) and each still resolves."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import pytest

from levelk_sumo.agents.schedules import LinearSchedule
from levelk_sumo.agents.store import PolicyStore, seed_store, trained_seeds
from levelk_sumo.rules import LEARNED_LEVELS, task_of_level


@pytest.mark.parametrize("level", LEARNED_LEVELS)
def test_every_shipped_model_loads_with_every_pickled_object(level):
    store = PolicyStore()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = store.load_model(level)
    assert not [w for w in caught if "deserializ" in str(w.message).lower()], [str(w.message) for w in caught]
    schedule = getattr(
        model.lr_schedule, "value_schedule", model.lr_schedule
    )  # SB3 wraps it in a FloatSchedule
    assert isinstance(schedule, LinearSchedule)  # unpickled through the levelk_sumo.training alias
    assert type(model.policy).__module__ == "levelk_sumo.agents.networks"
    policy = store.load(level)
    assert policy.level == level and policy.obs_dim == model.observation_space.shape[0]


def test_the_shipped_store_is_laid_out_by_training_seed():
    assert 0 in trained_seeds(level=1)
    assert PolicyStore().root.name == "seed0" and PolicyStore().seed == 0


def test_the_store_says_which_levels_were_trained_masked(tmp_path):
    import shutil

    from levelk_sumo.agents.store import trained_masked

    assert (
        not trained_masked(PolicyStore().metadata(1)) and not PolicyStore().load(1).masked
    )  # shipped: unmasked
    shutil.copytree(PolicyStore().level_dir(1), tmp_path / "level1")
    meta = json.loads((tmp_path / "level1" / "metadata.json").read_text())
    meta["config"]["agent"]["safety"] = "mask"
    (tmp_path / "level1" / "metadata.json").write_text(json.dumps(meta))
    assert trained_masked(meta) and PolicyStore(tmp_path).load(1).masked


REPO_ROOT = Path(__file__).resolve().parents[2]


def committed_levels(root: str):
    return [(root, level) for level in LEARNED_LEVELS if PolicyStore(REPO_ROOT / root / "seed0").has(level)]


MASKED_ROOTS = ("experiments/masked/policies", "experiments/masked_h4/policies")


@pytest.mark.parametrize(
    "root, level",
    [rl for root in MASKED_ROOTS + ("experiments/sumo_traffic/policies",) for rl in committed_levels(root)],
)
def test_every_committed_variant_loads_and_records_how_it_was_trained(root, level):
    from levelk_sumo.agents.store import trained_masked

    store = PolicyStore(REPO_ROOT / root / "seed0")
    policy = store.load(level)
    meta = store.metadata(level)
    assert policy.level == level and meta["timesteps"] == meta["config"]["total_timesteps"]
    if root in MASKED_ROOTS and task_of_level(level) == "keep_lane":
        # a masked store's keep-lane levels are the shipped ones its merging levels trained against, byte for
        # byte, and their metadata, which says where they were copied from
        shipped = seed_store(None, store.seed)
        for name in ("model.zip", "config.yaml"):
            assert (store.level_dir(level) / name).read_bytes() == (
                shipped.level_dir(level) / name
            ).read_bytes()
        copy = json.loads((store.level_dir(level) / "metadata.json").read_text())
        assert copy.pop("copied_from") == f"experiments/curriculum/policies/seed{store.seed}/level{level}"
        assert copy == json.loads((shipped.level_dir(level) / "metadata.json").read_text())
    elif root in MASKED_ROOTS:  # trained with the safety layer, in paper traffic
        assert (
            trained_masked(meta) and policy.masked and meta["env_config"].get("traffic", "paper") == "paper"
        )
    else:  # trained in SUMO traffic (experiments/sumo_traffic/train.yaml), without the mask
        assert meta["env_config"]["traffic"] == "sumo" and not policy.masked


def test_the_level_trained_in_sumo_traffic_is_committed():
    assert committed_levels("experiments/sumo_traffic/policies") == [("experiments/sumo_traffic/policies", 1)]


@pytest.mark.parametrize("root", MASKED_ROOTS)
def test_a_masked_store_holds_the_training_population_of_each_of_its_merging_levels(root):
    from levelk_sumo.config import EnvConfig
    from levelk_sumo.evaluation.episodes import evaluation_env_config
    from levelk_sumo.evaluation.fanout import learned_levels

    store = PolicyStore(REPO_ROOT / root / "seed0")
    merging = [level for _, level in committed_levels(root) if task_of_level(level) == "merge"]
    assert merging
    for level in merging:
        population = learned_levels(evaluation_env_config(level, None, EnvConfig()).population)
        assert all(store.has(lv) for lv in population), (level, population)
