"""A run's callbacks (periodic evaluation, checkpoints, progress lines): against a reference recorded before
they were SB3 callback classes, a tiny run and its resume give the very same weights, training curve, kept
models, checkpoint progress and progress lines; the progress lines and the run's clock on their own."""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path
from types import SimpleNamespace

import pytest

from levelk_sumo.training.callbacks import ProgressLines, RunClock
from levelk_sumo.training.run_files import RUN_PROVENANCE
from levelk_sumo.training.trainer import Checkpoint, TrainConfig, read_evaluations, train_level
from tests.training.test_training import tiny

#: Recorded on main at a401204 (before the callbacks were module-level classes) by :func:`fingerprint`,
#: with the settings of test_training.py's ``TINY``.
REFERENCE = Path(__file__).parent / "data" / "tiny_run_reference.json"


def weights_digest(model_zip: Path) -> str:
    """sha256 over a model's policy tensors (name and bytes, in name order)."""
    import torch

    with zipfile.ZipFile(model_zip) as archive:
        state = torch.load(io.BytesIO(archive.read("policy.pth")), map_location="cpu")
    digest = hashlib.sha256()
    for name in sorted(state):
        digest.update(name.encode())
        digest.update(state[name].numpy().tobytes())
    return digest.hexdigest()


def without_wall_time(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in rows]


def fingerprint(tmp: Path) -> dict:
    """test_training.py's tiny 400-interaction run of level 1, then resumed to 600: what each session leaves
    behind (wall times and the git revision apart), and the progress lines the runs said (rates and minutes
    apart)."""
    runs, store, lines, out = tmp / "runs", tmp / "store", [], {}
    for total in ("400", "600"):
        shipped = train_level(tiny(total_timesteps=total), runs, store, say=lines.append)
        meta = json.loads((shipped / "metadata.json").read_text())
        checkpoint = Checkpoint(runs / "level1")
        out[total] = {
            "shipped": weights_digest(shipped / "model.zip"),
            "checkpoint": weights_digest(checkpoint.dir / "model.zip"),
            "evaluations": without_wall_time(read_evaluations(runs / "level1")),
            "candidates": without_wall_time(checkpoint.candidates()),
            "progress": {
                k: v
                for k, v in checkpoint.progress().items()
                if k
                not in ("wall_time_s", "git_revision", *RUN_PROVENANCE)  # (test_training.py checks those)
            },
            "shipped_from": meta["shipped"],
            "selection": without_wall_time(meta["selection"]),
            "resumes": meta["resumes"],
            "timesteps": meta["timesteps"],
        }
    out["lines"] = [line.split(", ")[0] + " | " + line.split("; ", 1)[1] for line in lines]
    return out


@pytest.mark.sumo
@pytest.mark.slow
def test_a_tiny_run_and_its_resume_are_the_reference_run(tmp_path):
    assert fingerprint(tmp_path) == json.loads(REFERENCE.read_text())


def test_a_resumed_clock_carries_the_due_evaluation_and_checkpoint_and_the_wall_time():
    fresh = RunClock({"resumes": 0}, eval_every=200, checkpoint_every=500)
    assert (fresh.next_eval, fresh.next_checkpoint, fresh.resumes) == (200, 500, 0)
    resumed = RunClock(
        {"wall_time_s": 60.0, "next_eval": 800, "next_checkpoint": 1000, "resumes": 2}, 200, 500
    )
    record = resumed.record()
    assert (record["next_eval"], record["next_checkpoint"], record["resumes"]) == (800, 1000, 2)
    assert 60.0 <= record["wall_time_s"] < 70.0 and record["git_revision"]
    assert "sessions" not in record  # a clock of a run from before the provenance records carries none
    provenance = {
        "sessions": [
            {"event": "start", "git_commit": "abc", "dirty": False, "utc": "2026-12-20T00:00:00+00:00"}
        ],
        "lower_level_hashes": {"1": "f" * 64},
        "warm_start_source": None,
        "provenance_recorded": "at training",
    }
    assert RunClock(dict(provenance, resumes=1), 200, 500).record().items() >= provenance.items()


def test_progress_lines_come_every_so_many_interactions_and_once_after_an_evaluation():
    said: list[str] = []
    config = TrainConfig(total_timesteps=1_000)
    lines = ProgressLines(config, RunClock({}, 200, 500), said.append, every=100, last_evaluation=None)
    model = SimpleNamespace(num_timesteps=0)
    lines.init_callback(model)
    for t in range(1, 351):
        model.num_timesteps = t
        if t == 250:  # an evaluation reports; the periodic lines go on at the multiples of 100
            lines.last_evaluation = {"timesteps": 250, "success": 0.5, "collision": 0.25}
            lines.report(None)
        lines.on_step()
    assert [line.split(":")[1].split(",")[0] for line in said] == [
        " 100/1000 timesteps (10 %)",
        " 200/1000 timesteps (20 %)",
        " 250/1000 timesteps (25 %)",
        " 300/1000 timesteps (30 %)",
    ]
    assert said[0].endswith("no evaluation yet") and said[-1].endswith("success 50.0 %, collision 25.0 %")
