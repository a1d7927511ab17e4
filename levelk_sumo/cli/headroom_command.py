"""The ``headroom`` command: which failures of a level could a perturbed policy avoid."""

from __future__ import annotations

import json
from pathlib import Path

from levelk_sumo.agents.store import load_background_policies
from levelk_sumo.cli.common import (
    SHIPPED_RESULTS,
    add_level_args,
    env_config_from_args,
    store_of,
    unshipped_options,
)
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.episodes import evaluation_env_config
from levelk_sumo.evaluation.headroom import headroom
from levelk_sumo.reporting.documents import replace_section
from levelk_sumo.reporting.tables import headroom_table
from levelk_sumo.resources import shown_path
from levelk_sumo.rules import EVALUATION_SEED, check_level, task_of_level


def _refuse_unnamed_section(ns, level: int) -> None:
    """``--update-readme`` fills ``results/headroom_level<k>.json`` and the section ``headroom<k>`` of the
    shipped level: refused (before any episode runs) for another store, training seed, environment or
    episodes unless ``--readme-section`` names the section it goes to."""
    if not ns.update_readme or ns.readme_section is not None:
        return
    problems = unshipped_options(ns) + ([f"--seed {ns.seed}"] if ns.seed != EVALUATION_SEED else [])
    if problems:
        raise ConfigError(
            f"--update-readme with {', '.join(problems)} would fill the shipped level's headroom{level} "
            "section (and results/headroom_level<k>.json) with another search: pass --readme-section NAME "
            "(the docs section to fill; its verdicts go to results/<NAME>.json or --out)"
        )


def headroom_command(ns, level: int) -> str:
    """The command line that reproduces a published headroom search (its footer)."""
    words = [
        "python -m levelk_sumo.cli headroom",
        f"--level {level}",
        f"--episodes {ns.episodes}",
        f"--rollouts {ns.rollouts}",
    ]
    words += [f"--seed {ns.seed}"] if ns.seed != EVALUATION_SEED else []
    words += [f"--store {ns.store}"] if ns.store else []
    words += [f"--training-seed {ns.training_seed}"] if ns.training_seed else []
    words += [f"--env-level {ns.env_level}"] if ns.env_level is not None else []
    words += [f"--config {ns.config}"] if ns.config else []
    words += [f"--set {kv}" for kv in ns.set or []]
    words += [f"--readme-section {ns.readme_section}"] if ns.readme_section else []
    words += [f"--out {ns.out}"] if ns.out else []
    return " ".join(words + ["--update-readme"])


def cmd_headroom(ns) -> int:
    from levelk_sumo.envs.merge_env import LevelKMergeEnv  # numba kernels: only when the command runs

    level = check_level(ns.level)
    _refuse_unnamed_section(ns, level)
    store = store_of(ns)
    config = evaluation_env_config(level, ns.env_level, env_config_from_args(ns, {"scene.n_cars": "[50,50]"}))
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
        out = SHIPPED_RESULTS / (
            f"headroom_level{level}.json" if ns.readme_section is None else f"{section}.json"
        )
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=1))
        print(f"wrote {out}")
    if ns.update_readme:
        shown = shown_path(out)

        body = headroom_table(result) + (
            f"\n\n{result['episodes']} episodes (seeds {ns.seed}..{ns.seed + ns.episodes - 1}), up to {ns.rollouts} perturbed "
            f"rollouts per failure; `{headroom_command(ns, level)}` (each seed's verdict: `{shown}`).  No rollout avoided the failures of "
            f"{100 * result['unavoidable_rate']:.1f} % of the episodes (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %).\n"
        )
        replace_section(section, body)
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
        "results/headroom_level<k>.json, or results/<NAME>.json with --readme-section NAME)",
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
        help="publish: the verdicts (results/headroom_level<k>.json) and "
        "the headroom<k> section of docs/results.md",
    )
    p.set_defaults(func=cmd_headroom)
