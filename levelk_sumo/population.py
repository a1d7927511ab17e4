"""Who drives each background car: the rule-based level 0 or a frozen learned level-k policy."""

from __future__ import annotations

from typing import Mapping, Protocol, runtime_checkable

import numpy as np

from levelk_sumo.config import PopulationParams
from levelk_sumo.errors import PolicyError

RULE_BASED = 0


@runtime_checkable
class BackgroundPolicy(Protocol):
    """A frozen policy that drives background cars: one batched call per decision step.

    ``act`` maps observations (M, obs_dim) float32 of M cars to M discrete actions.
    """

    level: int

    def act(self, observations: np.ndarray) -> np.ndarray: ...


def draw_levels(rng: np.random.Generator, lanes: np.ndarray, bottom_lane: int, params: PopulationParams) -> np.ndarray:
    """Level of each background car, uniform over its lane's allowed levels."""
    bottom = lanes == bottom_lane
    levels = np.empty(len(lanes), dtype=np.int64)
    levels[bottom] = rng.choice(np.asarray(params.bottom_levels), size=int(bottom.sum()))
    levels[~bottom] = rng.choice(np.asarray(params.top_levels), size=int((~bottom).sum()))
    return levels


def check_policies(params: PopulationParams, policies: Mapping[int, BackgroundPolicy]) -> None:
    """Every learned level the population can draw must have a policy."""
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
