"""Tests for the sum tree and the prioritized replay buffer."""

import pickle

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from levelk_sumo.agents import PrioritizedReplayBuffer, PrioritizedReplayBufferSamples, SumTree

OBS_SPACE = spaces.Box(-10.0, 10.0, shape=(3,), dtype=np.float32)
ACT_SPACE = spaces.Discrete(4)


def make_buffer(size=16, n_envs=1, **kwargs):
    return PrioritizedReplayBuffer(size, OBS_SPACE, ACT_SPACE, device="cpu", n_envs=n_envs, **kwargs)


def fill(buf, n_steps, truncated=False):
    """Add n_steps rows; obs[...,0] encodes the flat index row * n_envs + env."""
    for _ in range(n_steps):
        flat = buf.pos * buf.n_envs + np.arange(buf.n_envs)
        obs = np.stack([flat, np.zeros_like(flat), np.zeros_like(flat)], axis=1).astype(np.float32)
        next_obs = obs + np.array([0.0, 1.0, 0.0], dtype=np.float32)
        action = (flat % 4).astype(np.int64)
        reward = flat.astype(np.float32) * 0.5
        done = np.ones(buf.n_envs, dtype=bool)
        infos = [{"TimeLimit.truncated": truncated} for _ in range(buf.n_envs)]
        buf.add(obs, next_obs, action, reward, done, infos)


# ---------------------------------------------------------------- SumTree


@pytest.mark.parametrize("capacity", [1, 2, 3, 5, 6, 7, 11, 100])
def test_sumtree_matches_brute_force(capacity):
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    ref = np.zeros(capacity)
    for _ in range(60):
        k = int(rng.integers(1, 6))
        idx = rng.integers(0, capacity, k)
        val = rng.random(k) * (rng.random(k) > 0.3)
        tree.update(idx, val)
        for i, v in zip(idx, val):  # last write wins
            ref[i] = v
        assert tree.total == pytest.approx(ref.sum(), rel=1e-12, abs=1e-12)
        positive = ref[ref > 0]
        assert tree.min() == (positive.min() if positive.size else np.inf)
        np.testing.assert_allclose(tree.get(np.arange(capacity)), ref)
        if ref.sum() > 0:
            drawn = tree.sample(500, rng=rng)
            assert np.all(ref[drawn] > 0), "sampled a zero-priority leaf"


def test_sumtree_sampling_proportional():
    rng = np.random.default_rng(0)
    values = np.array([1.0, 0.0, 3.0, 0.5, 2.5, 0.0, 1.0])  # capacity 7: not a power of two
    tree = SumTree(len(values))
    tree.update(np.arange(len(values)), values)
    n = 200_000
    for stratified in (True, False):
        counts = np.bincount(tree.sample(n, rng=rng, stratified=stratified), minlength=len(values))
        np.testing.assert_allclose(counts / n, values / values.sum(), atol=0.005)


def test_sumtree_rejects_bad_input():
    tree = SumTree(4)
    with pytest.raises(IndexError):
        tree.update([4], [1.0])
    with pytest.raises(ValueError):
        tree.update([0], [-1.0])
    with pytest.raises(ValueError):
        tree.sample(3)


# ---------------------------------------------------------------- buffer


def test_new_transitions_get_max_priority():
    buf = make_buffer(alpha=0.5)
    fill(buf, 3)
    np.testing.assert_allclose(buf.tree.get([0, 1, 2]), 1.0)
    buf.update_priorities([1], [8.0])
    assert buf.max_priority == pytest.approx(8.0 + buf.eps)
    fill(buf, 1)
    assert buf.tree.get([3])[0] == pytest.approx((8.0 + buf.eps) ** 0.5)
    assert buf.tree.get([1])[0] == pytest.approx((8.0 + buf.eps) ** 0.5)
    assert buf.tree.get([0])[0] == pytest.approx(1.0)


def test_sampling_frequencies_follow_priorities_alpha():
    np.random.seed(0)
    alpha = 0.6
    buf = make_buffer(size=16, alpha=alpha)
    fill(buf, 10)
    td = np.array([0.1, 0.5, 1.0, 2.0, 4.0, 0.0, 3.0, 0.2, 1.5, 6.0])
    buf.update_priorities(np.arange(10), td)
    p = (np.abs(td) + buf.eps) ** alpha
    expected = p / p.sum()

    n_batches, batch = 600, 64
    counts = np.zeros(10)
    for _ in range(n_batches):
        s = buf.sample(batch)
        assert isinstance(s, PrioritizedReplayBufferSamples)
        counts += np.bincount(s.indices, minlength=16)[:10]
        # the stored obs[0] encodes the index, so data and indices agree
        np.testing.assert_array_equal(s.observations[:, 0].numpy().astype(int), s.indices)
    n = n_batches * batch
    chi2 = np.sum((counts - n * expected) ** 2 / (n * expected))
    assert chi2 < 30.0, chi2  # df = 9; p-value ~ 4e-4 at 30


def test_weights_are_normalised_importance_weights():
    np.random.seed(1)
    buf = make_buffer(size=8, alpha=0.7, beta0=0.5)
    fill(buf, 6)
    td = np.array([0.3, 1.0, 2.0, 0.05, 0.8, 5.0])
    buf.update_priorities(np.arange(6), td)
    p = (np.abs(td) + buf.eps) ** 0.7
    prob = p / p.sum()
    n = 6
    w_all = (n * prob) ** (-buf.beta)
    s = buf.sample(256)
    expected = w_all[s.indices] / w_all.max()
    assert s.weights.shape == (256, 1)
    assert s.weights.dtype == th.float32
    np.testing.assert_allclose(s.weights.numpy().ravel(), expected, rtol=1e-5)
    assert s.weights.max().item() <= 1.0 + 1e-6


def test_beta_anneals_linearly_to_one():
    buf = make_buffer(size=64, beta0=0.4, beta_anneal_steps=100)
    assert buf.beta == pytest.approx(0.4)
    buf.timestep = 50
    assert buf.beta == pytest.approx(0.7)
    buf.timestep = 100
    assert buf.beta == pytest.approx(1.0)
    buf.timestep = 10_000
    assert buf.beta == pytest.approx(1.0)
    # timestep counts transitions added: n_envs per add
    buf2 = make_buffer(size=64, n_envs=2, beta_anneal_steps=40)
    fill(buf2, 10)
    assert buf2.timestep == 20
    assert buf2.beta == pytest.approx(0.4 + 0.6 * 0.5)
    # no schedule given: constant beta0
    assert make_buffer(beta0=0.3).beta == pytest.approx(0.3)


def test_update_priorities_from_td_errors():
    buf = make_buffer(size=8, alpha=1.0, eps=0.01)
    fill(buf, 4)
    buf.update_priorities(np.array([0, 2]), th.tensor([[-2.0], [0.5]]))
    np.testing.assert_allclose(buf.tree.get([0, 1, 2, 3]), [2.01, 1.0, 0.51, 1.0])
    assert buf.tree.total == pytest.approx(2.01 + 1.0 + 0.51 + 1.0)
    with pytest.raises(ValueError):
        buf.update_priorities([0], [np.nan])
    with pytest.raises(ValueError):
        buf.update_priorities([0, 1], [1.0])


def test_multiple_envs():
    np.random.seed(2)
    buf = make_buffer(size=20, n_envs=2, alpha=1.0)
    assert buf.buffer_size == 10 and buf.tree.capacity == 20
    fill(buf, 5)  # flat indices 0..9
    s = buf.sample(200)
    assert s.indices.max() < 10
    obs = s.observations.numpy()
    np.testing.assert_array_equal(obs[:, 0].astype(int), s.indices)
    np.testing.assert_allclose(s.next_observations.numpy()[:, 1], 1.0)
    np.testing.assert_array_equal(s.actions.numpy().ravel(), s.indices % 4)
    np.testing.assert_allclose(s.rewards.numpy().ravel(), s.indices * 0.5)
    # a single (row, env) transition with overwhelming priority dominates
    buf.update_priorities(np.arange(10), np.full(10, 1e-3))
    buf.update_priorities([7], [1e3])  # row 3, env 1
    s = buf.sample(100)
    assert np.mean(s.indices == 7) > 0.95
    np.testing.assert_array_equal(s.observations.numpy()[s.indices == 7, 0], 7)


def test_wraparound_overwrites_priorities():
    buf = make_buffer(size=4, alpha=1.0)
    fill(buf, 4)
    buf.update_priorities([0, 1, 2, 3], [0.0, 0.0, 0.0, 0.0])
    buf.update_priorities([1], [9.0])  # max priority 9
    fill(buf, 1)  # overwrites row 0 with max priority
    assert buf.full and buf.pos == 1
    assert buf.tree.get([0])[0] == pytest.approx(9.0 + buf.eps)


def test_timeouts_are_not_terminal():
    np.random.seed(3)
    buf = make_buffer(size=8, handle_timeout_termination=True)
    fill(buf, 3, truncated=True)
    fill(buf, 3, truncated=False)
    s = buf.sample(100)
    dones = s.dones.numpy().ravel()
    np.testing.assert_array_equal(dones, (s.indices >= 3).astype(np.float32))
    buf2 = make_buffer(size=8, handle_timeout_termination=False)
    fill(buf2, 3, truncated=True)
    np.testing.assert_allclose(buf2.sample(10).dones.numpy(), 1.0)


def test_optimize_memory_usage_never_samples_invalid_slot():
    np.random.seed(4)
    buf = make_buffer(size=5, optimize_memory_usage=True, handle_timeout_termination=False)
    fill(buf, 7)  # full, pos = 2: transition 2 has an overwritten obs
    assert buf.full and buf.pos == 2
    assert buf.tree.get([2])[0] == 0.0
    s = buf.sample(500)
    assert 2 not in set(s.indices.tolist())
    assert np.isfinite(s.weights.numpy()).all()


def test_pickle_round_trip():
    np.random.seed(5)
    buf = make_buffer(size=12, n_envs=2, alpha=0.5, beta0=0.3, beta_anneal_steps=50)
    fill(buf, 4)
    buf.update_priorities([0, 3, 5], [2.0, 0.1, 7.0])
    clone = pickle.loads(pickle.dumps(buf))
    assert isinstance(clone, PrioritizedReplayBuffer)
    np.testing.assert_array_equal(clone.tree._sum, buf.tree._sum)
    np.testing.assert_array_equal(clone.tree._min, buf.tree._min)
    assert (clone.alpha, clone.beta0, clone.beta_anneal_steps, clone.timestep) == (0.5, 0.3, 50, 8)
    assert clone.max_priority == buf.max_priority and clone.beta == buf.beta
    np.random.seed(6)
    a = buf.sample(32)
    np.random.seed(6)
    b = clone.sample(32)
    np.testing.assert_array_equal(a.indices, b.indices)
    th.testing.assert_close(a.weights, b.weights)
    th.testing.assert_close(a.observations, b.observations)


def test_a_buffer_pickled_before_the_safety_layer_resumes_without_masks():
    """A checkpoint's replay buffer from a run older than the safety layer has no store_masks: it
    loads as a buffer that keeps no masks, and goes on taking and sampling transitions."""
    buf = make_buffer(size=12)
    fill(buf, 3)
    del buf.__dict__["store_masks"]  # as such a buffer was pickled
    clone = pickle.loads(pickle.dumps(buf))
    assert clone.store_masks is False
    fill(clone, 2)  # adding calls the mask storage, which failed on such a buffer before
    assert clone.sample(4).next_action_masks is None
    masked = pickle.loads(pickle.dumps(make_buffer(size=12, store_masks=True)))
    assert masked.store_masks is True  # a buffer of today keeps what it had


def test_reset_clears_priorities():
    buf = make_buffer()
    fill(buf, 3)
    buf.update_priorities([0], [5.0])
    buf.reset()
    assert buf.tree.total == 0.0 and buf.max_priority == 1.0 and buf.size() == 0


def test_n_step_samples_sum_discounted_rewards_and_stop_at_episode_ends():
    gamma, n = 0.9, 3
    buf = make_buffer(size=16, n_envs=2, n_steps=n, gamma=gamma)
    # env 0: an episode of 5 transitions ending (done) at its 5th; env 1: no end, time-out at the 4th
    rewards = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0], [5.0, 50.0], [6.0, 60.0]])
    for t, r in enumerate(rewards):
        obs = np.array([[t, 0, 0], [t, 1, 0]], dtype=np.float32)
        done = np.array([t == 4, t == 3])
        infos = [{"TimeLimit.truncated": False}, {"TimeLimit.truncated": t == 3}]
        buf.add(obs, obs + np.array([100.0, 0.0, 0.0], dtype=np.float32), np.array([0, 1]), r, done, infos)
    rows, envs = np.array([0, 2, 3, 4, 0, 1, 2]), np.array([0, 0, 0, 0, 1, 1, 1])
    (obs, _, next_obs, dones, returns), discounts = buf._n_step_samples_at(rows, envs)
    expected = [
        (1 + gamma * 2 + gamma**2 * 3, gamma**3, 2, 0.0),  # rows 0..2 of env 0
        (3 + gamma * 4 + gamma**2 * 5, gamma**3, 4, 1.0),  # rows 2..4: the episode ends at row 4 (done)
        (4 + gamma * 5, gamma**2, 4, 1.0),  # rows 3..4, cut at the done
        (5.0, gamma, 4, 1.0),  # the last transition of the episode alone
        (10 + gamma * 20 + gamma**2 * 30, gamma**3, 2, 0.0),  # env 1, rows 0..2
        (20 + gamma * 30 + gamma**2 * 40, gamma**3, 3, 0.0),  # rows 1..3: a time-out is no terminal
        (30 + gamma * 40, gamma**2, 3, 0.0),  # cut at the time-out, bootstrapped from its next obs
    ]
    for i, (ret, disc, last_row, done) in enumerate(expected):
        assert returns[i, 0].item() == pytest.approx(ret, rel=1e-6), i
        assert discounts[i, 0].item() == pytest.approx(disc, rel=1e-6), i
        assert next_obs[i, 0].item() == last_row + 100 and dones[i, 0].item() == done, i
        assert obs[i, 0].item() == rows[i]
    # the newest row has no successor: a sequence from row 4 of env 1 stops at row 5 (the newest)
    (_, _, next_obs, _, returns), discounts = buf._n_step_samples_at(np.array([4]), np.array([1]))
    assert returns[0, 0].item() == pytest.approx(50 + gamma * 60) and next_obs[0, 0].item() == 105
    # sample() hands the discounts on; n_steps = 1 keeps them None (SB3 then uses gamma)
    assert buf.sample(4).discounts is not None and make_buffer().n_steps == 1
