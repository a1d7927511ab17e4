"""Training levels with the safety layer: the masked configs are the shipped ones plus the mask, a masked
(or shielded) level trains against and starts from levels of its variant in its own store only, and a tiny masked run ships a
masked policy whose buffer kept the masks."""

import json
import pickle
import shutil

import pytest
import yaml

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.config import load_config
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.resources import experiment_dir, train_configs
from levelk_sumo.training.seeds import provide_lower_levels, seed_plan
from levelk_sumo.training.trainer import TrainConfig, build_model, level_env_config, train_level

MERGING = (1, 3, 5)


def flat(tree, prefix=""):
    out = {}
    for key, value in tree.items():
        out.update(flat(value, f"{prefix}{key}.") if isinstance(value, dict) else {f"{prefix}{key}": value})
    return out


@pytest.mark.parametrize("level", MERGING)
def test_a_masked_config_is_the_shipped_one_plus_the_mask(level):
    shipped = flat(yaml.safe_load((train_configs() / f"level{level}.yaml").read_text()))
    masked = flat(yaml.safe_load((experiment_dir("masked") / "train" / f"level{level}.yaml").read_text()))
    assert masked == {**shipped, "agent.safety": "mask"}
    config = load_config(
        TrainConfig,
        [train_configs() / f"level{level}.yaml", experiment_dir("masked") / "train" / f"level{level}.yaml"],
        {"level": str(level)},
    )
    assert config.agent.safety == "mask" and level_env_config(config).safety.mode == "mask"
    assert level_env_config(load_config(TrainConfig, None, {"level": str(level)})).safety.mode == "none"


def test_bad_safety_settings_are_named():
    with pytest.raises(ConfigError, match="agent.safety"):
        load_config(TrainConfig, None, {"agent.safety": "maybe"})
    with pytest.raises(ConfigError, match="prioritized_replay"):
        load_config(
            TrainConfig,
            None,
            {"agent.safety": "mask", "agent.prioritized_replay": "false", "agent.n_steps": "3"},
        )


def fake_level(store_dir, level, masked, shielded=False, copied=False):
    """A store folder whose level has the shipped model and a metadata that says whether it was masked or
    shielded (and, with ``copied``, that it is a copy of the shipped level)."""
    folder = store_dir / f"level{level}"
    shutil.copytree(PolicyStore().level_dir(level), folder)
    meta = json.loads((folder / "metadata.json").read_text())
    meta["config"]["agent"]["safety"] = "mask" if masked else "none"
    meta["config"].setdefault("env", {}).setdefault("safety", {})["mode"] = "shield" if shielded else "none"
    if copied:
        meta["copied_from"] = "experiments/curriculum/policies/seed0/level1"
    (folder / "metadata.json").write_text(json.dumps(meta))


def masked_plan(tmp_path, level):
    config = load_config(TrainConfig, None, {"level": str(level), "agent.safety": "mask"})
    return seed_plan(
        0, [config], tmp_path / "experiments/masked/policies", tmp_path / "runs", skip_trained=False
    )


def test_a_masked_level_never_gets_the_shipped_levels_of_its_own_task(tmp_path):
    plan = masked_plan(tmp_path, 3)
    with pytest.raises(
        PolicyError, match=r"masked level 3 .* lacks level\(s\) \[1\]\. Train .* --level 1 --seeds 0"
    ):
        provide_lower_levels(plan, PolicyStore().root.parent, say=lambda _: None)
    fake_level(plan.store_dir, 1, masked=True)
    provide_lower_levels(
        plan, PolicyStore().root.parent, say=lambda _: None
    )  # level 2, of the other task, is copied
    store = PolicyStore(plan.store_dir)
    assert store.has(2) and not store.load(2).masked and store.load(1).masked
    unmasked = seed_plan(
        0, [load_config(TrainConfig, None, {"level": "3"})], tmp_path / "other", tmp_path / "runs", False
    )
    provide_lower_levels(
        unmasked, PolicyStore().root.parent, say=lambda _: None
    )  # unmasked: both copied, as before
    assert PolicyStore(unmasked.store_dir).has(1) and PolicyStore(unmasked.store_dir).has(2)


def test_a_shielded_level_never_gets_the_shipped_levels_of_its_own_task(tmp_path):
    config = load_config(
        TrainConfig,
        [train_configs() / "level3.yaml", experiment_dir("shield") / "train" / "level3.yaml"],
        {"level": "3"},
    )
    plan = seed_plan(
        0, [config], tmp_path / "experiments/shield/policies", tmp_path / "runs", skip_trained=False
    )
    with pytest.raises(PolicyError, match=r"shielded level 3 .* lacks level\(s\) \[1\]"):
        provide_lower_levels(plan, PolicyStore().root.parent, say=lambda _: None)
    assert not PolicyStore(plan.store_dir).has(2)  # refused before anything was copied
    # a level 1 there that is a copy of the shipped one, or trained masked, is refused too; a shielded one passes
    for kind in ({"masked": False, "copied": True}, {"masked": True}):
        fake_level(plan.store_dir, 1, **kind)
        with pytest.raises(
            PolicyError, match=r"level\(s\) \[1\] in .* are not shielded levels trained there"
        ):
            provide_lower_levels(plan, PolicyStore().root.parent, say=lambda _: None)
        shutil.rmtree(plan.store_dir / "level1")
    fake_level(plan.store_dir, 1, masked=False, shielded=True)
    provide_lower_levels(plan, PolicyStore().root.parent, say=lambda _: None)
    assert PolicyStore(plan.store_dir).has(2)  # the other task's shipped level is copied in


def test_a_masked_or_shielded_level_starts_only_from_a_level_of_its_kind(tmp_path):
    from levelk_sumo.envs.merge_env import LevelKMergeEnv

    env = LevelKMergeEnv(
        level_env_config(load_config(TrainConfig, None, {"level": "1"}))
    )  # spaces only: no SUMO
    store = PolicyStore(tmp_path / "seed0")
    fake_level(store.root, 1, masked=False)
    config = load_config(
        TrainConfig, None, {"level": "3", "agent.safety": "mask", "agent.learning_starts": "10"}
    )
    with pytest.raises(PolicyError, match=r"level 3 \(masked\) .* was trained unmasked and unshielded"):
        build_model(config, env, store, tmp_path)
    shutil.rmtree(store.level_dir(1))
    fake_level(store.root, 1, masked=True)
    model = build_model(config, env, store, tmp_path)
    assert model.safety == "mask" and model.replay_buffer_kwargs["store_masks"]
    with pytest.raises(PolicyError, match="was trained masked"):  # and an unmasked one not from a masked one
        build_model(load_config(TrainConfig, None, {"level": "3"}), env, store, tmp_path)
    shielded = load_config(TrainConfig, None, {"level": "3", "env.safety.mode": "shield"})
    with pytest.raises(PolicyError, match=r"level 3 \(shielded\) .* was trained masked"):
        build_model(shielded, env, store, tmp_path)  # nor a shielded one from another kind
    env.close()


@pytest.mark.sumo
@pytest.mark.slow
def test_a_tiny_masked_run_ships_a_masked_policy(tmp_path):
    tiny = {
        "total_timesteps": "300",
        "n_envs": "1",
        "eval_every": "150",
        "eval_episodes": "2",
        "eval_n_cars": "10",
        "checkpoint_every": "150",
        "progress_bar": "false",
        "agent.learning_starts": "100",
        "agent.buffer_size": "2000",
        "env.scene.n_cars": "[6,10]",
        "select_episodes": "2",
        "level": "1",
    }
    config = load_config(
        TrainConfig,
        [train_configs() / "level1.yaml", experiment_dir("masked") / "train" / "level1.yaml"],
        tiny,
    )
    out = train_level(config, run_root=tmp_path / "runs", store_root=tmp_path / "store" / "seed0")
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["config"]["agent"]["safety"] == "mask" and meta["env_config"]["safety"]["mode"] == "mask"
    assert PolicyStore(out.parent).load(1).masked
    with open(tmp_path / "runs" / "level1" / "checkpoint" / "replay_buffer.pkl", "rb") as fh:
        buffer = pickle.load(fh)
    assert buffer.store_masks and buffer.pos == 300
