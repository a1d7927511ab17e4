"""Run seeded episodes in worker processes and summarise their outcomes.

Episode ``i`` of a run is reset with seed ``base_seed + i``, so results do not depend on
how many workers ran them.  libsumo allows one simulation per process: each worker owns
one env.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import warnings
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from levelk_sumo.config import EnvConfig
from levelk_sumo.errors import ConfigError

OUTCOMES = ("success", "collision", "timeout")
Z_95 = 1.959963984540054


@dataclass(frozen=True)
class EpisodeResult:
    seed: int
    outcome: str
    steps: int  # decisions
    time: float  # simulated s
    reward: float


def wilson_interval(k: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """95 % Wilson score interval of a rate k/n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarise(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Rates of each outcome with 95 % Wilson intervals, and mean episode figures."""
    n = len(results)
    out: dict[str, Any] = {"episodes": n}
    for name in OUTCOMES:
        k = sum(r.outcome == name for r in results)
        lo, hi = wilson_interval(k, n)
        out[name] = {"count": k, "rate": k / n if n else 0.0, "ci95": [lo, hi]}
    out["mean_reward"] = float(np.mean([r.reward for r in results])) if n else 0.0
    out["mean_time"] = float(np.mean([r.time for r in results])) if n else 0.0
    return out


# An ego controller: built once per worker from the env, maps the ego observation to an action.
EgoController = Callable[[np.ndarray], int]
ControllerFactory = Callable[[Any], EgoController]


def rule_based_ego(config: EnvConfig) -> EnvConfig:
    """The config whose ego is driven by the level-0 rule-based driver (actions ignored)."""
    return dataclasses.replace(config, ego_driver="level0")


def _constant_action(_env) -> EgoController:
    return lambda _obs: 0


_worker_env = None
_worker_controller: EgoController | None = None


def _init_worker(config: EnvConfig, factory: ControllerFactory, torch_threads: int, store_root: str | None = None) -> None:
    global _worker_env, _worker_controller
    import torch

    torch.set_num_threads(torch_threads)
    from levelk_sumo.env import LevelKMergeEnv
    from levelk_sumo.training import load_background_policies

    _worker_env = LevelKMergeEnv(config, background_policies=load_background_policies(config, store_root))
    _worker_controller = factory(_worker_env)


def run_episode(env, controller: EgoController, seed: int) -> EpisodeResult:
    """One episode of ``env`` reset with ``seed``, the ego driven by ``controller``."""
    obs, info = env.reset(seed=int(seed))
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(controller(obs))
        total += reward
        steps += 1
        if terminated or truncated:
            return EpisodeResult(seed=int(seed), outcome=info["outcome"], steps=steps, time=info["time"], reward=total)


def _run_one(seed: int) -> EpisodeResult:
    return run_episode(_worker_env, _worker_controller, seed)


def _validate_in_parent(config: EnvConfig, store_root: str | None) -> None:
    """Build (without starting SUMO) what each worker will build, so errors surface once, by name."""
    from levelk_sumo.env import LevelKMergeEnv
    from levelk_sumo.training import load_background_policies

    LevelKMergeEnv(config, background_policies=load_background_policies(config, store_root)).close()


def _close_worker() -> None:
    global _worker_env
    if _worker_env is not None:
        _worker_env.close()
        _worker_env = None


def run_episodes(
    config: EnvConfig,
    seeds: Iterable[int],
    workers: int | None = None,
    controller_factory: ControllerFactory | None = None,
    progress: bool = True,
    description: str = "episodes",
    store_root: str | None = None,
    record_dir: str | os.PathLike | None = None,
    record_outcomes: Sequence[str] = ("collision",),
) -> list[EpisodeResult]:
    """Run one episode per seed, in ``workers`` processes (default: all cores), in seed order.

    With ``record_dir``, the episodes ending in one of ``record_outcomes`` are re-run with
    :class:`~levelk_sumo.recording.RecordEpisode` into ``record_dir/seed_<seed>/`` (episodes
    are deterministic given the seed and the controller), for ``replay``.

    Learned background levels of the config's population are loaded from the policy store
    ``store_root`` (default ``policies/``) in each worker.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ConfigError("no episodes to run (episodes must be >= 1)")
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    _validate_in_parent(config, store_root)  # a bad config or a missing policy fails here, not in every worker
    factory = controller_factory or _constant_action
    bar = _progress(len(seeds), description) if progress else None
    results: list[EpisodeResult] = []
    if workers == 1:
        _init_worker(config, factory, 1, store_root)
        try:
            for seed in seeds:
                results.append(_run_one(seed))
                if bar:
                    bar.update(1)
        finally:
            _close_worker()
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(workers, initializer=_init_worker, initargs=(config, factory, 1, store_root)) as pool:
            for result in pool.imap(_run_one, seeds, chunksize=max(1, len(seeds) // (workers * 8))):
                results.append(result)
                if bar:
                    bar.update(1)
    if bar:
        bar.close()
    if record_dir is not None:
        chosen = [r for r in results if r.outcome in tuple(record_outcomes)]
        again = record_episodes(config, [r.seed for r in chosen], record_dir, controller_factory, workers, store_root)
        for first, rerun in zip(chosen, again):
            if rerun.outcome != first.outcome or rerun.steps != first.steps:
                warnings.warn(f"seed {first.seed} re-ran as {rerun.outcome} after {rerun.steps} decisions, "
                              f"not {first.outcome} after {first.steps}: the controller is not deterministic")
    return results


def _init_recording_worker(config: EnvConfig, factory: ControllerFactory, store_root: str | None,
                           record_dir: str, record_kwargs: dict) -> None:
    global _worker_env
    from levelk_sumo.recording import RecordEpisode

    _init_worker(config, factory, 1, store_root)
    _worker_env = RecordEpisode(_worker_env, record_dir, **record_kwargs)


def record_episodes(
    config: EnvConfig,
    seeds: Iterable[int],
    record_dir: str | os.PathLike,
    controller_factory: ControllerFactory | None = None,
    workers: int | None = None,
    store_root: str | None = None,
    save_every: int | None = 10,
    save_on: Sequence[str] = ("start", "collision", "end"),
) -> list[EpisodeResult]:
    """Run and record one episode per seed into ``record_dir/seed_<seed>/`` (moments every
    ``save_every`` decisions and at ``save_on``); returns their results in seed order."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        return []
    args = (config, controller_factory or _constant_action, store_root, str(record_dir),
            {"save_every": save_every, "save_on": tuple(save_on)})
    workers = min(workers or os.cpu_count() or 1, len(seeds))
    if workers == 1:
        _init_recording_worker(*args)
        try:
            return [_run_one(seed) for seed in seeds]
        finally:
            _close_worker()
    with mp.get_context("spawn").Pool(workers, initializer=_init_recording_worker, initargs=args) as pool:
        return pool.map(_run_one, seeds, chunksize=1)


def _progress(total: int, description: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=description, unit="ep", dynamic_ncols=True)


def format_summary(summary: dict[str, Any]) -> str:
    """One line per outcome: rate and 95 % interval."""
    lines = [f"episodes: {summary['episodes']}"]
    for name in OUTCOMES:
        s = summary[name]
        lines.append(f"{name:>9}: {100 * s['rate']:5.1f} %  (95 % CI {100 * s['ci95'][0]:.1f}-{100 * s['ci95'][1]:.1f} %, n={s['count']})")
    return "\n".join(lines)
