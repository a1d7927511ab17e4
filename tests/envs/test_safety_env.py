"""The safety layer in the env: masks before every decision, the default unchanged bit for bit, a masked
policy that never takes a masked action over a recorded episode, masked background levels, and the
collisions unavoidable at spawn."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from levelk_sumo.agents.store import FrozenPolicy, PolicyStore, load_background_policies
from levelk_sumo.config import EnvConfig, PopulationParams, SafetyParams, SceneParams
from levelk_sumo.envs.merge_env import SPAWN_WINDOW, LevelKMergeEnv
from levelk_sumo.envs.recording import RecordEpisode, load_recording
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.episodes import run_episode
from levelk_sumo.evaluation.matrix import cell_config, standard_config

pytestmark = [pytest.mark.sumo]  # starts SUMO

ROOT = Path(__file__).resolve().parents[2]
MASK = SafetyParams(mode="mask")


class Prefers(torch.nn.Module):
    """A stand-in Q-network that ranks the actions in a fixed order, whatever it observes."""

    def __init__(self, order):
        super().__init__()
        self.q = torch.zeros(6)
        self.q[list(order)] = torch.arange(6, 0, -1, dtype=torch.float32)

    def forward(self, obs):
        return self.q.expand(obs.shape[0], 6)


def eager(level=1, masked=True):
    """A policy that always wants to change lane at 5 m/s, then at 3, ...: it tests the mask often."""
    return FrozenPolicy(
        level=level, task="merge", q_net=Prefers([5, 4, 2, 1, 3, 0]), obs_dim=48, masked=masked
    )


def dense(**kw):
    return EnvConfig(scene=SceneParams(n_cars=(50, 50)), **kw)


@pytest.fixture
def make_env():
    envs = []

    def make(cfg, **kw):
        envs.append(LevelKMergeEnv(cfg, **kw))
        return envs[-1]

    yield make
    for env in envs:
        env.close()


def trajectory(config, seeds, actions):
    """Observations, rewards, ends and infos of the given actions from each seed (one env, closed after)."""
    env = LevelKMergeEnv(config)
    out = []
    try:
        for seed in seeds:
            obs, info = env.reset(seed=seed)
            out.append((obs, info, env.action_masks()))
            for action in actions:
                step = env.step(int(action))
                out.append((*step, env.action_masks()))
                if step[2] or step[3]:
                    break
    finally:
        env.close()
    return out


def test_masks_before_every_decision_and_the_default_unchanged():
    actions = np.random.default_rng(0).integers(0, 6, 60)
    plain, masked = trajectory(dense(), (3, 4), actions), trajectory(dense(safety=MASK), (3, 4), actions)
    assert len(plain) == len(masked) > 20
    for a, b in zip(plain, masked):
        a_info, b_info = a[-2], b[-2]
        assert "action_mask" not in a_info  # the default reports none ...
        assert b_info["action_mask"].dtype == bool and b_info["action_mask"].shape == (6,)
        assert (b_info["action_mask"] == b[-1]).all()  # ... the masked env the one action_masks() gives
        assert (a[-1] == b[-1]).all()  # asked for, the default env computes the same
        assert (a[0] == b[0]).all() and a[1:-2] == b[
            1:-2
        ]  # the mask changes no motion, reward or random draw
        assert {k: v for k, v in b_info.items() if k != "action_mask"} == a_info
    assert any(not m[-1].all() for m in masked)


def test_a_masked_policy_never_takes_a_masked_action_over_a_recorded_episode(make_env, tmp_path):
    env = RecordEpisode(make_env(dense(safety=MASK)), tmp_path, save_on=())
    masked_decisions = 0
    for seed in (0, 1, 2):
        run_episode(env, eager(), seed)
        rec = load_recording(tmp_path / f"seed_{seed}")
        masks, actions = rec.arrays["ego_action_mask"], rec.arrays["ego_action"]
        assert masks.shape == (len(actions), 6)
        assert masks[np.arange(len(actions)), actions].all()  # every action taken was allowed
        masked_decisions += int((~masks[:, 5]).sum())
        assert (actions[~masks[:, 5]] != 5).all() and (
            actions[masks[:, 5]] == 5
        ).all()  # greedy among the allowed
    assert masked_decisions > 0  # the mask took the policy's favourite away sometimes
    env.close()


def test_an_unmasked_policy_is_not_handed_masks(make_env):
    env = make_env(dense(safety=MASK))
    result = run_episode(env, eager(masked=False), 0)
    assert result.steps > 0  # it ran on its own greedy choice (always 5)


def test_background_cars_of_a_masked_level_act_on_the_mask(make_env):
    population = PopulationParams(bottom_levels=(1,), top_levels=(0,))
    env = make_env(dense(population=population), background_policies={1: eager()})
    assert env.masked_levels == {1}
    seen = []
    act = env._policy_bank.act

    def spy(levels, observations, masks=None):
        actions = act(levels, observations, masks)
        seen.append((masks, actions))
        return actions

    env._policy_bank.act = spy
    env.reset(seed=5)
    for _ in range(30):
        env.step(1)
    assert seen and all(masks is not None for masks, _ in seen)
    assert all(masks[np.arange(len(actions)), actions].all() for masks, actions in seen)
    assert any((~masks).any() for masks, _ in seen)
    unmasked = make_env(dense(population=population), background_policies={1: eager(masked=False)})
    assert unmasked.masked_levels == frozenset()


def test_collisions_unavoidable_at_spawn_are_told_apart():
    """Level 1 in level-0 traffic, two collisions of the shipped matrix: one 0.2 s after the start, which no
    sequence of actions avoids, and one at 1.6 s, which some sequence does.  The check leaves the episode as it was."""
    matrix = json.loads(
        (ROOT / "experiments" / "curriculum" / "results" / "matrix" / "matrix.json").read_text()
    )
    cell = next(c for c in matrix["cells"] if (c["policy"], c["env"]) == (1, 0))
    stored = {
        r["seed"]: r
        for r in json.loads(
            (
                ROOT
                / "experiments"
                / "curriculum"
                / "results"
                / "matrix"
                / "cells"
                / f"p1_e0-{cell['key']}.json"
            ).read_text()
        )["results"]
    }
    config = cell_config(1, 0, standard_config())
    env = LevelKMergeEnv(config, background_policies=load_background_policies(config))
    policy = PolicyStore().load(1)
    try:
        for seed, unavoidable in ((4000209, True), (4000420, False)):
            assert stored[seed]["outcome"] == "collision" and stored[seed]["time"] <= SPAWN_WINDOW
            result = run_episode(env, policy, seed)
            assert (result.outcome, result.steps, result.time) == (
                stored[seed]["outcome"],
                stored[seed]["steps"],
                pytest.approx(stored[seed]["time"]),
            )
            assert result.unavoidable_at_spawn is unavoidable
        later = next(s for s, r in stored.items() if r["outcome"] == "collision" and r["time"] > SPAWN_WINDOW)
        assert not run_episode(env, policy, later).unavoidable_at_spawn  # too late to be the scenario's
    finally:
        env.close()


def test_a_snapshot_from_before_the_safety_layer_restores(make_env):
    env = make_env(dense())
    env.reset(seed=2)
    for _ in range(3):
        env.step(2)
    snap = env.snapshot()
    old = dict(snap, config={k: v for k, v in snap["config"].items() if k != "safety"})
    obs = env.restore(old)
    assert obs.shape == env.observation_space.shape and env.decisions == 3
    other = make_env(dense(safety=MASK))
    with pytest.raises(ConfigError, match="another env config"):
        other.restore(snap)
