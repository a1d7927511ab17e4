"""Command line: ``python -m levelk_sumo.cli <command>`` (installed as ``levelk-sumo``).

``levelk-sumo --help`` lists every command; ``levelk-sumo <command> --help`` its options.  The
env commands take ``--config FILE.yaml`` and ``--set key=value`` overrides of the env config
(e.g. ``--set scene.n_cars=[50,50]``); unknown keys are rejected by name.  Without
``--update-readme`` no command changes a committed file: results go to ``outputs/`` or ``--out``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

from levelk_sumo.agents.outside import ALGORITHMS as OUTSIDE_ALGORITHMS
from levelk_sumo.agents.store import PolicyStore, parse_seeds, require_seeds, seed_store
from levelk_sumo.cli import (
    contact_causes_command,
    env_table_command,
    experiment_command,
    headroom_command,
    matrix_commands,
    provenance_command,
    publish_command,
    replay_command,
    safety_command,
    traffic_commands,
)
from levelk_sumo.cli.claims_section import (
    across_seed_results_complete,
    claims_sources,
    missing_claim_inputs,
    refresh_claims_section,
    shipped_claims_beside,
)
from levelk_sumo.cli.common import (
    OUTPUTS,
    add_config_args,
    add_fanout_args,
    add_level_args,
    add_store_args,
    command_line,
    env_config_from_args,
    every_level_command,
    results_dir,
    run_batch,
    store_of,
    unshipped_options,
    wrote,
)
from levelk_sumo.cli.publishing import Publishes, publish
from levelk_sumo.config import EnvConfig, identity_dict, load_config, parse_overrides, save_config, to_dict
from levelk_sumo.errors import ConfigError, PolicyError, RecordingError, ScenarioError, SumoNotFoundError
from levelk_sumo.evaluation.across_seeds import summarise_across_seeds
from levelk_sumo.evaluation.claims import check_claims, read_claim_results
from levelk_sumo.evaluation.episodes import format_summary, own_population_config, rule_based_ego, summarise
from levelk_sumo.evaluation.fanout import build_spec, read_batch, spec_file
from levelk_sumo.reporting.tables import claims_table, format_across_seeds, outcome_table, seeds_table
from levelk_sumo.resources import shipped_policies, shown_path, train_configs
from levelk_sumo.rules import check_level, learned_levels
from levelk_sumo.schema import read_record, write_record


def cmd_claims(ns: argparse.Namespace) -> int:
    """The paper's claims checked against the standard results, or against the matrix of ``--matrix`` (alone,
    or with the own-population evaluations of ``--evaluations``)."""
    if ns.evaluations and not (ns.matrix and Path(ns.matrix).name == "matrix_seeds.json"):
        raise ConfigError(
            "--evaluations (the levels' evaluations over seeds) go with --matrix .../matrix_seeds.json, the "
            "matrix over the same seeds"
        )
    matrix_file, store_root, _, _ = claims_sources(ns)
    missing = missing_claim_inputs(matrix_file, store_root)
    if missing:
        how = (
            f" (`evaluate --seeds` writes the matrix, `evaluate-level --seeds` the files of {ns.evaluations})"
            if ns.evaluations
            else " (the shipped ones are in a checkout's experiments/curriculum/results/; `make evaluate` and "
            "`make evaluate-level LEVEL=k` compute them)"
        )
        raise ConfigError(
            "the claims need results that are missing: " + ", ".join(shown_path(p) for p in missing) + how
        )
    if ns.matrix is None and not across_seed_results_complete():
        print(
            f"judged on training seed 0 alone ({shown_path(matrix_file)}): the estimates over seeds are not all computed"
        )
    claims = check_claims(*read_claim_results(matrix_file, store_root))
    print(claims_table(claims, shipped_claims_beside(ns)))
    if ns.update_readme:
        refresh_claims_section(ns)
    return 0


# ---------------------------------------------------------------------------- baseline


def cmd_baseline(ns: argparse.Namespace) -> int:
    config = rule_based_ego(env_config_from_args(ns, {"scene.n_cars": "[50,50]"}))
    spec = build_spec(0, "baseline", config, store_of(ns), ns.seed, ns.episodes)
    results, wall = run_batch(ns, spec, "level-0 baseline")
    summary = summarise(results)
    summary.update(
        {"wall_time_s": wall, "workers": ns.workers, "first_seed": ns.seed, "config": to_dict(config)}
    )
    print(format_summary(summary))
    print(f"wall time: {wall:.1f} s")
    if ns.out:
        out = Path(ns.out)
        write_record(out, summary, indent=2)
        save_config(config, out.with_suffix(".config.yaml"))
        print(f"wrote {out}")
        wrote(ns, out, out.with_suffix(".config.yaml"))
    if ns.update_readme:
        n = summary["episodes"]
        body = (
            outcome_table(summary)
            + f"\n\n{n} episodes (seeds {ns.seed}..{ns.seed + n - 1}), {config.scene.n_cars[0]} level-0 cars, rule-based ego; "
            + f"`{command_line(ns)}` ({wall:.0f} s wall time with {ns.workers or 'all'} workers).\n"
        )
        publish(ns, "baseline", body, Path(ns.out) if ns.out else None)
    return 0


# ---------------------------------------------------------------------------- bench


def cmd_bench(ns: argparse.Namespace) -> int:
    from levelk_sumo.performance.bench import format_bench, run_bench  # torch: only when benchmarking

    config = env_config_from_args(ns, {"scene.n_cars": f"[{ns.n_cars},{ns.n_cars}]"})
    store_root = None if ns.stand_ins else store_of(ns).root
    result = run_bench(
        config,
        ns.decisions,
        rounds=ns.rounds,
        seed=ns.seed,
        training=not ns.no_training,
        train_envs=ns.train_envs,
        store_root=store_root,
        sumo_traffic=not ns.no_sumo_traffic,
    )
    text = format_bench(result)
    print(text)
    if ns.json:
        print(json.dumps(result))
    if ns.update_readme:
        publish(ns, "bench", f"```\n$ make bench\n{text}\n```")
    return 0


# ---------------------------------------------------------------------------- training & evaluation


def train_config_files(level: int, user_file: str | None) -> list[Path]:
    """The YAML files of a level's TrainConfig: ``configs/train/level<k>.yaml`` (the shipped
    run's settings, if the file exists), then the user's ``--config`` on top."""
    files = [train_configs() / f"level{level}.yaml"]
    files = [f for f in files if f.is_file()]
    return files + ([Path(user_file)] if user_file else [])


def _train_plans(ns: argparse.Namespace, levels: list[int], skip_trained: bool):
    """One plan per training seed of ``--seeds``, into the store root the options name: ``--store``,
    the shipped ``policies/`` with ``--replace``, else ``outputs/policies`` (never the shipped one)."""
    from levelk_sumo.training.seeds import provide_lower_levels, seed_plan
    from levelk_sumo.training.trainer import level_env_config
    from levelk_sumo.training_config import TrainConfig

    shipped = PolicyStore().root.parent
    root = Path(ns.store) if ns.store else shipped if ns.replace else OUTPUTS / "policies"
    overrides = parse_overrides(ns.set or [])
    if "seed" in overrides:
        raise ConfigError("the training seed is chosen with --seeds (e.g. --seeds 0,1,2), not --set seed=...")
    seeds = parse_seeds(ns.seeds)
    plans = []
    for seed in seeds:
        configs = [
            load_config(TrainConfig, train_config_files(level, ns.config), dict(overrides, level=str(level)))
            for level in levels
        ]
        for config in configs:  # every level's env checked before the first level trains
            level_env_config(config)
        plan = seed_plan(seed, configs, root, Path(ns.runs), skip_trained)
        if root.resolve() == shipped.resolve() and not ns.replace:
            taken = [
                c.level for c in plan.configs if PolicyStore(plan.store_dir).has(c.level) and not skip_trained
            ]
            if taken:
                raise ConfigError(
                    f"{plan.store_dir}/level{taken[0]} is a shipped policy; --replace trains into it "
                    f"(overwriting it), or leave out --store to train into {OUTPUTS / 'policies'}"
                )
        provide_lower_levels(plan, shipped)
        plans.append(plan)
    return plans


def cmd_train_level(ns: argparse.Namespace) -> int:
    from levelk_sumo.training.seeds import run_seeds  # torch: only when training
    from levelk_sumo.training_config import TrainConfig

    level = load_config(
        TrainConfig, ns.config, {"level": str(ns.level)} if ns.level is not None else {}
    ).level  # checked first
    t0 = time.perf_counter()
    plans = _train_plans(ns, [level], skip_trained=False)
    run_seeds(plans, parallel=ns.parallel, ray_address=_ray_address(ns))
    print(f"level {level}: done ({time.perf_counter() - t0:.0f} s this session)")
    wrote(ns, *(Path(plan.store_dir) / f"level{level}" for plan in plans))
    return 0


def cmd_curriculum(ns: argparse.Namespace) -> int:
    """Train levels 1..max in order for each training seed; trained levels are skipped, an interrupted one resumes."""
    from levelk_sumo.training.seeds import run_seeds  # torch: only when training

    top = check_level(ns.max_level)
    plans = _train_plans(ns, list(range(1, top + 1)), skip_trained=True)
    run_seeds(plans, parallel=ns.parallel, ray_address=_ray_address(ns))
    wrote(ns, *(Path(plan.store_dir) for plan in plans))
    return 0


def _ray_address(ns: argparse.Namespace) -> str | None:
    return ns.ray_address or os.environ.get("RAY_ADDRESS") or None


def _evaluation_path(
    ns: argparse.Namespace, store, level: int, config: EnvConfig, agent: tuple[str, bytes] | None = None
) -> Path:
    """Where an evaluation is saved: ``--out``; the store's ``evaluation.json`` for the level's own
    evaluation, if that store is not the shipped one or --update-readme says to publish it;
    otherwise a file of its own under ``<results>/evaluate_level/`` (named by a hash of the config
    and the policy; committed results/ with --update-readme, else outputs/), so that a quick look
    or an evaluation in other traffic never overwrites a shipped one.  ``agent``: :func:`outside_agent`'s."""
    if ns.out:
        return Path(ns.out)
    own = ns.env_level is None and not ns.set and not ns.config and agent is None
    if own and (ns.update_readme or not store.root.resolve().is_relative_to(shipped_policies().resolve())):
        path = store.level_dir(level) / "evaluation.json"
        if not (getattr(ns, "seeds", None) is not None and _other_episodes(path, ns)):
            return path
        # an evaluation over seeds on other episodes than a level's own evaluation: a file of its own
    digest = hashlib.sha256(json.dumps(identity_dict(config), sort_keys=True).encode())
    if agent is not None:  # an outside agent among this store's levels: both name the file
        digest.update(agent[1])
        for lv in learned_levels(config.population):
            digest.update((store.level_dir(lv) / "model.zip").read_bytes())
    else:  # another store's policy: another file
        digest.update((store.level_dir(level) / "model.zip").read_bytes())
    return results_dir(ns) / "evaluate_level" / f"level{level}-{digest.hexdigest()[:8]}.json"


def _other_episodes(path: Path, ns: argparse.Namespace) -> bool:
    """Does the evaluation at ``path`` exist and cover other episodes than ``ns`` asks for?"""
    if not path.is_file():
        return False
    saved = read_record(path, "summary")
    return (saved["episodes"], saved["first_seed"]) != (ns.episodes, ns.seed)


def _evaluation_departures(ns: argparse.Namespace) -> list[str]:
    """What makes a published level evaluation another one than the shipped level's own (another
    training seed publishes its own evaluation.json only; over seeds, ``--out`` keeps it apart)."""
    if ns.seeds is not None and ns.out:
        return []
    return unshipped_options(ns, training_seed=False)


EVALUATE_LEVEL_PUBLISHES = Publishes(
    section=lambda ns: "seeds" if ns.seeds is not None else f"level{ns.level}",
    departures=_evaluation_departures,
)


def outside_agent(ns: argparse.Namespace) -> tuple[str, bytes] | None:
    """``--agent`` (an SB3 model.zip) and ``--agent-algorithm``: the ego of an evaluation, or None."""
    if not getattr(ns, "agent", None):
        if getattr(ns, "agent_algorithm", None):
            raise ConfigError("--agent-algorithm names the algorithm of --agent MODEL_ZIP, which is missing")
        return None
    path = Path(ns.agent)
    if not path.is_file():
        raise PolicyError(f"--agent {ns.agent}: no such file (an SB3 model.zip)")
    return ns.agent_algorithm or "DQN", path.read_bytes()


def cmd_evaluate_policy(ns: argparse.Namespace) -> int:
    level = check_level(ns.level)
    if ns.agent and ns.seeds is not None:
        raise ConfigError(
            "--agent is one agent: evaluate it without --seeds (--training-seed picks its traffic)"
        )
    if ns.seeds is None:
        evaluate_one_seed(ns, level, store_of(ns))
        return 0
    publishing_seeds = ns.update_readme and not ns.out
    named = ns.readme_section if publishing_seeds else None  # another store's or config's table of its own
    if named and not named.startswith("seeds"):
        raise ConfigError(
            f"--readme-section {named!r}: an evaluation over seeds fills a section named seeds... "
            "(e.g. seeds_v1), the table of its level<k>.json"
        )
    seeds = parse_seeds(ns.seeds, ns.store, level)
    require_seeds(ns.store, seeds, level)
    stores = {s: seed_store(ns.store, s) for s in seeds}
    for store in stores.values():
        store.require([level])  # every seed checked before any episode runs
    out = (
        Path(ns.out).with_suffix(".seeds.json")
        if ns.out
        else results_dir(ns) / (named or "seeds") / f"level{level}.json"
    )  # a named section's files apart from the shipped ones the claims read
    # each seed's episodes kept in cells/ beside the record (with --out X.json: in X.episodes/cells/), read
    # back by a run again and by other commands (env-table)
    episodes_folder = Path(ns.out).with_suffix(".episodes") if ns.out else out.parent
    # each seed's summary: --out's X.seed<s>.json; in a named section's folder level<k>.seed<s>.json beside the
    # across-seed record; otherwise where the level's evaluation goes
    seed_out = Path(ns.out) if ns.out else out if named else None
    results = {
        s: evaluate_one_seed(_with_seed_out(ns, s, seed_out), level, store, cells=episodes_folder)
        for s, store in stores.items()
    }
    across = summarise_across_seeds(results)
    across.update(
        {
            "level": level,
            "store": shown_path(stores[seeds[0]].root.parent),
            "first_seed": ns.seed,
            "per_seed": {str(s): summarise(r) for s, r in results.items()},
            "training_wall_time_s": {
                str(s): store.metadata(level).get("wall_time_s") for s, store in stores.items()
            },
        }
    )
    print(f"level {level} over training seeds {seeds}:")
    print(format_across_seeds(across))
    write_record(out, across, indent=2)
    print(f"wrote {out}")
    wrote(ns, out, *([episodes_folder] if ns.out else []))
    if publishing_seeds:
        if named is None:
            publish(ns, "seeds", seeds_table(out.parent), out)
            refresh_claims_section()  # the claims turn to the across-seed estimates once all their files are published
        else:
            publish(ns, named, seeds_table(out.parent, every_level_command(command_line(ns))), out)
    return 0


def _with_seed_out(ns: argparse.Namespace, seed: int, out: Path | None) -> argparse.Namespace:
    """``ns`` for training seed ``seed`` of an evaluation over seeds: its summary to ``X.seed<s>.json`` for
    ``out`` = X.json (None: where the level's evaluation goes)."""
    if out is None:
        return ns
    ns.__dict__.setdefault("outputs", [])  # shared: the seed's files are recorded with the command's
    return argparse.Namespace(**{**vars(ns), "out": str(out.with_name(f"{out.stem}.seed{seed}{out.suffix}"))})


def evaluate_one_seed(
    ns: argparse.Namespace, level: int, store: PolicyStore, cells: Path | None = None
) -> list:
    """Level ``level`` of one training seed's store on the command's episodes; writes its summary.
    ``cells``: a folder whose ``cells/`` keeps the episodes (an evaluation over seeds), read back if there."""
    agent = outside_agent(ns)
    if agent is None:
        store.require([level])
    base = env_config_from_args(ns, {"scene.n_cars": "[50,50]"})
    config = own_population_config(level, ns.env_level, base, "evaluate-level")
    pop = config.population
    label = f"level{level}" if cells is None else f"level{level}_seed{store.seed}"
    spec = build_spec(level, label, config, store, ns.seed, ns.episodes, agent=agent)
    kept = read_batch(spec_file(cells, spec)) if cells is not None else None
    results, wall = run_batch(
        ns, spec, f"level {level}" + (f", training seed {store.seed}" if store.seed else ""), cells=cells
    )
    if kept is not None:  # read back: the time its episodes took when they were played (worker seconds)
        wall = kept["worker_time_s"]
    summary = summarise(results)
    summary.update(
        {"level": level, "env_population": to_dict(pop), "wall_time_s": wall, "first_seed": ns.seed}
    )
    print(format_summary(summary))
    summary["overrides"] = {"env_level": ns.env_level, "config": ns.config, "set": ns.set or []}
    if agent is not None:  # the ego: an outside agent on level k's task, among level k's population
        summary["agent"] = {
            "path": shown_path(Path(ns.agent)),
            "algorithm": agent[0],
            "sha256": hashlib.sha256(agent[1]).hexdigest(),
            "store": shown_path(store.root),
        }
    out = _evaluation_path(ns, store, level, config, agent)
    write_record(out, summary, indent=2)
    print(f"wrote {out}")
    wrote(ns, out)
    own_shipped = out == PolicyStore().level_dir(level) / "evaluation.json"
    if ns.update_readme and store.seed in (0, None) and (getattr(ns, "seeds", None) is None or own_shipped):
        # the docs' level sections: seed 0 (the first shipped run), evaluated on its own, or in an evaluation
        # over seeds that rewrote its own evaluation (the same episodes): the section follows its file
        meta = store.metadata(level)
        shipped = meta.get("shipped", {})
        body = outcome_table(summary) + (
            f"\n\n{summary['episodes']} episodes (seeds {ns.seed}..{ns.seed + ns.episodes - 1}), {config.scene.n_cars[0]} cars "
            f"of levels {sorted(set(pop.bottom_levels + pop.top_levels))}; `{command_line(ns)}`.  "
            f"Shipped: the {shipped.get('from', 'end of training')}, the model at "
            f"{shipped.get('timesteps', meta['timesteps'])} of the run's {meta['timesteps']} interactions; "
            f"training took {meta['wall_time_s'] / 60:.0f} min wall time on this machine"
            f"{', resumed ' + str(meta['resumes']) + ' times from its checkpoints' if meta.get('resumes') else ''} "
            f"(git {meta['git_revision'][:10]}).\n"
        )
        section = ns.readme_section or f"level{level}"
        publish(ns, section, body, out)
        if own_shipped:  # a shipped level's own evaluation changed
            refresh_claims_section()
    return results


# ---------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="levelk-sumo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("baseline", help="rule-based ego in level-0 traffic (default 50 cars)")
    add_config_args(p)
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode (episode i uses seed+i)")
    add_fanout_args(p)
    add_store_args(p)
    p.add_argument(
        "--out", default=None, help="write the summary JSON here (and the resolved config beside it)"
    )
    p.add_argument(
        "--update-readme", action="store_true", help="publish: the baseline section of docs/results.md"
    )
    p.set_defaults(func=cmd_baseline, publishes=Publishes(section="baseline"))

    for name, help_text in (
        ("train-level", "train one level of the curriculum for each training seed (resumes a killed run)"),
        ("curriculum", "train levels 1..MAX in order for each training seed, skipping trained ones"),
    ):
        p = sub.add_parser(name, help=help_text)
        if name == "train-level":
            p.add_argument("--level", type=int, required=True)
        else:
            p.add_argument("--max-level", type=int, default=5)
        p.add_argument(
            "--seeds",
            default=None,
            help="training seeds, e.g. 0,1,2 (default 0): one independent curriculum each",
        )
        p.add_argument(
            "--config", help="YAML file of TrainConfig fields, on top of configs/train/level<k>.yaml"
        )
        p.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help="override a TrainConfig field, e.g. agent.learning_rate=1e-4",
        )
        p.add_argument(
            "--runs",
            default="runs",
            help="scratch folder of runs: <runs>/seed<s>/level<k> (logs, checkpoints)",
        )
        p.add_argument(
            "--store",
            default=None,
            help="store root: policies go to <store>/seed<s>/level<k> "
            "(default: outputs/policies; the shipped policies/ only with --replace)",
        )
        p.add_argument(
            "--replace",
            action="store_true",
            help="train into the shipped policies/, overwriting its level(s)",
        )
        p.add_argument(
            "--parallel", type=int, default=1, help="seeds trained at a time in local processes (default 1)"
        )
        p.add_argument(
            "--ray-address",
            default=None,
            help="run each seed as a Ray task on this cluster (default: RAY_ADDRESS if set)",
        )
        p.set_defaults(func=cmd_train_level if name == "train-level" else cmd_curriculum)

    p = sub.add_parser("evaluate-level", help="evaluate a trained level over seeded episodes")
    add_level_args(p, episodes=500)
    add_fanout_args(p)
    p.add_argument(
        "--seeds",
        default=None,
        help="training seeds to evaluate on the same episodes, e.g. 0,1,2 or all: "
        "adds the across-seed estimate (mean, bootstrap CI over seeds and shared episodes, per-episode outcomes)",
    )
    p.add_argument(
        "--update-readme",
        action="store_true",
        help="publish: the store's evaluation.json (or results/), the level's docs section and the claims",
    )
    p.add_argument(
        "--readme-section",
        default=None,
        help="docs section to fill (default: level<k>; required with "
        "--update-readme and another --store, --set, --config or --env-level)",
    )
    p.add_argument(
        "--out",
        default=None,
        help="write the summary here (default: outputs/evaluate_level/level<k>-<hash>.json; "
        "with --update-readme the store's evaluation.json for the level's own evaluation, "
        "experiments/curriculum/results/evaluate_level/level<k>-<hash>.json with --set/--config/--env-level)",
    )
    p.add_argument(
        "--agent",
        default=None,
        metavar="MODEL_ZIP",
        help="evaluate an outside agent instead of level k: a Stable-Baselines3 model.zip trained on the env "
        "(docs/extending.md), as the ego on level k's task among level k's training population",
    )
    p.add_argument(
        "--agent-algorithm",
        default=None,
        choices=OUTSIDE_ALGORITHMS,
        help="the SB3 algorithm of --agent (default DQN)",
    )
    p.set_defaults(func=cmd_evaluate_policy, publishes=EVALUATE_LEVEL_PUBLISHES)

    p = sub.add_parser("bench", help="env decisions/s vs the SUMO limit")
    add_config_args(p)
    p.add_argument("--n-cars", type=int, default=50)
    p.add_argument("--decisions", type=int, default=2000, help="decisions per measurement")
    p.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="interleaved rounds (env, its SUMO replay, level-5 env); medians reported",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-training", action="store_true", help="skip the training-throughput measurement")
    p.add_argument(
        "--no-sumo-traffic", action="store_true", help="skip the SUMO-traffic env and its SUMO limit"
    )
    p.add_argument(
        "--update-readme", action="store_true", help="publish: the bench section of docs/performance.md"
    )
    p.add_argument("--train-envs", type=int, default=2)
    add_store_args(p)
    p.add_argument(
        "--stand-ins",
        action="store_true",
        help="untrained networks for every learned level of the level-5 env",
    )
    p.set_defaults(func=cmd_bench, publishes=Publishes(section="bench"))

    p = sub.add_parser(
        "claims",
        help="the paper's claims checked against experiments/curriculum/results/matrix/ and policies/level<k>/evaluation.json",
    )
    p.add_argument(
        "--matrix",
        default=None,
        help="check the matrix claims against this matrix.json alone (e.g. of other traffic)",
    )
    p.add_argument(
        "--evaluations",
        default=None,
        help="with --matrix (a matrix_seeds.json): the folder of the levels' own-population evaluations over "
        "seeds (level<k>.json, as evaluate-level --seeds writes them) that the level claims are judged on, "
        "e.g. experiments/merge_v1/results/seeds",
    )
    p.add_argument(
        "--beside-shipped",
        action="store_true",
        help="with --matrix (a matrix_seeds.json) and --evaluations: beside each claim's verdict, the shipped "
        "curriculum's verdict over its training seeds (Merge-v0, the README's table)",
    )
    p.add_argument("--readme-section", default=None, help="section to fill with --matrix (default: claims)")
    p.add_argument("--update-readme", action="store_true", help="publish: the claims section of README.md")
    p.set_defaults(
        func=cmd_claims,
        publishes=Publishes(
            section="claims",
            departures=lambda ns: [f"--matrix {ns.matrix}"] if ns.matrix else [],
        ),
    )

    matrix_commands.add_commands(sub)  # evaluate, plots
    headroom_command.add_command(sub)
    traffic_commands.add_commands(sub)  # traffic-table, lateral-resolution
    env_table_command.add_command(sub)  # env-table
    safety_command.add_command(sub)
    contact_causes_command.add_command(sub)
    experiment_command.add_command(sub)
    publish_command.add_command(sub)
    provenance_command.add_command(sub)
    p = sub.add_parser(
        "replay",
        help="a recorded episode in sumo-gui, or continued from a saved moment",
        description=replay_command.replay_doc(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    replay_command.add_arguments(p)
    p.set_defaults(func=replay_command.run)
    return parser


#: The commands that put each level in its own training population (or a level-j environment's):
#: a population set on their command line would be dropped, so it is refused.
OWN_POPULATION_COMMANDS = frozenset(
    {
        "train-level",
        "curriculum",
        "evaluate-level",
        "headroom",
        "safety-own",
        "safety-causes",
        "env-table",
        "traffic-table",
    }
)


def refuse_population_settings(ns: argparse.Namespace) -> None:
    """A ``--set population.*`` (``env.population.*`` for a training) that the command would drop is refused."""
    if ns.command not in OWN_POPULATION_COMMANDS:
        return
    given = [kv for kv in getattr(ns, "set", None) or [] if kv.removeprefix("env.").startswith("population.")]
    if given:
        raise ConfigError(
            f"{ns.command} puts each level in its own training population, so --set {given[0]} would be "
            "ignored: leave it out (another mix of levels: `evaluate --set population.bottom_levels=[...]`)"
        )


def main(argv: list[str] | None = None) -> int:
    from levelk_sumo.cli.publishing import check_publishing
    from levelk_sumo.experiments import record_outputs, record_sections, recorded_command

    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    ns = parser.parse_args(argv)
    ns.command_line = recorded_command(argv)
    try:
        refuse_population_settings(ns)
        check_publishing(ns)  # before any episode runs or any file is written
        status = ns.func(ns)
    except (ConfigError, ScenarioError, SumoNotFoundError, PolicyError, RecordingError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if status == 0:
        for path in record_outputs(getattr(ns, "outputs", []), ns.command_line) + record_sections(
            getattr(ns, "sections", []), ns.command_line
        ):
            print(f"recorded the command in {shown_path(path)}")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
