"""A run's callbacks (periodic evaluation, checkpoints, progress lines) against a reference recorded before
they were rewritten as SB3 callback classes: a tiny run and its resume give the very same weights, training
curve, kept models, checkpoint progress and progress lines."""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path

import pytest

from levelk_sumo.config import load_config
from levelk_sumo.training.trainer import Checkpoint, TrainConfig, read_evaluations, train_level

pytestmark = [pytest.mark.sumo, pytest.mark.slow]

#: Recorded on main at a401204 (before the callbacks were module-level classes) by :func:`fingerprint`.
REFERENCE = Path(__file__).parent / "data" / "tiny_run_reference.json"
TINY = {
    "n_envs": "1",
    "eval_every": "200",
    "eval_episodes": "2",
    "eval_n_cars": "10",
    "checkpoint_every": "200",
    "progress_bar": "false",
    "agent.learning_starts": "100",
    "agent.buffer_size": "5000",
    "env.scene.n_cars": "[6,10]",
    "select_episodes": "2",
}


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
    """A 400-interaction run of level 1, then resumed to 600: what each session leaves behind (wall times and
    the git revision apart), and the progress lines the runs said (rates and minutes apart)."""
    runs, store, lines, out = tmp / "runs", tmp / "store", [], {}
    for total in ("400", "600"):
        shipped = train_level(
            load_config(TrainConfig, None, dict(TINY, total_timesteps=total)), runs, store, say=lines.append
        )
        meta = json.loads((shipped / "metadata.json").read_text())
        checkpoint = Checkpoint(runs / "level1")
        out[total] = {
            "shipped": weights_digest(shipped / "model.zip"),
            "checkpoint": weights_digest(checkpoint.dir / "model.zip"),
            "evaluations": without_wall_time(read_evaluations(runs / "level1")),
            "candidates": without_wall_time(checkpoint.candidates()),
            "progress": {
                k: v for k, v in checkpoint.progress().items() if k not in ("wall_time_s", "git_revision")
            },
            "shipped_from": meta["shipped"],
            "selection": without_wall_time(meta["selection"]),
            "resumes": meta["resumes"],
            "timesteps": meta["timesteps"],
        }
    out["lines"] = [line.split(", ")[0] + " | " + line.split("; ", 1)[1] for line in lines]
    return out


def test_a_tiny_run_and_its_resume_are_the_reference_run(tmp_path):
    assert fingerprint(tmp_path) == json.loads(REFERENCE.read_text())
