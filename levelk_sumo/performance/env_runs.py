"""Timed runs of the env for the benchmarks: decisions/s with seeded random ego actions, and the
same run with every SUMO call recorded beside the replay of those calls alone (the SUMO limit)."""

from __future__ import annotations

import time

import numpy as np

from levelk_sumo.config import EnvConfig


def measure_env(
    config: EnvConfig,
    n_decisions: int,
    seed: int = 0,
    bridge_wrapper=None,
    background_policies=None,
    sumo_sync: str = "on_demand",
) -> dict:
    """Decisions/s of the env (resets included) with seeded random ego actions, and the wall time
    (s) its safety-layer mask calls took (``mask_s``; 0 when nothing is masked).  ``sumo_sync``:
    the env's (``always``: paper traffic pushed into SUMO every step, as a window or a recording has it)."""
    from levelk_sumo.envs.merge_env import LevelKMergeEnv

    env = LevelKMergeEnv(
        config, bridge_wrapper=bridge_wrapper, background_policies=background_policies, sumo_sync=sumo_sync
    )
    rng = np.random.default_rng(seed)
    mask_time = [0.0]
    compute_masks = env.compute_masks

    def timed_compute_masks(cars):
        t = time.perf_counter()
        try:
            return compute_masks(cars)
        finally:
            mask_time[0] += time.perf_counter() - t

    env.compute_masks = timed_compute_masks  # the ego's and the learned cars' masks both go through it
    try:
        env.reset(seed=seed)
        actions = rng.integers(0, env.action_space.n, size=n_decisions)
        episodes = 0
        t0, c0 = time.perf_counter(), time.process_time()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(int(a))
            if terminated or truncated:
                env.reset()
                episodes += 1
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        sumocfg = env.files.sumocfg
    finally:
        env.close()
    return {
        "decisions_per_s": n_decisions / wall,
        "wall_s": wall,
        "cpu_s": cpu,
        "episodes": episodes,
        "sumocfg": str(sumocfg),
        "mask_s": mask_time[0],
    }


def env_and_limit(config: EnvConfig, n_decisions: int, seed: int, on_recorder=None) -> tuple[dict, dict]:
    """The env's run with every SUMO call recorded, and the replay of those calls alone (``on_recorder``:
    handed the recorder, for replays of one's own)."""
    from levelk_sumo.performance.sumo_limit import BridgeRecorder, replay_sumo_work

    recorders: list[BridgeRecorder] = []

    def record(bridge):
        recorders.append(BridgeRecorder(bridge))
        return recorders[-1]

    env = measure_env(config, n_decisions, seed=seed, bridge_wrapper=record, sumo_sync="always")
    limit = replay_sumo_work(
        env["sumocfg"], recorders[0].calls, seed=seed, bridge_options=recorders[0].bridge_options
    )
    if on_recorder is not None:
        on_recorder(recorders[0])
    return env, dict(limit, sumocfg=env["sumocfg"])
