"""The domain rules of the level-k curriculum, each stated once.

* Levels are 0..``MAX_LEVEL``; level 0 is the rule-based driver, levels >= 1 are learned.
* Odd levels merge (bottom lane to top lane), even levels keep the top lane (paper section IV-A).
* Level k trains among cars of levels 0..k-1: the merging ones (0 and odd) in the bottom lane,
  the keep-lane ones (0 and even) in the top lane.
* Car colours by driver level (sumo-gui and the ``rgb_array`` frames).
* The seed bases of every kind of episode, apart so that no two kinds share an episode.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from levelk_sumo.config import PopulationParams
from levelk_sumo.errors import ConfigError, PolicyError

MAX_LEVEL = 5
LEVELS = tuple(range(MAX_LEVEL + 1))
LEARNED_LEVELS = tuple(range(1, MAX_LEVEL + 1))
MERGING_LEVELS = tuple(k for k in LEARNED_LEVELS if k % 2 == 1)
KEEP_LANE_LEVELS = tuple(k for k in LEARNED_LEVELS if k % 2 == 0)

# First episode seed of each kind of episode (episode i uses base + i).
TRAINING_EVAL_SEED = 1_000_000  # the periodic evaluations of a training run (its curve)
SELECTION_SEED = 1_500_000  # the validation episodes that choose the shipped model of a run
EVALUATION_SEED = 2_000_000  # evaluate-level, headroom
MATRIX_SEED = 3_000_000  # the evaluate matrix: cell (p, e) starts at base + 1_000_000 p + 100_000 e
TRAINING_SEED_STRIDE = 10_000  # training episodes of training seed s start at s * stride (see env_seed_base)

# RGBA by driver level (index = level), and of the ego and the blocked car.
LEVEL_COLOURS = np.array(
    [
        [220, 220, 220, 255],
        [80, 160, 255, 255],
        [255, 170, 0, 255],
        [0, 200, 120, 255],
        [200, 60, 200, 255],
        [240, 70, 60, 255],
    ],
    dtype=np.uint8,
)
EGO_COLOUR = np.array([30, 60, 255, 255], dtype=np.uint8)
BLOCKED_COLOUR = np.array([20, 20, 20, 255], dtype=np.uint8)


def check_level(level: Any, allow_zero: bool = False) -> int:
    """The level as an int, or a PolicyError naming the valid ones."""
    low = 0 if allow_zero else 1
    if (
        isinstance(level, bool)
        or not isinstance(level, (int, np.integer))
        or not low <= int(level) <= MAX_LEVEL
    ):
        raise PolicyError(f"unknown level {level!r}: levels are {low}..{MAX_LEVEL}")
    return int(level)


def task_of_level(level: int) -> str:
    """Odd levels merge, even levels keep lane (paper section IV-A); level 0 is rule-based."""
    check_level(level, allow_zero=True)
    return "merge" if level % 2 == 1 else "keep_lane"


def curriculum_population(level: int) -> PopulationParams:
    """The traffic level ``level`` trains in: levels U{0..level-1}, merging ones (0, odd) in the
    bottom lane, keep-lane ones (0, even) on top."""
    below = range(level)
    return PopulationParams(
        bottom_levels=tuple(lv for lv in below if lv == 0 or lv % 2 == 1),
        top_levels=tuple(lv for lv in below if lv % 2 == 0),
    )


def require_own_population(population: PopulationParams, level: int, what: str) -> None:
    """``what`` (a training, an evaluation) puts its cars in level ``level``'s training population and
    ignores any other: a config that sets one (neither the default nor that one) is refused by name."""
    own = curriculum_population(level)
    mix = (sorted(population.bottom_levels), sorted(population.top_levels))
    if mix not in [(sorted(p.bottom_levels), sorted(p.top_levels)) for p in (PopulationParams(), own)]:
        raise ConfigError(
            f"{what} uses level {level}'s training population (bottom_levels {list(own.bottom_levels)}, "
            f"top_levels {list(own.top_levels)}) and would ignore the config's population (bottom_levels "
            f"{list(population.bottom_levels)}, top_levels {list(population.top_levels)}): leave it out, or "
            "evaluate another mix with `evaluate --set population.bottom_levels=[...]`"
        )


def learned_levels(population: PopulationParams) -> list[int]:
    """The learned (k >= 1) levels a population draws."""
    return sorted({lv for lv in population.bottom_levels + population.top_levels if lv > 0})


def env_seed_base(training_seed: int) -> int:
    """The first training-episode seed of a training seed: env process i of a run starts at base + i
    (+ 7919 per restart).  Seeds are ``TRAINING_SEED_STRIDE`` apart, so the training episodes of
    two training seeds never share an RNG stream; seed 0's base is 0, as the shipped runs had."""
    return TRAINING_SEED_STRIDE * int(training_seed)


def car_colours(driver: np.ndarray, ego: int = 0, blocked: int = 1) -> np.ndarray:
    """RGBA (n, 4) uint8 by driver level; the ego blue, the blocked car black."""
    colours = LEVEL_COLOURS[np.clip(np.asarray(driver), 0, len(LEVEL_COLOURS) - 1)].copy()
    colours[ego], colours[blocked] = EGO_COLOUR, BLOCKED_COLOUR
    return colours
