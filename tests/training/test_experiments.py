"""The experiments' recorded configs: each says what it claims to be."""

from pathlib import Path

from levelk_sumo.config import load_config, versioned_config
from levelk_sumo.training.trainer import TrainConfig

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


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
