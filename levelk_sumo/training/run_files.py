"""A run's files in ``runs/level<k>/``: its checkpoint (model, replay buffer, progress, the kept models),
its training curve (``evaluations.csv``), and the git revision and sessions they record.

Every file of a checkpoint is written to a temporary name and renamed into place, and ``progress.json`` is
written last: a run killed at any moment restarts from the last complete checkpoint with nothing lost.
"""

from __future__ import annotations

import csv
import datetime
import io
import json
import os
import subprocess
from pathlib import Path
from typing import Any

from levelk_sumo.errors import PolicyError
from levelk_sumo.schema import migrate, write_record

PACKAGE_DIR = Path(__file__).resolve().parent  # git_revision asks git from here


def git_state() -> tuple[str, bool | None]:
    """The package's git commit and whether tracked files differ from it (``("unknown", None)`` outside git)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=PACKAGE_DIR, capture_output=True, text=True, timeout=10
        )
        rev = out.stdout.strip()
        if not rev:
            return "unknown", None
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=PACKAGE_DIR,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
        return rev, bool(dirty)
    except (OSError, subprocess.SubprocessError):
        return "unknown", None


def git_revision() -> str:
    """The git commit, ``+dirty`` when tracked files differ from it."""
    rev, dirty = git_state()
    return rev + ("+dirty" if dirty else "")


#: What a run's ``progress.json`` carries over its resumes about what the level is built on (see
#: :mod:`levelk_sumo.agents.provenance`): its sessions, the hashes of its lower levels and warm-start source.
RUN_PROVENANCE = ("sessions", "lower_level_hashes", "warm_start_source", "provenance_recorded")


def session_entry(event: str) -> dict[str, Any]:
    """One session of a run (``event``: "start" or "resume"): its git commit, dirty flag and UTC start time."""
    commit, dirty = git_state()
    utc = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    return {"event": event, "git_commit": commit, "dirty": dirty, "utc": utc}


def atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class Checkpoint:
    """``runs/level<k>/checkpoint/``: model.zip, replay_buffer.pkl, progress.json (written last)."""

    def __init__(self, run_dir: Path):
        self.dir = run_dir / "checkpoint"

    @property
    def progress_file(self) -> Path:
        return self.dir / "progress.json"

    def exists(self) -> bool:
        return self.progress_file.is_file()

    def progress(self) -> dict[str, Any]:
        try:
            data = json.loads(self.progress_file.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise PolicyError(
                f"checkpoint {self.progress_file} is corrupt ({exc}); delete {self.dir} to start over"
            ) from None
        return migrate(data, "checkpoint_progress", self.progress_file)

    def save(self, model, progress: dict[str, Any]) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        step = int(model.num_timesteps)
        model_tmp = self.dir / f"model.{step}.zip"
        buffer_tmp = self.dir / f"replay_buffer.{step}.pkl"
        model.save(model_tmp)
        model.save_replay_buffer(buffer_tmp)
        os.replace(model_tmp, self.dir / "model.zip")
        os.replace(buffer_tmp, self.dir / "replay_buffer.pkl")
        write_record(self.progress_file, dict(progress, timesteps=step), indent=2)

    def record_wall_time(self, wall_time_s: float) -> None:
        """Set the run's wall time (s) in progress.json, the model and buffer files unchanged."""
        write_record(self.progress_file, dict(self.progress(), wall_time_s=wall_time_s), indent=2)

    # ---- the best evaluated models (what ships, with TrainConfig.ship = "best")

    @property
    def candidates_file(self) -> Path:
        return self.dir / "candidates.json"

    def candidates(self) -> list[dict[str, Any]]:
        """The kept models, best periodic evaluation first (each row names its model file)."""
        path = next((p for p in (self.candidates_file, self.dir / "best.json") if p.is_file()), None)
        if path is None:  # (best.json: a schema-0 run's one kept model)
            return []
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise PolicyError(f"{path} is corrupt ({exc}); delete it to forget the kept models") from None
        return sorted(migrate(data, "candidates", path)["candidates"], key=rank, reverse=True)

    def best(self) -> dict[str, Any] | None:
        """The best periodic evaluation so far and its model file, or None."""
        rows = self.candidates()
        return rows[0] if rows else None

    def offer(self, model, row: dict[str, float], keep: int = 1) -> bool:
        """Keep ``model`` if its evaluation is among the ``keep`` best (more successes, then fewer collisions)."""
        rows = self.candidates()
        if len(rows) >= keep and rank(row) <= rank(rows[keep - 1]):
            return False
        self.dir.mkdir(parents=True, exist_ok=True)
        name = f"best_model.{int(row['timesteps'])}.zip"
        model.save(self.dir / name)  # a new file; the list switches to it only once it is complete
        rows = sorted(
            [r for r in rows if r["model"] != name] + [dict(row, model=name)], key=rank, reverse=True
        )
        kept, dropped = rows[:keep], rows[keep:]
        write_record(self.candidates_file, {"candidates": kept}, indent=2)
        (self.dir / "best.json").unlink(missing_ok=True)
        for old in dropped:
            (self.dir / old["model"]).unlink(missing_ok=True)
        return True

    def offer_best(self, model, row: dict[str, float]) -> bool:
        """Keep ``model`` only if it beats the best one."""
        return self.offer(model, row, keep=1)

    def load(self, env, custom_objects: dict | None = None):
        from levelk_sumo.agents import LevelKDQN

        progress = self.progress()
        model_path, buffer_path = self.dir / "model.zip", self.dir / "replay_buffer.pkl"
        for path in (model_path, buffer_path):
            if not path.is_file():
                raise PolicyError(f"checkpoint file missing: {path}; delete {self.dir} to start over")
        try:
            model = LevelKDQN.load(model_path, env=env, device="cpu", custom_objects=custom_objects)
            model.load_replay_buffer(buffer_path)
        except Exception as exc:  # noqa: BLE001
            raise PolicyError(
                f"checkpoint in {self.dir} could not be loaded ({type(exc).__name__}: {exc}); "
                f"delete it to start over"
            ) from None
        if int(model.num_timesteps) != int(progress["timesteps"]):
            raise PolicyError(
                f"checkpoint {self.dir} is inconsistent (model at {model.num_timesteps} steps, "
                f"progress at {progress['timesteps']}); delete it to start over"
            )
        return model, progress


def rank(row: dict[str, float]) -> tuple[float, float]:
    """How an evaluation row ranks models: more successes, then fewer collisions."""
    return (row["success"], -row["collision"])


# ------------------------------------------------------------------------ the training curve

EVAL_FIELDS = ("timesteps", "wall_time_s", "episodes", "success", "collision", "timeout", "mean_reward")


def read_evaluations(run_dir: Path, name: str = "evaluations.csv") -> list[dict[str, float]]:
    path = run_dir / name
    if not path.is_file():
        return []
    with path.open() as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def append_evaluations(path: Path, rows: list[dict[str, float]]) -> None:
    """Append periodic-evaluation rows to a CSV file, writing its header if the file is new."""
    new = not path.is_file()
    with path.open("a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=EVAL_FIELDS)
        if new:
            writer.writeheader()
        writer.writerows(rows)


def set_aside_evaluations_after(run_dir: Path, timesteps: int) -> int:
    """Move the periodic evaluations made after ``timesteps`` (a run killed after its last checkpoint
    evaluated models that resuming discards) to ``evaluations.discarded.csv``, so the training curve
    is the resumed model's own history.  Returns how many rows were moved."""
    rows = [
        {**row, "timesteps": int(row["timesteps"]), "episodes": int(row["episodes"])}
        for row in read_evaluations(run_dir)
    ]
    later = [row for row in rows if row["timesteps"] > timesteps]
    if not later:
        return 0
    append_evaluations(run_dir / "evaluations.discarded.csv", later)
    kept = io.StringIO()
    writer = csv.DictWriter(kept, fieldnames=EVAL_FIELDS)
    writer.writeheader()
    writer.writerows(row for row in rows if row["timesteps"] <= timesteps)
    atomic_write_text(run_dir / "evaluations.csv", kept.getvalue())
    return len(later)
