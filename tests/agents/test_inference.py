"""The stacked forward pass equals each level's own network, row by row."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from levelk_sumo.agents.inference import StackedQNetwork
from levelk_sumo.agents.networks import LevelKDQNPolicy, default_policy_kwargs
from levelk_sumo.agents.store import FrozenPolicy
from levelk_sumo.envs.population import PolicyBank

EGO, SLOTS, SLOT = 8, 8, 5


def q_net(seed, dueling=True, **kw):
    torch.manual_seed(seed)
    obs = gym.spaces.Box(-5, 5, (EGO + SLOTS * SLOT,), np.float32)
    policy = LevelKDQNPolicy(
        obs,
        gym.spaces.Discrete(6),
        lambda _: 1e-3,
        **default_policy_kwargs(EGO, SLOTS, SLOT, dueling=dueling, **kw),
    )
    return policy.q_net.eval()


def observations(n, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, EGO + SLOTS * SLOT)).astype(np.float32)
    slots = obs[:, EGO:].reshape(n, SLOTS, SLOT)
    slots[..., 0] = rng.random((n, SLOTS)) < 0.6  # presence flags
    slots[:3, :, 0] = 0  # some cars see nobody
    return obs


@pytest.mark.parametrize("dueling", [True, False])
def test_stacked_equals_each_network(dueling):
    nets = [q_net(s, dueling) for s in range(4)]
    obs = observations(40)
    group = np.random.default_rng(1).integers(0, 4, 40)
    stacked = StackedQNetwork(nets)(torch.from_numpy(obs), torch.from_numpy(group))
    with torch.no_grad():
        own = torch.stack([nets[g](torch.from_numpy(obs[m : m + 1]))[0] for m, g in enumerate(group)])
    torch.testing.assert_close(stacked, own, rtol=1e-5, atol=1e-5)


def test_policy_bank_matches_per_level_actions_and_rejects_mixed_shapes():
    nets = {1: q_net(1), 3: q_net(3)}
    policies = {
        lv: FrozenPolicy(level=lv, task="merge", q_net=n, obs_dim=EGO + SLOTS * SLOT)
        for lv, n in nets.items()
    }
    bank = PolicyBank(policies)
    assert bank._stacked is not None
    obs = observations(30, seed=2)
    levels = np.where(np.arange(30) % 3 == 0, 3, 1)
    expected = np.array([policies[lv].act(obs[m : m + 1])[0] for m, lv in enumerate(levels)])
    np.testing.assert_array_equal(bank.act(levels, obs), expected)
    with pytest.raises(ValueError, match="differ"):
        StackedQNetwork([q_net(0), q_net(1, slot_hidden=(16, 16))])


def test_masked_policies_choose_among_allowed_actions_in_the_bank_and_alone():
    nets = {1: q_net(1), 3: q_net(3)}
    obs = observations(30, seed=4)
    levels = np.where(np.arange(30) % 2 == 0, 3, 1)
    rng = np.random.default_rng(5)
    masks = rng.random((30, 6)) < 0.4
    masks[np.arange(30), rng.integers(0, 6, 30)] = True
    with torch.no_grad():
        q = {lv: n(torch.from_numpy(obs)).numpy() for lv, n in nets.items()}
    expected = np.array(
        [np.flatnonzero(masks[m])[np.argmax(q[lv][m][masks[m]])] for m, lv in enumerate(levels)]
    )
    masked = {
        lv: FrozenPolicy(level=lv, task="merge", q_net=n, obs_dim=EGO + SLOTS * SLOT, masked=True)
        for lv, n in nets.items()
    }
    stacked, per_level = PolicyBank(masked), PolicyBank({1: masked[1], 3: masked[3]})
    per_level._stacked = None  # the one-call-per-level path
    np.testing.assert_array_equal(stacked.act(levels, obs, masks), expected)
    np.testing.assert_array_equal(per_level.act(levels, obs, masks), expected)
    rows = levels == 1
    np.testing.assert_array_equal(masked[1].act(obs[rows], masks=masks[rows]), expected[rows])
    assert masked[1](obs[1], masks[1]) == expected[1]
    unmasked = np.array([np.argmax(q[lv][m]) for m, lv in enumerate(levels)])
    np.testing.assert_array_equal(stacked.act(levels, obs), unmasked)  # no masks: the greedy actions
    assert (expected != unmasked).any()  # the masks changed some choices
