"""A training run's progress lines: its interactions so far, its rate, its wall time and its latest evaluation."""

from __future__ import annotations

from collections.abc import Mapping

#: Env interactions between two progress lines of a training run (one also follows each periodic evaluation).
PROGRESS_EVERY = 10_000


def print_flushed(line: str) -> None:
    """Print ``line`` to stdout at once, also when stdout is a file (``nohup make train-level > log``)."""
    print(line, flush=True)


def progress_line(
    level: int,
    seed: int,
    timesteps: int,
    total: int,
    steps_per_s: float | None,
    wall_time_s: float,
    evaluation: Mapping[str, float] | None,
) -> str:
    """One progress line of a training run: its interactions so far, the env interactions per second
    since the previous line (None: no steps since), its wall time (all sessions) and the latest periodic
    evaluation's success and collision rates, e.g.
    ``level 1 seed 0: 20000/500000 timesteps (4 %), 512 env steps/s, 0.7 min; evaluation at 10000: success 45.0 %,
    collision 10.0 %``."""
    rate = f"{steps_per_s:.0f} env steps/s" if steps_per_s is not None else "- env steps/s"
    line = (
        f"level {level} seed {seed}: {timesteps}/{total} timesteps ({100 * timesteps / max(1, total):.0f} %), {rate}, "
        f"{wall_time_s / 60:.1f} min"
    )
    if evaluation is None:
        return line + "; no evaluation yet"
    return (
        line
        + f"; evaluation at {int(evaluation['timesteps'])}: success {100 * evaluation['success']:.1f} %, "
        f"collision {100 * evaluation['collision']:.1f} %"
    )
