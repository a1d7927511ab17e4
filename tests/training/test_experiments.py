"""The experiments' recorded configs: each says what it claims to be."""

from pathlib import Path

from levelk_sumo.config import load_config, versioned_config
from levelk_sumo.training.trainer import TrainConfig

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"
TRAIN_CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "train"


def test_the_v1_curriculum_trains_in_merge_v1():
    config = load_config(TrainConfig, EXPERIMENTS / "merge_v1" / "train.yaml")
    v1 = versioned_config(1)
    assert config.env.traffic == v1.traffic and config.env.physics == v1.physics


def test_the_v1_env_file_is_merge_v1_and_the_training_env():
    from levelk_sumo.config import EnvConfig, identity_dict

    env = load_config(EnvConfig, EXPERIMENTS / "merge_v1" / "env.yaml")
    assert identity_dict(env) == identity_dict(versioned_config(1))
    trained = load_config(TrainConfig, EXPERIMENTS / "merge_v1" / "train.yaml").env
    assert identity_dict(trained) == identity_dict(env)


def test_the_v1_levels_trained_so_far_load_and_were_trained_in_merge_v1():
    from levelk_sumo.agents.store import PolicyStore
    from levelk_sumo.config import identity_dict

    trained = sorted((EXPERIMENTS / "merge_v1" / "policies").glob("seed*/level*/model.zip"))
    assert trained, "the v1 curriculum has committed levels"
    for model in trained:
        level = int(model.parent.name.removeprefix("level"))
        assert PolicyStore(model.parent.parent).load(level) is not None
        config = load_config(TrainConfig, model.parent / "config.yaml")
        # trained in Merge-v1 under the shipped runs' settings (configs/train/level<k>.yaml pins how the
        # learned lower levels drive past the blocked car)
        shipped = load_config(
            TrainConfig, [TRAIN_CONFIGS / f"level{level}.yaml", EXPERIMENTS / "merge_v1" / "train.yaml"]
        )
        assert config.level == level and identity_dict(config.env) == identity_dict(shipped.env), model
        assert config.env.traffic == "sumo" and config.env.physics == versioned_config(1).physics
