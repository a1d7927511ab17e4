"""Command line: ``python -m levelk_sumo.cli <command>`` (installed as ``levelk-sumo``).

Commands:
  baseline  level-0 (rule-based) ego against level-0 traffic: success/collision/time-out rates
  bench     env decisions/s with 50 level-0 cars beside the SUMO limit, and their ratio
  evaluate  the policy-level x environment-level matrix (success/collision/time-out), figures
  plots     redraw the matrix and training-curve figures from saved results
  replay    show a recorded episode in sumo-gui, or continue the co-simulation from a saved moment

Every command takes ``--config FILE.yaml`` and ``--set key=value`` overrides of the env
config (e.g. ``--set scene.n_cars=[50,50]``); unknown keys are rejected by name.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import sys
import time
from pathlib import Path


from levelk_sumo.config import EnvConfig, load_config, parse_overrides, save_config, to_dict
from levelk_sumo.errors import ConfigError, PolicyError, ScenarioError, SumoNotFoundError

REPO_ROOT = Path(__file__).resolve().parent.parent
RESULTS_DIR = REPO_ROOT / "results"
README = REPO_ROOT / "README.md"
DEFAULT_EVALUATION_SEED = 2_000_000  # evaluate-level, headroom: episode i uses this + i (training: 1_000_000.., 1_500_000..)


def _env_config(ns: argparse.Namespace, defaults: dict[str, str] | None = None) -> EnvConfig:
    overrides = dict(defaults or {})
    overrides.update(parse_overrides(ns.set or []))
    return load_config(EnvConfig, ns.config, overrides)


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="YAML file of EnvConfig fields")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config field (repeatable)")


def replace_readme_section(name: str, body: str, readme: Path = README) -> bool:
    """Replace the text between ``<!-- name:start -->`` and ``<!-- name:end -->`` in the README."""
    if not readme.is_file():
        return False
    text = readme.read_text()
    pattern = re.compile(rf"(<!-- {re.escape(name)}:start -->\n).*?(<!-- {re.escape(name)}:end -->)", re.S)
    if not pattern.search(text):
        return False
    readme.write_text(pattern.sub(lambda m: m.group(1) + body.rstrip() + "\n" + m.group(2), text))
    return True


def _claims_sources(ns: argparse.Namespace | None) -> tuple[Path, Path | None, str, str]:
    """Matrix file, store (None for a matrix of other traffic), README footer and section of ``claims``."""
    from levelk_sumo.policy_store import PolicyStore

    if ns is None or ns.matrix is None:
        return (RESULTS_DIR / "matrix" / "matrix.json", PolicyStore().root,
                "Computed from `results/matrix/matrix.json` and `policies/level<k>/evaluation.json` by "
                "`python -m levelk_sumo.cli claims --update-readme` (which `make evaluate` and `make evaluate-level` "
                "also run).", "claims")
    section = ns.readme_section or "claims"
    return (Path(ns.matrix), None,
            f"Computed from `{ns.matrix}` alone by `python -m levelk_sumo.cli claims --matrix {ns.matrix} "
            f"--readme-section {section} --update-readme`.", section)


def refresh_claims_section(ns: argparse.Namespace | None = None) -> None:
    """Rewrite README.md's table of the paper's claims from the results it names (levelk_sumo.claims)."""
    from levelk_sumo.claims import claims_readme_body

    matrix_file, store_root, footer, section = _claims_sources(ns)
    if replace_readme_section(section, claims_readme_body(matrix_file, store_root, footer, with_matrix=store_root is None)):
        print(f"updated README.md ({section} section)")


def cmd_claims(ns: argparse.Namespace) -> int:
    """The paper's claims checked against the standard results, or against the matrix of ``--matrix`` alone."""
    from levelk_sumo.claims import check_claims, claims_table, read_results

    matrix_file, store_root, _, _ = _claims_sources(ns)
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


def outcome_table(summary: dict) -> str:
    """Markdown table of the three outcome rates with their 95 % intervals, and how much of those
    episodes the ego stood still."""
    rows = ["| outcome | rate | 95 % CI | ego standing (< 0.2 m/s) |", "|---|---|---|---|"]
    for name in ("success", "collision", "timeout"):
        s = summary[name]
        standing = s.get("mean_stopped_fraction")
        stood = f"{100 * standing:.0f} % of the decisions" if standing is not None and s["count"] else "–"
        rows.append(f"| {name} | {100 * s['rate']:.1f} % | {100 * s['ci95'][0]:.1f}–{100 * s['ci95'][1]:.1f} % | {stood} |")
    return "\n".join(rows)


def run_batch(ns: argparse.Namespace, spec, description: str) -> tuple[list, float]:
    """The spec's episodes on the chosen backend (and, with --record-collisions, its collisions
    run again and recorded for ``replay``); the results and the wall time (s)."""
    from levelk_sumo.fanout import LocalBackend, Recording, make_backend, record_episodes, run_spec

    t0 = time.perf_counter()
    results = run_spec(spec, make_backend(ns.workers, ns.ray_address), progress=not ns.no_progress, description=description)
    if ns.record_collisions:
        hit = [r for r in results if r.outcome == "collision"]
        again = record_episodes(spec, [r.seed for r in hit], Recording(str(ns.record_collisions)), LocalBackend(ns.workers))
        for first, rerun in zip(hit, again):
            if (rerun.outcome, rerun.steps) != (first.outcome, first.steps):
                print(f"warning: seed {first.seed} re-ran as {rerun.outcome} after {rerun.steps} decisions, not "
                      f"{first.outcome} after {first.steps}: the controller is not deterministic", file=sys.stderr)
        print(f"recorded {len(hit)} collision episode(s) in {ns.record_collisions}: "
              f"{' '.join(f'seed_{r.seed}' for r in hit) or '-'} (python -m levelk_sumo.cli replay DIR/seed_<seed>)")
    return results, time.perf_counter() - t0


def cmd_baseline(ns: argparse.Namespace) -> int:
    from levelk_sumo.evaluation import format_summary, rule_based_ego, summarise
    from levelk_sumo.fanout import build_spec
    from levelk_sumo.policy_store import PolicyStore

    config = rule_based_ego(_env_config(ns, {"scene.n_cars": "[50,50]"}))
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
        if replace_readme_section("baseline", body):
            print("updated README.md (baseline section)")
    return 0


# ---------------------------------------------------------------------------- bench


def cmd_bench(ns: argparse.Namespace) -> int:
    from levelk_sumo.bench import format_bench, run_bench
    from levelk_sumo.policy_store import PolicyStore

    config = _env_config(ns, {"scene.n_cars": f"[{ns.n_cars},{ns.n_cars}]"})
    store_root = None if ns.stand_ins else PolicyStore(ns.store).root
    result = run_bench(config, ns.decisions, rounds=ns.rounds, seed=ns.seed, training=not ns.no_training,
                       train_envs=ns.train_envs, store_root=store_root)
    text = format_bench(result)
    print(text)
    if ns.json:
        print(json.dumps(result))
    if ns.update_readme and replace_readme_section("bench", f"```\n$ make bench\n{text}\n```"):
        print("updated README.md (bench section)")
    return 0


# ---------------------------------------------------------------------------- training & evaluation


TRAIN_CONFIGS = REPO_ROOT / "configs" / "train"


def train_config_files(level: int, user_file: str | None) -> list[Path]:
    """The YAML files of a level's TrainConfig: ``configs/train/level<k>.yaml`` (the shipped
    run's settings, if the file exists), then the user's ``--config`` on top."""
    files = [TRAIN_CONFIGS / f"level{level}.yaml"]
    files = [f for f in files if f.is_file()]
    return files + ([Path(user_file)] if user_file else [])


def cmd_train_level(ns: argparse.Namespace) -> int:
    from levelk_sumo.training import TrainConfig, finished_run_in_store, train_level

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
    from levelk_sumo.policy_store import PolicyStore, check_level
    from levelk_sumo.training import TrainConfig, train_level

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


def evaluation_env_config(level: int, env_level: int | None, base: EnvConfig) -> EnvConfig:
    """The env a level-``level`` policy is evaluated in: its task, 50 cars, and the population of
    a level-``env_level`` environment (cars of levels 0..env_level; default: its own training population)."""
    import dataclasses

    from levelk_sumo.policy_store import task_of_level
    from levelk_sumo.training import curriculum_population

    population = curriculum_population(level) if env_level is None else curriculum_population(env_level + 1)
    task = dataclasses.replace(base.task, task=task_of_level(level) if level > 0 else base.task.task)
    return dataclasses.replace(base, task=task, population=population)


def _evaluate_level_command(ns: argparse.Namespace, level: int) -> str:
    """The command that reproduces this evaluation: the make target for the shipped store."""
    default_seed = ns.seed == DEFAULT_EVALUATION_SEED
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
    evaluation; otherwise a file of its own under results/evaluate_level/ (named by a hash of the
    config and the policy), so that an evaluation in other traffic never overwrites the shipped one."""
    if ns.out:
        return Path(ns.out)
    if ns.env_level is None and not ns.set and not ns.config:
        return store.level_dir(level) / "evaluation.json"
    digest = hashlib.sha256(json.dumps(to_dict(config), sort_keys=True).encode())
    digest.update((store.level_dir(level) / "model.zip").read_bytes())  # another store's policy: another file
    return RESULTS_DIR / "evaluate_level" / f"level{level}-{digest.hexdigest()[:8]}.json"


def cmd_evaluate_policy(ns: argparse.Namespace) -> int:
    from levelk_sumo.evaluation import format_summary, summarise
    from levelk_sumo.fanout import build_spec
    from levelk_sumo.policy_store import PolicyStore, check_level

    level = check_level(ns.level)
    store = PolicyStore(ns.store)
    store.require([level])
    config = evaluation_env_config(level, ns.env_level, _env_config(ns, {"scene.n_cars": "[50,50]"}))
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
        if replace_readme_section(section, body):
            print(f"updated README.md ({section} section)")
        if out == PolicyStore().level_dir(level) / "evaluation.json":  # a shipped level's own evaluation changed
            refresh_claims_section()
    return 0


# ---------------------------------------------------------------------------- main


def add_level_args(p: argparse.ArgumentParser, episodes: int) -> None:
    """The env config options, --level, --env-level, --episodes, --seed and --store of a command on one trained level."""
    _add_config_args(p)
    p.add_argument("--level", type=int, required=True)
    p.add_argument("--env-level", type=int, default=None, help="population of a level-j environment (default: its training one)")
    p.add_argument("--episodes", type=int, default=episodes)
    p.add_argument("--seed", type=int, default=DEFAULT_EVALUATION_SEED, help="seed of the first episode (episode i uses seed+i)")
    p.add_argument("--store", default=None, help="policy store folder (default: policies/)")


def add_fanout_args(p: argparse.ArgumentParser, record: bool = True) -> None:
    """--workers, --ray-address, --no-progress (and --record-collisions) of the evaluation commands."""
    p.add_argument("--workers", type=int, default=None, help="worker processes or Ray actors (default: all cores / cluster CPUs)")
    p.add_argument("--ray-address", default=None, help="run on a Ray cluster (e.g. auto, ray://host:10001, local; "
                   "default: RAY_ADDRESS if set, else local processes)")
    if record:
        p.add_argument("--record-collisions", default=None, metavar="DIR",
                       help="run the collision episodes again, recorded for `replay`, into DIR/seed_<seed>")
    p.add_argument("--no-progress", action="store_true")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="levelk-sumo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("baseline", help="rule-based ego in level-0 traffic (default 50 cars)")
    _add_config_args(p)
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
    p.add_argument("--runs", default=str(REPO_ROOT / "runs"), help="scratch folder of runs (logs, checkpoints)")
    p.add_argument("--store", default=None, help="policy store folder (default: policies/)")
    p.set_defaults(func=cmd_train_level)

    p = sub.add_parser("curriculum", help="train levels 1..MAX in order, skipping trained ones, resuming an interrupted one")
    p.add_argument("--max-level", type=int, default=5)
    p.add_argument("--config", help="YAML file of TrainConfig fields (level is set per step)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE")
    p.add_argument("--runs", default=str(REPO_ROOT / "runs"))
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
    _add_config_args(p)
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

    from levelk_sumo.matrix import add_matrix_commands  # evaluate, plots

    add_matrix_commands(sub)

    from levelk_sumo.headroom import add_headroom_command

    add_headroom_command(sub)

    from levelk_sumo import replay

    p = sub.add_parser("replay", help="a recorded episode in sumo-gui, or continued from a saved moment",
                       description=replay.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    replay.add_arguments(p)
    p.set_defaults(func=replay.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    ns = parser.parse_args(argv)
    try:
        return ns.func(ns)
    except (ConfigError, ScenarioError, SumoNotFoundError, PolicyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
