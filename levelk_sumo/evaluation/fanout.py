"""Seeded episodes fanned out over worker processes or Ray actors: the project's one runner.

Every evaluation command (``baseline``, ``evaluate-level``, the ``evaluate`` matrix, the
recording of chosen episodes) describes its work as :class:`EpisodeBatchSpec` values: one
env config, the ego's level, the policy files it needs, and a range of seeds.  A backend
maps chunks of seeds to workers; each worker owns one env (libsumo: one simulation per
process) and rebuilds it only when the spec changes.  Episode ``i`` of a spec is reset with
seed ``first_seed + i``, so results do not depend on the backend or the number of workers.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from levelk_sumo.agents.outside import load_outside_agent
from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.config import EnvConfig, PopulationParams, SafetyParams, from_dict, identity_dict, to_dict
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.episodes import EpisodeResult, faults_recorded, run_episode, summarise
from levelk_sumo.resources import scenario_root as shipped_scenario_root
from levelk_sumo.rules import task_of_level
from levelk_sumo.schema import StaleRecordError, read_record, write_record
from levelk_sumo.sumo.scenarios import other_scenario, write_scenario


def learned_levels(population: PopulationParams) -> list[int]:
    """The learned (k >= 1) levels a population draws."""
    return sorted({lv for lv in population.bottom_levels + population.top_levels if lv > 0})


@dataclass(frozen=True)
class RecordingTarget:
    """Where and how a worker records its episodes (``recording.RecordEpisode``; local workers only)."""

    out_dir: str
    save_every: int | None = 10  # decisions between saved SUMO moments
    save_on: tuple[str, ...] = ("start", "collision", "end")


@dataclass(frozen=True)
class EpisodeBatchSpec:
    """Everything a worker needs to run seeded episodes of one env (picklable, self-contained).

    ``policy`` is the ego's level (0: the rule-based driver); ``label`` names the batch (a
    matrix cell ``p<p>_e<e>``, or a command's own name).  ``ego_policy`` (model.zip, metadata.json)
    is the ego's own policy when it comes from another store than the background's (e.g. a masked
    level among the shipped levels); None: the ego's level is the one in ``policies``.
    """

    policy: int
    label: str
    config: EnvConfig  # the env: ego task/driver, population, scene
    policies: tuple[tuple[int, bytes, bytes], ...]  # (level, model.zip, metadata.json) of ego and background
    first_seed: int
    episodes: int
    recording: RecordingTarget | None = None
    ego_policy: tuple[bytes, bytes] | None = None
    # another scenario than the shipped one (LEVELK_SUMO_SCENARIOS): its digest and files (other_scenario)
    scenario: tuple[str, tuple[tuple[str, bytes], ...]] | None = None
    # an outside agent as the ego (agents/outside.py): its SB3 algorithm and model.zip
    agent: tuple[str, bytes] | None = None

    @property
    def name(self) -> str:
        return self.label

    @property
    def seeds(self) -> range:
        return range(self.first_seed, self.first_seed + self.episodes)

    @functools.cached_property
    def env_key(self) -> str:
        """Hash of what the worker's env and controller depend on (not the seeds); computed once."""
        content = {
            "config": identity_dict(self.config),
            "policy": self.policy,
            "policies": {lv: hashlib.sha256(model).hexdigest() for lv, model, _ in self.policies},
        }
        if self.ego_policy is not None:  # the ego's own policy, where it is not the level's in ``policies``
            content["ego_policy"] = hashlib.sha256(self.ego_policy[0]).hexdigest()
        if self.agent is not None:
            content["agent"] = [self.agent[0], hashlib.sha256(self.agent[1]).hexdigest()]
        if self.scenario is not None:
            # another road than the shipped one: other numbers (the shipped keys stay as they were)
            content["scenario_files"] = self.scenario[0]
        blob = json.dumps(content, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    @property
    def key(self) -> str:
        """Hash of what the batch's numbers depend on: the env key, the first seed and the episodes."""
        blob = json.dumps({"env": self.env_key, "first_seed": self.first_seed, "episodes": self.episodes})
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def policy_files(store: PolicyStore, levels) -> tuple[tuple[int, bytes, bytes], ...]:
    """(level, model.zip, metadata.json) bytes of the given levels of ``store``, as specs carry them."""
    return tuple(
        (
            lv,
            (store.level_dir(lv) / "model.zip").read_bytes(),
            (store.level_dir(lv) / "metadata.json").read_bytes(),
        )
        for lv in levels
    )


def build_spec(
    policy: int,
    label: str,
    config: EnvConfig,
    store: PolicyStore,
    first_seed: int,
    episodes: int,
    recording: RecordingTarget | None = None,
    check: bool = True,
    ego_store: PolicyStore | None = None,
    agent: tuple[str, bytes] | None = None,
) -> EpisodeBatchSpec:
    """The spec of ``episodes`` episodes from ``first_seed`` of ``config`` with a level-``policy`` ego.

    The ego's and the background's policy files are read from ``store`` into the spec (so a
    cluster needs no shared file system); with ``ego_store`` (another store than ``store``) the
    ego's policy comes from there, the background's from ``store``; with ``agent`` (an SB3 algorithm's
    name and model.zip, :mod:`levelk_sumo.agents.outside`) the ego is that agent, on level ``policy``'s
    task among its background.  With ``check``, the env is
    built here once without starting SUMO, so a bad config or a missing / wrong-task policy fails
    by name before any worker starts.
    """
    if episodes < 1:
        raise ConfigError(f"no episodes to run (episodes must be >= 1, got {episodes})")
    if agent is not None and ego_store is not None:
        raise ConfigError("the ego is an outside agent or a store's level, not both (agent and ego_store)")
    if policy > 0 and config.ego_driver != "agent":
        raise ConfigError(f"a level-{policy} ego needs ego_driver 'agent', got {config.ego_driver!r}")
    own_ego = ego_store is not None and policy > 0 and ego_store.root.resolve() != store.root.resolve()
    store_ego = policy > 0 and not own_ego and agent is None  # the ego's policy is the store's level
    levels = sorted(set(learned_levels(config.population)) | ({policy} if store_ego else set()))
    store.require(levels)
    for level in levels:
        if store.metadata(level).get("task") != task_of_level(level):
            raise ConfigError(
                f"level {level} in {store.level_dir(level)} is not a {task_of_level(level)!r} policy"
            )
    ego_policy = None
    if own_ego:
        ego_store.require([policy])
        if ego_store.metadata(policy).get("task") != task_of_level(policy):
            raise ConfigError(
                f"level {policy} in {ego_store.level_dir(policy)} is not a {task_of_level(policy)!r} policy"
            )
        ego_policy = policy_files(ego_store, [policy])[0][1:]
    if policy > 0 and agent is None:
        warn_other_safety(ego_store if own_ego else store, policy, config)
    spec = EpisodeBatchSpec(
        policy,
        label,
        config,
        policy_files(store, levels),
        int(first_seed),
        int(episodes),
        recording,
        ego_policy,
        other_scenario(config.scenario),
        agent,
    )
    if check:
        from levelk_sumo.agents.store import load_background_policies
        from levelk_sumo.envs.merge_env import LevelKMergeEnv

        env = LevelKMergeEnv(config, background_policies=load_background_policies(config, store.root))
        env.close()
        if agent is not None:
            load_outside_agent(*agent, env.observation_space.shape[0])
        elif policy > 0:
            (ego_store if own_ego else store).load(policy, expect_task=task_of_level(policy))
    return spec


def other_safety(meta: dict[str, Any], config: EnvConfig) -> dict[str, tuple[Any, Any]]:
    """The safety-layer settings (but its mode) a masked level was trained with that ``config``
    does not share: ``{field: (trained, here)}``; empty for an unmasked level."""
    from levelk_sumo.agents.store import trained_masked

    if not trained_masked(meta):
        return {}
    trained = to_dict(from_dict(SafetyParams, meta["env_config"].get("safety", {})))  # absent: the defaults
    here = to_dict(config.safety)
    return {
        name: (trained[name], here[name])
        for name in trained
        if name != "mode" and trained[name] != here[name]
    }


def warn_other_safety(store: PolicyStore, level: int, config: EnvConfig) -> None:
    """Warn when a masked level is evaluated with other safety settings than it was trained with:
    its mask is the env's (``config.safety``), not the one it learned under."""
    differ = other_safety(store.metadata(level), config)
    if differ:
        import warnings

        warnings.warn(
            f"level {level} of {store.root} was trained with "
            + ", ".join(f"safety.{k}={a}" for k, (a, _) in differ.items())
            + "; it is evaluated here with "
            + ", ".join(f"safety.{k}={b}" for k, (_, b) in differ.items())
            + " ("
            + " ".join(f"--set safety.{k}={a}" for k, (a, _) in differ.items())
            + " evaluates it with its own)",
            stacklevel=3,
        )


# ------------------------------------------------------------------------ the worker


class EpisodeWorker:
    """One worker's env: built for a spec on first use, kept for the spec's later chunks."""

    def __init__(self):
        import torch

        torch.set_num_threads(1)
        self.key = self.env = self.controller = self.store_dir = None

    def run(
        self, spec: EpisodeBatchSpec, seeds: Sequence[int], play: Callable[[Any, Any, int], Any] = run_episode
    ) -> tuple[str, list, float]:
        """``play(env, controller, seed)`` for each seed of ``spec`` (in order; by default one
        :class:`EpisodeResult` per episode), and the worker's wall time (s) for them.  ``play``
        is a module-level function, so that it travels to processes and Ray actors by name."""
        t0 = time.perf_counter()
        env, controller = self.env_and_controller(spec)
        out = [play(env, controller, seed) for seed in seeds]
        return spec.name, out, time.perf_counter() - t0

    def env_and_controller(self, spec: EpisodeBatchSpec):
        """The worker's env and ego controller for ``spec`` (built on first use), to play episodes by hand."""
        if (spec.env_key, spec.recording) != self.key:
            self._build(spec)
        return self.env, self.controller

    def _build(self, spec: EpisodeBatchSpec) -> None:
        from levelk_sumo.agents.store import load_background_policies
        from levelk_sumo.envs.merge_env import LevelKMergeEnv

        self.close()
        self.store_dir = tempfile.mkdtemp(prefix="levelk_worker_store_")
        for level, model, meta in spec.policies:  # a private copy: no shared file system needed on a cluster
            folder = Path(self.store_dir) / f"level{level}"
            folder.mkdir()
            (folder / "model.zip").write_bytes(model)
            (folder / "metadata.json").write_bytes(meta)
        # the spec's own scenario files (no shared file system needed), else the shipped ones, whatever
        # LEVELK_SUMO_SCENARIOS says here
        scenario_dir = shipped_scenario_root()
        if spec.scenario is not None:
            scenario_dir = write_scenario(
                spec.config.scenario, spec.scenario[1], Path(self.store_dir) / "scenarios"
            )
        self.env = LevelKMergeEnv(
            spec.config,
            background_policies=load_background_policies(spec.config, self.store_dir),
            scenario_dir=scenario_dir,
        )
        if spec.recording is not None:
            from levelk_sumo.envs.recording import RecordEpisode

            rec = spec.recording
            self.env = RecordEpisode(self.env, rec.out_dir, save_every=rec.save_every, save_on=rec.save_on)
        if spec.agent is not None:  # an outside agent (checked where the spec was built)
            self.controller = load_outside_agent(*spec.agent, self.env.unwrapped.observation_space.shape[0])
        elif spec.policy > 0 and spec.ego_policy is not None:  # the ego's policy from its own store
            folder = Path(self.store_dir) / "ego" / f"level{spec.policy}"
            folder.mkdir(parents=True)
            (folder / "model.zip").write_bytes(spec.ego_policy[0])
            (folder / "metadata.json").write_bytes(spec.ego_policy[1])
            self.controller = PolicyStore(folder.parent).load(
                spec.policy, expect_task=task_of_level(spec.policy)
            )
        elif spec.policy > 0:
            self.controller = PolicyStore(self.store_dir).load(
                spec.policy, expect_task=task_of_level(spec.policy)
            )
        else:
            self.controller = lambda _obs: 0  # the rule-based ego ignores actions
        self.key = (spec.env_key, spec.recording)

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
        if self.store_dir:
            shutil.rmtree(self.store_dir, ignore_errors=True)
        self.key = self.env = self.controller = self.store_dir = None


_worker: EpisodeWorker | None = None


def _pool_init(warm: EpisodeBatchSpec | None = None, barrier=None) -> None:
    global _worker
    from multiprocessing.util import Finalize

    _worker = EpisodeWorker()
    Finalize(
        _worker, _worker.close, exitpriority=10
    )  # on the worker's normal exit: close SUMO, remove its files
    if warm is not None:  # one discarded episode: env built, SUMO started, kernels loaded
        _worker.run(warm, [warm.first_seed])
    if barrier is not None:
        barrier.wait()


def _pool_run(task: tuple) -> tuple[str, list, float]:
    """``(spec, seeds)`` or ``(spec, seeds, play)`` on this process's worker."""
    return _worker.run(*task)


# ------------------------------------------------------------------------ backends


class LocalBackend:
    """``workers`` spawned processes (default: all cores); 1 worker runs in this process unless ``in_process=False``.

    With ``warm`` (a spec), every worker first runs one discarded episode of it, and ``started``
    is when all are warm (for timing without start-up).
    """

    def __init__(
        self, workers: int | None = None, in_process: bool | None = None, warm: EpisodeBatchSpec | None = None
    ):
        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers}")
        self.in_process = self.workers == 1 if in_process is None else in_process
        self.warm, self.started = warm, None
        self.label = f"local, {self.workers} worker process{'es' if self.workers > 1 else ''}"

    def map(self, tasks: list) -> Iterator[tuple[str, list, float]]:
        if self.in_process:
            worker = EpisodeWorker()
            try:
                if self.warm is not None:
                    worker.run(self.warm, [self.warm.first_seed])
                self.started = time.perf_counter()
                for task in tasks:
                    yield worker.run(*task)
            finally:
                worker.close()
            return
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        barrier = ctx.Barrier(self.workers + 1) if self.warm is not None else None
        with ctx.Pool(self.workers, initializer=_pool_init, initargs=(self.warm, barrier)) as pool:
            if barrier is not None:
                barrier.wait(timeout=600)
            self.started = time.perf_counter()
            yield from pool.imap_unordered(_pool_run, tasks, chunksize=1)
            pool.close()
            pool.join()

    def close(self) -> None:
        pass


def import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "a Ray cluster was asked for (--ray-address or RAY_ADDRESS) but ray is not installed; "
            'install it with pip install -e ".[ray]"'
        ) from None
    return ray


class RayBackend:
    """One Ray actor per worker (default: the cluster's CPUs), each owning one env.

    ``address`` goes to ``ray.init`` ("auto", "ray://host:10001", "local", or None to read
    RAY_ADDRESS); an already initialised Ray is used as it is.  Cluster nodes need this
    package installed; policies travel inside the tasks.
    """

    def __init__(self, address: str | None = None, workers: int | None = None):
        ray = import_ray()
        self.ray, self.owns = ray, not ray.is_initialized()
        if self.owns:
            ray.init(
                address=address,
                log_to_driver=False,
                **({"include_dashboard": False} if address == "local" else {}),
            )
        self.workers = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        actor = ray.remote(num_cpus=1)(EpisodeWorker)
        self.actors = [actor.remote() for _ in range(self.workers)]
        self.label = f"ray, {self.workers} actors"

    def map(self, tasks: list) -> Iterator[tuple[str, list, float]]:
        from ray.util import ActorPool

        if any(task[0].recording is not None for task in tasks):
            raise ConfigError(
                "recording episodes writes files on the worker's machine: use local workers for it"
            )
        yield from ActorPool(self.actors).map_unordered(lambda actor, task: actor.run.remote(*task), tasks)

    def close(self) -> None:
        try:
            self.ray.get([actor.close.remote() for actor in self.actors], timeout=60)
        except Exception:  # noqa: BLE001 - a dead actor has nothing left to close
            pass
        for actor in self.actors:
            self.ray.kill(actor)
        if self.owns:
            self.ray.shutdown()


def make_backend(workers: int | None = None, ray_address: str | None = None):
    """Ray when an address is given (argument or RAY_ADDRESS), else local processes."""
    address = ray_address or os.environ.get("RAY_ADDRESS")
    return RayBackend(address, workers) if address else LocalBackend(workers)


# ------------------------------------------------------------------------ running specs


def spec_file(out: Path, spec: EpisodeBatchSpec) -> Path:
    return out / "cells" / f"{spec.name}-{spec.key}.json"


def read_batch(path: Path) -> dict[str, Any] | None:
    """The record of a finished spec at ``path`` (:func:`batch_record`), brought to the current schema; None
    if there is none, or if it is stale (it lacks what the current schema counts: it is computed again)."""
    if not path.is_file():
        return None
    try:
        return read_record(path, "batch")
    except StaleRecordError:
        return None


def reuse_records(specs: list[EpisodeBatchSpec], source: Path, out: Path) -> list[str]:
    """Copy into ``out/cells`` the records of ``specs`` that ``source/cells`` holds (and that are not stale)
    and ``out`` lacks: the same spec (config, policies, seeds) under the same key, so the same episodes.
    Returns the names of the specs copied."""
    copied = []
    for spec in specs:
        src, dst = spec_file(source, spec), spec_file(out, spec)
        if not dst.is_file() and read_batch(src) is not None:
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
            copied.append(spec.name)
    return copied


def cells_by_key(folders: Sequence[Path]) -> dict[str, list[Path]]:
    """Every cell file under ``folders`` (``**/cells/<name>-<key>.json``), by its key."""
    index: dict[str, list[Path]] = {}
    for folder in folders:
        for path in sorted(Path(folder).glob("**/cells/*-*.json")):
            index.setdefault(path.stem.rsplit("-", 1)[1], []).append(path)
    return index


def reuse_by_key(specs: list[EpisodeBatchSpec], index: dict[str, list[Path]], out: Path) -> list[str]:
    """Write into ``out/cells``, under each spec's own name and label, the records of ``specs`` that ``out``
    lacks and ``index`` (:func:`cells_by_key`) holds under the same key: the same config, policies and
    episodes, whichever cell of whichever command computed them.  Only a record of the current schema
    whose every episode has its fault class is taken (older code's records are not).  Returns the names
    of the specs written."""
    copied = []
    for spec in specs:
        dst = spec_file(out, spec)
        if read_batch(dst) is not None:
            continue
        for src in index.get(spec.key, []):
            record = read_batch(src)
            if record is None or record.get("key") != spec.key:
                continue
            if not faults_recorded(episode_results(record)):
                continue
            write_record(dst, {**record, "label": spec.label})
            copied.append(spec.name)
            break
    return copied


def batch_record(spec: EpisodeBatchSpec, results: list[EpisodeResult], worker_time: float) -> dict[str, Any]:
    """Summary of a finished spec, with every episode's result in seed order."""
    results = sorted(results, key=lambda r: r.seed)
    return {
        "policy": spec.policy,
        "label": spec.label,
        "first_seed": spec.first_seed,
        "key": spec.key,
        **summarise(results),
        "worker_time_s": round(worker_time, 2),
        "results": [dataclasses.asdict(r) for r in results],
    }


def cell_summary(record: dict[str, Any], drop: tuple[str, ...] = ()) -> dict[str, Any]:
    """A batch record (:func:`batch_record`) without its per-episode ``results`` (and the keys ``drop``): what a
    table's cell keeps; the episodes stay in the cells folder."""
    return {k: v for k, v in record.items() if k != "results" and k not in drop}


def episode_results(record: dict[str, Any]) -> list[EpisodeResult]:
    """The episodes of a record of the current schema (:func:`batch_record`, :func:`read_batch`)."""
    return [EpisodeResult(**r) for r in record["results"]]


def chunk_size(episodes: int, workers: int) -> int:
    """Seeds per task: about four tasks per worker (so they finish together), at most 20 (progress)."""
    return max(1, min(20, math.ceil(episodes / (4 * workers))))


def seed_chunks(
    spec: EpisodeBatchSpec, size: int, play: Callable[[Any, Any, int], Any] | None = None
) -> list[tuple]:
    """The tasks of one spec for :meth:`EpisodeWorker.run`: its seeds in order, ``size`` per task,
    each ``(spec, seeds)``, or ``(spec, seeds, play)`` with a ``play`` function."""
    seeds = list(spec.seeds)
    with_play = () if play is None else (play,)
    return [(spec, seeds[i : i + size], *with_play) for i in range(0, len(seeds), size)]


def run_specs(
    specs: list[EpisodeBatchSpec],
    backend,
    out: Path | None = None,
    progress: bool = True,
    chunk: int | None = None,
    description: str | None = None,
) -> tuple[dict[str, dict], list[str]]:
    """Records of every spec (finished ones read from ``out/cells``), and the names of the specs computed now."""
    records, pending, stale = {}, [], []
    for spec in specs:
        path = spec_file(out, spec) if out is not None else None
        record = read_batch(path) if path is not None else None
        if record is not None:
            records[spec.name] = record
        else:
            pending.append(spec)
            stale += [spec.name] if path is not None and path.is_file() else []
    if stale and progress:
        print(
            f"{len(stale)} cell(s) in {out / 'cells'} lack what the current schema counts: computed again "
            f"({', '.join(stale)})"
        )
    if not pending:
        return records, []
    tasks = []
    for spec in pending:  # chunks of seeds, spec after spec: a worker rebuilds its env only between specs
        tasks += seed_chunks(spec, chunk or chunk_size(spec.episodes, backend.workers))
    by_name = {spec.name: spec for spec in pending}
    done: dict[str, list[EpisodeResult]] = {name: [] for name in by_name}
    worker_time = dict.fromkeys(by_name, 0.0)
    bar = (
        _progress(sum(s.episodes for s in pending), f"{description or 'episodes'} ({backend.label})")
        if progress
        else None
    )
    try:
        for name, results, seconds in backend.map(tasks):
            done[name] += results
            worker_time[name] += seconds
            if bar:
                bar.update(len(results))
            if (
                len(done[name]) == by_name[name].episodes
            ):  # finished: on disk at once, kept if interrupted later
                records[name] = batch_record(by_name[name], done[name], worker_time[name])
                if out is not None:
                    write_record(spec_file(out, by_name[name]), records[name], indent=None)
    finally:
        if bar:
            bar.close()
    return records, [s.name for s in pending]


def map_episodes(
    spec: EpisodeBatchSpec,
    play: Callable[[Any, Any, int], Any],
    backend,
    progress: bool = True,
    description: str | None = None,
) -> list:
    """``play(env, controller, seed)`` for every seed of ``spec`` on the backend's workers (processes
    or Ray actors), for what an :class:`EpisodeResult` does not hold (e.g. every decision of a
    collision episode).  The values come back in the order their chunks finish: let each carry its
    seed.  Nothing is cached; the backend is closed afterwards."""
    values: list = []
    bar = None
    try:
        if spec.recording is not None:
            raise ConfigError(
                "map_episodes plays episodes without recording them: record with record_episodes"
            )
        tasks = seed_chunks(spec, chunk_size(spec.episodes, backend.workers), play)
        bar = _progress(spec.episodes, f"{description or spec.label} ({backend.label})") if progress else None
        for _name, part, _seconds in backend.map(tasks):
            values += part
            if bar:
                bar.update(len(part))
    finally:
        if bar:
            bar.close()
        backend.close()
    return values


def run_spec(
    spec: EpisodeBatchSpec,
    backend,
    progress: bool = True,
    description: str | None = None,
    out: Path | None = None,
) -> list[EpisodeResult]:
    """The episodes of one spec, in seed order (with ``out``: its record kept in, or read back from,
    ``out/cells``); the backend is closed afterwards."""
    try:
        records, _ = run_specs([spec], backend, out, progress=progress, description=description or spec.label)
    finally:
        backend.close()
    return episode_results(records[spec.name])


def record_episodes(
    spec: EpisodeBatchSpec, seeds: Sequence[int], recording: RecordingTarget, backend
) -> list[EpisodeResult]:
    """Run again and record the episodes of ``spec`` with the given seeds, into
    ``recording.out_dir/seed_<seed>/``; their results in the order of ``seeds``.

    Episodes are deterministic given the seed and the policy: a re-run that ends otherwise
    than the first run is warned about.
    """
    specs = [
        dataclasses.replace(
            spec, label=f"{spec.label}_seed{seed}", first_seed=int(seed), episodes=1, recording=recording
        )
        for seed in seeds
    ]
    if not specs:
        return []
    try:
        records, _ = run_specs(specs, backend, progress=False)
    finally:
        backend.close()
    return [episode_results(records[s.name])[0] for s in specs]


def _progress(total: int, description: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=description, unit="ep", dynamic_ncols=True)
