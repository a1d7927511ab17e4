"""Learning-rate schedules (picklable: SB3 stores them in model.zip)."""

from __future__ import annotations


class LinearSchedule:
    """Learning rate falling linearly from ``start`` to ``end`` as SB3's progress_remaining goes 1 -> 0 (picklable)."""

    def __init__(self, start: float, end: float):
        self.start, self.end = float(start), float(end)

    def __call__(self, progress_remaining: float) -> float:
        return self.end + (self.start - self.end) * progress_remaining
