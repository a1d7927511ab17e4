"""The ``headroom`` command: which failures of a level could a perturbed policy avoid."""

from __future__ import annotations

import json
from pathlib import Path

from levelk_sumo.agents.store import load_background_policies
from levelk_sumo.cli.common import SHIPPED_RESULTS, add_level_args, env_config_from_args, store_of
from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.evaluation.episodes import evaluation_env_config
from levelk_sumo.evaluation.headroom import headroom
from levelk_sumo.reporting.documents import replace_section
from levelk_sumo.reporting.tables import headroom_table
from levelk_sumo.resources import CHECKOUT
from levelk_sumo.rules import check_level, task_of_level


def cmd_headroom(ns) -> int:
    level = check_level(ns.level)
    store = store_of(ns)
    config = evaluation_env_config(level, ns.env_level, env_config_from_args(ns, {"scene.n_cars": "[50,50]"}))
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
    out = ns.out or (SHIPPED_RESULTS / f"headroom_level{level}.json" if ns.update_readme else None)  # the README's verdicts
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=1))
        print(f"wrote {out}")
    if ns.update_readme:
        shown = Path(out).resolve()
        shown = shown.relative_to(CHECKOUT) if shown.is_relative_to(CHECKOUT) else shown

        body = headroom_table(result) + (
            f"\n\n{result['episodes']} episodes (seeds {ns.seed}..{ns.seed + ns.episodes - 1}), up to {ns.rollouts} perturbed "
            f"rollouts per failure; `python -m levelk_sumo.cli headroom --level {level} --episodes {ns.episodes} "
            f"--rollouts {ns.rollouts}{' --out ' + ns.out if ns.out else ''} --update-readme` (each seed's verdict: `{shown}`).  No rollout avoided the failures of "
            f"{100 * result['unavoidable_rate']:.1f} % of the episodes (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %).\n")
        replace_section(f"headroom{level}", body)
    return 0


def add_command(sub) -> None:
    p = sub.add_parser("headroom", help="which failures of a level could a perturbed policy avoid (an upper bound on success)")
    add_level_args(p, episodes=200)
    p.add_argument("--rollouts", type=int, default=60, help="perturbed rollouts per failed episode")
    p.add_argument("--out", default=None, help="write the verdicts as JSON here")
    p.add_argument("--update-readme", action="store_true", help="publish: results/headroom_level<k>.json and the headroom<k> section of docs/results.md")
    p.set_defaults(func=cmd_headroom)
