"""The learner's shortcuts change no result: the compiled sum tree, the skipped training-mode switches
and torch's multi-tensor Adam give, bit for bit, what the code paths they replaced give.

The reference paths are kept here, not in the package: :class:`ReferenceSumTree` is the numpy sum tree
the compiled kernels replaced (verbatim), ``DQNPolicy.set_training_mode`` is SB3's switch, and
``foreach=False`` is torch's one-tensor-at-a-time Adam (what ``foreach=None`` means on the CPU).
"""

import importlib
import pickle
import types
from unittest import mock

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.dqn.policies import DQNPolicy

from levelk_sumo.agents import LevelKDQN, PrioritizedReplayBuffer, SumTree, default_policy_kwargs
from levelk_sumo.agents.dqn import foreach_adam

th.set_num_threads(1)
ADAM = importlib.import_module("torch.optim.adam")  # the module (torch.optim.adam is the function)


class ReferenceSumTree(SumTree):
    """The numpy sum tree from before the compiled kernels (update / find as they were)."""

    def update(self, indices, values):
        idx = self._check_indices(indices)
        vals = np.broadcast_to(np.asarray(values, dtype=np.float64).ravel(), idx.shape)
        if idx.size == 0:
            return
        if not np.all(np.isfinite(vals)) or np.any(vals < 0):
            raise ValueError("SumTree values must be finite and non-negative")
        if idx.size == 1:
            self._update_one(int(idx[0]) + self._leaf0, float(vals[0]))
            return
        nodes = idx + self._leaf0
        self._sum[nodes] = vals
        self._min[nodes] = np.where(vals > 0, vals, np.inf)
        nodes = nodes[nodes > 0]
        while nodes.size:
            nodes = (nodes - 1) // 2
            if nodes.size > 1:
                nodes = np.unique(nodes)
            left = 2 * nodes + 1
            self._sum[nodes] = self._sum[left] + self._sum[left + 1]
            self._min[nodes] = np.minimum(self._min[left], self._min[left + 1])
            nodes = nodes[nodes > 0]

    def _update_one(self, node, value):
        s, m = self._sum, self._min
        s[node] = value
        m[node] = value if value > 0 else np.inf
        while node > 0:
            node = (node - 1) // 2
            left = 2 * node + 1
            s[node] = s[left] + s[left + 1]
            m[node] = min(m[left], m[left + 1])

    def find(self, values):
        v = np.array(values, dtype=np.float64).ravel()
        node = np.zeros(v.shape, dtype=np.int64)
        active = np.arange(v.size) if self._leaf0 > 0 else np.zeros(0, dtype=np.int64)
        while active.size:
            cur = node[active]
            left = 2 * cur + 1
            lsum = self._sum[left]
            rsum = self._sum[left + 1]
            q = v[active]
            go_right = (q >= lsum) & (rsum > 0)
            v[active] = np.where(go_right, q - lsum, q)
            cur = np.where(go_right, left + 1, left)
            node[active] = cur
            active = active[cur < self._leaf0]
        return node - self._leaf0


def rebuilt(tree):
    """The sum and min trees computed afresh from the leaves, bottom up."""
    s, m = tree._sum.copy(), tree._min.copy()
    for node in range(tree._leaf0 - 1, -1, -1):
        s[node] = s[2 * node + 1] + s[2 * node + 2]
        m[node] = min(m[2 * node + 1], m[2 * node + 2])
    return s, m


# ---------------------------------------------------------------- the sum tree


@pytest.mark.parametrize("capacity", [1, 2, 3, 5, 7, 12, 100, 1000, 4097])
def test_the_compiled_sum_tree_is_the_numpy_one_bit_for_bit(capacity):
    """Random updates (batches with duplicate indices, zeros, broadcast scalars, values over many
    magnitudes) leave the same trees, and queries and draws find the same leaves."""
    rng = np.random.default_rng(capacity)
    tree, ref = SumTree(capacity), ReferenceSumTree(capacity)
    order_matters = False
    for step in range(150):
        k = int(rng.choice([1, 2, 3, 32, 64]))
        idx = rng.integers(0, capacity, k)
        if k > 1 and step % 3 == 0:
            idx[-1] = idx[0]  # a duplicate: the last value wins
        vals = np.exp(rng.uniform(-12, 6, k)) * (rng.random(k) > 0.15)
        if step % 7 == 0:
            vals = np.array([float(vals[0])])  # one value for every index
        tree.update(idx, vals)
        ref.update(idx, vals)
        assert np.array_equal(tree._sum, ref._sum) and np.array_equal(tree._min, ref._min), step
        s, m = rebuilt(tree)
        assert np.array_equal(tree._sum, s) and np.array_equal(tree._min, m), step
        if tree.total > 0:
            leaves = tree._sum[tree._leaf0 :]
            bounds = np.cumsum(leaves)
            queries = np.concatenate(
                [
                    rng.uniform(0, tree.total, 64),
                    [0.0, np.nextafter(tree.total, 0.0)],
                    bounds[:-1],
                    np.nextafter(bounds[:-1], 0.0),
                ]
            )
            assert np.array_equal(tree.find(queries), ref.find(queries)), step
            for stratified in (True, False):
                seed = int(rng.integers(1 << 30))
                drawn = tree.sample(32, rng=np.random.default_rng(seed), stratified=stratified)
                assert np.array_equal(
                    drawn, ref.sample(32, rng=np.random.default_rng(seed), stratified=stratified)
                )
                assert np.all(leaves[drawn] > 0)
            order_matters |= bounds[-1] != tree.total
    if capacity >= 100:  # the data tell summation orders apart: a wrong order would have shown
        assert order_matters


def test_the_compiled_sum_tree_rejects_bad_input_and_then_is_unchanged():
    tree = SumTree(6)
    tree.update([0, 3, 5], [1.0, 2.0, 3.0])
    before = tree._sum.copy(), tree._min.copy()
    for idx, vals, error in [
        ([1, 6], [1.0, 1.0], IndexError),
        ([-1], [1.0], IndexError),
        ([1, 2], [1.0, -1.0], ValueError),
        ([2], [np.nan], ValueError),
        ([2], [np.inf], ValueError),
        ([1, 2, 3], [1.0, 2.0], ValueError),
        ([9, 2, 3], [1.0, 2.0], IndexError),
    ]:
        with pytest.raises(error):
            tree.update(idx, vals)
        assert np.array_equal(tree._sum, before[0]) and np.array_equal(tree._min, before[1])
    tree.update([], [])
    assert np.array_equal(tree._sum, before[0])


def test_a_sum_tree_pickled_before_the_kernels_resumes():
    """The tree keeps the attributes it had (a checkpoint's buffer unpickles into them): a tree restored
    from the state the numpy code pickled goes on updating and sampling as that code does."""
    rng = np.random.default_rng(0)
    old = ReferenceSumTree(37)
    old.update(np.arange(37), rng.random(37))
    state = pickle.loads(pickle.dumps(old.__dict__))
    assert set(state) == set(SumTree(37).__dict__) == {"capacity", "_leaf0", "_sum", "_min"}
    tree = SumTree.__new__(SumTree)
    tree.__dict__.update(state)
    for _ in range(20):
        idx, vals = rng.integers(0, 37, 32), rng.random(32)
        tree.update(idx, vals)
        old.update(idx, vals)
        assert np.array_equal(tree._sum, old._sum) and np.array_equal(tree._min, old._min)
        assert np.array_equal(
            tree.sample(16, rng=np.random.default_rng(1)), old.sample(16, rng=np.random.default_rng(1))
        )


# ---------------------------------------------------------------- Adam


def test_foreach_adam_is_the_one_tensor_adam_bit_for_bit():
    shapes = [(32, 5), (32,), (32, 32), (32,), (32, 8), (32,), (64, 64), (64,), (6, 64), (6,)]
    gen = th.Generator().manual_seed(0)
    init = [th.randn(s, generator=gen) for s in shapes]
    grads = [
        [th.randn(s, generator=gen) * 10.0 ** float(th.randint(-6, 2, (), generator=gen)) for s in shapes]
        for _ in range(300)
    ]
    runs = {}
    for foreach in (False, True):
        params = [th.nn.Parameter(p.clone()) for p in init]
        opt = th.optim.Adam(params, lr=2.5e-4, foreach=foreach)
        for k, step_grads in enumerate(grads):
            for group in opt.param_groups:
                group["lr"] = 2.5e-4 * (1 - k / 400)  # SB3 sets the scheduled rate before each round
            for p, g in zip(params, step_grads):
                p.grad = g.clone()
            opt.step()
        runs[foreach] = params, opt.state_dict()["state"]
    (p0, s0), (p1, s1) = runs[False], runs[True]
    assert all(th.equal(a, b) for a, b in zip(p0, p1))
    assert all(th.equal(s0[i][key], s1[i][key]) for i in s0 for key in ("step", "exp_avg", "exp_avg_sq"))
    assert not th.equal(p0[0], init[0])


def test_foreach_adam_leaves_the_saved_settings_as_they_were():
    params = [th.nn.Parameter(th.ones(3))]
    default, explicit = th.optim.Adam(params), th.optim.Adam(params, foreach=False)
    saved = default.state_dict()["param_groups"]
    with foreach_adam(default), foreach_adam(explicit):
        assert default.param_groups[0]["foreach"] is True
        assert explicit.param_groups[0]["foreach"] is False  # a choice made by the user stays
    assert default.state_dict()["param_groups"] == saved and default.param_groups[0]["foreach"] is None
    sgd = th.optim.SGD(params, lr=0.1)
    with foreach_adam(sgd):
        assert sgd.param_groups[0]["foreach"] is None  # only Adam, whose identity is tested


# ---------------------------------------------------------------- training mode

EGO, N_SLOTS, SLOT = 3, 4, 5
DIM = EGO + N_SLOTS * SLOT


class NoisyEnv(gym.Env):
    """Random per-vehicle observations (presence flags at slot index 0), a reward for action 1, episode
    ends and time-outs at fixed periods; every info has an all-allowed action mask."""

    def __init__(self):
        # per instance: SB3 seeds the action space, which a class attribute would share between the models
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(DIM,), dtype=np.float32)
        self.action_space = spaces.Discrete(4)

    def _obs(self):
        obs = self.np_random.uniform(-1, 1, DIM).astype(np.float32)
        obs[EGO::SLOT] = self.np_random.random(N_SLOTS) > 0.4
        return obs

    def action_masks(self):
        return np.ones(4, dtype=bool)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self._obs(), {"action_mask": self.action_masks()}

    def step(self, action):
        self._t += 1
        reward = float(action == 1) + float(self.np_random.normal())
        return self._obs(), reward, self._t % 13 == 0, self._t % 29 == 0, {"action_mask": self.action_masks()}


def make_model(**kwargs):
    return LevelKDQN(
        "MlpPolicy",
        DummyVecEnv([NoisyEnv, NoisyEnv]),
        learning_rate=lambda p: 1e-3 * p,
        buffer_size=600,
        learning_starts=100,
        batch_size=32,
        train_freq=1,
        target_update_interval=200,
        exploration_fraction=0.5,
        policy_kwargs=default_policy_kwargs(EGO, N_SLOTS, SLOT),
        seed=7,
        device="cpu",
        **kwargs,
    )


def test_the_networks_have_no_layer_whose_mode_matters_and_the_switch_still_follows_sb3():
    model = make_model()
    policy = model.policy
    obs = th.as_tensor(np.stack([NoisyEnv().reset(seed=s)[0] for s in range(16)]))
    for net in (policy.q_net, policy.q_net_target):
        net.train(True)
        q_train = net(obs)
        net.train(False)
        assert th.equal(net(obs), q_train)
    policy.q_net_target.train(False)
    for mode in (True, True, False, False, True, False):
        policy.set_training_mode(mode)
        assert policy.training == mode and all(m.training == mode for m in policy.q_net.modules())
        assert not any(m.training for m in policy.q_net_target.modules())  # SB3 keeps the target in eval
    policy.set_training_mode(True)
    policy.q_net.eval()  # as FrozenPolicy does: the next switch to training puts it back
    policy.set_training_mode(True)
    assert all(m.training for m in policy.q_net.modules())


# ---------------------------------------------------------------- whole training runs


def reference_paths(model):
    """The model as the code before the shortcuts ran it: the numpy sum tree, SB3's training-mode switch
    on every call, and one-tensor-at-a-time Adam."""
    buffer = model.replay_buffer
    buffer.tree = ReferenceSumTree(buffer.tree.capacity)
    policy = model.policy
    switches = []

    def set_training_mode(self, mode):
        switches.append(mode)
        DQNPolicy.set_training_mode(self, mode)

    policy.set_training_mode = types.MethodType(set_training_mode, policy)
    for group in policy.optimizer.param_groups:
        group["foreach"] = False
    return switches


def run(model, timesteps=1200):
    """``learn`` with every sampled batch's indices recorded; then a few greedy and epsilon-greedy
    predictions (of fixed observations, from a fixed np.random state)."""
    drawn = []
    sample = model.replay_buffer.sample

    def recording_sample(*args, **kwargs):
        batch = sample(*args, **kwargs)
        drawn.append(batch.indices.copy())
        return batch

    model.replay_buffer.sample = recording_sample
    model.learn(timesteps)
    np.random.seed(11)
    obs = np.stack([NoisyEnv().reset(seed=s)[0] for s in range(8)])
    actions = [model.predict(obs, deterministic=d)[0] for d in (True, False, False)]
    return np.concatenate(drawn), actions


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"n_steps": 3, "safety": "mask"}, {"double_q": False}],
    ids=["default", "nstep_masked", "vanilla"],
)
def test_training_is_bit_identical_to_the_reference_code_paths(kwargs):
    """Two models from the same seed learn on the same env: one on today's code, one on the reference
    paths. Weights, optimizer state, priorities, sampled indices, actions and the global RNG states
    come out exactly equal."""
    fast, ref = make_model(**kwargs), make_model(**kwargs)
    switches = reference_paths(ref)
    with mock.patch.object(ADAM, "_multi_tensor_adam", wraps=ADAM._multi_tensor_adam) as multi:
        np.random.seed(0)
        th.manual_seed(0)
        drawn_ref, actions_ref = run(ref)
        assert multi.call_count == 0
        state_ref = np.random.get_state()[1].copy(), th.get_rng_state()
        np.random.seed(0)
        th.manual_seed(0)
        drawn_fast, actions_fast = run(fast)
        assert multi.call_count == fast._n_updates > 300  # the fast model did use the multi-tensor Adam
    # the reference model did run the old paths
    assert isinstance(ref.replay_buffer.tree, ReferenceSumTree) and type(fast.replay_buffer.tree) is SumTree
    assert len(switches) > 2 * ref._n_updates and ref._n_updates == fast._n_updates

    assert np.array_equal(drawn_fast, drawn_ref) and len(drawn_ref) == 32 * fast._n_updates
    assert all(np.array_equal(a, b) for a, b in zip(actions_fast, actions_ref))
    for key, value in ref.policy.state_dict().items():
        assert th.equal(fast.policy.state_dict()[key], value), key
    opt_fast, opt_ref = fast.policy.optimizer.state_dict(), ref.policy.optimizer.state_dict()
    for i, state in opt_ref["state"].items():
        for key, value in state.items():
            assert th.equal(opt_fast["state"][i][key], value), (i, key)
    groups_ref = [{k: v for k, v in g.items() if k != "foreach"} for g in opt_ref["param_groups"]]
    assert [{k: v for k, v in g.items() if k != "foreach"} for g in opt_fast["param_groups"]] == groups_ref
    assert opt_fast["param_groups"][0]["foreach"] is None  # saved as before
    buf_fast, buf_ref = fast.replay_buffer, ref.replay_buffer
    assert isinstance(buf_fast, PrioritizedReplayBuffer)
    assert np.array_equal(buf_fast.tree._sum, buf_ref.tree._sum) and np.array_equal(
        buf_fast.tree._min, buf_ref.tree._min
    )
    assert buf_fast.max_priority == buf_ref.max_priority
    assert np.array_equal(np.random.get_state()[1], state_ref[0]) and th.equal(
        th.get_rng_state(), state_ref[1]
    )
