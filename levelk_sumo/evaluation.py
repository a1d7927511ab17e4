"""Run seeded episodes in worker processes and summarise their outcomes.

Episode ``i`` of a run is reset with seed ``base_seed + i``, so results do not depend on
how many workers ran them.  libsumo allows one simulation per process: each worker owns
one env.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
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


def _run_one(seed: int) -> EpisodeResult:
    env, controller = _worker_env, _worker_controller
    obs, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(controller(obs))
        total += reward
        steps += 1
        if terminated or truncated:
            return EpisodeResult(seed=seed, outcome=info["outcome"], steps=steps, time=info["time"], reward=total)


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
) -> list[EpisodeResult]:
    """Run one episode per seed, in ``workers`` processes (default: all cores), in seed order.

    Learned background levels of the config's population are loaded from the policy store
    ``store_root`` (default ``policies/``) in each worker.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ConfigError("no episodes to run (episodes must be >= 1)")
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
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
    return results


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
