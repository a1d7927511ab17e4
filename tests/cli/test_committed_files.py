"""No command changes a committed file without an explicit flag: a quick look, another seed or
--out leave every tracked file of the repository as it was (results, figures, docs, policies)."""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

import pytest

from levelk_sumo.cli.app import main
from tests.helpers import command_line

pytestmark = [pytest.mark.sumo, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
SMALL = ["--set", "scene.n_cars=[10,10]"]


def tracked_files() -> dict[str, str]:
    names = subprocess.run(
        ["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout.split()
    return {n: hashlib.sha256((REPO / n).read_bytes()).hexdigest() for n in names if (REPO / n).is_file()}


@pytest.fixture
def unchanged(tmp_path, monkeypatch):
    """Run from a scratch directory; afterwards every tracked file must be byte for byte what it was."""
    if not (REPO / ".git").exists():
        pytest.skip("needs a git checkout")
    before = tracked_files()
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    after = tracked_files()
    assert {n for n in before if before[n] != after.get(n)} == set()


def test_baseline_without_flags(unchanged):
    assert main(["baseline", "--episodes", "1", "--workers", "1", "--no-progress", *SMALL]) == 0


def test_evaluate_level_quick_look_another_seed_and_out(unchanged):
    assert (
        main(["evaluate-level", "--level", "1", "--episodes", "1", "--workers", "1", "--no-progress", *SMALL])
        == 0
    )
    assert list((unchanged / "outputs" / "evaluate_level").glob("level1-*.json"))
    assert (
        main(
            command_line(
                "evaluate-level --level 1 --episodes 1 --seed 7 --workers 1 --no-progress --out",
                unchanged / "mine.json",
            )
        )
        == 0
    )
    assert (unchanged / "mine.json").is_file()


def test_evaluate_quick_look_writes_its_own_folder(unchanged):
    assert (
        main(
            command_line(
                "evaluate --episodes 1 --levels 0,1 --env-levels 0 --workers 1 --no-progress --speedup-episodes 0"
            )
        )
        == 0
    )
    assert (unchanged / "outputs" / "matrix" / "matrix.json").is_file() and (
        unchanged / "outputs" / "matrix" / "matrix.png"
    ).is_file()


def test_plots_and_headroom_without_flags(unchanged):
    assert main(["plots"]) == 0
    assert (unchanged / "outputs" / "figures" / "training_curves.png").is_file()
    assert main(["headroom", "--level", "1", "--episodes", "1", "--rollouts", "1", *SMALL]) == 0


def test_train_level_says_where_it_writes_and_never_into_the_shipped_store(unchanged, capsys):
    tiny = [
        "--set",
        "total_timesteps=200",
        "--set",
        "n_envs=1",
        "--set",
        "eval_every=200",
        "--set",
        "eval_episodes=1",
        "--set",
        "eval_n_cars=10",
        "--set",
        "checkpoint_every=200",
        "--set",
        "progress_bar=false",
        "--set",
        "agent.learning_starts=100",
        "--set",
        "agent.buffer_size=1000",
        "--set",
        "env.scene.n_cars=[6,10]",
        "--set",
        "select_episodes=1",
    ]
    assert main(["train-level", "--level", "1", *tiny]) == 0
    said = capsys.readouterr().out
    assert (
        "training seed 0: level(s) 1; checkpoints and logs in runs/seed0/level<k>, policies to outputs/policies/seed0/level<k>"
        in said
    )
    assert (unchanged / "outputs" / "policies" / "seed0" / "level1" / "model.zip").is_file()
    assert (
        main(
            [
                "train-level",
                "--level",
                "1",
                "--store",
                str(REPO / "experiments" / "curriculum" / "policies"),
                *tiny,
            ]
        )
        == 2
    )  # the shipped store: --replace only
    assert "is a shipped policy; --replace trains into it" in capsys.readouterr().err
