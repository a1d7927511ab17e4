"""Tests for LevelKDQN: targets, PER loss, vanilla equivalence, save/load, learning."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv
from torch.nn import functional as F

from levelk_sumo.agents import (
    DuelingQNetwork,
    LevelKDQN,
    LevelKDQNPolicy,
    OverlappedUpdatesVecEnv,
    PrioritizedReplayBuffer,
    PrioritizedReplayBufferSamples,
    default_policy_kwargs,
)

th.set_num_threads(1)

EGO, N_SLOTS, SLOT = 3, 4, 5


class SlotBanditEnv(gym.Env):
    """Contextual bandit with the per-vehicle observation layout.

    Each step shows the ego features and 0-4 present cars (presence flag at slot index 0;
    absent slots hold junk features). Correct action: 0 if some present car has
    feature 1 > 0.5 ("close car"), else 1 if ego[0] > 0, else 2. Reward 1 if correct.
    Episodes are truncated after ``horizon`` steps; a random policy earns horizon / 3.
    """

    def __init__(self, horizon: int = 10):
        self.horizon = horizon
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(EGO + N_SLOTS * SLOT,), dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self._t = 0
        self._target = 0

    def _draw(self):
        rng = self.np_random
        ego = rng.uniform(-1, 1, EGO)
        slots = rng.uniform(-1, 1, (N_SLOTS, SLOT))
        present = np.zeros(N_SLOTS, dtype=bool)
        present[rng.permutation(N_SLOTS)[: rng.integers(0, N_SLOTS + 1)]] = True
        slots[:, 0] = present
        if np.any(slots[present, 1] > 0.5):
            self._target = 0
        else:
            self._target = 1 if ego[0] > 0 else 2
        return np.concatenate([ego, slots.ravel()]).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self._draw(), {}

    def step(self, action):
        reward = float(int(action) == self._target)
        self._t += 1
        return self._draw(), reward, False, self._t >= self.horizon, {}


class TinyEnv(gym.Env):
    """2-d observations, 3 actions; only used to build models with hand-set weights."""

    observation_space = spaces.Box(-5.0, 5.0, shape=(2,), dtype=np.float32)
    action_space = spaces.Discrete(3)

    def _obs(self):
        return self.np_random.uniform(-5, 5, 2).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._obs(), {}

    def step(self, action):
        return self._obs(), float(action == 1), False, bool(self.np_random.random() < 0.2), {}


def make_env():
    return SlotBanditEnv()


def slot_model(env, model_class=LevelKDQN, **kwargs):
    """A ``model_class`` on ``env`` with the per-vehicle network of the slot layout, on the CPU, seed 0, a
    1000-transition buffer learning from step 50 in batches of 16; ``kwargs`` add to or override these."""
    settings = dict(learning_starts=50, batch_size=16, buffer_size=1000, seed=0, device="cpu")
    settings["policy_kwargs"] = default_policy_kwargs(EGO, N_SLOTS, SLOT)
    return model_class("MlpPolicy", env, **{**settings, **kwargs})


def evaluate(act, n_episodes=30, seed=123):
    """Mean return of ``act(obs) -> action`` on fixed-seed episodes."""
    env = SlotBanditEnv()
    returns = []
    for ep in range(n_episodes):
        obs, _ = env.reset(seed=seed + ep)
        done, total = False, 0.0
        while not done:
            action = act(obs)
            obs, r, term, trunc, _ = env.step(action)
            total += r
            done = term or trunc
        returns.append(total)
    return float(np.mean(returns))


def linear_q_model(env, **kwargs):
    """A LevelKDQN on ``env`` whose Q-networks are one linear layer (no hidden layer, no dueling head), gamma
    0.9, on the CPU, seed 0; ``kwargs`` add to or override these."""
    settings = dict(gamma=0.9, dueling=False, policy_kwargs={"net_arch": []}, device="cpu", seed=0)
    return LevelKDQN("MlpPolicy", env, **{**settings, **kwargs})


def linear_model(double_q, gamma=0.9):
    model = linear_q_model(TinyEnv(), gamma=gamma, double_q=double_q, prioritized_replay=False)
    # Q(s) = W s + b, s in R^2, 3 actions
    online = th.tensor([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    target = th.tensor([[2.0, 0.0], [0.0, -1.0], [1.0, 3.0]])
    with th.no_grad():
        model.q_net.q_net[0].weight.copy_(online)
        model.q_net.q_net[0].bias.zero_()
        model.q_net_target.q_net[0].weight.copy_(target)
        model.q_net_target.q_net[0].bias.copy_(th.tensor([0.0, 0.0, 0.1]))
    return model, online, target


def hand_batch():
    obs = th.tensor([[1.0, 2.0], [0.0, 0.0], [-1.0, 1.0]])
    next_obs = th.tensor([[3.0, 1.0], [1.0, 4.0], [-2.0, 1.0]])
    actions = th.tensor([[0], [2], [1]])
    rewards = th.tensor([[1.0], [0.5], [-1.0]])
    dones = th.tensor([[0.0], [0.0], [1.0]])
    return ReplayBufferSamples(obs, actions, next_obs, dones, rewards)


def test_double_q_target_matches_formula():
    model, online, target = linear_model(double_q=True)
    batch = hand_batch()
    q_online_next = batch.next_observations @ online.T
    q_target_next = batch.next_observations @ target.T + th.tensor([0.0, 0.0, 0.1])
    a_star = q_online_next.argmax(dim=1)
    # the hand-set nets disagree about the best next action on the first two samples
    assert a_star[:2].tolist() == [0, 1]
    assert q_target_next.argmax(dim=1)[:2].tolist() == [2, 2]
    expected = batch.rewards + 0.9 * (1 - batch.dones) * q_target_next.gather(1, a_star[:, None])
    # by hand: 1 + 0.9 * 6 = 6.4 and 0.5 + 0.9 * (-4) = -3.1; terminal: r
    th.testing.assert_close(expected, th.tensor([[6.4], [-3.1], [-1.0]]))
    th.testing.assert_close(model.compute_target_q_values(batch), expected)


def test_vanilla_target_is_max_of_target_net():
    model, _, target = linear_model(double_q=False)
    batch = hand_batch()
    q_target_next = batch.next_observations @ target.T + th.tensor([0.0, 0.0, 0.1])
    expected = batch.rewards + 0.9 * (1 - batch.dones) * q_target_next.max(dim=1, keepdim=True).values
    th.testing.assert_close(expected, th.tensor([[1 + 0.9 * 6.1], [0.5 + 0.9 * 13.1], [-1.0]]))
    th.testing.assert_close(model.compute_target_q_values(batch), expected)


def test_per_loss_is_importance_weighted_huber():
    model, online, _ = linear_model(double_q=True)
    b = hand_batch()
    weights = th.tensor([[1.0], [0.25], [0.5]])
    batch = PrioritizedReplayBufferSamples(*b[:5], weights=weights, indices=np.arange(3))
    loss, td, current = model.compute_loss(batch)
    current_ref = (b.observations @ online.T).gather(1, b.actions)
    target_ref = model.compute_target_q_values(b)
    th.testing.assert_close(current, current_ref)
    th.testing.assert_close(td, current_ref - target_ref)
    elementwise = F.smooth_l1_loss(current_ref, target_ref, reduction="none")
    th.testing.assert_close(loss, (weights * elementwise).mean())
    # without weights: SB3's unweighted Huber loss
    loss_plain, _, _ = model.compute_loss(b)
    th.testing.assert_close(loss_plain, F.smooth_l1_loss(current_ref, target_ref))


def test_switches_configure_buffer_and_policy():
    model = LevelKDQN(
        "MlpPolicy", TinyEnv(), per_alpha=0.5, per_beta0=0.3, per_beta_anneal_steps=77, device="cpu"
    )
    assert isinstance(model.policy, LevelKDQNPolicy) and isinstance(model.q_net, DuelingQNetwork)
    buf = model.replay_buffer
    assert isinstance(buf, PrioritizedReplayBuffer)
    assert (buf.alpha, buf.beta0, buf.beta_anneal_steps) == (0.5, 0.3, 77)
    off = LevelKDQN("MlpPolicy", TinyEnv(), double_q=False, prioritized_replay=False, dueling=False)
    assert type(off.replay_buffer) is ReplayBuffer and not isinstance(off.q_net, DuelingQNetwork)
    with pytest.raises(ValueError):
        LevelKDQN("MlpPolicy", TinyEnv(), dueling=True, policy_kwargs={"dueling": False})
    with pytest.raises(ValueError):
        LevelKDQN("MlpPolicy", TinyEnv(), prioritized_replay=True, replay_buffer_class=ReplayBuffer)
    with pytest.raises(ValueError):
        LevelKDQN("CnnPolicy", TinyEnv(), dueling=True)
    # n-step returns reach both buffers: ours (PER) through its kwargs, SB3's own otherwise
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "n_steps is ignored" warning: it is not
        nstep = LevelKDQN("MlpPolicy", TinyEnv(), n_steps=3, gamma=0.8, device="cpu")
    assert isinstance(nstep.replay_buffer, PrioritizedReplayBuffer)
    assert (nstep.replay_buffer.n_steps, nstep.replay_buffer.gamma) == (3, 0.8)
    plain = LevelKDQN("MlpPolicy", TinyEnv(), n_steps=3, prioritized_replay=False, device="cpu")
    assert getattr(plain.replay_buffer, "n_steps", 1) == 3


def test_all_switches_off_equals_sb3_dqn():
    kwargs = dict(
        learning_starts=50, batch_size=16, train_freq=1, target_update_interval=40, seed=3, device="cpu"
    )
    # build and train one after the other: both use the global numpy / torch RNGs
    ours = LevelKDQN(
        "MlpPolicy", TinyEnv(), double_q=False, prioritized_replay=False, dueling=False, **kwargs
    )
    ours.learn(300)
    ref = DQN("MlpPolicy", TinyEnv(), **kwargs)
    ref.learn(300)
    assert ours._n_updates == ref._n_updates > 0
    for p, q in zip(ours.policy.state_dict().values(), ref.policy.state_dict().values()):
        th.testing.assert_close(p, q)


def test_training_updates_priorities_and_anneals_beta_with_two_envs():
    env = DummyVecEnv([make_env, make_env])
    model = slot_model(
        env, learning_starts=100, batch_size=32, train_freq=1, buffer_size=2000, target_update_interval=100
    )
    model.learn(600)
    buf = model.replay_buffer
    assert isinstance(buf, PrioritizedReplayBuffer) and buf.n_envs == 2
    assert buf.beta_anneal_steps == 600 and buf.beta == pytest.approx(1.0, abs=0.01)
    leaves = buf.tree.get(np.arange(buf.size() * 2))
    assert np.all(leaves > 0)
    assert np.unique(leaves).size > 50  # priorities came from TD errors, not all max
    model.train(gradient_steps=2, batch_size=32)  # logging keys of one train() call
    logged = model.logger.name_to_value
    assert {"train/loss", "train/mean_q", "train/per_beta"} <= set(logged)
    assert logged["train/per_beta"] == pytest.approx(buf.beta)


def test_subproc_vec_env_smoke():
    env = SubprocVecEnv([make_env, make_env], start_method="fork")
    try:
        model = slot_model(env, train_freq=2)
        model.learn(200)
        assert model.replay_buffer.n_envs == 2 and model.replay_buffer.size() == 100
    finally:
        env.close()


def test_save_load_round_trip(tmp_path):
    model = slot_model(SlotBanditEnv(), train_freq=1, target_update_interval=60, per_alpha=0.7, seed=1)
    model.learn(250)
    obs = th.as_tensor(np.stack([SlotBanditEnv().observation_space.sample() for _ in range(16)]))
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")

    loaded = LevelKDQN.load(tmp_path / "model.zip", env=SlotBanditEnv(), device="cpu")
    assert (loaded.double_q, loaded.prioritized_replay, loaded.dueling) == (True, True, True)
    assert isinstance(loaded.policy, LevelKDQNPolicy) and isinstance(loaded.q_net, DuelingQNetwork)
    with th.no_grad():
        th.testing.assert_close(loaded.q_net(obs), model.q_net(obs), rtol=0, atol=0)
        th.testing.assert_close(loaded.q_net_target(obs), model.q_net_target(obs), rtol=0, atol=0)
    np.testing.assert_array_equal(
        loaded.predict(obs.numpy(), deterministic=True)[0], model.predict(obs.numpy(), deterministic=True)[0]
    )
    assert isinstance(loaded.replay_buffer, PrioritizedReplayBuffer) and loaded.replay_buffer.alpha == 0.7

    loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    buf, orig = loaded.replay_buffer, model.replay_buffer
    assert isinstance(buf, PrioritizedReplayBuffer)
    np.testing.assert_array_equal(buf.tree._sum, orig.tree._sum)
    assert buf.max_priority == orig.max_priority and buf.size() == orig.size()
    loaded.learn(100, reset_num_timesteps=False)  # training continues on the restored buffer
    assert loaded.num_timesteps == 350


def test_learning_beats_random_policy():
    env = SlotBanditEnv()
    model = slot_model(
        env,
        learning_rate=1e-3,
        buffer_size=10_000,
        learning_starts=300,
        batch_size=64,
        gamma=0.5,
        train_freq=1,
        target_update_interval=200,
        exploration_fraction=0.3,
        exploration_final_eps=0.02,
        double_q=True,
        prioritized_replay=True,
        dueling=True,  # as slot_model's network (default_policy_kwargs: dueling)
    )
    rng = np.random.default_rng(0)
    random_return = evaluate(lambda obs: rng.integers(3))
    assert random_return == pytest.approx(env.horizon / 3, abs=1.0)
    model.learn(3000)
    mean_return = evaluate(lambda obs: model.predict(obs, deterministic=True)[0])
    assert mean_return > random_return + 3.0  # how long it takes is the benchmarks' business, not a test's


class LoggingVecEnv(DummyVecEnv):
    """Records when actions are handed over and when the step results are collected."""

    def __init__(self, fns, events):
        super().__init__(fns)
        self.events = events

    def step_async(self, actions):
        self.events.append("async")
        super().step_async(actions)

    def step_wait(self):
        self.events.append("wait")
        return super().step_wait()


class LoggingDQN(LevelKDQN):
    def _gradient_steps(self, gradient_steps, batch_size):
        self.env.events.append("update")
        super()._gradient_steps(gradient_steps, batch_size)


def overlap_model(overlap, events, env_cls=LoggingVecEnv):
    env = env_cls([make_env, make_env], events)
    return slot_model(env, LoggingDQN, train_freq=2, target_update_interval=60, overlap_updates=overlap)


def test_overlapped_updates_run_while_the_envs_step():
    plain, overlapped = [], []
    m_plain, m_over = overlap_model(False, plain), overlap_model(True, overlapped)
    m_plain.learn(300)
    m_over.learn(300)
    # the same number of gradient steps (the last round is run when learn ends)
    assert m_plain._n_updates == m_over._n_updates == plain.count("update") == overlapped.count("update") > 50
    # SB3's order: after a step's results are in; overlapped: between handing over actions and collecting results
    assert all(
        plain[i - 1] == "wait" or plain[i - 1] == "update" for i, e in enumerate(plain) if e == "update"
    )
    inner = [i for i, e in enumerate(overlapped[:-1]) if e == "update"]
    assert inner and all(overlapped[i - 1] == "async" and overlapped[i + 1] == "wait" for i in inner)
    assert overlapped[-1] == "update"  # the round owed when the loop ended


def test_overlapped_updates_survive_save_and_load(tmp_path):
    events = []
    model = overlap_model(True, events)
    model.learn(200)
    model.save(tmp_path / "model.zip")
    loaded = LoggingDQN.load(
        tmp_path / "model.zip", env=LoggingVecEnv([make_env, make_env], events), device="cpu"
    )
    assert loaded.overlap_updates and isinstance(loaded.get_env(), OverlappedUpdatesVecEnv)
    before = loaded._n_updates
    events.clear()
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded._n_updates == before + events.count("update") and events.count("update") > 0
    assert events[events.index("update") - 1] == "async"
