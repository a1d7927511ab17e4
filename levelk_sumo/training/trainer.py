"""Train one level of the curriculum with LevelKDQN, resumably (``make train-level LEVEL=k``).

A run lives in ``runs/level<k>/`` (scratch, not committed; :mod:`levelk_sumo.training.run_files`): SB3
CSV/TensorBoard logs, the periodic evaluation (``evaluations.csv``: success/collision/time-out rates against
environment interactions) and ``checkpoint/`` (model, replay buffer, progress), written by the run's callbacks
(:mod:`levelk_sumo.training.callbacks`); a run killed at any moment restarts from the last complete checkpoint
with nothing lost.  The finished policy goes to the policy store (``policies/level<k>/``) with its resolved
config, step count, wall time, git revision and provenance: the hashes of the levels it trained against and
started from, and the revision and time of its start and of each resume (carried over resumes in the
checkpoint's ``progress.json``; a resume against other lower-level files is refused).  The run's config, ``TrainConfig`` and ``AgentParams``, is
:mod:`levelk_sumo.training_config`'s (both names are still importable from here).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from levelk_sumo.agents.provenance import (
    RECORDED_AT_TRAINING,
    backfilled_sessions,
    level_hashes,
    policy_file,
    warm_start_record,
)
from levelk_sumo.agents.schedules import LinearSchedule
from levelk_sumo.agents.store import PolicyStore, load_background_policies, safety_variant, trained_variant
from levelk_sumo.config import EnvConfig, read_yaml, save_config, to_dict
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.rules import (
    curriculum_population,
    env_seed_base,
    learned_levels,
    require_own_population,
    task_of_level,
)
from levelk_sumo.schema import stamped, write_record
from levelk_sumo.sim.observation import EGO_DIM, SLOT_DIM
from levelk_sumo.sumo.scenarios import other_scenario
from levelk_sumo.training.progress import print_flushed
from levelk_sumo.training.run_files import (
    RUN_PROVENANCE,
    Checkpoint,
    git_revision,
    rank,
    read_evaluations,
    session_entry,
    set_aside_evaluations_after,
)
from levelk_sumo.training_config import AgentParams, TrainConfig, recorded_train_config


def level_env_config(config: TrainConfig) -> EnvConfig:
    """The training env of ``config.level``: its task and its curriculum population; with
    ``agent.safety`` mask the env computes the safety layer's masks (``env.safety.mode`` mask)."""
    env = config.env
    require_own_population(env.population, config.level, "the training")
    task = dataclasses.replace(
        env.task, task=task_of_level(config.level), end_at_success=config.train_end_at_success
    )
    if config.agent.safety == "mask":
        env = dataclasses.replace(env, safety=dataclasses.replace(env.safety, mode="mask"))
    return dataclasses.replace(env, task=task, population=curriculum_population(config.level))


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


# ------------------------------------------------------------------------ the run


def learning_rate_schedule(agent: AgentParams):
    """The constant ``learning_rate``, or its linear decay to ``learning_rate_final``."""
    if agent.learning_rate_final is None:
        return agent.learning_rate
    return LinearSchedule(agent.learning_rate, agent.learning_rate_final)


def warm_start_source(config: TrainConfig) -> int | None:
    """The level whose weights ``config.level`` starts from (k-2 of the same task), or None."""
    return config.level - 2 if config.warm_start and config.level > 2 else None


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
    source = warm_start_source(config)
    if source is not None:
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
        wanted = safety_variant(config.agent.safety, config.env.safety.mode) or "unmasked and unshielded"
        donor_kind = trained_variant(meta) or "unmasked and unshielded"
        if donor_kind != wanted:
            raise PolicyError(
                f"level {config.level} ({wanted}) starts from level {source}'s weights, but level {source} in "
                f"{store.level_dir(source)} was trained {donor_kind}; train it the same way into this store first"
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
        return  # no settings recorded beside the checkpoint to compare with
    saved = _flatten(to_dict(recorded_train_config(read_yaml(saved_file), saved_file)))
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


def run_provenance(config: TrainConfig, checkpoint: Checkpoint, store: PolicyStore) -> dict[str, Any]:
    """What this session of the run records about what it is built on (``RUN_PROVENANCE``): its sessions with
    this one appended, and the hashes of its lower levels and warm-start source, taken at the start.

    A resume whose lower levels' files differ from those the run started against is refused (a PolicyError
    naming the level, the file and both hashes): it would train one level against two populations."""
    hashes = level_hashes(store.root, learned_levels(level_env_config(config).population))
    if not checkpoint.exists():
        return {
            "sessions": [session_entry("start")],
            "lower_level_hashes": hashes,
            "warm_start_source": warm_start_record(store.root, warm_start_source(config)),
            "provenance_recorded": RECORDED_AT_TRAINING,
        }
    saved = checkpoint.progress()
    if "lower_level_hashes" not in saved:  # a checkpoint of a run started before sessions were recorded
        resume = int(saved.get("resumes", 0)) + 1
        saved = {
            "sessions": backfilled_sessions(saved),
            "lower_level_hashes": hashes,
            "warm_start_source": warm_start_record(store.root, warm_start_source(config)),
            "provenance_recorded": (
                f"from resume {resume} on: the run's earlier sessions recorded only their last git revision; "
                f"the hashes are of the files the store held at resume {resume}"
            ),
        }
    for level, recorded in sorted(saved["lower_level_hashes"].items()):
        if hashes.get(level) != recorded:
            raise PolicyError(
                f"{checkpoint.dir} is a level-{config.level} run trained against lower level {level} with "
                f"sha256 {recorded}, but {policy_file(store.root, level)} now has sha256 {hashes.get(level)}: "
                f"resuming would train one level against two populations; restore that file, or give --runs "
                f"another folder to start a new run"
            )
    return {
        **{key: saved[key] for key in RUN_PROVENANCE if key != "sessions"},
        "sessions": [*saved["sessions"], session_entry("resume")],
    }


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
    from levelk_sumo.training.callbacks import LevelCallbacks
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
    provenance = run_provenance(config, checkpoint, store)  # a resume on other lower levels: refused here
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
            progress = dict(saved, resumes=int(saved.get("resumes", 0)) + 1, **provenance)
            set_aside_evaluations_after(run_dir, int(model.num_timesteps))
        else:
            model, progress = build_model(config, vec_env, store, run_dir), {"resumes": 0, **provenance}
        model.set_logger(run_logger(run_dir / "logs"))  # progress.csv appended to on resume
        callback = LevelCallbacks(config, run_dir, checkpoint, progress, eval_env, say=say)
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
        best, selection = choose_candidate(
            config, checkpoint, eval_config, store, provenance["lower_level_hashes"]
        )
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
        "warm_start_from": warm_start_source(config),
        **{key: progress[key] for key in RUN_PROVENANCE},
        "config": to_dict(config),
        "env_config": to_dict(env_config),
        "evaluations": read_evaluations(run_dir),
    }
    write_record(out / "metadata.json", metadata, indent=2)
    save_config(config, out / "config.yaml")
    return out


def choose_candidate(
    config: TrainConfig,
    checkpoint: Checkpoint,
    eval_config: EnvConfig,
    store: PolicyStore,
    lower_level_hashes: dict[str, str],
) -> tuple[dict[str, Any] | None, list[dict[str, Any]] | None]:
    """The kept model to ship, and the validation table it was chosen from (None without one).

    The periodic evaluations rank models on few episodes, so their best is partly luck: each
    kept model plays ``select_episodes`` validation episodes (seeds ``select_seed + i``, apart
    from the training-curve and the evaluate-level seeds) in ``n_envs`` worker processes, and
    the most successful one (then the fewest collisions) ships.  Each candidate's metadata records the
    run's ``lower_level_hashes``, which the workers check against the background's files.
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
        stamped(
            {
                "level": config.level,
                "task": task_of_level(config.level),
                "config": {"agent": {"safety": config.agent.safety}},
                "lower_level_hashes": lower_level_hashes,
            }
        )
    ).encode()
    specs = [
        EpisodeBatchSpec(
            config.level,
            f"candidate_{row['timesteps']}",
            eval_config,
            background + ((config.level, (checkpoint.dir / row["model"]).read_bytes(), meta),),
            config.select_seed,
            config.select_episodes,
            scenario=other_scenario(eval_config.scenario),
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
    return max(table, key=lambda r: rank(r["validation"])), table


def _resume_count(checkpoint: Checkpoint) -> int:
    """How many times this run was restarted (distinct env seeds for each restart)."""
    if not checkpoint.exists():
        return 0
    return int(checkpoint.progress().get("resumes", 0)) + 1
