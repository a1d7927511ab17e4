"""Per-vehicle Q-network after Hoel et al. (2020), with an optional dueling head.

Observation layout (flat ``Box``)::

    [ego (ego_dim)] + n_slots x [slot (slot_dim)],  slot[0] = presence flag (1/0)

Slots go through one layer stack whose weights are shared across slots (a ``Linear``
applied per slot, i.e. a kernel-1 ``Conv1d``), are pooled over the *present* slots,
concatenated with the (optionally encoded) ego features and passed through a fully
connected layer. :class:`LevelKDQNPolicy` puts either SB3's plain Q head or a dueling
head ``Q = V + A - mean_a A`` on top.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn

__all__ = ["PerVehicleExtractor", "DuelingQNetwork", "LevelKDQNPolicy", "default_policy_kwargs"]


def _mlp(in_dim: int, hidden: Sequence[int], activation_fn: type[nn.Module]) -> tuple[nn.Module, int]:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(in_dim, int(h)), activation_fn()]
        in_dim = int(h)
    return (nn.Sequential(*layers) if layers else nn.Identity()), in_dim


def pool_present(h: th.Tensor, present: th.Tensor, pooling: str) -> th.Tensor:
    """Pool encoded slots ``h`` (batch, n_slots, width) over the ``present`` ones (zeros if none)."""
    mask = present.unsqueeze(-1)
    if pooling == "max":
        pooled = h.masked_fill(~mask, float("-inf")).max(dim=1).values
        return th.where(present.any(dim=1, keepdim=True), pooled, th.zeros_like(pooled))
    count = present.sum(dim=1, keepdim=True).clamp(min=1).to(h.dtype)
    return (h * mask.to(h.dtype)).sum(dim=1) / count


class PerVehicleExtractor(BaseFeaturesExtractor):
    """Ego / vehicle-slot feature extractor with weights shared across slots.

    :param observation_space: flat ``Box`` of size ``ego_dim + n_slots * slot_dim``
    :param ego_dim: number of leading ego features
    :param n_slots: number of vehicle slots
    :param slot_dim: features per slot, index 0 being the presence flag (> 0.5 = present)
    :param slot_hidden: widths of the shared per-slot layers
    :param out_dim: width of the final fully connected layer (= ``features_dim``)
    :param ego_hidden: widths of the ego encoder (``()`` = raw ego features)
    :param pooling: ``"max"`` or ``"mean"`` over present slots (zeros if none present)
    :param activation_fn: activation after every layer
    """

    def __init__(
        self,
        observation_space: gym.Space,
        ego_dim: int,
        n_slots: int,
        slot_dim: int,
        slot_hidden: Sequence[int] = (32, 32),
        out_dim: int = 64,
        ego_hidden: Sequence[int] = (32,),
        pooling: str = "max",
        activation_fn: type[nn.Module] = nn.ReLU,
    ) -> None:
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(
                f"PerVehicleExtractor needs a flat Box observation space, got {observation_space}"
            )
        expected = ego_dim + n_slots * slot_dim
        if observation_space.shape[0] != expected:
            raise ValueError(
                f"observation size {observation_space.shape[0]} != ego_dim + n_slots * slot_dim = {expected}"
            )
        if n_slots < 1 or slot_dim < 1 or ego_dim < 0:
            raise ValueError("need n_slots >= 1, slot_dim >= 1 (presence flag) and ego_dim >= 0")
        if pooling not in ("max", "mean"):
            raise ValueError(f"pooling must be 'max' or 'mean', got {pooling!r}")
        super().__init__(observation_space, features_dim=int(out_dim))
        self.ego_dim = int(ego_dim)
        self.n_slots = int(n_slots)
        self.slot_dim = int(slot_dim)
        self.pooling = pooling
        self.slot_net, slot_out = _mlp(self.slot_dim, slot_hidden, activation_fn)
        self.ego_net, ego_out = _mlp(self.ego_dim, ego_hidden if self.ego_dim > 0 else (), activation_fn)
        self.fc = nn.Sequential(nn.Linear(slot_out + ego_out, int(out_dim)), activation_fn())

    def pool_slots(self, observations: th.Tensor) -> th.Tensor:
        """Encoded slots pooled over present slots, shape ``(batch, slot_out)``."""
        slots = observations[:, self.ego_dim :].reshape(-1, self.n_slots, self.slot_dim)
        present = slots[..., 0] > 0.5  # (batch, n_slots)
        h = self.slot_net(slots)  # shared weights: Linear acts on the last dim of every slot
        return pool_present(h, present, self.pooling)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        ego = self.ego_net(observations[:, : self.ego_dim])
        return self.fc(th.cat([ego, self.pool_slots(observations)], dim=1))


class DuelingQNetwork(QNetwork):
    """Q-network with a shared trunk (``net_arch``) and value / advantage heads.

    ``Q(s, a) = V(s) + A(s, a) - mean_a' A(s, a')``; the mean is over actions, per sample.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            features_dim=features_dim,
            net_arch=net_arch,
            activation_fn=activation_fn,
            normalize_images=normalize_images,
        )
        # replace SB3's MLP (which ends in n_actions) by the shared trunk + two heads
        self.q_net = nn.Sequential(*create_mlp(self.features_dim, -1, self.net_arch, self.activation_fn))
        trunk_dim = self.net_arch[-1] if len(self.net_arch) > 0 else self.features_dim
        self.value_head = nn.Linear(trunk_dim, 1)
        self.advantage_head = nn.Linear(trunk_dim, int(self.action_space.n))

    def value_and_advantage(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        """Raw streams: ``V`` of shape ``(batch, 1)``, ``A`` of shape ``(batch, n_actions)``."""
        h = self.q_net(self.extract_features(obs, self.features_extractor))
        return self.value_head(h), self.advantage_head(h)

    def forward(self, obs: PyTorchObs) -> th.Tensor:
        value, adv = self.value_and_advantage(obs)
        return value + adv - adv.mean(dim=1, keepdim=True)


class LevelKDQNPolicy(DQNPolicy):
    """SB3 ``DQNPolicy`` whose online and target nets are plain or dueling Q-networks.

    Takes the ``DQNPolicy`` arguments plus ``dueling``. With ``dueling=False`` it is
    SB3's policy unchanged.
    """

    def __init__(self, *args: Any, dueling: bool = False, **kwargs: Any) -> None:
        self.dueling = bool(dueling)  # read by make_q_net during DQNPolicy.__init__
        super().__init__(*args, **kwargs)

    def make_q_net(self) -> QNetwork:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        cls = DuelingQNetwork if self.dueling else QNetwork
        return cls(**net_args).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["dueling"] = self.dueling
        return data

    def set_training_mode(self, mode: bool) -> None:
        """SB3's switch (the online net's ``train(mode)``), skipped when the policy and the online net
        are in ``mode`` already. SB3 calls it before every gradient round and every ``predict``; the
        recursion over the modules costs about as much as a small forward pass, and these networks have
        no dropout or batch norm, so the mode changes no result."""
        if self.training == mode and self.q_net.training == mode:
            return
        super().set_training_mode(mode)


def default_policy_kwargs(
    ego_dim: int,
    n_slots: int,
    slot_dim: int,
    dueling: bool = True,
    slot_hidden: Sequence[int] = (32, 32),
    ego_hidden: Sequence[int] = (32,),
    out_dim: int = 64,
    net_arch: Sequence[int] = (64,),
    pooling: str = "max",
) -> dict[str, Any]:
    """``policy_kwargs`` for ``LevelKDQN`` / ``LevelKDQNPolicy`` with the per-vehicle net."""
    return {
        "features_extractor_class": PerVehicleExtractor,
        "features_extractor_kwargs": {
            "ego_dim": int(ego_dim),
            "n_slots": int(n_slots),
            "slot_dim": int(slot_dim),
            "slot_hidden": tuple(int(h) for h in slot_hidden),
            "ego_hidden": tuple(int(h) for h in ego_hidden),
            "out_dim": int(out_dim),
            "pooling": pooling,
        },
        "net_arch": [int(h) for h in net_arch],
        "dueling": bool(dueling),
    }
