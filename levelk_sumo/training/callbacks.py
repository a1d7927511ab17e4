"""The callbacks of one level's training run, on its env-interaction clock (all env processes together),
composed in :class:`LevelCallbacks` (an SB3 ``CallbackList``), in this order at every step:

* :class:`PeriodicEvaluation` (an SB3 ``EvalCallback``): every ``eval_every`` interactions, greedy episodes of
  the model on seeds ``eval_seed + i`` (the same at every evaluation; among the safety layer's allowed actions
  for a masked level), a row of ``evaluations.csv`` (the training curve), ``eval/*`` in SB3's logger, the model
  offered to the checkpoint's kept models (the ``ship_candidates`` best), then a progress line;
* :class:`ProgressLines`: a progress line every ``every`` interactions otherwise (not SB3's logger: its CSV and
  TensorBoard output stay as they are);
* :class:`RunCheckpoint` (an SB3 ``CheckpointCallback``): every ``checkpoint_every`` interactions the model, its
  replay buffer and ``progress.json`` (:class:`~levelk_sumo.training.run_files.Checkpoint`).

SB3's own callbacks count calls (one per vectorised step); these count interactions, and the next due
evaluation and checkpoint are carried over a resume in ``progress.json``, with the run's wall time over all
its sessions (:class:`RunClock`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback

from levelk_sumo.training.progress import PROGRESS_EVERY, print_flushed, progress_line
from levelk_sumo.training.run_files import (
    RUN_PROVENANCE,
    Checkpoint,
    append_evaluations,
    git_revision,
    read_evaluations,
)
from levelk_sumo.training_config import TrainConfig


def evaluate_q_net(q_net, env, seeds, masked: bool = False) -> dict[str, float]:
    """Greedy episodes of ``q_net`` in ``env`` (one per seed): outcome rates and mean return; ``masked``:
    greedy among the safety layer's allowed actions."""
    from levelk_sumo.agents.store import FrozenPolicy
    from levelk_sumo.evaluation.episodes import run_episode

    greedy = FrozenPolicy(
        level=0, task="", q_net=q_net, obs_dim=int(env.observation_space.shape[0]), masked=masked
    )
    results = [run_episode(env, greedy, seed) for seed in seeds]
    n = len(results)
    return {
        "episodes": n,
        **{name: sum(r.outcome == name for r in results) / n for name in ("success", "collision", "timeout")},
        "mean_reward": float(np.mean([r.reward for r in results])),
    }


class RunClock:
    """What a run's callbacks share and its ``progress.json`` records: the wall time (s) of the sessions
    before this one, this session's start, the next due evaluation and checkpoint (env interactions) and
    how often the run was resumed, and what the run is built on (``RUN_PROVENANCE``: its sessions, the hashes
    of its lower levels and warm-start source); from a checkpoint's ``progress`` (empty for a fresh run)."""

    def __init__(self, progress: Mapping[str, Any], eval_every: int, checkpoint_every: int):
        self.wall_before = float(progress.get("wall_time_s", 0.0))
        self.next_eval = int(progress.get("next_eval", eval_every))
        self.next_checkpoint = int(progress.get("next_checkpoint", checkpoint_every))
        self.resumes = int(progress.get("resumes", 0))
        self.provenance = {key: progress[key] for key in RUN_PROVENANCE if key in progress}
        self.restart()

    def restart(self) -> None:
        """Start this session's clock (again): at ``learn()``'s start, or now for a run that only ships."""
        self.session_start = time.perf_counter()

    def wall_time(self) -> float:
        """The run's wall time (s) over all its sessions."""
        return self.wall_before + time.perf_counter() - self.session_start

    def record(self) -> dict[str, Any]:
        """The run's progress as ``progress.json`` holds it (the checkpoint adds the interactions)."""
        return {
            "wall_time_s": self.wall_time(),
            "next_eval": self.next_eval,
            "next_checkpoint": self.next_checkpoint,
            "git_revision": git_revision(),
            "resumes": self.resumes,
            **self.provenance,
        }


class ProgressLines(BaseCallback):
    """``say`` gets a :func:`~levelk_sumo.training.progress.progress_line` every ``every`` interactions, and
    one after each periodic evaluation (:meth:`report`); the rate is that of the interactions since the previous
    line."""

    def __init__(
        self,
        config: TrainConfig,
        clock: RunClock,
        say: Callable[[str], None],
        every: int,
        last_evaluation: dict[str, float] | None,
    ):
        super().__init__()
        self.level, self.seed, self.total = config.level, config.seed, config.total_timesteps
        self.clock, self.say, self.every = clock, say, every
        self.last_evaluation = last_evaluation  # a resumed run's latest, until the next one

    def _init_callback(self) -> None:
        self._start_rate_clock()

    def _on_training_start(self) -> None:
        self._start_rate_clock()

    def _start_rate_clock(self) -> None:
        self.rate_from = (time.perf_counter(), int(self.model.num_timesteps))
        self.next_report = (int(self.model.num_timesteps) // self.every + 1) * self.every

    def steps_per_s(self) -> float | None:
        """Env interactions per second since the previous progress line (or the session's start)."""
        since, steps = self.rate_from
        done = int(self.model.num_timesteps) - steps
        elapsed = time.perf_counter() - since
        return done / elapsed if done > 0 and elapsed > 0 else None

    def report(self, steps_per_s: float | None) -> None:
        """Say the run's progress line now, with ``steps_per_s`` as its rate."""
        t = int(self.model.num_timesteps)
        self.say(
            progress_line(
                self.level,
                self.seed,
                t,
                self.total,
                steps_per_s,
                self.clock.wall_time(),
                self.last_evaluation,
            )
        )
        self._start_rate_clock()

    def _on_step(self) -> bool:
        if self.model.num_timesteps >= self.next_report:
            self.report(self.steps_per_s())
        return True


class PeriodicEvaluation(EvalCallback):
    """The training curve: SB3's ``EvalCallback`` every ``eval_every`` env interactions (``eval_freq``), each
    evaluation ``n_eval_episodes`` greedy episodes with their own seeds, ranked by their outcomes (more
    successes, then fewer collisions) rather than by mean reward: the model joins the checkpoint's kept models
    if it ranks among the ``ship_candidates`` best."""

    def __init__(
        self,
        eval_env,
        config: TrainConfig,
        run_dir: Path,
        checkpoint: Checkpoint,
        clock: RunClock,
        progress: ProgressLines,
    ):
        super().__init__(
            eval_env, n_eval_episodes=config.eval_episodes, eval_freq=config.eval_every, verbose=0, warn=False
        )
        self.episodes_env = self.eval_env.envs[0]  # SB3 keeps it in a DummyVecEnv; episodes reset it by seed
        self.seeds = range(config.eval_seed, config.eval_seed + config.eval_episodes)
        self.masked = config.agent.safety == "mask"
        self.keep = max(1, config.ship_candidates)
        self.run_dir, self.checkpoint, self.clock, self.progress = run_dir, checkpoint, clock, progress

    def _init_callback(self) -> None:
        pass  # SB3's check that the eval env is of the training env's type, and its folders: neither applies

    def _on_step(self) -> bool:
        if self.model.num_timesteps >= self.clock.next_eval:
            self.clock.next_eval += self.eval_freq
            self.evaluate()
        return True

    def evaluate(self) -> dict[str, float]:
        """Evaluate the model now: its row of ``evaluations.csv``, which is also returned."""
        rate = self.progress.steps_per_s()  # of the training alone, before the evaluation's episodes
        result = evaluate_q_net(self.model.policy.q_net, self.episodes_env, self.seeds, masked=self.masked)
        row = {
            "timesteps": self.model.num_timesteps,
            "wall_time_s": round(self.clock.wall_time(), 1),
            **result,
        }
        append_evaluations(self.run_dir / "evaluations.csv", [row])
        for key in ("success", "collision", "timeout", "mean_reward"):
            self.logger.record(f"eval/{key}", result[key])
        self.checkpoint.offer(self.model, row, keep=self.keep)
        self.last_mean_reward = result["mean_reward"]
        self.progress.last_evaluation = row
        self.progress.report(rate)
        return row


class RunCheckpoint(CheckpointCallback):
    """SB3's ``CheckpointCallback`` every ``checkpoint_every`` env interactions (``save_freq``): the model, its
    replay buffer and the run's progress into ``checkpoint/`` under fixed names, written so that a killed run
    resumes from the last complete one (:meth:`Checkpoint.save`)."""

    def __init__(self, checkpoint: Checkpoint, clock: RunClock, save_freq: int):
        super().__init__(save_freq, str(checkpoint.dir), name_prefix="model", save_replay_buffer=True)
        self.checkpoint, self.clock = checkpoint, clock

    def _on_step(self) -> bool:
        if self.model.num_timesteps >= self.clock.next_checkpoint:
            self.clock.next_checkpoint += self.save_freq
            self.save()
        return True

    def save(self) -> None:
        """Checkpoint the run now."""
        self.checkpoint.save(self.model, self.clock.record())


class LevelCallbacks(CallbackList):
    """The run's callbacks: its periodic evaluation, progress lines and checkpoints, sharing one
    :class:`RunClock` started from the checkpoint's ``progress``; ``say`` gets the progress lines."""

    def __init__(
        self,
        config: TrainConfig,
        run_dir: Path,
        checkpoint: Checkpoint,
        progress: Mapping[str, Any],
        eval_env,
        say: Callable[[str], None] = print_flushed,
        every: int = PROGRESS_EVERY,
    ):
        clock = RunClock(progress, config.eval_every, config.checkpoint_every)
        evaluations = read_evaluations(run_dir)
        lines = ProgressLines(config, clock, say, every, evaluations[-1] if evaluations else None)
        evaluation = PeriodicEvaluation(eval_env, config, run_dir, checkpoint, clock, lines)
        saving = RunCheckpoint(checkpoint, clock, config.checkpoint_every)
        super().__init__([evaluation, lines, saving])
        self.clock, self.evaluation, self.saving = clock, evaluation, saving

    def _on_training_start(self) -> None:
        self.clock.restart()
        super()._on_training_start()

    def evaluate(self) -> dict[str, float]:
        return self.evaluation.evaluate()

    def save(self) -> None:
        self.saving.save()

    def wall_time(self) -> float:
        return self.clock.wall_time()
