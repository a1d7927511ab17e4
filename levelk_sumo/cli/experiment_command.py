"""The ``experiment`` command: list the experiments, or run one's recorded commands again, in order."""

from __future__ import annotations

import shlex
import subprocess
import sys

from levelk_sumo.errors import ConfigError
from levelk_sumo.experiments import CLI, experiment_commands, experiment_names
from levelk_sumo.resources import CHECKOUT, experiment_dir, in_checkout


def cmd_experiment(ns) -> int:
    if not in_checkout():
        raise ConfigError("experiments are folders of a checkout (experiments/<name>/): run it from one")
    if ns.name is None:
        for name in experiment_names():
            print(f"{name}: {len(experiment_commands(name))} recorded command(s), {experiment_dir(name)}")
        return 0
    pairs = experiment_commands(ns.name)
    if ns.only:
        pairs = [(o, c) for o, c in pairs if o == ns.only or o.startswith(ns.only.rstrip("/") + "/")]
        if not pairs:
            raise ConfigError(f"experiment {ns.name!r} records no command for {ns.only!r}")
    for output, command in pairs:
        print(f"{output}: {command}")
        if ns.dry_run:
            continue
        if not command.startswith(CLI + " "):
            raise ConfigError(f"{ns.name}/commands.yaml: {output}: not a {CLI} command: {command!r}")
        argv = [sys.executable, "-m", "levelk_sumo.cli", *shlex.split(command[len(CLI) + 1 :])]
        status = subprocess.run(argv, cwd=CHECKOUT).returncode
        if status != 0:
            print(f"error: {command!r} failed with status {status}", file=sys.stderr)
            return status
    return 0


def add_command(sub) -> None:
    p = sub.add_parser(
        "experiment",
        help="list the experiments (experiments/<name>/), or run one's recorded commands again in order",
    )
    p.add_argument("name", nargs="?", default=None, help="the experiment (a folder of experiments/)")
    p.add_argument("--only", default=None, help="only the command(s) recorded for this output (a path in it)")
    p.add_argument("--dry-run", action="store_true", help="print the commands without running them")
    p.set_defaults(func=cmd_experiment)
