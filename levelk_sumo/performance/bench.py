"""``make bench``: the env's decisions/s beside the SUMO limit of the very same work, and more.

One round: run the env (50 level-0 cars, seeded random ego actions, resets included)
while recording every call it makes to SUMO; replay exactly those calls on a fresh SUMO
with nothing else computed (the SUMO limit of the same cars and poses); run the level-5
environment (cars of levels 0..5, learned ones driven by one stacked forward pass); and the
same pair for the SUMO-traffic env (``traffic: sumo``: SUMO drives the 50 level-0 cars; its
limit replays the env's vehicle types, cars, moveToXY calls and ghosts, so SUMO steps the same
traffic with nothing else computed); and the first pair again with the safety layer: the level-0
env computing the ego's mask before every decision (``safety.mode: mask``; the same episodes, the
mask changes no motion), and the level-5 env with every learned car masked (one vectorised mask
call for all of them per decision); and the level-0 env with the ego's fail-safe shield
(``safety.mode: shield``, :func:`measure_shield`: its checks before every decision and at every step,
timed; the shield changes the ego's motion, so its episodes are not the same).  After one short
unreported warm-up round, rounds are interleaved and medians reported, since the machine is shared
and noisy.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from levelk_sumo.config import EnvConfig
from levelk_sumo.performance.env_runs import env_and_limit, measure_env

__all__ = [
    "env_and_limit",
    "format_bench",
    "level5_policies",
    "measure_env",
    "measure_kernel_limit",
    "measure_shield",
    "run_bench",
    "training_budget",
    "with_mask",
    "with_shield",
]


def measure_kernel_limit(config: EnvConfig, n_decisions: int, seed: int) -> dict:
    """Decisions/s of the project's compiled step alone (:func:`~levelk_sumo.sim.physics.advance_scene`,
    ``decision_period`` steps a decision) for the cars of the episode ``seed``, with no env around
    it: each 40 s of simulated time the scene starts again from its spawn."""
    from levelk_sumo.envs.merge_env import LevelKMergeEnv
    from levelk_sumo.sim.physics import CarArrays, DriverArrays, advance_scene, new_yield_state

    env = LevelKMergeEnv(config)
    env.reset(seed=seed)
    start, n = env.state.copy(), len(env.state.x)
    rng = np.random.default_rng(seed)
    steps = n_decisions * config.decision_period
    restart = int(round(40.0 / config.sim_step))
    draws = rng.random((restart, n)) < env.cooperation
    idm, lanes_table, params = env.idm.as_tuple(), env._lane_table, env._step_params
    movable, eta = env.movable, env.eta_percept
    elapsed = 0.0
    done = 0
    while done < steps:
        s = start.copy()
        cars = CarArrays(
            s.x, s.y, s.vx, s.vy, s.heading, s.steering, env.lanes.copy(), env.target_lanes.copy()
        )
        intruder, kept = new_yield_state(n)
        chunk = min(restart, steps - done)
        t0 = time.perf_counter()
        for k in range(chunk):
            advance_scene(
                cars,
                idm,
                DriverArrays(eta, movable, draws[k], intruder, kept, env.guarded),
                lanes_table,
                params,
            )
        elapsed += time.perf_counter() - t0
        done += chunk
    env.close()
    return {"decisions_per_s": n_decisions / elapsed, "us_per_step": 1e6 * elapsed / steps, "n_cars": n}


def bench_round(
    config: EnvConfig,
    level5: EnvConfig,
    policies: dict,
    n_decisions: int,
    seed: int,
    sumo_traffic: bool = True,
) -> dict[str, Any]:
    synced, limit = env_and_limit(config, n_decisions, seed)
    env = measure_env(config, n_decisions, seed=seed)  # on demand: nothing reads SUMO, so it is never started
    kernel = measure_kernel_limit(config, n_decisions, seed)
    l5 = measure_env(level5, n_decisions, seed=seed, background_policies=policies)
    masked = measure_env(with_mask(config), n_decisions, seed=seed)
    l5_masked = measure_env(
        level5,
        n_decisions,
        seed=seed,
        background_policies={lv: dataclasses.replace(p, masked=True) for lv, p in policies.items()},
    )
    shielded = measure_shield(config, n_decisions, seed)
    out = {
        "env_decisions_per_s": env["decisions_per_s"],
        "synced_decisions_per_s": synced["decisions_per_s"],
        "on_demand_to_synced": env["decisions_per_s"] / synced["decisions_per_s"],
        "kernel_decisions_per_s": kernel["decisions_per_s"],
        "kernel_us_per_step": kernel["us_per_step"],
        "kernel_share": env["decisions_per_s"] / kernel["decisions_per_s"],
        "limit_decisions_per_s": n_decisions / limit["wall_s"],  # the same decisions, SUMO work only
        "steps": limit["n_steps"],
        "resets": env["episodes"],
        "ratio": limit["wall_s"] / synced["wall_s"],  # the synced env against SUMO replaying its calls
        "level5_decisions_per_s": l5["decisions_per_s"],
        "level5_ratio": l5["decisions_per_s"] / env["decisions_per_s"],
        "masked_decisions_per_s": masked["decisions_per_s"],
        "mask_ratio": masked["decisions_per_s"] / env["decisions_per_s"],
        "level5_masked_decisions_per_s": l5_masked["decisions_per_s"],
        "level5_mask_ratio": l5_masked["decisions_per_s"] / l5["decisions_per_s"],
        # the mask's own time, timed around each call: per decision (µs) and its share of the run
        "mask_us_per_decision": 1e6 * masked["mask_s"] / n_decisions,
        "mask_share": masked["mask_s"] / masked["wall_s"],
        "level5_mask_us_per_decision": 1e6 * l5_masked["mask_s"] / n_decisions,
        "level5_mask_share": l5_masked["mask_s"] / l5_masked["wall_s"],
        # the fail-safe shield: the env's rate with it, and its own time per decision (µs) and share
        "shield_decisions_per_s": shielded["decisions_per_s"],
        "shield_ratio": shielded["decisions_per_s"] / env["decisions_per_s"],
        "shield_us_per_decision": shielded["shield_us_per_decision"],
        "shield_share": shielded["shield_share"],
    }
    if sumo_traffic:
        sumo_env, sumo_limit = env_and_limit(dataclasses.replace(config, traffic="sumo"), n_decisions, seed)
        out.update(
            {
                "sumo_env_decisions_per_s": sumo_env["decisions_per_s"],
                "sumo_limit_decisions_per_s": n_decisions / sumo_limit["wall_s"],
                "sumo_ratio": sumo_limit["wall_s"] / sumo_env["wall_s"],
                "sumo_ratio_cpu": sumo_limit["cpu_s"]
                / sumo_env["cpu_s"],  # libsumo runs in the process: its CPU time
                "sumo_to_paper": sumo_env["decisions_per_s"] / env["decisions_per_s"],
                "sumo_resets": sumo_env["episodes"],
            }
        )
    return out


def with_mask(config: EnvConfig) -> EnvConfig:
    """The config whose env computes the ego's safety mask before every decision."""
    return dataclasses.replace(config, safety=dataclasses.replace(config.safety, mode="mask"))


def with_shield(config: EnvConfig) -> EnvConfig:
    """The config whose env shields the ego (``safety.mode: shield``)."""
    return dataclasses.replace(config, safety=dataclasses.replace(config.safety, mode="shield"))


@contextmanager
def _timed_shield(total: list[float]):
    """Add the wall time (s) of every check of the ego's shield to ``total[0]`` while active."""
    from levelk_sumo.envs.shield import EgoShield

    originals = {name: getattr(EgoShield, name) for name in ("verify", "after_kernel_step", "reset")}

    def timed(method):
        def run(self, *args):
            t = time.perf_counter()
            try:
                return method(self, *args)
            finally:
                total[0] += time.perf_counter() - t

        return run

    try:
        for name, method in originals.items():
            setattr(EgoShield, name, timed(method))
        yield
    finally:
        for name, method in originals.items():
            setattr(EgoShield, name, method)


def measure_shield(config: EnvConfig, n_decisions: int, seed: int = 0) -> dict[str, Any]:
    """:func:`measure_env` of the env with the ego's fail-safe shield, and the shield's own time: its
    checks before each decision, after each step and at each reset, per decision (µs) and as a share
    of the run."""
    total = [0.0]
    with _timed_shield(total):
        run = measure_env(with_shield(config), n_decisions, seed=seed)
    return {
        **run,
        "shield_s": total[0],
        "shield_us_per_decision": 1e6 * total[0] / n_decisions,
        "shield_share": total[0] / run["wall_s"],
    }


def level5_policies(level5: EnvConfig, store_root: str | Path | None) -> tuple[dict[int, Any], list[int]]:
    """The frozen policies the level-5 environment draws: the store's shipped ones, and untrained
    networks of the same shape for levels it does not hold.  Returns them and the shipped levels."""
    from levelk_sumo.agents.store import PolicyStore
    from levelk_sumo.performance.training_bench import stand_in_policies
    from levelk_sumo.rules import task_of_level

    policies = stand_in_policies(level5)
    store = PolicyStore(store_root) if store_root is not None else None
    shipped = [lv for lv in sorted(policies) if store is not None and store.has(lv)]
    for level in shipped:
        policies[level] = store.load(level, expect_task=task_of_level(level))
    return policies, shipped


def run_bench(
    config: EnvConfig,
    n_decisions: int = 2000,
    rounds: int = 3,
    seed: int = 0,
    training: bool = True,
    train_envs: int = 2,
    store_root: str | Path | None = None,
    sumo_traffic: bool = True,
    training_rounds: int = 3,
) -> dict[str, Any]:
    """Decisions/s of the level-0 env, its SUMO limit and the level-5 env (with the policies of
    ``store_root`` where it has them), of the SUMO-traffic env and its SUMO limit (unless
    ``sumo_traffic`` is False), and optionally the training throughput in env steps/s."""
    import torch

    from levelk_sumo.performance.sumo_limit import measure_sumo_limit
    from levelk_sumo.performance.training_bench import measure_training_throughput
    from levelk_sumo.rules import curriculum_population

    torch.set_num_threads(1)  # one env per process, as in training and evaluation workers
    level5 = dataclasses.replace(config, population=curriculum_population(6))
    policies, shipped = level5_policies(level5, store_root)
    config = dataclasses.replace(
        config, traffic="paper"
    )  # the paper-traffic env; the SUMO-traffic one beside it
    # a short unreported round first: the first env of a process pays for numba's cache loads and
    # torch's first passes, which otherwise land in round 1's env alone and skew its ratios
    bench_round(config, level5, policies, min(100, n_decisions), seed, sumo_traffic)
    per_round = [
        bench_round(config, level5, policies, n_decisions, seed, sumo_traffic) for _ in range(rounds)
    ]
    median = {k: statistics.median(r[k] for r in per_round) for k in per_round[0]}
    n_cars = config.scene.n_cars[0]
    result: dict[str, Any] = {
        "n_cars": n_cars,
        "decisions": n_decisions,
        "decision_period": config.decision_period,
        "rounds": per_round,
        "median": median,
        "levels_learned_in_level5": sorted(policies),
        "levels_shipped_in_level5": shipped,
        "synthetic_jam": measure_sumo_limit(n_cars=n_cars, n_steps=2000, seed=seed),
        "lateral_resolution": config.sumo.lateral_resolution,
    }
    if sumo_traffic:
        from levelk_sumo.performance.sumo_step import profile_sumo_step

        result["sumo_step"] = profile_sumo_step(config, n_decisions, seed)
    if training:  # today's path (every pose pushed into SUMO) and the new one, interleaved
        today, new = [], []
        for _ in range(training_rounds):
            today.append(measure_training_throughput(n_envs=train_envs, sumo_sync="always"))
            new.append(measure_training_throughput(n_envs=train_envs))
        result["training_synced"] = _median_run(today)
        result["training"] = _median_run(new)
        result["training_ratios"] = [n["steps_per_s"] / t["steps_per_s"] for t, n in zip(today, new)]
        result["training_ratio"] = statistics.median(result["training_ratios"])
        if "synced_decisions_per_s" in median:
            result["training_budget"] = training_budget(result)
    return result


def training_budget(result: dict[str, Any], level: int = 1) -> dict[str, dict[str, float]]:
    """Where a level's whole run spends its time (h), on the path before SUMO followed on demand and on
    today's, from the bench's measured rates: learning (env steps at the training throughput), the
    periodic evaluations (``eval_episodes`` each ``eval_every`` steps, one env process) and the final
    choice of the model (``ship_candidates`` x ``select_episodes`` on ``n_envs`` processes); an
    episode takes as many decisions as the bench's episodes did on average."""
    from levelk_sumo.config import load_config
    from levelk_sumo.resources import train_configs
    from levelk_sumo.training_config import TrainConfig

    config = load_config(TrainConfig, train_configs() / f"level{level}.yaml")
    m, decisions = result["median"], result["decisions"]
    per_episode = decisions / max(1, statistics.median(r["resets"] for r in result["rounds"]))
    out = {"timesteps": config.total_timesteps, "decisions_per_episode": per_episode}
    for name, env_rate, train_rate in (
        ("synced", m["synced_decisions_per_s"], result["training_synced"]["steps_per_s"]),
        ("now", m["env_decisions_per_s"], result["training"]["steps_per_s"]),
    ):
        learning = config.total_timesteps / train_rate
        evaluations = (
            (config.total_timesteps // config.eval_every) * config.eval_episodes * per_episode / env_rate
        )
        selection = config.ship_candidates * config.select_episodes * per_episode / (config.n_envs * env_rate)
        out[name] = {
            "learning_h": learning / 3600,
            "evaluations_h": evaluations / 3600,
            "selection_h": selection / 3600,
            "total_h": (learning + evaluations + selection) / 3600,
        }
    out["ratio"] = out["synced"]["total_h"] / out["now"]["total_h"]
    return out


def _median_run(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The run of median throughput (the first of the two middle ones)."""
    return sorted(runs, key=lambda r: r["steps_per_s"])[(len(runs) - 1) // 2]


def _shipped_text(result: dict[str, Any]) -> str:
    shipped = result.get("levels_shipped_in_level5", [])
    stand_ins = [lv for lv in result["levels_learned_in_level5"] if lv not in shipped]
    parts = [f"{shipped} shipped"] if shipped else []
    parts += [f"{stand_ins} untrained stand-ins"] if stand_ins else []
    return ", ".join(parts)


def shield_rows(median: dict[str, Any], rounds: list[dict[str, Any]]) -> list[str]:
    """The lines of the fail-safe shield's cost (none for a result from before it was measured)."""
    if "shield_ratio" not in median:
        return []
    ratios = ", ".join(f"{r['shield_ratio']:.3f}" for r in rounds)
    return [
        f"with the fail-safe shield (the ego's): {median['shield_decisions_per_s']:8.1f} decisions/s = "
        f"{median['shield_ratio']:.3f} x the level-0 env   (its own episodes; rounds: {ratios})",
        f"  the shield's own time: {median['shield_us_per_decision']:.0f} µs per decision (its checks before "
        f"each decision and after each step; {100 * median['shield_share']:.1f} % of that run)",
    ]


def format_bench(result: dict[str, Any]) -> str:
    m, rounds = result["median"], result["rounds"]
    ratios = ", ".join(f"{r['ratio']:.3f}" for r in rounds)
    l5_ratios = ", ".join(f"{r['level5_ratio']:.3f}" for r in rounds)
    rows = [
        f"cars: {result['n_cars']} level-0 + ego + blocked car; {result['decisions']} decisions of "
        f"{result['decision_period']} SUMO steps per measurement; random ego actions, resets included; "
        f"{len(rounds)} interleaved rounds, medians:",
    ]
    sync_ratios = ", ".join(f"{r['on_demand_to_synced']:.2f}" for r in rounds)
    share = ", ".join(f"{r['kernel_share']:.3f}" for r in rounds)
    rows += [
        f"env (level-0 traffic), SUMO on demand: {m['env_decisions_per_s']:8.1f} decisions/s   (nothing reads SUMO: "
        f"the project's kernels alone)",
        f"env synced (every pose into SUMO):     {m['synced_decisions_per_s']:8.1f} decisions/s   (a window, a recording)",
        f"  on demand / synced:                  {m['on_demand_to_synced']:8.2f} x   (rounds: {sync_ratios})",
        f"kernel limit (the compiled step alone, same cars): {m['kernel_decisions_per_s']:8.1f} decisions/s "
        f"({m['kernel_us_per_step']:.1f} µs a step)",
        f"  env on demand / kernel limit:        {m['kernel_share']:8.3f}   (rounds: {share})",
        f"SUMO limit (same cars and poses):      {m['limit_decisions_per_s']:8.1f} decisions/s  (SUMO replaying the "
        f"synced env's own calls)",
        f"  synced env / SUMO limit:             {m['ratio']:8.3f}   (rounds: {ratios})",
    ]
    rows += [
        f"level-5 environment:              {m['level5_decisions_per_s']:8.1f} decisions/s = {m['level5_ratio']:.3f} x the level-0 env"
        f"   (levels {result['levels_learned_in_level5']} learned, {_shipped_text(result)}; rounds: {l5_ratios})",
        f"(SUMO alone, straight-line jam:   {result['synthetic_jam']['decisions_per_s']:8.1f} decisions/s)",
    ]
    mask_ratios = ", ".join(f"{r['mask_ratio']:.3f}" for r in rounds)
    l5_mask_ratios = ", ".join(f"{r['level5_mask_ratio']:.3f}" for r in rounds)
    rows[-1:-1] = [
        f"with the safety mask (the ego's): {m['masked_decisions_per_s']:8.1f} decisions/s = {m['mask_ratio']:.3f} x the "
        f"level-0 env   (the same episodes; rounds: {mask_ratios})",
        f"level-5, every learned car masked:{m['level5_masked_decisions_per_s']:8.1f} decisions/s = "
        f"{m['level5_mask_ratio']:.3f} x the level-5 env   (rounds: {l5_mask_ratios})",
        f"  the mask's own time, timed per call: {m['mask_us_per_decision']:.0f} µs per decision for the ego "
        f"({100 * m['mask_share']:.1f} % of that run), {m['level5_mask_us_per_decision']:.0f} µs for every "
        f"learned car of the level-5 env ({100 * m['level5_mask_share']:.1f} %)",
        *shield_rows(m, rounds),
    ]
    if "sumo_env_decisions_per_s" in m:
        sumo_ratios = ", ".join(f"{r['sumo_ratio']:.3f}" for r in rounds)
        rows += [
            f"SUMO-traffic env (SUMO drives the {result['n_cars']} level-0 cars, lateral resolution "
            f"{result.get('lateral_resolution', '?')} m):",
            f"  env:                            {m['sumo_env_decisions_per_s']:8.1f} decisions/s = {m['sumo_to_paper']:.3f} x the "
            f"paper-traffic env",
            f"  its SUMO limit (same traffic, same moveToXY calls): {m['sumo_limit_decisions_per_s']:8.1f} decisions/s",
            f"  ratio env / SUMO limit:         {m['sumo_ratio']:8.3f}   (target >= 0.7; rounds: {sumo_ratios}; "
            f"on CPU time {m['sumo_ratio_cpu']:.3f})",
        ]
        if "sumo_step" in result:
            from levelk_sumo.performance.sumo_step import format_sumo_step

            rows += format_sumo_step(result["sumo_step"])
    if "training_synced" in result:
        t, old_path = result["training"], result["training_synced"]
        train_ratios = ", ".join(f"{r:.2f}" for r in result["training_ratios"])
        rows += [
            f"training throughput (LevelKDQN learning, {t['n_envs']} envs, U{{10..50}} cars, {t['steps']} steps):",
            f"  the path before (envs synced with SUMO, a process each): {old_path['steps_per_s']:7.1f} env steps/s",
            f"  the path now (on demand, in the learner's process):      {t['steps_per_s']:7.1f} env steps/s = "
            f"{result['training_ratio']:.2f} x   (rounds: {train_ratios})",
        ]
        b = result.get("training_budget")
        if b:
            rows.append(
                f"  a level-1 run ({b['timesteps']} steps; from these rates, {b['decisions_per_episode']:.0f} decisions "
                f"an episode): learning / periodic evaluations / choosing the model / all"
            )
            for name, label in (("synced", "before"), ("now", "now")):
                r = b[name]
                rows.append(
                    f"    {label:>6}: {r['learning_h']:.2f} h / {60 * r['evaluations_h']:.1f} min / "
                    f"{60 * r['selection_h']:.1f} min / {r['total_h']:.2f} h"
                )
            rows.append(f"    the whole run {b['ratio']:.2f} x faster")
    elif "training" in result:
        t = result["training"]
        rows.append(
            f"training throughput (LevelKDQN learning, {t['n_envs']} env processes, U{{10..50}} cars): "
            f"{t['steps_per_s']:7.1f} env steps/s over {t['steps']} steps"
        )
    if "training_overlapped" in result:
        o = result["training_overlapped"]
        rows.append(
            f"  with agent.overlap_updates (gradient steps while the envs step): {o['steps_per_s']:7.1f} env steps/s"
            f" = {o['steps_per_s'] / result['training']['steps_per_s']:.2f} x"
        )
    return "\n".join(rows)
