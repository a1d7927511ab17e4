"""Helpers that test files of more than one folder share (``from tests.helpers import ...``)."""

from __future__ import annotations

from collections.abc import Container, Sequence


def command_line(*parts: object) -> list[str]:
    """A command's arguments: each string part split at its spaces (options and their values), each other
    part (a path) one argument."""
    args: list[str] = []
    for part in parts:
        args += part.split() if isinstance(part, str) else [str(part)]
    return args


def episode_results(
    outcomes: Sequence[str],
    stopped_fractions: Sequence[float] | None = None,
    unavoidable: Container[int] = (),
) -> list:
    """EpisodeResults of seeds 0, 1, ... with ``outcomes``: 10 decisions in 5 s, no reward, no background
    collision; the ego stood ``stopped_fractions`` of them (default none), the episodes whose seed is in
    ``unavoidable`` were unavoidable at spawn."""
    from levelk_sumo.evaluation.episodes import EpisodeResult

    stopped = [0.0] * len(outcomes) if stopped_fractions is None else stopped_fractions
    return [
        EpisodeResult(
            seed=i,
            outcome=o,
            steps=10,
            time=5.0,
            reward=0.0,
            stopped_fraction=f,
            background_collisions=0,
            unavoidable_at_spawn=i in unavoidable,
        )
        for i, (o, f) in enumerate(zip(outcomes, stopped))
    ]
