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
import sys
import time
from pathlib import Path

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.cli import headroom_command, matrix_commands, replay_command
from levelk_sumo.cli.claims_section import claims_sources, refresh_claims_section
from levelk_sumo.cli.common import (
    add_config_args, add_fanout_args, add_level_args, env_config_from_args,
    results_dir, run_batch,
)
from levelk_sumo.config import EnvConfig, load_config, parse_overrides, save_config, to_dict
from levelk_sumo.errors import ConfigError, PolicyError, RecordingError, ScenarioError, SumoNotFoundError
from levelk_sumo.evaluation.claims import check_claims, read_results
from levelk_sumo.evaluation.episodes import evaluation_env_config, format_summary, rule_based_ego, summarise
from levelk_sumo.evaluation.fanout import build_spec
from levelk_sumo.reporting.documents import replace_section
from levelk_sumo.reporting.tables import claims_table, outcome_table
from levelk_sumo.resources import train_configs
from levelk_sumo.rules import EVALUATION_SEED, check_level


def cmd_claims(ns: argparse.Namespace) -> int:
    """The paper's claims checked against the standard results, or against the matrix of ``--matrix`` alone."""
    matrix_file, store_root, _, _ = claims_sources(ns)
    if ns.matrix is not None and not matrix_file.is_file():
        raise ConfigError(f"no matrix at {matrix_file} (python -m levelk_sumo.cli evaluate writes one)")
    claims = check_claims(*read_results(matrix_file, store_root))
    if not claims:
        print("no results to check the paper's claims against yet (make evaluate-level LEVEL=k, make evaluate)")
        return 0
    print(claims_table(claims))
    if ns.update_readme:
        refresh_claims_section(ns)
    return 0


# ---------------------------------------------------------------------------- baseline


def cmd_baseline(ns: argparse.Namespace) -> int:
    config = rule_based_ego(env_config_from_args(ns, {"scene.n_cars": "[50,50]"}))
    spec = build_spec(0, "baseline", config, PolicyStore(ns.store), ns.seed, ns.episodes)
    results, wall = run_batch(ns, spec, "level-0 baseline")
    summary = summarise(results)
    summary.update({"wall_time_s": wall, "workers": ns.workers, "first_seed": ns.seed, "config": to_dict(config)})
    print(format_summary(summary))
    print(f"wall time: {wall:.1f} s")
    if ns.out:
        out = Path(ns.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(summary, indent=2))
        save_config(config, out.with_suffix(".config.yaml"))
        print(f"wrote {out}")
    if ns.update_readme:
        n = summary["episodes"]
        body = (
            outcome_table(summary)
            + f"\n\n{n} episodes (seeds {ns.seed}..{ns.seed + n - 1}), {config.scene.n_cars[0]} level-0 cars, rule-based ego; "
            + f"`make baseline` ({wall:.0f} s wall time with {ns.workers or 'all'} workers).\n"
        )
        replace_section("baseline", body)
    return 0


# ---------------------------------------------------------------------------- bench


def cmd_bench(ns: argparse.Namespace) -> int:
    from levelk_sumo.performance.bench import format_bench, run_bench  # torch: only when benchmarking

    config = env_config_from_args(ns, {"scene.n_cars": f"[{ns.n_cars},{ns.n_cars}]"})
    store_root = None if ns.stand_ins else PolicyStore(ns.store).root
    result = run_bench(config, ns.decisions, rounds=ns.rounds, seed=ns.seed, training=not ns.no_training,
                       train_envs=ns.train_envs, store_root=store_root)
    text = format_bench(result)
    print(text)
    if ns.json:
        print(json.dumps(result))
    if ns.update_readme:
        replace_section("bench", f"```\n$ make bench\n{text}\n```")
    return 0


# ---------------------------------------------------------------------------- training & evaluation


def train_config_files(level: int, user_file: str | None) -> list[Path]:
    """The YAML files of a level's TrainConfig: ``configs/train/level<k>.yaml`` (the shipped
    run's settings, if the file exists), then the user's ``--config`` on top."""
    files = [train_configs() / f"level{level}.yaml"]
    files = [f for f in files if f.is_file()]
    return files + ([Path(user_file)] if user_file else [])


def cmd_train_level(ns: argparse.Namespace) -> int:
    from levelk_sumo.training.trainer import TrainConfig, finished_run_in_store, train_level  # torch: only when training

    overrides = parse_overrides(ns.set or [])
    if ns.level is not None:
        overrides["level"] = str(ns.level)
    level = load_config(TrainConfig, ns.config, overrides).level  # validates the level before any file is looked for
    config = load_config(TrainConfig, train_config_files(level, ns.config), overrides)
    already = finished_run_in_store(config, ns.runs, ns.store) is not None
    t0 = time.perf_counter()
    out = train_level(config, run_root=ns.runs, store_root=ns.store)  # a finished, saved run: checked, then left as it is
    if already:
        print(f"level {level}: the run in {Path(ns.runs) / f'level{level}'} finished its {config.total_timesteps} "
              f"interactions and {out} holds its policy; nothing to do (raise total_timesteps to train on)")
    else:
        print(f"level {config.level} saved to {out} ({time.perf_counter() - t0:.0f} s this session)")
    return 0


def cmd_curriculum(ns: argparse.Namespace) -> int:
    """Train levels 1..max in order; trained levels are skipped, an interrupted one resumes."""
    from levelk_sumo.training.trainer import TrainConfig, train_level  # torch: only when training

    top = check_level(ns.max_level)
    store = PolicyStore(ns.store)
    for level in range(1, top + 1):
        if store.has(level):
            print(f"level {level}: already trained ({store.level_dir(level)}), skipped")
            continue
        overrides = dict(parse_overrides(ns.set or []), level=str(level))
        config = load_config(TrainConfig, train_config_files(level, ns.config), overrides)
        print(f"level {level}: training ({'resuming' if (Path(ns.runs) / f'level{level}' / 'checkpoint').is_dir() else 'fresh'})")
        train_level(config, run_root=ns.runs, store_root=ns.store)
    return 0


def _evaluate_level_command(ns: argparse.Namespace, level: int) -> str:
    """The command that reproduces this evaluation: the make target for the shipped store."""
    default_seed = ns.seed == EVALUATION_SEED
    if (ns.store is None and ns.readme_section is None and ns.env_level is None and not ns.set and not ns.config
            and ns.out is None and default_seed):
        return f"make evaluate-level LEVEL={level}" + (f" EPISODES={ns.episodes}" if ns.episodes != 500 else "")
    words = ["python -m levelk_sumo.cli evaluate-level", f"--level {level}", f"--episodes {ns.episodes}"]
    words += [] if default_seed else [f"--seed {ns.seed}"]
    words += [f"--store {ns.store}"] if ns.store else []
    words += [f"--env-level {ns.env_level}"] if ns.env_level is not None else []
    words += [f"--config {ns.config}"] if ns.config else []
    words += [f"--set {kv}" for kv in ns.set or []]
    words += [f"--out {ns.out}"] if ns.out else []
    return " ".join(words)


def _evaluation_path(ns: argparse.Namespace, store, level: int, config: EnvConfig) -> Path:
    """Where an evaluation is saved: ``--out``; the store's ``evaluation.json`` for the level's own
    evaluation, if that store is not the shipped one or --update-readme says to publish it;
    otherwise a file of its own under ``<results>/evaluate_level/`` (named by a hash of the config
    and the policy; committed results/ with --update-readme, else outputs/), so that a quick look
    or an evaluation in other traffic never overwrites a shipped one."""
    if ns.out:
        return Path(ns.out)
    own = ns.env_level is None and not ns.set and not ns.config
    if own and (ns.update_readme or store.root.resolve() != PolicyStore().root.resolve()):
        return store.level_dir(level) / "evaluation.json"
    digest = hashlib.sha256(json.dumps(to_dict(config), sort_keys=True).encode())
    digest.update((store.level_dir(level) / "model.zip").read_bytes())  # another store's policy: another file
    return results_dir(ns) / "evaluate_level" / f"level{level}-{digest.hexdigest()[:8]}.json"


def cmd_evaluate_policy(ns: argparse.Namespace) -> int:
    level = check_level(ns.level)
    store = PolicyStore(ns.store)
    store.require([level])
    config = evaluation_env_config(level, ns.env_level, env_config_from_args(ns, {"scene.n_cars": "[50,50]"}))
    pop = config.population
    spec = build_spec(level, f"level{level}", config, store, ns.seed, ns.episodes)
    results, wall = run_batch(ns, spec, f"level {level}")
    summary = summarise(results)
    summary.update({"level": level, "env_population": to_dict(pop), "wall_time_s": wall, "first_seed": ns.seed})
    print(format_summary(summary))
    summary["overrides"] = {"env_level": ns.env_level, "config": ns.config, "set": ns.set or []}
    out = _evaluation_path(ns, store, level, config)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary, indent=2))
    print(f"wrote {out}")
    if ns.update_readme:
        meta = store.metadata(level)
        shipped = meta.get("shipped", {})
        body = outcome_table(summary) + (
            f"\n\n{summary['episodes']} episodes (seeds {ns.seed}..{ns.seed + ns.episodes - 1}), {config.scene.n_cars[0]} cars "
            f"of levels {sorted(set(pop.bottom_levels + pop.top_levels))}; `{_evaluate_level_command(ns, level)}`.  "
            f"Shipped: the {shipped.get('from', 'end of training')}, the model at "
            f"{shipped.get('timesteps', meta['timesteps'])} of the run's {meta['timesteps']} interactions; "
            f"training took {meta['wall_time_s'] / 60:.0f} min wall time on this machine"
            f"{', resumed ' + str(meta['resumes']) + ' times from its checkpoints' if meta.get('resumes') else ''} "
            f"(git {meta['git_revision'][:10]}).\n"
        )
        section = ns.readme_section or f"level{level}"
        replace_section(section, body)
        if out == PolicyStore().level_dir(level) / "evaluation.json":  # a shipped level's own evaluation changed
            refresh_claims_section()
    return 0


# ---------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="levelk-sumo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("baseline", help="rule-based ego in level-0 traffic (default 50 cars)")
    add_config_args(p)
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode (episode i uses seed+i)")
    add_fanout_args(p)
    p.add_argument("--store", default=None, help="policy store folder (default: policies/)")
    p.add_argument("--out", default=None, help="write the summary JSON here (and the resolved config beside it)")
    p.add_argument("--update-readme", action="store_true", help="write the table into README.md's baseline section")
    p.set_defaults(func=cmd_baseline)

    p = sub.add_parser("train-level", help="train one level of the curriculum (resumes a killed run)")
    p.add_argument("--level", type=int, default=None)
    p.add_argument("--config", help="YAML file of TrainConfig fields")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a TrainConfig field, e.g. agent.learning_rate=1e-4")
    p.add_argument("--runs", default="runs", help="scratch folder of runs (logs, checkpoints)")
    p.add_argument("--store", default=None, help="policy store folder (default: policies/)")
    p.set_defaults(func=cmd_train_level)

    p = sub.add_parser("curriculum", help="train levels 1..MAX in order, skipping trained ones, resuming an interrupted one")
    p.add_argument("--max-level", type=int, default=5)
    p.add_argument("--config", help="YAML file of TrainConfig fields (level is set per step)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE")
    p.add_argument("--runs", default="runs")
    p.add_argument("--store", default=None)
    p.set_defaults(func=cmd_curriculum)

    p = sub.add_parser("evaluate-level", help="evaluate a trained level over seeded episodes")
    add_level_args(p, episodes=500)
    add_fanout_args(p)
    p.add_argument("--update-readme", action="store_true")
    p.add_argument("--readme-section", default=None, help="README section to fill (default: level<k>)")
    p.add_argument("--out", default=None, help="write the summary here (default: the store's evaluation.json for the "
                   "level's own evaluation, results/evaluate_level/level<k>-<hash>.json with --set/--config/--env-level)")
    p.set_defaults(func=cmd_evaluate_policy)

    p = sub.add_parser("bench", help="env decisions/s vs the SUMO limit")
    add_config_args(p)
    p.add_argument("--n-cars", type=int, default=50)
    p.add_argument("--decisions", type=int, default=2000, help="decisions per measurement")
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds (env, its SUMO replay, level-5 env); medians reported")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-training", action="store_true", help="skip the training-throughput measurement")
    p.add_argument("--update-readme", action="store_true", help="write the printout into README.md's bench section")
    p.add_argument("--train-envs", type=int, default=2)
    p.add_argument("--store", default=None, help="policy store whose levels drive the level-5 env (default: policies/)")
    p.add_argument("--stand-ins", action="store_true", help="untrained networks for every learned level of the level-5 env")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("claims", help="the paper's claims checked against results/matrix/ and policies/level<k>/evaluation.json")
    p.add_argument("--matrix", default=None, help="check the matrix claims against this matrix.json alone (e.g. of other traffic)")
    p.add_argument("--readme-section", default=None, help="README section to fill with --matrix (default: claims)")
    p.add_argument("--update-readme", action="store_true", help="write the table into README.md's claims section")
    p.set_defaults(func=cmd_claims)

    matrix_commands.add_commands(sub)  # evaluate, plots
    headroom_command.add_command(sub)
    p = sub.add_parser("replay", help="a recorded episode in sumo-gui, or continued from a saved moment",
                       description=replay_command.replay_doc(), formatter_class=argparse.RawDescriptionHelpFormatter)
    replay_command.add_arguments(p)
    p.set_defaults(func=replay_command.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    ns = parser.parse_args(argv)
    try:
        return ns.func(ns)
    except (ConfigError, ScenarioError, SumoNotFoundError, PolicyError, RecordingError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
