"""Experiments as folders of data: ``experiments/<name>/`` holds its config, its policy stores
(``policies/``), its results (``results/``), its docs page (``README.md``, with generated sections)
and ``commands.yaml``, the command lines that produced each of them, recorded as they were run.

A command that writes inside an experiment records itself there (:func:`record_outputs`);
``python -m levelk_sumo.cli experiment NAME`` runs an experiment's recorded commands again, in order.
"""

from __future__ import annotations

import shlex
from collections.abc import Iterable, Sequence
from pathlib import Path

import yaml

from levelk_sumo.errors import ConfigError
from levelk_sumo.resources import CHECKOUT, EXPERIMENTS, experiment_of, relative_to_checkout

COMMANDS_FILE = "commands.yaml"
CLI = "python -m levelk_sumo.cli"
_HEADER = (
    "# The command lines that produced this experiment's files, as they were run from the repository root.\n"
    "# Recorded by the commands themselves (levelk_sumo/experiments.py); `python -m levelk_sumo.cli experiment\n"
    "# {name}` runs them again in this order.  outputs: file or folder (relative to the experiment) -> command.\n"
)


def recorded_command(argv: Sequence[str], root: Path = CHECKOUT) -> str:
    """``python -m levelk_sumo.cli`` and ``argv`` as typed, with absolute paths inside ``root`` made
    relative to it (so that the record holds on any checkout)."""

    def shown(word: str) -> str:
        prefix, _, value = word.partition("=") if word.startswith("--") and "=" in word else ("", "", word)
        if value.startswith("/"):
            relative = relative_to_checkout(value, root)
            if relative is not None:
                value = relative
        return f"{prefix}={value}" if prefix else value

    return " ".join([CLI, *(shlex.quote(shown(w)) for w in argv)])


def commands_file(experiment: Path) -> Path:
    return experiment / COMMANDS_FILE


def read_commands(experiment: Path) -> dict:
    """An experiment's ``commands.yaml``: ``{"outputs": {path: command}, "notes": {...}}``."""
    path = commands_file(experiment)
    if not path.is_file():
        return {"outputs": {}}
    try:
        record = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path} is not valid YAML: {exc}") from None
    if not isinstance(record, dict) or not isinstance(record.get("outputs", {}), dict):
        raise ConfigError(f"{path}: expected a mapping with an 'outputs' mapping of path -> command")
    record.setdefault("outputs", {})
    return record


def write_commands(experiment: Path, record: dict) -> Path:
    path = commands_file(experiment)
    body = yaml.safe_dump(record, sort_keys=False, width=10_000, allow_unicode=True)
    path.write_text(_HEADER.format(name=experiment.name) + body)
    return path


def record_outputs(outputs: Iterable[Path], command: str, root: Path = CHECKOUT) -> list[Path]:
    """Record ``command`` as the producer of each output that lies inside an experiment of ``root``
    (a later run of another command for the same output replaces it); the commands files written."""
    by_experiment: dict[Path, list[str]] = {}
    for output in outputs:
        experiment = experiment_of(output, root)
        if experiment is not None:
            inside = Path(output).resolve().relative_to(experiment.resolve()).as_posix()
            by_experiment.setdefault(experiment, []).append(inside)
    written = []
    for experiment, names in by_experiment.items():
        record = read_commands(experiment)
        changed = False
        for name in names:
            if record["outputs"].get(name) != command:
                record["outputs"][name] = command
                changed = True
        if changed:
            written.append(write_commands(experiment, record))
    return written


def record_sections(sections: Iterable[tuple[Path, str]], command: str) -> list[Path]:
    """Record ``command`` as the producer of each (experiment, docs section) pair, as output ``section:<name>``."""
    written = []
    for experiment in {e for e, _ in sections}:
        record = read_commands(experiment)
        names = [f"section:{s}" for e, s in sections if e == experiment]
        if any(record["outputs"].get(n) != command for n in names):
            record["outputs"].update({n: command for n in names})
            written.append(write_commands(experiment, record))
    return written


def experiment_names(root: Path = CHECKOUT) -> list[str]:
    folder = root / EXPERIMENTS
    return sorted(p.name for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []


def experiment_commands(name: str, root: Path = CHECKOUT) -> list[tuple[str, str]]:
    """The (output, command) pairs of experiment ``name``, in recorded order, each command once."""
    if name not in experiment_names(root):
        raise ConfigError(f"no experiment {name!r} in {root / EXPERIMENTS}; known: {experiment_names(root)}")
    outputs = read_commands(root / EXPERIMENTS / name)["outputs"]
    seen, pairs = set(), []
    for output, command in outputs.items():
        if command not in seen:
            seen.add(command)
            pairs.append((output, command))
    return pairs
