"""Prioritized experience replay (Schaul et al., 2016) for stable-baselines3.

:class:`SumTree` is a flat-array binary sum tree (with a parallel min tree) over an
arbitrary capacity (no power-of-two requirement). :class:`PrioritizedReplayBuffer`
subclasses SB3's :class:`~stable_baselines3.common.buffers.ReplayBuffer`, keeps its
storage layout ``(buffer_size, n_envs, ...)`` and indexes priorities by the flat index
``row * n_envs + env``.

With ``store_masks`` both buffers here keep, for every transition, the safety layer's mask of
its next state (``infos[i]["action_mask"]``, all actions allowed where an info has none) and
return it as ``next_action_masks``: the masked double-Q target maximises over allowed actions only.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from numba import njit
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

__all__ = [
    "MaskedReplayBuffer",
    "SumTree",
    "PrioritizedReplayBuffer",
    "PrioritizedReplayBufferSamples",
]


@njit(cache=True)
def _tree_update(tree_sum, tree_min, leaf0, indices, values):
    """Set leaves ``indices`` to ``values`` and refresh their ancestors; 0 on success, 1 for an index out
    of range, 2 for a negative or non-finite value (the tree is left unchanged then).

    One leaf after the other, each walked up to the root (with duplicate indices the last value wins).
    A node is recomputed after the last change below it, so every node touched ends as the sum (and
    min) of its two children's final values: the same additions as a level-by-level walk or a rebuild
    from the leaves, and the same tree bit for bit (tests/agents/test_fast_learner.py)."""
    capacity = leaf0 + 1
    n = indices.shape[0]
    for k in range(n):
        if indices[k] < 0 or indices[k] >= capacity:
            return 1
    for k in range(n):
        v = values[k]
        if not (np.isfinite(v) and v >= 0.0):
            return 2
    for k in range(n):
        node = indices[k] + leaf0
        v = values[k]
        tree_sum[node] = v
        tree_min[node] = v if v > 0.0 else np.inf
        while node > 0:
            node = (node - 1) // 2
            left = 2 * node + 1
            tree_sum[node] = tree_sum[left] + tree_sum[left + 1]
            a, b = tree_min[left], tree_min[left + 1]
            tree_min[node] = a if a <= b else b
    return 0


@njit(cache=True)
def _tree_find(tree_sum, leaf0, queries):
    """For each query, the leaf whose prefix-sum interval contains it (see :meth:`SumTree.find`)."""
    out = np.empty(queries.shape[0], dtype=np.int64)
    for k in range(queries.shape[0]):
        q = queries[k]
        node = 0
        while node < leaf0:
            left = 2 * node + 1
            lsum = tree_sum[left]
            if q >= lsum and tree_sum[left + 1] > 0.0:
                q = q - lsum
                node = left + 1
            else:
                node = left
        out[k] = node - leaf0
    return out


class SumTree:
    """Binary sum tree (plus min tree) over ``capacity`` non-negative leaf values.

    Heap layout of ``2 * capacity - 1`` nodes: internal nodes ``0 .. capacity - 2``,
    leaves ``capacity - 1 .. 2 * capacity - 2`` (leaf ``i`` holds value ``i``). Works for
    any capacity; leaves then lie on at most two depths. Updates and prefix-sum look-ups
    cost O(log n) per index / query value (compiled loops, :func:`_tree_update` and
    :func:`_tree_find`).
    """

    def __init__(self, capacity: int) -> None:
        capacity = int(capacity)
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self._leaf0 = capacity - 1
        self._sum = np.zeros(2 * capacity - 1, dtype=np.float64)
        # min over strictly positive leaves (zero leaves count as +inf)
        self._min = np.full(2 * capacity - 1, np.inf, dtype=np.float64)

    def __len__(self) -> int:
        return self.capacity

    @property
    def total(self) -> float:
        """Sum of all leaf values."""
        return float(self._sum[0])

    def min(self) -> float:
        """Smallest strictly positive leaf value (``inf`` if all leaves are zero)."""
        return float(self._min[0])

    def reset(self) -> None:
        """Set every leaf to zero."""
        self._sum.fill(0.0)
        self._min.fill(np.inf)

    def get(self, indices: Any) -> np.ndarray:
        """Leaf values at ``indices``."""
        idx = self._check_indices(indices)
        return self._sum[idx + self._leaf0]

    def update(self, indices: Any, values: Any) -> None:
        """Set leaves ``indices`` to ``values`` (broadcast) and refresh their ancestors.

        With duplicate indices the last value wins.
        """
        idx = np.asarray(indices, dtype=np.int64).ravel()
        try:
            vals = np.broadcast_to(np.asarray(values, dtype=np.float64).ravel(), idx.shape)
        except ValueError:
            self._check_indices(idx)  # a bad index is reported first, as it always was
            raise
        if idx.size == 0:
            return
        status = _tree_update(self._sum, self._min, self._leaf0, idx, vals)
        if status == 1:
            raise IndexError(f"SumTree index out of range [0, {self.capacity})")
        if status == 2:
            raise ValueError("SumTree values must be finite and non-negative")

    def find(self, values: Any) -> np.ndarray:
        """Leaf indices whose prefix-sum interval contains each query in ``values``.

        Queries should lie in ``[0, total)``; the descent never enters a zero-mass
        subtree, so the returned leaves always have positive value when ``total > 0``.
        """
        return _tree_find(self._sum, self._leaf0, np.asarray(values, dtype=np.float64).ravel())

    def sample(self, batch_size: int, rng: Any = None, stratified: bool = True) -> np.ndarray:
        """Draw ``batch_size`` leaf indices with probability proportional to their value.

        ``stratified`` splits ``[0, total)`` into ``batch_size`` equal segments and draws
        one query per segment (Schaul et al.); every draw still has marginal probability
        ``value_i / total``. ``rng`` is a ``np.random.Generator`` or ``None`` (global
        ``np.random``, which SB3 seeds).
        """
        total = self.total
        if not total > 0:
            raise ValueError("cannot sample from a SumTree whose total is zero")
        rng = np.random if rng is None else rng
        u = rng.random(batch_size)
        if stratified:
            u = (np.arange(batch_size) + u) / batch_size
        queries = np.minimum(u * total, np.nextafter(total, 0.0))
        return self.find(queries)

    def _check_indices(self, indices: Any) -> np.ndarray:
        idx = np.asarray(indices, dtype=np.int64).ravel()
        if idx.size and (idx.min() < 0 or idx.max() >= self.capacity):
            raise IndexError(f"SumTree index out of range [0, {self.capacity})")
        return idx


class PrioritizedReplayBufferSamples(NamedTuple):
    """SB3's ``ReplayBufferSamples`` fields plus importance weights and buffer indices.

    ``weights`` has shape ``(batch, 1)`` and is normalised by the largest weight in the
    buffer; ``indices`` are flat indices to pass back to ``update_priorities``.  The uniform
    :class:`MaskedReplayBuffer`'s samples have neither, only ``next_action_masks``.
    """

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None = None
    weights: th.Tensor | None = None
    indices: np.ndarray | None = None
    next_action_masks: th.Tensor | None = None  # (batch, n_actions) bool, with ``store_masks``


class _NextMasks:
    """Storage of the next state's action mask of every transition, (buffer_size, n_envs, n_actions) bool."""

    def _init_masks(self, store_masks: bool, action_space: spaces.Space) -> None:
        self.store_masks = bool(store_masks)
        if self.store_masks:
            if not isinstance(action_space, spaces.Discrete):
                raise ValueError(f"store_masks needs a Discrete action space, got {action_space}")
            self.next_action_masks = np.ones((self.buffer_size, self.n_envs, int(action_space.n)), dtype=bool)

    def __setstate__(self, state: dict[str, Any]) -> None:
        # a buffer pickled before the safety layer existed (a checkpoint of an older run) keeps no masks
        state.setdefault("store_masks", False)
        self.__dict__.update(state)

    def _store_masks(self, row: int, infos: list[dict[str, Any]]) -> None:
        if not self.store_masks:
            return
        for env, info in enumerate(infos):
            mask = info.get("action_mask") if info else None
            self.next_action_masks[row, env] = True if mask is None else np.asarray(mask, dtype=bool)

    def _masks_at(self, rows: np.ndarray, env_indices: np.ndarray) -> th.Tensor | None:
        return (
            th.as_tensor(self.next_action_masks[rows, env_indices], device=self.device)
            if self.store_masks
            else None
        )


class MaskedReplayBuffer(_NextMasks, ReplayBuffer):
    """SB3's uniform ``ReplayBuffer`` (one-step samples) that also stores each transition's next mask
    (``store_masks``, on by default): what ``LevelKDQN(safety="mask")`` uses without prioritized replay."""

    def __init__(self, *args: Any, store_masks: bool = True, **kwargs: Any) -> None:
        """SB3's ``ReplayBuffer`` arguments, and ``store_masks``."""
        super().__init__(*args, **kwargs)
        self._init_masks(store_masks, self.action_space)

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        row = self.pos
        super().add(obs, next_obs, action, reward, done, infos)
        self._store_masks(row, infos)

    def _get_samples(
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> PrioritizedReplayBufferSamples:
        """``ReplayBuffer._get_samples`` (the same draws of env indices) plus the next masks."""
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        if self.optimize_memory_usage:
            next_obs = self._normalize_obs(
                self.observations[(batch_inds + 1) % self.buffer_size, env_indices, :], env
            )
        else:
            next_obs = self._normalize_obs(self.next_observations[batch_inds, env_indices, :], env)
        data = (
            self._normalize_obs(self.observations[batch_inds, env_indices, :], env),
            self.actions[batch_inds, env_indices, :],
            next_obs,
            (self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])).reshape(
                -1, 1
            ),
            self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env),
        )
        return PrioritizedReplayBufferSamples(
            *tuple(map(self.to_torch, data)), next_action_masks=self._masks_at(batch_inds, env_indices)
        )


class PrioritizedReplayBuffer(_NextMasks, ReplayBuffer):
    """Proportional prioritized replay on top of SB3's ``ReplayBuffer``.

    ``P(i) = p_i^alpha / sum_k p_k^alpha`` with ``p_i = |td_i| + eps``; new transitions get
    the largest priority seen so far. Importance weights ``w_i = (N P(i))^-beta`` are
    divided by ``max_k w_k`` over the whole buffer, i.e. ``w_i = (p_i / p_min)^(-alpha
    beta)``. ``beta`` grows linearly from ``beta0`` to 1 over ``beta_anneal_steps``
    timesteps (``None``: stays at ``beta0`` until set, which ``LevelKDQN`` does from the
    total timesteps of ``learn``). ``timestep`` counts added transitions (``n_envs`` per
    ``add``); the algorithm may overwrite it with its own step count.

    :param alpha: priority exponent (0 = uniform)
    :param beta0: initial importance-sampling exponent
    :param eps: added to ``|td|`` so no transition gets zero priority
    :param beta_anneal_steps: timesteps over which beta reaches 1
    :param stratified: stratified (segment) sampling as in Schaul et al.
    :param n_steps: n-step returns: a sample's reward is ``sum_k gamma^k r_{t+k}`` over up to
        ``n_steps`` transitions of its env, cut at the episode's end, and its ``discounts``
        are ``gamma^m`` for the ``m`` transitions summed (1: plain one-step samples)
    :param gamma: discount of the n-step returns
    :param store_masks: keep each transition's next-state action mask (``infos[i]["action_mask"]``)
        and return it as ``next_action_masks`` (of the last transition an n-step sample sums)
    """

    def __init__(
        self,
        *args: Any,
        alpha: float = 0.6,
        beta0: float = 0.4,
        eps: float = 1e-6,
        beta_anneal_steps: int | None = None,
        stratified: bool = True,
        n_steps: int = 1,
        gamma: float = 0.99,
        store_masks: bool = False,
        **kwargs: Any,
    ) -> None:
        """SB3's ``ReplayBuffer`` arguments, then the keyword-only ones above."""
        super().__init__(*args, **kwargs)
        if alpha < 0:
            raise ValueError(f"alpha must be >= 0, got {alpha}")
        if not 0 <= beta0 <= 1:
            raise ValueError(f"beta0 must be in [0, 1], got {beta0}")
        if eps <= 0:
            raise ValueError(f"eps must be > 0, got {eps}")
        if n_steps < 1 or (n_steps > 1 and self.optimize_memory_usage):
            raise ValueError(f"n_steps must be >= 1 (and 1 with optimize_memory_usage), got {n_steps}")
        self.n_steps = int(n_steps)
        self.gamma = float(gamma)
        self.alpha = float(alpha)
        self.beta0 = float(beta0)
        self.eps = float(eps)
        self.beta_anneal_steps = beta_anneal_steps
        self.stratified = bool(stratified)
        self.timestep = 0
        self.max_priority = 1.0
        self.tree = SumTree(self.buffer_size * self.n_envs)
        self._init_masks(store_masks, self.action_space)

    # ------------------------------------------------------------------ schedule
    @property
    def beta(self) -> float:
        """Current importance-sampling exponent."""
        if not self.beta_anneal_steps or self.beta_anneal_steps <= 0:
            return self.beta0
        frac = min(1.0, max(0.0, self.timestep / float(self.beta_anneal_steps)))
        return self.beta0 + frac * (1.0 - self.beta0)

    # ------------------------------------------------------------------ storage
    def _row_indices(self, row: int) -> np.ndarray:
        return row * self.n_envs + np.arange(self.n_envs)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store one step of ``n_envs`` transitions with the current max priority."""
        row = self.pos
        super().add(obs, next_obs, action, reward, done, infos)
        self._store_masks(row, infos)
        self.tree.update(self._row_indices(row), self.max_priority**self.alpha)
        if self.optimize_memory_usage and self.full:
            # obs of row `pos` was overwritten by this step's next_obs: invalid transition
            self.tree.update(self._row_indices(self.pos), 0.0)
        self.timestep += self.n_envs

    def reset(self) -> None:
        """Empty the buffer and forget all priorities."""
        super().reset()
        self.tree.reset()
        if getattr(self, "store_masks", False):
            self.next_action_masks.fill(True)
        self.max_priority = 1.0

    # ------------------------------------------------------------------ sampling
    def sample(self, batch_size: int, env: VecNormalize | None = None) -> PrioritizedReplayBufferSamples:  # type: ignore[override]
        """Sample proportionally to priority; returns weights and flat indices too."""
        flat = self.tree.sample(batch_size, stratified=self.stratified)
        priorities = self.tree.get(flat)
        p_min = self.tree.min()
        weights = (priorities / p_min) ** (-self.beta)
        rows, env_indices = np.divmod(flat, self.n_envs)
        if self.n_steps > 1:
            data, discounts = self._n_step_samples_at(rows, env_indices, env)
            end_rows = self._n_step_ends(rows, env_indices)[2] if self.store_masks else rows
        else:
            data, discounts, end_rows = self._get_samples_at(rows, env_indices, env), None, rows
        return PrioritizedReplayBufferSamples(
            *data,
            discounts=discounts,
            weights=self.to_torch(weights.astype(np.float32).reshape(-1, 1)),
            indices=flat,
            next_action_masks=self._masks_at(end_rows, env_indices),
        )

    def _get_samples_at(
        self, batch_inds: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None = None
    ) -> tuple[th.Tensor, ...]:
        """Like ``ReplayBuffer._get_samples`` but with given env indices."""
        if self.optimize_memory_usage:
            next_obs = self.observations[(batch_inds + 1) % self.buffer_size, env_indices, :]
        else:
            next_obs = self.next_observations[batch_inds, env_indices, :]
        data = (
            self._normalize_obs(self.observations[batch_inds, env_indices, :], env),
            self.actions[batch_inds, env_indices, :],
            self._normalize_obs(next_obs, env),
            # dones caused by time limits are not terminal
            (self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])).reshape(
                -1, 1
            ),
            self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env),
        )
        return tuple(map(self.to_torch, data))

    def _n_step_samples_at(
        self, rows: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None = None
    ) -> tuple[tuple[th.Tensor, ...], th.Tensor]:
        """Samples with n-step returns: rewards of up to ``n_steps`` consecutive rows of the same
        env, cut after the first done or time-out; next obs / done of the last row summed."""
        n = self.n_steps
        seq, last, end_rows = self._n_step_ends(rows, env_indices)
        envs = env_indices[:, None]
        used = np.arange(n)[None, :] <= last[:, None]
        rewards = self._normalize_reward(self.rewards[seq, envs], env)
        returns = (rewards * (self.gamma ** np.arange(n))[None, :] * used).sum(axis=1, keepdims=True)
        next_obs = self._normalize_obs(self.next_observations[end_rows, env_indices, :], env)
        dones = self.dones[end_rows, env_indices] * (1 - self.timeouts[end_rows, env_indices])
        data = (
            self._normalize_obs(self.observations[rows, env_indices, :], env),
            self.actions[rows, env_indices, :],
            next_obs,
            dones.reshape(-1, 1),
            returns.astype(np.float32),
        )
        discounts = (self.gamma ** (last + 1)).astype(np.float32).reshape(-1, 1)
        return tuple(map(self.to_torch, data)), self.to_torch(discounts)

    def _n_step_ends(
        self, rows: np.ndarray, env_indices: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rows of each n-step sample (batch, n), the offset of the last one summed (cut after the
        first done or time-out, and at the newest row) and that last row."""
        n = self.n_steps
        seq = (rows[:, None] + np.arange(n)[None, :]) % self.buffer_size  # (batch, n)
        envs = env_indices[:, None]
        ended = np.logical_or(self.dones[seq, envs], self.timeouts[seq, envs]).astype(bool)
        # the newest row has no successor yet: a sequence may not run past it into older data
        ended |= seq == (self.pos - 1) % self.buffer_size
        last = np.where(ended.any(axis=1), ended.argmax(axis=1), n - 1)  # offset of the last row summed
        return seq, last, seq[np.arange(len(rows)), last]

    # ------------------------------------------------------------------ priorities
    def update_priorities(self, indices: Any, td_errors: Any) -> None:
        """Set ``p_i = |td_i| + eps`` for the flat ``indices`` returned by ``sample``."""
        if isinstance(td_errors, th.Tensor):
            td_errors = td_errors.detach().cpu().numpy()
        if isinstance(indices, th.Tensor):
            indices = indices.detach().cpu().numpy()
        idx = np.asarray(indices, dtype=np.int64).ravel()
        td = np.asarray(td_errors, dtype=np.float64).ravel()
        if idx.shape != td.shape:
            raise ValueError(f"indices and td_errors differ in size: {idx.shape} vs {td.shape}")
        if not np.all(np.isfinite(td)):
            raise ValueError("td_errors must be finite")
        priorities = np.abs(td) + self.eps
        if priorities.size:
            self.max_priority = max(self.max_priority, float(priorities.max()))
        self.tree.update(idx, priorities**self.alpha)
