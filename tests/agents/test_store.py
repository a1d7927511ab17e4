"""The shipped policies load after the package was layered: SB3 pickled their class paths
(``levelk_sumo.training.LinearSchedule``, ``levelk_sumo.agents.networks``...) and each still resolves."""

from __future__ import annotations

import warnings

import pytest

from levelk_sumo.agents.schedules import LinearSchedule
from levelk_sumo.agents.store import PolicyStore, trained_seeds
from levelk_sumo.rules import LEARNED_LEVELS


@pytest.mark.parametrize("level", LEARNED_LEVELS)
def test_every_shipped_model_loads_with_every_pickled_object(level):
    store = PolicyStore()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = store.load_model(level)
    assert not [w for w in caught if "deserializ" in str(w.message).lower()], [str(w.message) for w in caught]
    schedule = getattr(model.lr_schedule, "value_schedule", model.lr_schedule)  # SB3 wraps it in a FloatSchedule
    assert isinstance(schedule, LinearSchedule)  # unpickled through the levelk_sumo.training alias
    assert type(model.policy).__module__ == "levelk_sumo.agents.networks"
    policy = store.load(level)
    assert policy.level == level and policy.obs_dim == model.observation_space.shape[0]


def test_the_shipped_store_is_laid_out_by_training_seed():
    assert 0 in trained_seeds(level=1)
    assert PolicyStore().root.name == "seed0" and PolicyStore().seed == 0


def test_the_store_says_which_levels_were_trained_masked(tmp_path):
    import json
    import shutil

    from levelk_sumo.agents.store import trained_masked

    assert not trained_masked(PolicyStore().metadata(1)) and not PolicyStore().load(1).masked  # shipped: unmasked
    shutil.copytree(PolicyStore().level_dir(1), tmp_path / "level1")
    meta = json.loads((tmp_path / "level1" / "metadata.json").read_text())
    meta["config"]["agent"]["safety"] = "mask"
    (tmp_path / "level1" / "metadata.json").write_text(json.dumps(meta))
    assert trained_masked(meta) and PolicyStore(tmp_path).load(1).masked
