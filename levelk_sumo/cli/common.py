"""Options and helpers that several commands share."""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

from levelk_sumo.agents.store import PolicyStore, seed_store
from levelk_sumo.config import EnvConfig, load_config, parse_overrides
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.episodes import OUTCOMES
from levelk_sumo.evaluation.fanout import (
    LocalBackend,
    RecordingTarget,
    make_backend,
    record_episodes,
    run_spec,
)
from levelk_sumo.resources import (
    CHECKOUT,
    SHIPPED_EXPERIMENT,
    experiment_dir,
    experiment_of,
    shipped_policies,
)
from levelk_sumo.rules import EVALUATION_SEED

OUTPUTS = Path(
    "outputs"
)  # where results go without --out or --update-readme (relative to the current directory)
# the shipped curriculum's committed results: written only with --update-readme
SHIPPED_RESULTS = experiment_dir(SHIPPED_EXPERIMENT) / "results"
DOCS = CHECKOUT / "docs"  # the committed figures: likewise


def positive_int(text: str) -> int:
    """An argparse type: a whole number >= 1 (``--workers 0`` is refused by name, not read as "all")."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(
            f"must be at least 1, got {value} (leave the option out for all cores)"
        )
    return value


def env_config_from_args(ns: argparse.Namespace, defaults: dict[str, str] | None = None) -> EnvConfig:
    """The EnvConfig of ``--config`` and ``--set`` on top of ``defaults`` (unknown keys are named)."""
    return env_config_of(ns.config, ns.set, defaults)


def env_config_of(
    path: str | Path | None, sets: list[str] | None, defaults: dict[str, str] | None = None
) -> EnvConfig:
    """The EnvConfig of the YAML file ``path`` (None: the default config) with the ``--set`` items ``sets``
    and ``defaults`` applied on top, as ``--config`` and ``--set`` give it (unknown keys are named)."""
    overrides = dict(defaults or {})
    overrides.update(parse_overrides(sets or []))
    return load_config(EnvConfig, path, overrides)


def store_of(ns: argparse.Namespace) -> PolicyStore:
    """The levels of training seed ``--training-seed`` (default 0) in the store root ``--store``
    (default: the shipped ``policies/``)."""
    return seed_store(getattr(ns, "store", None), getattr(ns, "training_seed", 0))


def unshipped_options(ns: argparse.Namespace, training_seed: bool = True) -> list[str]:
    """The options that make a level command's evaluation another one than the shipped level's own:
    another ``--store``, ``--training-seed`` (unless ``training_seed`` is False), ``--env-level``,
    ``--config`` or ``--set`` (as typed)."""
    store = getattr(ns, "store", None)
    problems = (
        [] if store is None or Path(store).resolve() == shipped_policies().resolve() else [f"--store {store}"]
    )
    problems += (
        [f"--training-seed {ns.training_seed}"] if training_seed and getattr(ns, "training_seed", 0) else []
    )
    problems += [f"--env-level {ns.env_level}"] if getattr(ns, "env_level", None) is not None else []
    problems += [f"--config {ns.config}"] if getattr(ns, "config", None) else []
    problems += [f"--agent {ns.agent}"] if getattr(ns, "agent", None) else []
    problems += [f"--set {kv}" for kv in getattr(ns, "set", None) or []]
    return problems


def results_dir(ns: argparse.Namespace) -> Path:
    """With --update-readme, the results folder of the experiment whose policy store the command
    reads (``--shield-store``, ``--policy-store`` or ``--store`` inside ``experiments/<name>/``, the
    first given; the shipped curriculum otherwise); without it, ``outputs/``."""
    if not getattr(ns, "update_readme", False):
        return OUTPUTS
    for store in (
        getattr(ns, "shield_store", None),
        getattr(ns, "policy_store", None),
        getattr(ns, "store", None),
    ):
        experiment = experiment_of(store) if store else None
        if experiment is not None:
            return experiment / "results"
    return SHIPPED_RESULTS


def add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="YAML file of EnvConfig fields")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config field (repeatable)")


def add_level_args(p: argparse.ArgumentParser, episodes: int) -> None:
    """The env config options, --level, --env-level, --episodes, --seed and --store of a command on one trained level."""
    add_config_args(p)
    p.add_argument("--level", type=int, required=True)
    p.add_argument(
        "--env-level",
        type=int,
        default=None,
        help="population of a level-j environment (default: its training one)",
    )
    add_episode_args(p, episodes)
    add_store_args(p)


def add_episode_args(p: argparse.ArgumentParser, episodes: int = 500, per: str = "") -> None:
    """``--episodes`` (default ``episodes``; ``per``: what each count is of, e.g. "per cell") and ``--seed``,
    the seed of the first episode (episode i uses seed + i; every cell plays the same ones)."""
    p.add_argument("--episodes", type=int, default=episodes, help=f"episodes {per}".strip())
    p.add_argument(
        "--seed", type=int, default=EVALUATION_SEED, help="seed of the first episode (episode i uses seed+i)"
    )


def add_store_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--store", default=None, help="store root: <store>/seed<s>/level<k> (default: the shipped policies/)"
    )
    p.add_argument("--training-seed", type=int, default=0, help="which training seed's levels (default 0)")


def add_fanout_args(p: argparse.ArgumentParser, record: bool = True) -> None:
    """--workers, --ray-address, --no-progress (and --record-collisions) of the evaluation commands."""
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="worker processes or Ray actors, at least 1 (default: all cores / cluster CPUs)",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        help="run on a Ray cluster (e.g. auto, ray://host:10001, local; "
        "default: RAY_ADDRESS if set, else local processes)",
    )
    if record:
        p.add_argument(
            "--record-collisions",
            default=None,
            metavar="DIR",
            help="run the collision episodes again, recorded for `replay`, into DIR/seed_<seed>",
        )
        p.add_argument(
            "--record",
            default=None,
            metavar="DIR",
            help="run the episodes ending in --record-outcomes again, recorded for `replay`, into DIR/seed_<seed>",
        )
        p.add_argument(
            "--record-outcomes",
            default="collision",
            help="comma-separated outcomes that --record keeps, of success, collision, timeout (default collision)",
        )
    p.add_argument("--no-progress", action="store_true")


def add_publish_arg(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--update-readme",
        action="store_true",
        help=f"publish: write {what} (committed files; without it nothing committed changes)",
    )


def run_batch(
    ns: argparse.Namespace, spec, description: str, cells: Path | None = None
) -> tuple[list, float]:
    """The spec's episodes on the chosen backend (and, with --record-collisions or --record, the
    episodes of the chosen outcomes run again and recorded for ``replay``); the results and the wall time (s).
    ``cells``: a folder whose ``cells/`` keeps the spec's record, read back instead of run again."""
    folder = ns.record or ns.record_collisions
    kept = (
        {"collision"}
        if ns.record_collisions
        else {o.strip() for o in ns.record_outcomes.split(",") if o.strip()}
    )
    if folder and (not kept or kept - set(OUTCOMES)):  # before any episode runs
        raise ConfigError(
            f"--record-outcomes takes outcomes of {', '.join(OUTCOMES)}, got {ns.record_outcomes!r}"
        )
    t0 = time.perf_counter()
    results = run_spec(
        spec,
        make_backend(ns.workers, ns.ray_address),
        progress=not ns.no_progress,
        description=description,
        out=cells,
    )
    if folder:
        hit = [r for r in results if r.outcome in kept]
        again = record_episodes(
            spec, [r.seed for r in hit], RecordingTarget(str(folder)), LocalBackend(ns.workers)
        )
        for first, rerun in zip(hit, again):
            if (rerun.outcome, rerun.steps) != (first.outcome, first.steps):
                print(
                    f"warning: seed {first.seed} re-ran as {rerun.outcome} after {rerun.steps} decisions, not "
                    f"{first.outcome} after {first.steps}: the controller is not deterministic",
                    file=sys.stderr,
                )
        print(
            f"recorded {len(hit)} {'/'.join(sorted(kept))} episode(s) in {folder}: "
            f"{' '.join(f'seed_{r.seed}' for r in hit) or '-'} (python -m levelk_sumo.cli replay DIR/seed_<seed>)"
        )
    return results, time.perf_counter() - t0


def command_line(ns: argparse.Namespace) -> str:
    """The command line this run was started with, as recorded (``main`` sets it)."""
    return getattr(ns, "command_line", None) or "python -m levelk_sumo.cli"


def every_level_command(command: str) -> str:
    """A recorded ``evaluate-level`` command as the one command of every level: its ``--level N`` as ``--level k``."""
    return re.sub(r"--level(=| )\d+\b", "--level k", command)


def wrote(ns: argparse.Namespace, *paths: Path) -> None:
    """Note files or folders this run wrote: ``main`` records its command line for those inside an experiment."""
    ns.__dict__.setdefault("outputs", []).extend(Path(p) for p in paths)


def published(ns: argparse.Namespace, section: str, source: Path) -> None:
    """Note that this run filled docs section ``section`` from the result ``source``: recorded in the
    experiment holding ``source`` as the output ``section:<name>``."""
    experiment = experiment_of(source)
    if experiment is not None:
        ns.__dict__.setdefault("sections", []).append((experiment, section))
