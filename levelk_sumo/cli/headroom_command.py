"""The ``headroom`` command: which failures of a level could a perturbed policy avoid."""

from __future__ import annotations

from pathlib import Path

from levelk_sumo.agents.store import load_background_policies
from levelk_sumo.cli.common import (
    add_level_args,
    command_line,
    env_config_from_args,
    results_dir,
    store_of,
    unshipped_options,
    wrote,
)
from levelk_sumo.cli.publishing import Publishes, publish
from levelk_sumo.evaluation.episodes import own_population_config
from levelk_sumo.evaluation.headroom import headroom
from levelk_sumo.reporting.tables import headroom_table
from levelk_sumo.resources import shown_path
from levelk_sumo.rules import EVALUATION_SEED, check_level, task_of_level
from levelk_sumo.schema import write_record


def _headroom_departures(ns) -> list[str]:
    """What makes a search another one than the shipped level's published ``headroom<k>``."""
    return unshipped_options(ns) + ([f"--seed {ns.seed}"] if ns.seed != EVALUATION_SEED else [])


def cmd_headroom(ns) -> int:
    from levelk_sumo.envs.merge_env import LevelKMergeEnv  # numba kernels: only when the command runs

    level = check_level(ns.level)
    store = store_of(ns)
    config = own_population_config(
        level, ns.env_level, env_config_from_args(ns, {"scene.n_cars": "[50,50]"}), "headroom"
    )
    policy = store.load(level, expect_task=task_of_level(level))
    env = LevelKMergeEnv(config, background_policies=load_background_policies(config, store.root))
    try:
        result = headroom(env, policy, range(ns.seed, ns.seed + ns.episodes), ns.rollouts)
    finally:
        env.close()
    print(
        f"level {level}, {result['episodes']} episodes from seed {ns.seed}: success {100 * result['success']:.1f} %"
    )
    for name, count in result["failures"].items():
        print(f"  {name}: {count}")
    lo, hi = result["unavoidable_ci95"]
    print(
        f"failures no perturbed rollout avoided: {100 * result['unavoidable_rate']:.1f} % of episodes "
        f"(95 % CI {100 * lo:.1f}-{100 * hi:.1f} %), so success above {100 * result['reachable_success_bound']:.1f} % "
        f"needs a driver this search did not find"
    )
    section = ns.readme_section or f"headroom{level}"
    out = ns.out
    if out is None and ns.update_readme:  # the docs' verdicts
        out = results_dir(ns) / (
            f"headroom_level{level}.json" if ns.readme_section is None else f"{section}.json"
        )
    result["command"] = command_line(ns)
    if out:
        write_record(out, result)
        print(f"wrote {out}")
        wrote(ns, Path(out))
    if ns.update_readme:
        shown = shown_path(out)

        body = headroom_table(result) + (
            f"\n\n{result['episodes']} episodes (seeds {ns.seed}..{ns.seed + ns.episodes - 1}), up to {ns.rollouts} perturbed "
            f"rollouts per failure; `{command_line(ns)}` (each seed's verdict: `{shown}`).  No rollout avoided the failures of "
            f"{100 * result['unavoidable_rate']:.1f} % of the episodes (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %).\n"
        )
        publish(ns, section, body, Path(out))
    return 0


def add_command(sub) -> None:
    p = sub.add_parser(
        "headroom",
        help="which failures of a level could a perturbed policy avoid (an upper bound on success)",
    )
    add_level_args(p, episodes=200)
    p.add_argument("--rollouts", type=int, default=60, help="perturbed rollouts per failed episode")
    p.add_argument(
        "--out",
        default=None,
        help="write the verdicts as JSON here (default with --update-readme: "
        "experiments/curriculum/results/headroom_level<k>.json, or results/<NAME>.json with --readme-section NAME)",
    )
    p.add_argument(
        "--readme-section",
        default=None,
        help="docs section to fill with --update-readme (default: headroom<k>; "
        "required with another --store, --training-seed, --seed, --env-level, --config or --set)",
    )
    p.add_argument(
        "--update-readme",
        action="store_true",
        help="publish: the verdicts (experiments/curriculum/results/headroom_level<k>.json) and "
        "the headroom<k> section of docs/results.md",
    )
    p.set_defaults(
        func=cmd_headroom,
        publishes=Publishes(section=lambda ns: f"headroom{ns.level}", departures=_headroom_departures),
    )
