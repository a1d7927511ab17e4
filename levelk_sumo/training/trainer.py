"""Train one level of the curriculum with LevelKDQN, resumably (``make train-level LEVEL=k``).

A run lives in ``runs/level<k>/`` (scratch, not committed): SB3 CSV/TensorBoard logs, the
periodic evaluation (``evaluations.csv``: success/collision/time-out rates against
environment interactions) and ``checkpoint/`` (model, replay buffer, progress).  Every
file of a checkpoint is written to a temporary name and renamed into place, and
``progress.json`` is written last: a run killed at any moment restarts from the last
complete checkpoint with nothing lost.  The finished policy goes to the policy store
(``policies/level<k>/``) with its resolved config, step count, wall time and git revision.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import io
import json
import os
import shutil
import subprocess
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from levelk_sumo.agents.schedules import LinearSchedule
from levelk_sumo.agents.store import PolicyStore, load_background_policies, trained_masked
from levelk_sumo.config import (
    SAFETY_MODES,
    EnvConfig,
    PopulationParams,
    from_dict,
    read_yaml,
    save_config,
    to_dict,
)
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.rules import (
    SELECTION_SEED,
    TRAINING_EVAL_SEED,
    check_level,
    curriculum_population,
    env_seed_base,
    learned_levels,
    task_of_level,
)
from levelk_sumo.sim.observation import EGO_DIM, SLOT_DIM

PACKAGE_DIR = Path(__file__).resolve().parent  # git_revision asks git from here


@dataclass(frozen=True)
class AgentParams:
    """LevelKDQN hyper-parameters (docs/model.md section 7)."""

    learning_rate: float = 2.5e-4
    learning_rate_final: float | None = None  # if set: linear decay from learning_rate to this over the run
    gamma: float = 0.95  # at a 0.5 s decision period
    batch_size: int = 32
    buffer_size: int = 400_000
    learning_starts: int = 5_000  # env steps before the first update
    train_freq: int = 4  # transitions (all envs together) per gradient update
    gradient_steps: int = 1
    n_steps: int = 1  # n-step returns (with or without prioritized replay)
    target_update_interval: int = 5_000  # env steps
    exploration_fraction: float = 0.3  # of the run, epsilon initial -> final
    exploration_initial_eps: float = 1.0  # a warm-started level may start lower
    exploration_final_eps: float = 0.01
    max_grad_norm: float = 10.0
    double_q: bool = True
    prioritized_replay: bool = True
    dueling: bool = True
    per_alpha: float = 0.6
    per_beta0: float = 0.4
    overlap_updates: bool = False  # gradient steps run while the env processes step (both cores busy)
    slot_hidden: tuple[int, ...] = (32, 32)
    ego_hidden: tuple[int, ...] = (32,)
    extractor_out: int = 64
    net_arch: tuple[int, ...] = (64,)
    # "mask": the agent acts on the safety layer's masks (greedy, exploration, the double-Q target; docs/model.md
    # section 12) and the training env computes them (env.safety.mode is set to mask); "none": the shipped levels
    safety: str = "none"


@dataclass(frozen=True)
class TrainConfig:
    """One level's training run."""

    level: int = 1
    total_timesteps: int = 500_000  # env interactions (decisions), all env processes together
    n_envs: int = 2  # env processes (libsumo allows one simulation per process)
    seed: int = (
        0  # the training seed: network init, exploration and the training episodes (see env_seed_base)
    )
    eval_every: int = 25_000  # env interactions between evaluations
    eval_episodes: int = 60
    eval_n_cars: int = 50
    eval_seed: int = (
        TRAINING_EVAL_SEED  # evaluation episodes use seeds eval_seed + i: the same at every evaluation
    )
    checkpoint_every: int = 50_000
    warm_start: bool = True  # start from level k-2 (same task) where it exists; levels 1 and 2 start fresh
    train_end_at_success: bool = (
        False  # training episodes go on to the passing reward (see TaskParams.end_at_success)
    )
    progress_bar: bool = True
    ship: str = "best"  # "best": the best of the kept models (see below); "last": the final one
    ship_candidates: int = 5  # models of the best periodic evaluations kept for the final choice
    select_episodes: int = (
        300  # validation episodes per kept model for the final choice (0: best periodic evaluation)
    )
    select_seed: int = (
        SELECTION_SEED  # validation episodes use seeds select_seed + i (evaluate-level: EVALUATION_SEED + i)
    )
    agent: AgentParams = field(default_factory=AgentParams)
    env: EnvConfig = field(default_factory=EnvConfig)

    def validate(self) -> TrainConfig:
        check_level(self.level)
        if self.ship not in ("best", "last"):
            raise ConfigError(f"ship must be 'best' or 'last', got {self.ship!r}")
        for name in (
            "total_timesteps",
            "n_envs",
            "eval_every",
            "eval_episodes",
            "checkpoint_every",
            "ship_candidates",
        ):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.select_episodes < 0:
            raise ConfigError(f"select_episodes must be >= 0, got {self.select_episodes}")
        a = self.agent
        if not a.learning_rate > 0 or (
            a.learning_rate_final is not None and not 0 <= a.learning_rate_final <= a.learning_rate
        ):
            raise ConfigError(
                f"learning rates must satisfy 0 < learning_rate ({a.learning_rate}) and "
                f"0 <= learning_rate_final ({a.learning_rate_final}) <= learning_rate"
            )
        if not 0 <= a.exploration_final_eps <= a.exploration_initial_eps <= 1:
            raise ConfigError(
                f"exploration must satisfy 0 <= exploration_final_eps ({a.exploration_final_eps}) <= "
                f"exploration_initial_eps ({a.exploration_initial_eps}) <= 1"
            )
        if not 0 < a.gamma <= 1:
            raise ConfigError(f"agent.gamma must be in (0, 1], got {a.gamma}")
        if a.safety not in SAFETY_MODES:
            raise ConfigError(f"agent.safety must be one of {list(SAFETY_MODES)}, got {a.safety!r}")
        if a.safety == "mask" and not a.prioritized_replay and a.n_steps > 1:
            raise ConfigError("agent.safety=mask with agent.n_steps > 1 needs agent.prioritized_replay=true")
        self.env.validate()
        return self


def level_env_config(config: TrainConfig) -> EnvConfig:
    """The training env of ``config.level``: its task and its curriculum population; with
    ``agent.safety`` mask the env computes the safety layer's masks (``env.safety.mode`` mask)."""
    env = config.env
    task = dataclasses.replace(
        env.task, task=task_of_level(config.level), end_at_success=config.train_end_at_success
    )
    if config.agent.safety == "mask":
        env = dataclasses.replace(env, safety=dataclasses.replace(env.safety, mode="mask"))
    return dataclasses.replace(env, task=task, population=curriculum_population(config.level))


def git_revision() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=PACKAGE_DIR, capture_output=True, text=True, timeout=10
        )
        rev = out.stdout.strip() or "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=PACKAGE_DIR,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


# ------------------------------------------------------------------------ env construction


class _EnvFactory:
    """Picklable constructor of one training env (runs inside its own process)."""

    def __init__(self, env_config: EnvConfig, store_root: str, sumo_sync: str = "on_demand"):
        self.env_config = env_config
        self.store_root = store_root
        self.sumo_sync = sumo_sync

    def __call__(self):
        import torch
        from stable_baselines3.common.monitor import Monitor

        from levelk_sumo.envs.merge_env import LevelKMergeEnv

        torch.set_num_threads(1)
        background = load_background_policies(self.env_config, self.store_root)
        return Monitor(
            LevelKMergeEnv(self.env_config, background_policies=background, sumo_sync=self.sumo_sync)
        )


def stand_in_policies(env_config: EnvConfig, seed: int = 0) -> dict[int, Any]:
    """Untrained frozen policies, with the trained ones' network, for every learned level the
    population draws: they cost exactly what trained ones cost (benchmarks, tests)."""
    from levelk_sumo.agents.store import FrozenPolicy
    from levelk_sumo.envs.merge_env import LevelKMergeEnv

    pop = env_config.population
    levels = learned_levels(pop)
    probe = LevelKMergeEnv(
        dataclasses.replace(env_config, population=PopulationParams())
    )  # spaces only; SUMO not started
    policies = {}
    for level in levels:
        model = build_model(TrainConfig(seed=seed + level), probe, PolicyStore(), Path("."))
        q_net = model.policy.q_net.eval()
        policies[level] = FrozenPolicy(
            level=level, task=task_of_level(level), q_net=q_net, obs_dim=int(probe.observation_space.shape[0])
        )
    probe.close()
    return policies


def make_vec_env(
    env_config: EnvConfig,
    n_envs: int,
    seed: int,
    store_root: str | Path | None = None,
    sumo_sync: str = "on_demand",
    in_process: bool | None = None,
):
    """``n_envs`` training envs (``sumo_sync``: the envs', see LevelKMergeEnv).  ``in_process``: all of
    them in this process, stepped one after the other (SB3's DummyVecEnv); else one process each.
    Default: in this process where no env starts SUMO (paper traffic on demand) and no learned car
    drives, since an env's step then costs less than handing it to another process; libsumo runs one
    simulation per process, and learned cars' forward passes run in parallel in processes.
    Both give the same transitions, in the same order."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if in_process is None:  # no learned background car either: its forward passes are the envs' own work
        in_process = (
            env_config.traffic == "paper"
            and sumo_sync == "on_demand"
            and not learned_levels(env_config.population)
        )
    factory = _EnvFactory(env_config, str(store_root) if store_root else None, sumo_sync)
    vec = (
        DummyVecEnv([factory] * n_envs)
        if in_process
        else SubprocVecEnv([factory] * n_envs, start_method="spawn")
    )
    vec.seed(seed)
    return vec


# ------------------------------------------------------------------------ checkpoints


def _atomic_write_text(path: Path, text: str) -> None:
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
            return json.loads(self.progress_file.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise PolicyError(
                f"checkpoint {self.progress_file} is corrupt ({exc}); delete {self.dir} to start over"
            ) from None

    def save(self, model, progress: dict[str, Any]) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        step = int(model.num_timesteps)
        model_tmp = self.dir / f"model.{step}.zip"
        buffer_tmp = self.dir / f"replay_buffer.{step}.pkl"
        model.save(model_tmp)
        model.save_replay_buffer(buffer_tmp)
        os.replace(model_tmp, self.dir / "model.zip")
        os.replace(buffer_tmp, self.dir / "replay_buffer.pkl")
        _atomic_write_text(self.progress_file, json.dumps(dict(progress, timesteps=step), indent=2))

    def record_wall_time(self, wall_time_s: float) -> None:
        """Set the run's wall time (s) in progress.json, the model and buffer files unchanged."""
        _atomic_write_text(
            self.progress_file, json.dumps(dict(self.progress(), wall_time_s=wall_time_s), indent=2)
        )

    # ---- the best evaluated models (what ships, with TrainConfig.ship = "best")

    @property
    def candidates_file(self) -> Path:
        return self.dir / "candidates.json"

    def candidates(self) -> list[dict[str, Any]]:
        """The kept models, best periodic evaluation first (each row names its model file)."""
        legacy = self.dir / "best.json"  # runs from before top-k candidates kept one best model
        path = (
            self.candidates_file if self.candidates_file.is_file() else legacy if legacy.is_file() else None
        )
        if path is None:
            return []
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise PolicyError(f"{path} is corrupt ({exc}); delete it to forget the kept models") from None
        rows = data if isinstance(data, list) else [data]
        return sorted(rows, key=_rank, reverse=True)

    def best(self) -> dict[str, Any] | None:
        """The best periodic evaluation so far and its model file, or None."""
        rows = self.candidates()
        return rows[0] if rows else None

    def offer(self, model, row: dict[str, float], keep: int = 1) -> bool:
        """Keep ``model`` if its evaluation is among the ``keep`` best (more successes, then fewer collisions)."""
        rows = self.candidates()
        if len(rows) >= keep and _rank(row) <= _rank(rows[keep - 1]):
            return False
        self.dir.mkdir(parents=True, exist_ok=True)
        name = f"best_model.{int(row['timesteps'])}.zip"
        model.save(self.dir / name)  # a new file; the list switches to it only once it is complete
        rows = sorted(
            [r for r in rows if r["model"] != name] + [dict(row, model=name)], key=_rank, reverse=True
        )
        kept, dropped = rows[:keep], rows[keep:]
        _atomic_write_text(self.candidates_file, json.dumps(kept, indent=2))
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


def _rank(row: dict[str, float]) -> tuple[float, float]:
    return (row["success"], -row["collision"])


# ------------------------------------------------------------------------ evaluation during training


EVAL_FIELDS = ("timesteps", "wall_time_s", "episodes", "success", "collision", "timeout", "mean_reward")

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


def _make_callback(
    config: TrainConfig,
    run_dir: Path,
    checkpoint: Checkpoint,
    progress: dict[str, Any],
    eval_env,
    say: Callable[[str], None] = print_flushed,
    every: int = PROGRESS_EVERY,
):
    """The run's callback; ``say`` gets a :func:`progress_line` every ``every`` interactions and after
    each periodic evaluation (not SB3's logger: its csv/tensorboard output stays as it was)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class LevelCallback(BaseCallback):
        """Periodic evaluation (the training curve), checkpoints and progress lines, on the env-interaction clock."""

        def __init__(self):
            super().__init__()
            self._on_training_start()  # also valid when a finished run is only re-shipped (no learn() call)
            evaluations = read_evaluations(run_dir)
            self.last_evaluation = evaluations[-1] if evaluations else None  # a resumed run's latest

        def _init_callback(self) -> None:
            self._start_rate_clock()

        def _on_training_start(self) -> None:
            self.session_start = time.perf_counter()
            self.wall_before = float(progress.get("wall_time_s", 0.0))
            self.next_eval = int(progress.get("next_eval", config.eval_every))
            self.next_checkpoint = int(progress.get("next_checkpoint", config.checkpoint_every))
            if getattr(self, "model", None) is not None:
                self._start_rate_clock()

        def _start_rate_clock(self) -> None:
            self.rate_from = (time.perf_counter(), int(self.model.num_timesteps))
            self.next_report = (int(self.model.num_timesteps) // every + 1) * every

        def steps_per_s(self) -> float | None:
            """Env interactions per second since the previous progress line (or the session's start)."""
            since, steps = self.rate_from
            done = int(self.model.num_timesteps) - steps
            elapsed = time.perf_counter() - since
            return done / elapsed if done > 0 and elapsed > 0 else None

        def report(self, steps_per_s: float | None) -> None:
            t = int(self.model.num_timesteps)
            say(
                progress_line(
                    config.level,
                    config.seed,
                    t,
                    config.total_timesteps,
                    steps_per_s,
                    self.wall_time(),
                    self.last_evaluation,
                )
            )
            self._start_rate_clock()

        def wall_time(self) -> float:
            return self.wall_before + time.perf_counter() - self.session_start

        def _on_step(self) -> bool:
            t = self.model.num_timesteps
            if t >= self.next_eval:
                self.next_eval += config.eval_every
                self.evaluate()  # reports
            elif t >= self.next_report:
                self.report(self.steps_per_s())
            if t >= self.next_checkpoint:
                self.next_checkpoint += config.checkpoint_every
                self.save()
            return True

        def evaluate(self) -> dict[str, float]:
            rate = self.steps_per_s()  # of the training alone, before the evaluation's episodes
            seeds = range(config.eval_seed, config.eval_seed + config.eval_episodes)
            result = evaluate_q_net(
                self.model.policy.q_net, eval_env, seeds, masked=config.agent.safety == "mask"
            )
            row = {"timesteps": self.model.num_timesteps, "wall_time_s": round(self.wall_time(), 1), **result}
            append_evaluations(run_dir / "evaluations.csv", [row])
            for key in ("success", "collision", "timeout", "mean_reward"):
                self.logger.record(f"eval/{key}", result[key])
            checkpoint.offer(self.model, row, keep=max(1, config.ship_candidates))
            self.last_evaluation = row
            self.report(rate)
            return row

        def save(self) -> None:
            checkpoint.save(
                self.model,
                {
                    "wall_time_s": self.wall_time(),
                    "next_eval": self.next_eval,
                    "next_checkpoint": self.next_checkpoint,
                    "git_revision": git_revision(),
                    "resumes": int(progress.get("resumes", 0)),
                },
            )

    return LevelCallback()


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
    _atomic_write_text(run_dir / "evaluations.csv", kept.getvalue())
    return len(later)


# ------------------------------------------------------------------------ the run


def learning_rate_schedule(agent: AgentParams):
    """The constant ``learning_rate``, or its linear decay to ``learning_rate_final``."""
    if agent.learning_rate_final is None:
        return agent.learning_rate
    return LinearSchedule(agent.learning_rate, agent.learning_rate_final)


def build_model(config: TrainConfig, env, store: PolicyStore, log_dir: Path):
    """A fresh LevelKDQN for ``config.level``, warm-started from level k-2 where the curriculum says so."""
    from levelk_sumo.agents import LevelKDQN, default_policy_kwargs

    a = config.agent
    obs_cfg = config.env.observation
    policy_kwargs = default_policy_kwargs(
        EGO_DIM,
        obs_cfg.n_slots,
        SLOT_DIM,
        dueling=a.dueling,
        slot_hidden=a.slot_hidden,
        ego_hidden=a.ego_hidden,
        out_dim=a.extractor_out,
        net_arch=a.net_arch,
    )
    model = LevelKDQN(
        "MlpPolicy",
        env,
        learning_rate=learning_rate_schedule(a),
        buffer_size=a.buffer_size,
        learning_starts=a.learning_starts,
        batch_size=a.batch_size,
        gamma=a.gamma,
        train_freq=max(1, a.train_freq // config.n_envs),
        gradient_steps=a.gradient_steps,
        n_steps=a.n_steps,
        target_update_interval=a.target_update_interval,  # SB3 divides it by n_envs itself
        exploration_fraction=a.exploration_fraction,
        exploration_initial_eps=a.exploration_initial_eps,
        exploration_final_eps=a.exploration_final_eps,
        max_grad_norm=a.max_grad_norm,
        double_q=a.double_q,
        prioritized_replay=a.prioritized_replay,
        dueling=a.dueling,
        per_alpha=a.per_alpha,
        per_beta0=a.per_beta0,
        per_beta_anneal_steps=config.total_timesteps,
        overlap_updates=a.overlap_updates,
        safety=a.safety,
        policy_kwargs=policy_kwargs,
        seed=config.seed,
        device="cpu",
        verbose=0,
    )
    source = config.level - 2
    if config.warm_start and source >= 1:
        if not store.has(source):
            raise PolicyError(
                f"level {config.level} starts from level {source}'s weights, which are missing in "
                f"{store.root}; train it first (make train-level LEVEL={source})"
            )
        meta = store.metadata(source)
        if meta.get("task") != task_of_level(config.level):
            raise PolicyError(
                f"level {source} in {store.level_dir(source)} is a {meta.get('task')!r} policy; "
                f"level {config.level} needs {task_of_level(config.level)!r} weights"
            )
        donor_safety = "mask" if trained_masked(meta) else "none"
        if donor_safety != config.agent.safety:
            raise PolicyError(
                f"level {config.level} (agent.safety={config.agent.safety}) starts from level {source}'s "
                f"weights, but level {source} in {store.level_dir(source)} was trained with "
                f"agent.safety={donor_safety}; train it with the same setting into this store first"
            )
        donor = store.load_model(source)
        try:
            model.policy.load_state_dict(donor.policy.state_dict())
        except RuntimeError as exc:
            raise PolicyError(
                f"level {source}'s network does not fit level {config.level}'s ({exc})"
            ) from None
    return model


# Fields a resumed run may change: the budget (a run can be extended; its schedules stretch to the
# new total), and fields that affect neither the learning nor which models are kept.
RESUME_FREE_FIELDS = frozenset({"total_timesteps", "progress_bar", "ship", "select_episodes", "select_seed"})


# Fields whose default changed after they were added: a record without the field was made under
# the old value, which is the behaviour from before the field existed, not the new default.
RECORDED_BEFORE_THE_FIELD = {"env.learned_after_passing": "policy"}


def with_defaults(recorded: dict[str, Any]) -> dict[str, Any]:
    """A run's recorded TrainConfig with the fields added since then at their defaults (which keep
    the old behaviour: that is the rule for a new field), or, for a field whose default changed
    since, at ``RECORDED_BEFORE_THE_FIELD``'s value."""
    tree = copy.deepcopy(recorded)
    for dotted, value in RECORDED_BEFORE_THE_FIELD.items():
        *parents, leaf = dotted.split(".")
        node = tree
        for key in parents:
            node = node.setdefault(key, {})
        node.setdefault(leaf, value)
    return to_dict(from_dict(TrainConfig, tree))


def _flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(tree, dict):
        return {prefix[:-1]: tree}
    out: dict[str, Any] = {}
    for key, value in tree.items():
        out.update(_flatten(value, f"{prefix}{key}."))
    return out


def check_resumable(run_dir: Path, config: TrainConfig) -> None:
    """Refuse to resume the checkpoint in ``run_dir`` with settings other than those it was trained with.

    A run resumed under another config would mix two experiments in one policy; the error names each
    differing field with both values.  Only ``RESUME_FREE_FIELDS`` may change."""
    saved_file = run_dir / "config.yaml"
    if not saved_file.is_file():
        return  # a run from before configs were saved beside it
    saved = _flatten(with_defaults(read_yaml(saved_file)))
    wanted = _flatten(to_dict(config))
    differs = [
        f"{key}: {saved.get(key, '<absent>')!r} in the run, {wanted.get(key, '<absent>')!r} now"
        for key in sorted(set(saved) | set(wanted))
        if key not in RESUME_FREE_FIELDS and saved.get(key) != wanted.get(key)
    ]
    if differs:
        raise ConfigError(
            f"{run_dir} holds a level-{config.level} run trained with other settings ({'; '.join(differs)}); "
            f"resume it with the settings it was started with, or give --runs another folder "
            f"(or delete {run_dir}) to start a new run"
        )


def finished_run_in_store(
    config: TrainConfig, run_root: str | Path, store_root: str | Path | None
) -> Path | None:
    """The store folder of ``config.level`` if it holds what this run's finished training saved
    (the run reached ``total_timesteps`` and the store's metadata has its interactions and wall
    time), else None.  A finished run whose model choice or save was cut off is not in the store."""
    checkpoint = Checkpoint(Path(run_root) / f"level{config.level}")
    store = PolicyStore(store_root)
    if not checkpoint.exists() or not store.has(config.level):
        return None
    progress = checkpoint.progress()
    if int(progress.get("timesteps", 0)) < config.total_timesteps or "wall_time_s" not in progress:
        return None
    meta = store.metadata(config.level)
    same = meta.get("timesteps") == progress["timesteps"] and meta.get("wall_time_s") == round(
        progress["wall_time_s"], 1
    )
    return store.level_dir(config.level) if same else None


def train_level(
    config: TrainConfig,
    run_root: str | Path = "runs",
    store_root: str | Path | None = None,
    say: Callable[[str], None] = print_flushed,
) -> Path:
    """Train (or resume) ``config.level`` and save it to the policy store; returns its folder.

    ``say`` gets the run's progress lines (:func:`progress_line`; default: stdout, flushed)."""
    import torch

    from levelk_sumo.envs.merge_env import LevelKMergeEnv
    from levelk_sumo.training.logs import run_logger

    config.validate()
    torch.set_num_threads(1)
    store = PolicyStore(store_root)
    if store.seed is not None and store.seed != config.seed:
        raise PolicyError(
            f"{store.root} is the store of training seed {store.seed}, but the run's seed is {config.seed}: "
            f"level k of seed s trains only against levels of seed s"
        )
    env_config = level_env_config(config)
    lower = learned_levels(env_config.population)
    store.require(lower)  # before starting any process: name what is missing
    run_dir = Path(run_root) / f"level{config.level}"
    run_dir.mkdir(parents=True, exist_ok=True)
    checkpoint = Checkpoint(run_dir)
    if checkpoint.exists():
        check_resumable(run_dir, config)  # before the saved config is overwritten
    shipped = finished_run_in_store(config, run_root, store.root)
    if shipped is not None:  # nothing left to do: the store's record of it stays as it was
        return shipped
    save_config(config, run_dir / "config.yaml")

    eval_config = (
        dataclasses.replace(  # evaluations count outcomes the paper's way: 50 cars, ending at success
            env_config,
            scene=dataclasses.replace(env_config.scene, n_cars=(config.eval_n_cars,) * 2),
            task=dataclasses.replace(env_config.task, end_at_success=True),
        )
    )
    background = load_background_policies(
        eval_config, store.root
    )  # names a missing/wrong policy before any process starts
    eval_env = LevelKMergeEnv(eval_config, background_policies=background)
    try:
        vec_env = make_vec_env(
            env_config,
            config.n_envs,
            env_seed_base(config.seed) + 7919 * _resume_count(checkpoint),
            store.root,
            in_process=False if config.agent.overlap_updates else None,
        )  # overlap needs processes
    except BaseException:
        eval_env.close()
        raise
    try:
        if checkpoint.exists():
            model, progress = checkpoint.load(vec_env)
            saved = checkpoint.progress()
            progress = dict(saved, resumes=int(saved.get("resumes", 0)) + 1)
            set_aside_evaluations_after(run_dir, int(model.num_timesteps))
        else:
            model, progress = build_model(config, vec_env, store, run_dir), {"resumes": 0}
        model.set_logger(run_logger(run_dir / "logs"))  # progress.csv appended to on resume
        callback = _make_callback(config, run_dir, checkpoint, progress, eval_env, say=say)
        remaining = config.total_timesteps - int(model.num_timesteps)
        callback.init_callback(model)  # learn() does it again; a finished run only evaluates and saves
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=callback,
                reset_num_timesteps=False,
                progress_bar=config.progress_bar,
            )
        if not read_evaluations(run_dir) or read_evaluations(run_dir)[-1]["timesteps"] < model.num_timesteps:
            callback.evaluate()
        callback.save()
    finally:
        vec_env.close()
        eval_env.close()

    out = store.level_dir(config.level)
    out.mkdir(parents=True, exist_ok=True)
    best, selection = None, None
    if config.ship == "best":
        best, selection = choose_candidate(config, checkpoint, eval_config, store)
    wall = callback.wall_time()  # training, evaluations and the choice of the model, over all sessions
    checkpoint.record_wall_time(wall)  # a later restart counts on from here
    if best is not None:
        shutil.copyfile(checkpoint.dir / best["model"], out / "model.zip")
        if selection:
            shipped = {
                "from": f"best of the {len(selection)} kept models on {config.select_episodes} validation episodes",
                "timesteps": best["timesteps"],
                **best["validation"],
            }
        else:
            shipped = {
                "from": "best evaluation",
                **{k: best[k] for k in ("timesteps", "success", "collision", "timeout")},
            }
    else:
        model.save(out / "model.zip")
        shipped = {"from": "end of training", "timesteps": int(model.num_timesteps)}
    metadata = {
        "level": config.level,
        "task": task_of_level(config.level),
        "timesteps": int(model.num_timesteps),
        "wall_time_s": round(wall, 1),
        "git_revision": git_revision(),
        "resumes": int(progress.get("resumes", 0)),
        "shipped": shipped,
        "selection": selection,
        "warm_start_from": config.level - 2 if config.warm_start and config.level > 2 else None,
        "config": to_dict(config),
        "env_config": to_dict(env_config),
        "evaluations": read_evaluations(run_dir),
    }
    _atomic_write_text(out / "metadata.json", json.dumps(metadata, indent=2))
    save_config(config, out / "config.yaml")
    return out


def choose_candidate(
    config: TrainConfig, checkpoint: Checkpoint, eval_config: EnvConfig, store: PolicyStore
) -> tuple[dict[str, Any] | None, list[dict[str, Any]] | None]:
    """The kept model to ship, and the validation table it was chosen from (None without one).

    The periodic evaluations rank models on few episodes, so their best is partly luck: each
    kept model plays ``select_episodes`` validation episodes (seeds ``select_seed + i``, apart
    from the training-curve and the evaluate-level seeds) in ``n_envs`` worker processes, and
    the most successful one (then the fewest collisions) ships.
    """
    rows = checkpoint.candidates()
    if not rows:
        return None, None
    if config.select_episodes == 0 or len(rows) == 1:
        return rows[0], None
    from levelk_sumo.evaluation.episodes import summarise
    from levelk_sumo.evaluation.fanout import (
        EpisodeBatchSpec,
        LocalBackend,
        episode_results,
        policy_files,
        run_specs,
    )

    background = policy_files(store, learned_levels(eval_config.population))
    meta = json.dumps(
        {
            "level": config.level,
            "task": task_of_level(config.level),
            "config": {"agent": {"safety": config.agent.safety}},
        }
    ).encode()
    specs = [
        EpisodeBatchSpec(
            config.level,
            f"candidate_{row['timesteps']}",
            eval_config,
            background + ((config.level, (checkpoint.dir / row["model"]).read_bytes(), meta),),
            config.select_seed,
            config.select_episodes,
        )
        for row in rows
    ]
    records, _ = run_specs(
        specs, LocalBackend(config.n_envs), progress=config.progress_bar, description="choosing the model"
    )
    table = []
    for row, spec in zip(rows, specs):
        summary = summarise(episode_results(records[spec.name]))
        table.append(
            dict(row, validation={k: summary[k]["rate"] for k in ("success", "collision", "timeout")})
        )
    return max(table, key=lambda r: _rank(r["validation"])), table


def _resume_count(checkpoint: Checkpoint) -> int:
    """How many times this run was restarted (distinct env seeds for each restart)."""
    if not checkpoint.exists():
        return 0
    return int(checkpoint.progress().get("resumes", 0)) + 1


def measure_training_throughput(
    n_envs: int = 2,
    timesteps: int = 4_000,
    learning_starts: int = 1_000,
    seed: int = 0,
    overlap_updates: bool = False,
    sumo_sync: str = "on_demand",
) -> dict:
    """Env interactions per second while LevelKDQN learns (after ``learning_starts``), for ``make bench``
    (``sumo_sync="always"``: the training envs push every pose into SUMO, the path before SUMO followed on demand)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    config = TrainConfig(
        total_timesteps=timesteps,
        n_envs=n_envs,
        seed=seed,
        progress_bar=False,
        agent=dataclasses.replace(
            AgentParams(),
            learning_starts=learning_starts,
            buffer_size=50_000,
            overlap_updates=overlap_updates,
        ),
    )
    env_config = level_env_config(config)
    vec_env = make_vec_env(
        env_config, n_envs, seed, sumo_sync=sumo_sync, in_process=False if overlap_updates else None
    )
    marks: dict[str, float] = {}

    class Clock(BaseCallback):
        def _on_step(self) -> bool:
            if "start" not in marks and self.model.num_timesteps >= learning_starts:
                marks["start"], marks["start_steps"] = time.perf_counter(), self.model.num_timesteps
            return True

    try:
        model = build_model(config, vec_env, PolicyStore(), Path("."))
        model.learn(total_timesteps=timesteps, callback=Clock())
        wall = time.perf_counter() - marks["start"]
        steps = model.num_timesteps - marks["start_steps"]
    finally:
        vec_env.close()
    return {"steps_per_s": steps / wall, "steps": steps, "n_envs": n_envs, "overlap_updates": overlap_updates}
