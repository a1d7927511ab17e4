"""The progress lines of a training run (the tiny run's lines: tests/training/test_training.py)."""

from levelk_sumo.training.progress import PROGRESS_EVERY, progress_line


def test_a_progress_line_names_the_run_its_rate_and_its_latest_evaluation():
    evaluation = {"timesteps": 25_000.0, "success": 0.45, "collision": 0.1, "timeout": 0.45}
    assert progress_line(3, 1, 30_000, 500_000, 512.4, 3_000.0, evaluation) == (
        "level 3 seed 1: 30000/500000 timesteps (6 %), 512 env steps/s, 50.0 min; "
        "evaluation at 25000: success 45.0 %, collision 10.0 %"
    )


def test_a_progress_line_before_any_evaluation_or_step():
    assert progress_line(1, 0, 10_000, 500_000, None, 30.0, None) == (
        "level 1 seed 0: 10000/500000 timesteps (2 %), - env steps/s, 0.5 min; no evaluation yet"
    )


def test_a_line_every_ten_thousand_interactions():
    assert PROGRESS_EVERY == 10_000
