"""LevelKDQN with the safety layer's masks (``safety="mask"``): the masked double-Q target on a hand-made
batch, masked exploration and greedy actions, the buffers keeping each transition's next mask, a short
learning run that never takes a masked action, and the default staying SB3's DQN."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv

from levelk_sumo.agents import LevelKDQN
from levelk_sumo.agents.dqn import masked_argmax, sample_allowed
from levelk_sumo.agents.per_buffer import (
    MaskedReplayBuffer,
    PrioritizedReplayBuffer,
    PrioritizedReplayBufferSamples,
)
from tests.agents.test_dqn import linear_q_model

th.set_num_threads(1)
N = 6


class MaskedToyEnv(gym.Env):
    """2-d observations, 6 actions; a fresh random mask before each decision (at least one action
    allowed), reported as ``info["action_mask"]`` and by ``action_masks()``; counts masked actions taken."""

    observation_space = spaces.Box(-5.0, 5.0, shape=(2,), dtype=np.float32)
    action_space = spaces.Discrete(N)

    def __init__(self, horizon: int = 8):
        self.horizon = horizon
        self.violations = 0
        self.decisions = 0

    def _draw(self):
        self.mask = self.np_random.random(N) < 0.4
        self.mask[self.np_random.integers(N)] = True
        return self.np_random.uniform(-5, 5, 2).astype(np.float32)

    def action_masks(self):
        return self.mask.copy()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        obs = self._draw()
        return obs, {"action_mask": self.mask.copy()}

    def step(self, action):
        self.decisions += 1
        self.violations += not self.mask[int(action)]
        reward = float(action == 1)
        self._t += 1
        obs = self._draw()
        return obs, reward, False, self._t >= self.horizon, {"action_mask": self.mask.copy()}


class FixedQ(th.nn.Module):
    """A stand-in network returning hand-set Q-values, one row per observation (looked up by its first entry)."""

    def __init__(self, rows):
        super().__init__()
        self.rows = th.tensor(rows, dtype=th.float32)

    def forward(self, obs):
        return self.rows[obs[:, 0].long()]


def masked_model(double_q=True, prioritized=True, **kw):
    return linear_q_model(
        MaskedToyEnv(),
        double_q=double_q,
        prioritized_replay=prioritized,
        safety="mask",
        learning_starts=20,
        buffer_size=500,
        **kw,
    )


# The hand-made batch: 3 next states (looked up by index), their online and target Q-values and masks.
ONLINE = [
    [5.0, 1.0, 0.0, 0.0, 0.0, 0.0],  # unmasked argmax 0; masked (allowed 1, 4): argmax 1
    [0.0, 0.0, 3.0, 2.0, 0.0, 9.0],  # unmasked argmax 5; masked (allowed 2, 3): argmax 2
    [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
]  # no action allowed in the stored mask: all are, argmax 5
TARGET = [[10.0, 7.0, 0.0, 0.0, 8.0, 0.0], [0.0, 0.0, 1.5, 4.0, 0.0, 20.0], [0.0, 0.0, 0.0, 0.0, 0.0, 3.0]]
MASKS = [[False, True, False, False, True, False], [False, False, True, True, False, False], [False] * 6]


def hand_batch(masks=MASKS):
    next_obs = th.tensor([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    return PrioritizedReplayBufferSamples(
        observations=next_obs,
        actions=th.zeros((3, 1), dtype=th.long),
        next_observations=next_obs,
        dones=th.tensor([[0.0], [0.0], [1.0]]),
        rewards=th.tensor([[1.0], [0.5], [-1.0]]),
        discounts=th.tensor([[0.9], [0.81], [0.9]]),
        weights=th.ones((3, 1)),
        indices=np.arange(3),
        next_action_masks=None if masks is None else th.tensor(masks),
    )


def test_the_masked_double_q_target_on_a_hand_made_batch():
    model = masked_model(double_q=True)
    model.q_net, model.q_net_target = FixedQ(ONLINE), FixedQ(TARGET)
    target = model.compute_target_q_values(hand_batch()).squeeze(1).tolist()
    # row 0: the online net's best allowed action is 1 (not its overall best 0): 1 + 0.9 * TARGET[0][1]
    # row 1: best allowed is 2 (not 5): 0.5 + 0.81 * TARGET[1][2];  row 2: terminal, the reward alone
    assert target == pytest.approx([1 + 0.9 * 7.0, 0.5 + 0.81 * 1.5, -1.0])
    # without masks in the batch (all actions allowed) it is the plain double-Q target
    plain = model.compute_target_q_values(hand_batch(masks=None)).squeeze(1).tolist()
    assert plain == pytest.approx([1 + 0.9 * 10.0, 0.5 + 0.81 * 20.0, -1.0])


def test_the_masked_vanilla_target_maxes_over_allowed_actions():
    model = masked_model(double_q=False)
    model.q_net, model.q_net_target = FixedQ(ONLINE), FixedQ(TARGET)
    target = model.compute_target_q_values(hand_batch()).squeeze(1).tolist()
    assert target == pytest.approx([1 + 0.9 * 8.0, 0.5 + 0.81 * 4.0, -1.0])


def test_a_row_with_no_allowed_action_is_not_nan():
    model = masked_model(double_q=True)
    model.q_net, model.q_net_target = FixedQ(ONLINE), FixedQ(TARGET)
    batch = hand_batch()._replace(dones=th.zeros((3, 1)))
    assert model.compute_target_q_values(batch)[2].item() == pytest.approx(-1.0 + 0.9 * 3.0)


def test_an_unmasked_agent_ignores_masks_in_the_batch():
    model = linear_q_model(MaskedToyEnv(), prioritized_replay=False)
    model.q_net, model.q_net_target = FixedQ(ONLINE), FixedQ(TARGET)
    assert model.compute_target_q_values(hand_batch()).squeeze(1).tolist() == pytest.approx(
        [1 + 0.9 * 10.0, 0.5 + 0.81 * 20.0, -1.0]
    )


def test_greedy_and_random_actions_are_allowed_ones():
    model = masked_model()
    model.q_net = FixedQ(ONLINE)
    obs = np.array([[0.0, 0.0], [1.0, 0.0]], dtype=np.float32)
    masks = np.array(MASKS[:2])
    greedy, _ = model.predict(obs, deterministic=True, action_masks=masks)
    assert greedy.tolist() == [1, 2]
    single, _ = model.predict(obs[0], deterministic=True, action_masks=masks[0])
    assert int(single) == 1
    model.exploration_rate = 1.0
    drawn = {tuple(model.predict(obs, action_masks=masks)[0]) for _ in range(200)}
    assert {a for a, _ in drawn} == {1, 4} and {b for _, b in drawn} == {2, 3}
    assert masked_argmax(th.tensor(ONLINE), None).tolist() == [0, 5, 5]
    assert set(sample_allowed(np.array([[False, True, False, True, False, False]] * 100))) == {1, 3}


@pytest.mark.parametrize("prioritized", [True, False])
def test_the_buffers_keep_the_next_states_masks(prioritized):
    space_o, space_a = spaces.Box(-1, 1, (2,)), spaces.Discrete(N)
    if prioritized:
        buf = PrioritizedReplayBuffer(
            20, space_o, space_a, device="cpu", n_envs=2, store_masks=True, n_steps=2, gamma=0.5
        )
    else:
        buf = MaskedReplayBuffer(20, space_o, space_a, device="cpu", n_envs=2)
    rng = np.random.default_rng(0)
    stored = []
    for t in range(6):
        masks = rng.random((2, N)) < 0.5
        infos = [{"action_mask": masks[0]}, {"action_mask": masks[1]} if t != 3 else {}]
        stored.append(np.array([masks[0], masks[1] if t != 3 else np.ones(N, dtype=bool)]))
        buf.add(
            np.zeros((2, 2)),
            np.zeros((2, 2)),
            np.zeros((2, 1)),
            np.zeros(2),
            np.array([False, t == 2]),
            infos,
        )
    assert (buf.next_action_masks[:6] == np.array(stored)).all()
    sample = buf.sample(8)
    assert isinstance(sample, PrioritizedReplayBufferSamples)
    assert (sample.weights is None) == (not prioritized)  # the uniform buffer's samples have no weights
    assert sample.next_action_masks.shape == (8, N) and sample.next_action_masks.dtype == th.bool
    if (
        prioritized
    ):  # an n-step sample carries the mask of the last transition it sums: row 1 of env 1 ends at row 2
        end = buf._n_step_ends(np.array([1, 2, 4]), np.array([1, 1, 0]))[2]
        assert end.tolist() == [2, 2, 5]


def test_a_short_masked_run_never_takes_a_masked_action():
    env = DummyVecEnv([MaskedToyEnv, MaskedToyEnv])
    model = LevelKDQN(
        "MlpPolicy",
        env,
        gamma=0.9,
        learning_starts=40,
        buffer_size=1000,
        batch_size=16,
        train_freq=2,
        n_steps=3,
        dueling=True,
        policy_kwargs={"net_arch": [16]},
        device="cpu",
        seed=1,
        safety="mask",
        exploration_fraction=0.5,
    )
    model.learn(total_timesteps=400)
    toys = env.envs
    assert sum(t.decisions for t in toys) >= 400 and sum(t.violations for t in toys) == 0
    assert (
        model.replay_buffer.store_masks
        and not model.replay_buffer.next_action_masks[: model.replay_buffer.pos].all()
    )


def test_the_safety_switch_is_saved_with_the_model(tmp_path):
    model = masked_model()
    model.save(tmp_path / "m.zip")
    assert LevelKDQN.load(tmp_path / "m.zip", device="cpu").safety == "mask"
    assert LevelKDQN("MlpPolicy", MaskedToyEnv(), device="cpu").safety == "none"
    with pytest.raises(ValueError, match="safety"):
        LevelKDQN("MlpPolicy", MaskedToyEnv(), device="cpu", safety="maybe")
    with pytest.raises(ValueError, match="n_steps > 1 needs prioritized_replay"):
        LevelKDQN(
            "MlpPolicy", MaskedToyEnv(), device="cpu", safety="mask", prioritized_replay=False, n_steps=3
        )
