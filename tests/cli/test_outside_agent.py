"""An outside agent (an SB3 model of any algorithm) evaluated by `evaluate-level --agent`: the same
episodes as a direct Python run, and a wrong file, algorithm or observation named."""

from __future__ import annotations

import json

import gymnasium as gym
import pytest

from levelk_sumo.agents.outside import load_outside_agent
from levelk_sumo.cli.app import main
from levelk_sumo.config import EnvConfig, load_config
from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.evaluation.episodes import evaluation_env_config, run_episode, summarise
from levelk_sumo.rules import EVALUATION_SEED

pytestmark = [pytest.mark.sumo, pytest.mark.slow]  # starts SUMO, trains an SB3 agent a few steps

FEW_CARS = "scene.n_cars=[5,5]"


def trained_agent(path, **config):
    from stable_baselines3 import DQN

    env = gym.make("levelk_sumo/Merge-v0", config={"scene": {"n_cars": [5, 5]}, **config})
    model = DQN("MlpPolicy", env, learning_starts=16, seed=0)
    model.learn(total_timesteps=32)
    model.save(path)
    env.close()
    return path


@pytest.fixture(scope="module")
def agent_zip(tmp_path_factory):
    return trained_agent(tmp_path_factory.mktemp("agent") / "agent.zip")


def test_an_outside_agent_plays_the_level_s_episodes(agent_zip, tmp_path):
    out = tmp_path / "agent.json"
    args = ["evaluate-level", "--level", "1", "--agent", str(agent_zip), "--episodes", "2", "--set", FEW_CARS]
    assert main([*args, "--workers", "1", "--no-progress", "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    assert record["agent"]["algorithm"] == "DQN" and record["episodes"] == 2
    # the same episodes played directly from Python with the same agent
    config = evaluation_env_config(1, None, load_config(EnvConfig, None, {"scene.n_cars": "[5,5]"}))
    env = LevelKMergeEnv(config)
    agent = load_outside_agent("DQN", agent_zip.read_bytes(), env.observation_space.shape[0])
    direct = summarise([run_episode(env, agent, EVALUATION_SEED + i) for i in range(2)])
    env.close()
    for outcome in ("success", "collision", "timeout"):
        assert record[outcome]["count"] == direct[outcome]["count"]
    assert record["mean_reward"] == pytest.approx(direct["mean_reward"])


def test_a_wrong_agent_is_named(agent_zip, tmp_path, capsys):
    base = [
        "evaluate-level",
        "--level",
        "1",
        "--episodes",
        "1",
        "--set",
        FEW_CARS,
        "--out",
        str(tmp_path / "x.json"),
    ]
    assert main([*base, "--agent", str(tmp_path / "nope.zip")]) == 2
    assert "--agent" in capsys.readouterr().err
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a model")
    assert main([*base, "--agent", str(junk)]) == 2
    assert "does not load as a Stable-Baselines3 DQN model" in capsys.readouterr().err
    assert main([*base, "--agent", str(agent_zip), "--agent-algorithm", "PPO"]) == 2
    assert "is a Stable-Baselines3 DQN model, not PPO: pass --agent-algorithm DQN" in capsys.readouterr().err
    assert main([*base, "--agent-algorithm", "PPO"]) == 2  # an algorithm without its agent
    assert (
        "--agent-algorithm names the algorithm of --agent MODEL_ZIP, which is missing"
        in capsys.readouterr().err
    )
    other = trained_agent(tmp_path / "four_slots.zip", observation={"n_slots": 4})
    assert main([*base, "--agent", str(other)]) == 2
    assert "takes observations of size 28, the env's config gives 48" in capsys.readouterr().err
    assert main([*base, "--agent", str(agent_zip), "--seeds", "0,1"]) == 2
    assert "--agent is one agent" in capsys.readouterr().err
    assert main([*base, "--agent", str(agent_zip), "--update-readme"]) == 2
    assert "an --agent's results go to outputs/ or --out" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()  # nothing written by a refused run


def test_an_agent_s_file_names_its_traffic(agent_zip):
    """Two training seeds' traffic for the same agent: two files (the background levels name it too), never
    the store's own evaluation.json."""
    import argparse

    from levelk_sumo.agents.store import seed_store
    from levelk_sumo.cli.app import _evaluation_path

    ns = argparse.Namespace(
        out=None, env_level=None, set=None, config=None, agent=str(agent_zip), update_readme=False
    )
    config = evaluation_env_config(3, None, EnvConfig())
    paths = {s: _evaluation_path(ns, seed_store(None, s), 3, config) for s in (0, 1)}
    assert paths[0] != paths[1] and all(p.name != "evaluation.json" for p in paths.values())
