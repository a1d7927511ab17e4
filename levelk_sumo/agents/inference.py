"""One forward pass for the learned background cars of every level at once.

The frozen Q-networks of several levels share one architecture (the per-vehicle network
with a plain or dueling head) but not their weights.  :class:`StackedQNetwork` stacks each
layer's weights over levels, ``(L, in, out)``, gathers every car's level weights and runs
all cars through batched matrix products: the cost of one small network, whatever the
number of levels in the traffic.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch as th
from torch import nn

from levelk_sumo.agents.networks import DuelingQNetwork, PerVehicleExtractor, pool_present


def _linears(module: nn.Module) -> list[nn.Linear]:
    """The Linear layers of an MLP built from Linear/ReLU (Identity = none); else ValueError."""
    layers = []
    for m in module.modules():
        if isinstance(m, nn.Linear):
            layers.append(m)
        elif not isinstance(m, (nn.Sequential, nn.ReLU, nn.Identity)):
            raise ValueError(f"cannot stack a {type(m).__name__} layer")
    return layers


class _StackedMLP:
    """Linear+ReLU layers of L networks, stacked: ``weight (L, in, out)``, ``bias (L, out)``."""

    def __init__(self, mlps: Sequence[list[nn.Linear]], relu_last: bool):
        shapes = {tuple(tuple(layer.weight.shape) for layer in mlp) for mlp in mlps}
        if len(shapes) != 1:
            raise ValueError("the networks differ in shape")
        self.weights = [th.stack([mlp[k].weight.detach().T for mlp in mlps]) for k in range(len(mlps[0]))]
        self.biases = [th.stack([mlp[k].bias.detach() for mlp in mlps]) for k in range(len(mlps[0]))]
        self.relu_last = relu_last

    def __call__(self, x: th.Tensor, group: th.Tensor) -> th.Tensor:
        """``x`` (M, ..., in) with row m through network ``group[m]``."""
        squeeze = x.dim() == 2
        h = x.unsqueeze(1) if squeeze else x
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = th.bmm(h, w[group]) + b[group].unsqueeze(1)
            if k < last or self.relu_last:
                h = th.relu(h)
        return h.squeeze(1) if squeeze else h


class StackedQNetwork:
    """Q-values of many cars, each through its own level's network, in one batched pass."""

    def __init__(self, q_nets: Sequence[nn.Module]):
        for q in q_nets:
            if not isinstance(q.features_extractor, PerVehicleExtractor):
                raise ValueError("only per-vehicle networks can be stacked")
        ex = [q.features_extractor for q in q_nets]
        first = ex[0]
        if any(
            (e.ego_dim, e.n_slots, e.slot_dim, e.pooling)
            != (first.ego_dim, first.n_slots, first.slot_dim, first.pooling)
            for e in ex
        ):
            raise ValueError("the networks differ in their observation layout")
        self.ego_dim, self.n_slots, self.slot_dim, self.pooling = (
            first.ego_dim,
            first.n_slots,
            first.slot_dim,
            first.pooling,
        )
        self.dueling = isinstance(q_nets[0], DuelingQNetwork)
        if any(isinstance(q, DuelingQNetwork) != self.dueling for q in q_nets):
            raise ValueError("dueling and plain networks cannot be stacked")
        self.slot = _StackedMLP([_linears(e.slot_net) for e in ex], relu_last=True)
        self.ego = (
            _StackedMLP([_linears(e.ego_net) for e in ex], relu_last=True)
            if _linears(first.ego_net)
            else None
        )
        self.fc = _StackedMLP([_linears(e.fc) for e in ex], relu_last=True)
        if self.dueling:
            self.trunk = (
                _StackedMLP([_linears(q.q_net) for q in q_nets], relu_last=True)
                if _linears(q_nets[0].q_net)
                else None
            )
            self.value = _StackedMLP([[q.value_head] for q in q_nets], relu_last=False)
            self.advantage = _StackedMLP([[q.advantage_head] for q in q_nets], relu_last=False)
        else:
            self.head = _StackedMLP([_linears(q.q_net) for q in q_nets], relu_last=False)

    @th.no_grad()
    def __call__(self, obs: th.Tensor, group: th.Tensor) -> th.Tensor:
        """Q-values (M, n_actions) of observations ``obs`` (M, obs_dim), row m by network ``group[m]``."""
        ego_in = obs[:, : self.ego_dim]
        ego = self.ego(ego_in, group) if self.ego is not None else ego_in
        slots = obs[:, self.ego_dim :].reshape(-1, self.n_slots, self.slot_dim)
        present = slots[..., 0] > 0.5
        pooled = pool_present(self.slot(slots, group), present, self.pooling)
        features = self.fc(th.cat([ego, pooled], dim=1), group)
        if not self.dueling:
            return self.head(features, group)
        trunk = self.trunk(features, group) if self.trunk is not None else features
        value, adv = self.value(trunk, group), self.advantage(trunk, group)
        return value + adv - adv.mean(dim=1, keepdim=True)
