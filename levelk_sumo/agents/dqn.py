"""SB3 DQN with switches for double Q-learning, prioritized replay and a dueling head."""

from __future__ import annotations

import warnings
from contextlib import contextmanager
from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, ReplayBufferSamples, Schedule
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.dqn import DQN
from stable_baselines3.dqn.policies import DQNPolicy
from torch.nn import functional as F

from levelk_sumo.agents.networks import LevelKDQNPolicy
from levelk_sumo.agents.per_buffer import (
    MaskedReplayBuffer,
    PrioritizedReplayBuffer,
    PrioritizedReplayBufferSamples,
)

__all__ = [
    "LevelKDQN",
    "OverlappedUpdatesVecEnv",
    "SAFETY_MODES",
    "foreach_adam",
    "masked_argmax",
    "sample_allowed",
]

SAFETY_MODES = ("none", "mask")


def masked_argmax(q: th.Tensor, masks: th.Tensor | None) -> th.Tensor:
    """``argmax`` over the last axis among the allowed entries (``masks`` bool, same shape; None: all)."""
    if masks is None:
        return q.argmax(dim=-1)
    return q.masked_fill(~masks, -th.inf).argmax(dim=-1)


def sample_allowed(masks: np.ndarray) -> np.ndarray:
    """One action per row of ``masks`` (M, n) bool, uniform over the row's allowed ones (SB3's global
    ``np.random``, which it seeds)."""
    masks = np.atleast_2d(np.asarray(masks, dtype=bool))
    return np.array(
        [np.random.choice(np.flatnonzero(row)) if row.any() else np.random.randint(len(row)) for row in masks]
    )


@contextmanager
def foreach_adam(optimizer: th.optim.Optimizer):
    """Within the block, torch's multi-tensor ("foreach") implementation for the param groups of an
    ``Adam`` that leave the choice to torch (``foreach=None``, which on the CPU means one tensor at a
    time). Both run the same element-wise operations in the same order: the weights and the optimizer
    state come out bit for bit the same (tests/agents/test_fast_learner.py), with less Python overhead
    per step. The groups get ``None`` back afterwards, so what is saved stays as before."""
    adam = type(optimizer) is th.optim.Adam  # subclasses (AdamW) are not covered by the test
    groups = [g for g in optimizer.param_groups if g.get("foreach", False) is None] if adam else []
    for group in groups:
        group["foreach"] = True
    try:
        yield
    finally:
        for group in groups:
            group["foreach"] = None


class OverlappedUpdatesVecEnv(VecEnvWrapper):
    """Runs the learner's owed gradient steps while the wrapped env processes step.

    ``step`` is SB3's ``step_async`` + ``step_wait``: between the two, the actions are already with
    the env processes, so the main process trains instead of waiting for them.
    """

    def __init__(self, venv: VecEnv, run_owed_updates):
        super().__init__(venv)
        self._run_owed_updates = run_owed_updates

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        self._run_owed_updates()
        return self.venv.step_wait()


class LevelKDQN(DQN):
    """SB3 ``DQN`` plus three switches (all off = SB3's DQN semantics).

    :param double_q: target ``r + gamma (1 - done) Q_target(s', argmax_a Q_online(s', a))``
    :param prioritized_replay: use :class:`PrioritizedReplayBuffer` (injected when no
        ``replay_buffer_class`` is given), importance-weighted Huber loss and priority
        updates from ``|TD error|``
    :param dueling: dueling head, passed to the policy as ``policy_kwargs["dueling"]``
        (needs a :class:`LevelKDQNPolicy`; ``"MlpPolicy"`` maps to it here)
    :param per_alpha: PER priority exponent
    :param per_beta0: PER initial importance-sampling exponent
    :param per_eps: PER priority offset
    :param per_beta_anneal_steps: timesteps for beta to reach 1; ``None`` = the total
        timesteps of each ``learn`` call
    :param overlap_updates: run each round of gradient steps while the env processes compute the
        next step (:class:`OverlappedUpdatesVecEnv`) instead of after it: the same updates, one env
        step later, on both cores at once. Off = SB3's order.
    :param safety: ``"mask"``: act on the safety layer's masks (docs/model.md section 12), which the
        env reports in ``info["action_mask"]`` (``reset_infos`` after an automatic reset): greedy
        actions and exploration (warm-up included) only among allowed actions, each transition
        stored with its next state's mask, and the double-Q target's argmax and max over allowed
        actions only.  ``"none"`` (default): SB3's DQN, bit for bit.
    Entries already in ``replay_buffer_kwargs`` (``alpha``, ``beta0``, ``eps``,
    ``beta_anneal_steps``) take precedence over the ``per_*`` arguments. The other
    arguments are SB3's ``DQN`` arguments.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        **DQN.policy_aliases,
        "MlpPolicy": LevelKDQNPolicy,
        "LevelKDQNPolicy": LevelKDQNPolicy,
    }

    def __init__(
        self,
        policy: str | type[DQNPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 32,
        tau: float = 1.0,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 4,
        gradient_steps: int = 1,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        target_update_interval: int = 10000,
        exploration_fraction: float = 0.1,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.05,
        max_grad_norm: float = 10,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        double_q: bool = True,
        prioritized_replay: bool = True,
        dueling: bool = True,
        per_alpha: float = 0.6,
        per_beta0: float = 0.4,
        per_eps: float = 1e-6,
        per_beta_anneal_steps: int | None = None,
        overlap_updates: bool = False,
        safety: str = "none",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            target_update_interval=target_update_interval,
            exploration_fraction=exploration_fraction,
            exploration_initial_eps=exploration_initial_eps,
            exploration_final_eps=exploration_final_eps,
            max_grad_norm=max_grad_norm,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.double_q = bool(double_q)
        self.prioritized_replay = bool(prioritized_replay)
        self.dueling = bool(dueling)
        self.per_alpha = per_alpha
        self.per_beta0 = per_beta0
        self.per_eps = per_eps
        self.per_beta_anneal_steps = per_beta_anneal_steps
        self.overlap_updates = bool(overlap_updates)
        if safety not in SAFETY_MODES:
            raise ValueError(f"safety must be one of {SAFETY_MODES}, got {safety!r}")
        self.safety = safety
        self._current_masks: np.ndarray | None = None  # (n_envs, n_actions) of the observations in _last_obs
        if _init_setup_model:
            self._setup_model()

    def _wrap_for_overlap(self) -> None:
        if (
            self.overlap_updates
            and self.env is not None
            and not isinstance(self.env, OverlappedUpdatesVecEnv)
        ):
            self.env = OverlappedUpdatesVecEnv(self.env, self._run_owed_updates)

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        super().set_env(env, force_reset=force_reset)
        self._wrap_for_overlap()

    def learn(self, *args, **kwargs):
        try:
            return super().learn(*args, **kwargs)
        finally:
            self._run_owed_updates()  # the last round, owed when the loop ended

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_owed_updates", "_current_masks"]

    def _run_owed_updates(self) -> None:
        owed, self._owed_updates = self._owed_updates, []
        for gradient_steps, batch_size in owed:
            self._gradient_steps(gradient_steps, batch_size)

    # ------------------------------------------------------------------ setup
    def _configure_switches(self) -> None:
        """Fill ``policy_kwargs`` / replay buffer settings from the switches (idempotent)."""
        self.policy_kwargs = dict(self.policy_kwargs)
        is_levelk_policy = isinstance(self.policy_class, type) and issubclass(
            self.policy_class, LevelKDQNPolicy
        )
        if "dueling" in self.policy_kwargs and bool(self.policy_kwargs["dueling"]) != self.dueling:
            raise ValueError(
                f"policy_kwargs['dueling']={self.policy_kwargs['dueling']} contradicts dueling={self.dueling}"
            )
        if self.dueling and not is_levelk_policy:
            raise ValueError(f"dueling=True needs a LevelKDQNPolicy, got {self.policy_class}")
        if is_levelk_policy:
            self.policy_kwargs["dueling"] = self.dueling

        if self.prioritized_replay:
            if self.replay_buffer_class is None:
                self.replay_buffer_class = PrioritizedReplayBuffer
            if not issubclass(self.replay_buffer_class, PrioritizedReplayBuffer):
                raise ValueError(
                    f"prioritized_replay=True needs a PrioritizedReplayBuffer, got {self.replay_buffer_class}"
                )
            kwargs = dict(self.replay_buffer_kwargs)
            if self.n_steps > 1:  # SB3 gives n-step returns to its own buffer only: ours computes them too
                kwargs.setdefault("n_steps", self.n_steps)
                kwargs.setdefault("gamma", self.gamma)
            kwargs.setdefault("alpha", self.per_alpha)
            kwargs.setdefault("beta0", self.per_beta0)
            kwargs.setdefault("eps", self.per_eps)
            if self.per_beta_anneal_steps is not None:
                kwargs.setdefault("beta_anneal_steps", self.per_beta_anneal_steps)
            if self.masked:
                kwargs.setdefault("store_masks", True)
            self.replay_buffer_kwargs = kwargs
        elif self.replay_buffer_class is not None and issubclass(
            self.replay_buffer_class, PrioritizedReplayBuffer
        ):
            raise ValueError("a PrioritizedReplayBuffer was given but prioritized_replay=False")
        elif self.masked:
            if self.n_steps > 1:
                raise ValueError(
                    "safety='mask' with n_steps > 1 needs prioritized_replay (its buffer computes the n-step "
                    "returns and keeps the masks)"
                )
            if self.replay_buffer_class is None:
                self.replay_buffer_class = MaskedReplayBuffer
            if not issubclass(self.replay_buffer_class, MaskedReplayBuffer):
                raise ValueError(
                    f"safety='mask' needs a buffer that keeps the masks, got {self.replay_buffer_class}"
                )

    @property
    def masked(self) -> bool:
        """Does the agent act on the safety layer's masks?"""
        return getattr(self, "safety", "none") == "mask"

    def _setup_model(self) -> None:
        self._configure_switches()
        with warnings.catch_warnings():
            # SB3 warns that n_steps is ignored with a custom buffer: ours was handed n_steps above
            warnings.filterwarnings(
                "ignore", message=r"`n_steps=\d+` is ignored because a custom `replay_buffer_class`"
            )
            super()._setup_model()
        self._owed_updates: list[tuple[int, int]] = []  # (gradient_steps, batch_size) rounds not yet run
        self._wrap_for_overlap()  # also after ``load``, which sets the switch from the saved data

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        resets = reset_num_timesteps or self._last_obs is None  # SB3 resets the env then
        out = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if isinstance(self.replay_buffer, PrioritizedReplayBuffer):
            if self.replay_buffer_kwargs.get("beta_anneal_steps") is None:
                self.replay_buffer.beta_anneal_steps = self._total_timesteps
            self.replay_buffer.timestep = self.num_timesteps
        if self.masked and (resets or self._current_masks is None):
            self._current_masks = self._masks_after(
                [{}] * self.env.num_envs, np.ones(self.env.num_envs, dtype=bool)
            )
        return out

    # ------------------------------------------------------------------ the safety layer's masks
    def _masks_after(self, infos: list[dict[str, Any]], dones: np.ndarray) -> np.ndarray:
        """The masks of the observations an env step (or reset: ``dones`` all True) handed over: an env's
        ``info["action_mask"]``, or after an automatic reset its ``reset_infos`` entry; the env's
        ``action_masks()`` where an info has none."""
        venv = self.env
        while isinstance(venv, VecEnvWrapper):
            venv = venv.venv
        reset_infos = getattr(venv, "reset_infos", None) or [{}] * len(infos)
        found = [
            (reset_infos[i] if done else infos[i] or {}).get("action_mask") for i, done in enumerate(dones)
        ]
        if any(mask is None for mask in found):
            found = self.env.env_method("action_masks")
        return np.array([np.asarray(mask, dtype=bool) for mask in found])

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if self.masked:
            self._current_masks = self._masks_after(infos, dones)

    def _sample_action(
        self, learning_starts: int, action_noise=None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """SB3's exploration; with ``safety="mask"`` only allowed actions, in the warm-up too."""
        if not self.masked:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        masks = (
            self._current_masks
            if self._current_masks is not None
            else np.array(self.env.env_method("action_masks"))
        )
        if self.num_timesteps < learning_starts:
            action = sample_allowed(masks)
        else:
            action, _ = self.predict(self._last_obs, deterministic=False, action_masks=masks)
        return action, action

    def predict(
        self,
        observation,
        state=None,
        episode_start=None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ):
        """SB3's epsilon-greedy ``predict``; with ``action_masks`` ((n_actions,) or (batch, n_actions)
        bool) both the greedy and the random action are among the allowed ones."""
        if action_masks is None:
            return super().predict(observation, state, episode_start, deterministic)
        obs = np.asarray(observation)
        vectorized = self.policy.is_vectorized_observation(obs)
        masks = np.asarray(action_masks, dtype=bool).reshape(-1, self.action_space.n)
        if not deterministic and np.random.rand() < self.exploration_rate:
            action = sample_allowed(masks)
        else:
            obs_tensor, _ = self.policy.obs_to_tensor(obs)
            with th.no_grad():
                q = self.q_net(obs_tensor)
            action = masked_argmax(q, th.as_tensor(masks, device=q.device)).cpu().numpy()
        return (action if vectorized else action[0]), state

    # ------------------------------------------------------------------ training
    def compute_target_q_values(self, replay_data: ReplayBufferSamples) -> th.Tensor:
        """TD targets ``(batch, 1)``: vanilla max over the target net, or double Q; with ``safety="mask"``
        over the next state's allowed actions (``replay_data.next_action_masks``) only."""
        discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
        masks = getattr(replay_data, "next_action_masks", None) if self.masked else None
        with th.no_grad():
            next_q_target = self.q_net_target(replay_data.next_observations)
            if (
                masks is not None
            ):  # the max runs over the next state's allowed actions only (a row with none: all)
                masks = masks | ~masks.any(dim=1, keepdim=True)
            if self.double_q:
                next_actions = masked_argmax(self.q_net(replay_data.next_observations), masks).unsqueeze(1)
                next_q = th.gather(next_q_target, dim=1, index=next_actions)
            elif masks is not None:
                next_q = next_q_target.masked_fill(~masks, -th.inf).max(dim=1, keepdim=True).values
            else:
                next_q = next_q_target.max(dim=1, keepdim=True).values
            return replay_data.rewards + (1 - replay_data.dones) * discounts * next_q

    def compute_loss(self, replay_data: ReplayBufferSamples) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Huber loss (importance-weighted with PER), TD errors and Q(s, a), each per sample."""
        target_q = self.compute_target_q_values(replay_data)
        current_q = th.gather(self.q_net(replay_data.observations), dim=1, index=replay_data.actions.long())
        weights = getattr(replay_data, "weights", None)
        if weights is None:
            loss = F.smooth_l1_loss(current_q, target_q)
        else:
            elementwise = F.smooth_l1_loss(current_q, target_q, reduction="none")
            loss = (weights.reshape(-1, 1) * elementwise).mean()
        return loss, (current_q - target_q).detach(), current_q.detach()

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's hook after each rollout: the gradient steps now, or (``overlap_updates``) during the next env step."""
        if isinstance(self.env, OverlappedUpdatesVecEnv):  # wrapped only with overlap_updates
            self._owed_updates.append((gradient_steps, batch_size))
        else:
            self._gradient_steps(gradient_steps, batch_size)

    def _gradient_steps(self, gradient_steps: int, batch_size: int) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        per = isinstance(self.replay_buffer, PrioritizedReplayBuffer)
        if per:
            self.replay_buffer.timestep = self.num_timesteps  # type: ignore[union-attr]

        losses, mean_qs = [], []
        with foreach_adam(self.policy.optimizer):
            for _ in range(gradient_steps):
                replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
                loss, td_errors, current_q = self.compute_loss(replay_data)
                losses.append(loss.item())
                mean_qs.append(current_q.mean().item())

                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()

                if per:
                    assert isinstance(replay_data, PrioritizedReplayBufferSamples)
                    self.replay_buffer.update_priorities(  # type: ignore[union-attr]
                        replay_data.indices, td_errors.abs().cpu().numpy()
                    )

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))
        self.logger.record("train/mean_q", np.mean(mean_qs))
        if per:
            self.logger.record("train/per_beta", self.replay_buffer.beta)  # type: ignore[union-attr]
