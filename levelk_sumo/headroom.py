"""How much of a policy's failure could any driver avoid?  (``python -m levelk_sumo.cli headroom``)

For each seeded episode the policy fails, perturbed copies of the policy replay the same
episode (same seed: the same traffic until the ego acts differently): at every decision,
with probability ``eps``, a random action or the previous one replaces the policy's.  A
failure is *avoidable* if some perturbed rollout succeeds.  Failures no rollout turns into
a success are a lower bound on what the scenario itself costs (spawned into a trap, hit
before the first decision matters); the rest is what a better policy could still gain.
"""

from __future__ import annotations

import collections
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from levelk_sumo.evaluation import wilson_interval

EPSILONS = (0.1, 0.25, 0.5, 1.0)  # perturbation strengths, cycled over the rollouts of a seed


@dataclass(frozen=True)
class SeedVerdict:
    seed: int
    outcome: str  # the policy's own outcome
    avoidable: bool | None  # None when the policy succeeded
    rollouts: int  # perturbed rollouts played (up to the first success)


def play(env, policy: Callable[[np.ndarray], int], seed: int, eps: float, rng: np.random.Generator) -> str:
    """One episode of ``policy`` with seed ``seed``, each action replaced with probability ``eps``."""
    obs, info = env.reset(seed=int(seed))
    previous = 0
    while True:
        action = policy(obs)
        if eps > 0 and rng.random() < eps:
            action = int(rng.integers(env.action_space.n)) if rng.random() < 0.5 else previous
        previous = int(action)
        obs, _, terminated, truncated, info = env.step(previous)
        if terminated or truncated:
            return info["outcome"]


def judge_seed(env, policy, seed: int, rollouts: int, rng: np.random.Generator) -> SeedVerdict:
    outcome = play(env, policy, seed, 0.0, rng)
    if outcome == "success":
        return SeedVerdict(seed, outcome, None, 0)
    for k in range(rollouts):
        if play(env, policy, seed, EPSILONS[k % len(EPSILONS)], rng) == "success":
            return SeedVerdict(seed, outcome, True, k + 1)
    return SeedVerdict(seed, outcome, False, rollouts)


def headroom(env, policy, seeds, rollouts: int = 60, search_seed: int = 0, say=print) -> dict:
    """Verdicts over ``seeds`` and their summary: success rate, and how many failures are avoidable."""
    rng = np.random.default_rng(search_seed)
    verdicts, t0 = [], time.perf_counter()
    for seed in seeds:
        verdicts.append(judge_seed(env, policy, seed, rollouts, rng))
        v = verdicts[-1]
        if v.avoidable is not None:
            say(f"seed {v.seed}: {v.outcome}, {'avoidable after %d rollouts' % v.rollouts if v.avoidable else 'no success in %d rollouts' % v.rollouts}"
                f" ({time.perf_counter() - t0:.0f} s)")
    n = len(verdicts)
    counts = collections.Counter((v.outcome, v.avoidable) for v in verdicts)
    unavoidable = sum(1 for v in verdicts if v.avoidable is False)
    return {
        "episodes": n, "rollouts_per_failure": rollouts,
        "success": counts["success", None] / n,
        "failures": {f"{o} ({'avoidable' if a else 'none found'})": c for (o, a), c in sorted(counts.items(), key=str) if a is not None},
        "unavoidable_rate": unavoidable / n, "unavoidable_ci95": list(wilson_interval(unavoidable, n)),
        "reachable_success_bound": 1 - unavoidable / n,
        "verdicts": [v.__dict__ for v in verdicts],
    }


def headroom_table(result: dict) -> str:
    """Markdown table of a ``headroom`` result: the policy's successes and each kind of failure."""
    rows = ["| episodes of the policy | count |", "|---|---|", f"| success | {round(result['success'] * result['episodes'])} |"]
    rows += [f"| {name} | {count} |" for name, count in result["failures"].items()]
    return "\n".join(rows)


def cmd_headroom(ns) -> int:
    import json
    from pathlib import Path

    from levelk_sumo.cli import REPO_ROOT, RESULTS_DIR, _env_config, evaluation_env_config
    from levelk_sumo.env import LevelKMergeEnv
    from levelk_sumo.policy_store import PolicyStore, check_level, task_of_level
    from levelk_sumo.training import load_background_policies

    level = check_level(ns.level)
    store = PolicyStore(ns.store)
    config = evaluation_env_config(level, ns.env_level, _env_config(ns, {"scene.n_cars": "[50,50]"}))
    policy = store.load(level, expect_task=task_of_level(level))
    env = LevelKMergeEnv(config, background_policies=load_background_policies(config, store.root))
    try:
        result = headroom(env, policy, range(ns.seed, ns.seed + ns.episodes), ns.rollouts)
    finally:
        env.close()
    print(f"level {level}, {result['episodes']} episodes from seed {ns.seed}: success {100 * result['success']:.1f} %")
    for name, count in result["failures"].items():
        print(f"  {name}: {count}")
    lo, hi = result["unavoidable_ci95"]
    print(f"failures no perturbed rollout avoided: {100 * result['unavoidable_rate']:.1f} % of episodes "
          f"(95 % CI {100 * lo:.1f}-{100 * hi:.1f} %), so success above {100 * result['reachable_success_bound']:.1f} % "
          f"needs a driver this search did not find")
    out = ns.out or (RESULTS_DIR / f"headroom_level{level}.json" if ns.update_readme else None)  # the README's verdicts
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=1))
        print(f"wrote {out}")
    if ns.update_readme:
        from levelk_sumo.cli import replace_readme_section

        shown = Path(out).resolve()
        shown = shown.relative_to(REPO_ROOT) if shown.is_relative_to(REPO_ROOT) else shown

        body = headroom_table(result) + (
            f"\n\n{result['episodes']} episodes (seeds {ns.seed}..{ns.seed + ns.episodes - 1}), up to {ns.rollouts} perturbed "
            f"rollouts per failure; `python -m levelk_sumo.cli headroom --level {level} --episodes {ns.episodes} "
            f"--rollouts {ns.rollouts}{' --out ' + ns.out if ns.out else ''} --update-readme` (each seed's verdict: `{shown}`).  No rollout avoided the failures of "
            f"{100 * result['unavoidable_rate']:.1f} % of the episodes (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %).\n")
        if replace_readme_section(f"headroom{level}", body):
            print(f"updated README.md (headroom{level} section)")
    return 0


def add_headroom_command(sub) -> None:
    from levelk_sumo.cli import add_level_args

    p = sub.add_parser("headroom", help="which failures of a level could a perturbed policy avoid (an upper bound on success)")
    add_level_args(p, episodes=200)
    p.add_argument("--rollouts", type=int, default=60, help="perturbed rollouts per failed episode")
    p.add_argument("--out", default=None, help="write the verdicts as JSON here")
    p.add_argument("--update-readme", action="store_true", help="write the counts into README.md's headroom<k> section")
    p.set_defaults(func=cmd_headroom)
