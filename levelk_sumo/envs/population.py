"""Who drives each background car: the rule-based level 0 or a frozen learned level-k policy."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import numpy as np

from levelk_sumo.config import PopulationParams
from levelk_sumo.errors import PolicyError, require_observation_size

#: Driver codes of ``env.driver``: a level k >= 1 is a learned level's frozen policy.
RULE_BASED = 0  # the level-0 driver (IDM and MOBIL)
AGENT = -1  # the car the env's action drives
STATIC = -2  # the blocked car


@runtime_checkable
class BackgroundPolicy(Protocol):
    """A frozen policy that drives background cars: one batched call per decision step.

    ``act`` maps observations (M, obs_dim) float32 of M cars to M discrete actions.  A policy
    with a true ``masked`` attribute (trained with the safety layer) is also handed ``masks``
    (M, 6) bool, the actions the layer allows each car, and must choose among them.
    """

    level: int

    def act(self, observations: np.ndarray) -> np.ndarray: ...


def draw_levels(
    rng: np.random.Generator, lanes: np.ndarray, bottom_lane: int, params: PopulationParams
) -> np.ndarray:
    """Level of each background car, uniform over its lane's allowed levels."""
    bottom = lanes == bottom_lane
    levels = np.empty(len(lanes), dtype=np.int64)
    levels[bottom] = rng.choice(np.asarray(params.bottom_levels), size=int(bottom.sum()))
    levels[~bottom] = rng.choice(np.asarray(params.top_levels), size=int((~bottom).sum()))
    return levels


def check_policies(
    params: PopulationParams, policies: Mapping[int, BackgroundPolicy], obs_dim: int | None = None
) -> None:
    """Every learned level the population can draw must have a policy; one that states its ``obs_dim``
    must take the env's observation size ``obs_dim`` (floats per car)."""
    needed = sorted({lv for lv in params.bottom_levels + params.top_levels if lv != RULE_BASED})
    missing = [lv for lv in needed if lv not in policies]
    if missing:
        raise PolicyError(
            f"the population draws level(s) {missing} but no policy was given for them; "
            f"pass background_policies={{level: policy}} or train them (make train-level LEVEL=k)"
        )
    for level, policy in policies.items():
        if not hasattr(policy, "act"):
            raise PolicyError(f"background policy for level {level} has no act(observations) method")
        expects = getattr(policy, "obs_dim", None)
        if obs_dim is not None and expects is not None:
            require_observation_size(f"background policy for level {level}", int(expects), int(obs_dim))


class PolicyBank:
    """Actions of every learned background car from one batched forward pass.

    Frozen per-vehicle Q-networks (:class:`levelk_sumo.agents.store.FrozenPolicy`) of all
    levels are stacked into one network; other policy objects are called once per level.
    """

    def __init__(self, policies: Mapping[int, BackgroundPolicy]):
        self.policies = dict(policies)
        self.levels = sorted(self.policies)
        self._stacked = None
        q_nets = [getattr(self.policies[lv], "q_net", None) for lv in self.levels]
        if self.levels and all(q is not None for q in q_nets):
            from levelk_sumo.agents.inference import StackedQNetwork

            try:
                self._stacked = StackedQNetwork(q_nets)
            except (
                ValueError,
                AttributeError,
            ):  # architectures differ (or are not per-vehicle networks): one call per level
                self._stacked = None
        self._index = {lv: k for k, lv in enumerate(self.levels)}

    def act(
        self, levels: np.ndarray, observations: np.ndarray, masks: np.ndarray | None = None
    ) -> np.ndarray:
        """Discrete actions (M,) of cars of ``levels`` (M,) observing ``observations`` (M, obs_dim);
        with ``masks`` (M, 6) bool, each car's greedy action among its allowed ones."""
        if self._stacked is not None:
            import torch

            group = torch.from_numpy(
                np.fromiter((self._index[int(lv)] for lv in levels), dtype=np.int64, count=len(levels))
            )
            q = self._stacked(torch.from_numpy(np.ascontiguousarray(observations, dtype=np.float32)), group)
            if masks is not None:
                q = q.masked_fill(~torch.from_numpy(np.asarray(masks, dtype=bool)), -torch.inf)
            return q.argmax(dim=1).numpy()
        actions = np.empty(len(levels), dtype=np.int64)
        for level in np.unique(levels):
            rows = levels == level
            policy = self.policies[int(level)]
            if masks is not None and getattr(policy, "masked", False):
                actions[rows] = policy.act(observations[rows], masks=masks[rows])
            else:
                actions[rows] = policy.act(observations[rows])
        return actions
