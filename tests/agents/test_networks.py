"""Tests for the per-vehicle extractor and the (dueling) Q-network policy."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.dqn.policies import QNetwork

from levelk_sumo.agents import DuelingQNetwork, LevelKDQNPolicy, PerVehicleExtractor, default_policy_kwargs

th.set_num_threads(1)

EGO, N_SLOTS, SLOT = 3, 4, 5
OBS_DIM = EGO + N_SLOTS * SLOT
OBS_SPACE = spaces.Box(-1.0, 1.0, shape=(OBS_DIM,), dtype=np.float32)
ACT_SPACE = spaces.Discrete(5)


def random_obs(batch, seed=0, present=None):
    """Random observations; ``present`` (batch, n_slots) bools, random if None."""
    g = th.Generator().manual_seed(seed)
    obs = th.rand(batch, OBS_DIM, generator=g) * 2 - 1
    slots = obs[:, EGO:].view(batch, N_SLOTS, SLOT)
    if present is None:
        present = th.rand(batch, N_SLOTS, generator=g) > 0.4
    slots[..., 0] = present.float()
    return obs


def make_policy(dueling=True, **kwargs):
    th.manual_seed(0)
    pk = default_policy_kwargs(EGO, N_SLOTS, SLOT, dueling=dueling, **kwargs)
    return LevelKDQNPolicy(OBS_SPACE, ACT_SPACE, lambda _: 1e-3, **pk)


def permute_slots(obs, perm):
    out = obs.clone()
    slots = obs[:, EGO:].view(-1, N_SLOTS, SLOT)
    out[:, EGO:] = slots[:, perm].reshape(obs.shape[0], -1)
    return out


def test_extractor_shapes_and_shared_weights():
    ext = PerVehicleExtractor(OBS_SPACE, EGO, N_SLOTS, SLOT, slot_hidden=(16, 8), out_dim=12)
    assert ext.features_dim == 12
    assert ext(random_obs(7)).shape == (7, 12)
    # per-slot weights are shared: the parameter count does not depend on n_slots
    space8 = spaces.Box(-1.0, 1.0, shape=(EGO + 8 * SLOT,), dtype=np.float32)
    ext8 = PerVehicleExtractor(space8, EGO, 8, SLOT, slot_hidden=(16, 8), out_dim=12)
    n_params = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert n_params(ext) == n_params(ext8)
    with pytest.raises(ValueError):
        PerVehicleExtractor(OBS_SPACE, EGO, N_SLOTS + 1, SLOT)


@pytest.mark.parametrize("pooling", ["max", "mean"])
def test_slot_permutation_invariance(pooling):
    policy = make_policy(pooling=pooling)
    obs = random_obs(16, seed=1)
    q = policy.q_net(obs)
    for seed in range(5):
        perm = th.randperm(N_SLOTS, generator=th.Generator().manual_seed(seed))
        th.testing.assert_close(policy.q_net(permute_slots(obs, perm)), q, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("pooling", ["max", "mean"])
def test_absent_slots_are_masked(pooling):
    policy = make_policy(pooling=pooling)
    present = th.tensor([[True, False, True, False], [False, False, False, True], [False] * 4])
    obs = random_obs(3, seed=2, present=present)
    q = policy.q_net(obs)
    changed = obs.clone()
    slots = changed[:, EGO:].view(3, N_SLOTS, SLOT)
    noise = th.randn(3, N_SLOTS, SLOT - 1, generator=th.Generator().manual_seed(3)) * 5
    slots[..., 1:] = th.where(present.unsqueeze(-1), slots[..., 1:], noise)
    assert not th.equal(changed, obs)
    th.testing.assert_close(policy.q_net(changed), q)
    # changing a *present* slot does change the output
    other = obs.clone()
    other[0, EGO + 1] += 1.0
    assert not th.allclose(policy.q_net(other)[0], q[0])
    # all slots absent: the pooled vector is zeros
    ext = policy.q_net.features_extractor
    th.testing.assert_close(ext.pool_slots(obs)[2], th.zeros(ext.pool_slots(obs).shape[1]))
    # masking keeps gradients finite, also for the all-absent sample
    policy.q_net(obs).sum().backward()
    assert all(th.isfinite(p.grad).all() for p in policy.q_net.parameters() if p.grad is not None)


def test_dueling_mean_over_actions_equals_value():
    policy = make_policy(dueling=True)
    q_net = policy.q_net
    assert isinstance(q_net, DuelingQNetwork)
    obs = random_obs(9, seed=4)
    q = q_net(obs)
    value, adv = q_net.value_and_advantage(obs)
    assert q.shape == (9, ACT_SPACE.n) and value.shape == (9, 1)
    th.testing.assert_close(q.mean(dim=1, keepdim=True), value, rtol=1e-5, atol=1e-6)
    th.testing.assert_close(q - value, adv - adv.mean(dim=1, keepdim=True), rtol=1e-5, atol=1e-6)
    # centring is per sample: a sample's Q does not depend on the rest of the batch
    for i in range(3):
        th.testing.assert_close(q_net(obs[i : i + 1]), q[i : i + 1], rtol=1e-5, atol=1e-6)


def test_plain_head_and_target_net():
    policy = make_policy(dueling=False)
    assert type(policy.q_net) is QNetwork and type(policy.q_net_target) is QNetwork
    dueling = make_policy(dueling=True)
    assert isinstance(dueling.q_net_target, DuelingQNetwork)
    obs = random_obs(4, seed=5)
    th.testing.assert_close(dueling.q_net_target(obs), dueling.q_net(obs))
    # separate feature extractors for online and target nets
    assert dueling.q_net.features_extractor is not dueling.q_net_target.features_extractor


def test_policy_save_load(tmp_path):
    policy = make_policy(dueling=True)
    obs = random_obs(6, seed=6)
    policy.save(tmp_path / "policy.pt")
    loaded = LevelKDQNPolicy.load(tmp_path / "policy.pt")
    assert loaded.dueling and isinstance(loaded.q_net, DuelingQNetwork)
    th.testing.assert_close(loaded.q_net(obs), policy.q_net(obs))
