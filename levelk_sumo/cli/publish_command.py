"""The ``publish`` command: a docs section written again from a committed result and its recorded
command, without running anything.

``publish TARGET``: TARGET is a result inside an experiment (its path) or a docs section recorded by
one (``section:<name>`` in its ``commands.yaml``).  The recorded command names the section, through
the same rules as when it ran (``--readme-section`` or the command's default), and the kind of body.
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from levelk_sumo.cli.common import every_level_command
from levelk_sumo.cli.publishing import Publishes, publish, publishing_section
from levelk_sumo.errors import ConfigError
from levelk_sumo.experiments import CLI, experiment_names, read_commands
from levelk_sumo.reporting.documents import section_page
from levelk_sumo.resources import CHECKOUT, experiment_dir, experiment_of, shown_path
from levelk_sumo.schema import read_record


def _record(path: Path, kind: str, name: str | None = None) -> dict:
    """The result of kind ``kind`` at ``path`` (or ``path/name`` for a folder), brought to the current schema."""
    path = path / name if name and path.is_dir() else path
    if not path.is_file():
        raise ConfigError(f"no result at {shown_path(path)} to publish")
    return read_record(path, kind)


def _safety_table(result: Path, command: str, section: str) -> str:
    from levelk_sumo.cli.safety_command import safety_section

    return safety_section(_record(result, "safety_comparison"), result, section_page(section))


def _safety_own(result: Path, command: str, section: str) -> str:
    from levelk_sumo.cli.safety_command import own_population_section

    return own_population_section(
        _record(result, "own_population", "own_population.json"), result / "own_population.json"
    )


def _safety_causes(result: Path, command: str, section: str) -> str:
    from levelk_sumo.cli.safety_command import causes_section

    return causes_section(_record(result, "safety_causes"), result)


def _traffic_table(result: Path, command: str, section: str) -> str:
    from levelk_sumo.reporting.tables import traffic_table_body

    return traffic_table_body(
        _record(result, "traffic_table", "traffic_table.json"),
        command,
        shown_path(result / "traffic_table.json"),
    )


def _env_table(result: Path, command: str, section: str) -> str:
    from levelk_sumo.reporting.tables import env_table_body

    return env_table_body(
        _record(result, "env_table", "env_table.json"), command, shown_path(result / "env_table.json")
    )


def _contact_causes(result: Path, command: str, section: str) -> str:
    from levelk_sumo.cli.contact_causes_command import contact_causes_section
    from levelk_sumo.evaluation.contact_causes import read_contact_causes

    return contact_causes_section(read_contact_causes(str(result)), command)


def _lateral_resolution(result: Path, command: str, section: str) -> str:
    from levelk_sumo.performance.lateral_resolution import markdown

    return markdown(_record(result, "lateral_resolution"))


def _seeds_table(result: Path, command: str, section: str) -> str:
    from levelk_sumo.reporting.tables import seeds_table

    if section == "seeds":
        return seeds_table(experiment_of(result) / "results" / "seeds")
    # a named section (e.g. seeds_v1): its own folder, and its command for every level k
    return seeds_table(experiment_of(result) / "results" / section, every_level_command(command))


def _matrix_seeds(result: Path, command: str, section: str) -> str:
    from levelk_sumo.cli.matrix_commands import named_seeds_matrix_body
    from levelk_sumo.reporting.tables import seeds_matrix_body

    matrix = _record(result, "matrix_seeds", "matrix_seeds.json")
    if section == "matrix_seeds":
        return seeds_matrix_body(matrix, command)
    # a named section (e.g. matrix_seeds_v1): its figures beside the matrix unless the command said --figures
    words = shlex.split(command)
    figures = Path(words[words.index("--figures") + 1]) if "--figures" in words else None
    folder = result if result.is_dir() else result.parent
    figures = folder if figures is None else figures if figures.is_absolute() else CHECKOUT / figures
    return named_seeds_matrix_body(matrix, command, folder, figures, section)


#: the recorded command's subcommand -> the body of its section, from its result, the command and the section
RENDERERS = {
    "safety-table": _safety_table,
    "safety-own": _safety_own,
    "safety-causes": _safety_causes,
    "traffic-table": _traffic_table,
    "env-table": _env_table,
    "contact-causes": _contact_causes,
    "lateral-resolution": _lateral_resolution,
}
#: the same for a subcommand run with ``--seeds``: the section of its estimates over training seeds (computed
#: from files) and its renderer; the per-level sections the same run fills are not rendered from files
SEEDS_RENDERERS = {"evaluate": ("matrix_seeds", _matrix_seeds), "evaluate-level": ("seeds", _seeds_table)}


def renderer_of(command: str, section: str | None = None):
    """The renderer of a recorded command's ``section`` (:data:`RENDERERS`, :data:`SEEDS_RENDERERS`), or None;
    without ``section``, of any section the command fills."""
    words = shlex.split(command[len(CLI) + 1 :]) if command.startswith(CLI + " ") else []
    if not words:
        return None
    if words[0] in RENDERERS:
        return RENDERERS[words[0]]
    seeds_section, render = SEEDS_RENDERERS.get(words[0], (None, None))
    named_seeds = section is not None and section.startswith(
        f"{seeds_section}_"
    )  # e.g. seeds_v1, matrix_seeds_v1
    if "--seeds" not in words or not (section in (None, seeds_section) or named_seeds):
        return None
    return render


def resolve(target: str, parse, root: Path = CHECKOUT) -> tuple[Path, str, str]:
    """(result, recorded command, section) of a result path or a recorded section name; ``parse``
    turns a recorded command line into its options (the CLI's parser)."""
    if target.startswith("section:") or "/" not in target:
        name = target.removeprefix("section:")
        for experiment in (experiment_dir(e, root) for e in experiment_names(root)):
            outputs = read_commands(experiment)["outputs"]
            command = outputs.get(f"section:{name}")
            if command is not None:
                results = [o for o, c in outputs.items() if c == command and not o.startswith("section:")]
                result = experiment / results[0] if results else _source_of(parse(command))
                return result, command, name
        for experiment in (experiment_dir(e, root) for e in experiment_names(root)):
            for output, command in read_commands(experiment)["outputs"].items():
                if not output.startswith("section:") and _fills(command, parse) == name:
                    return experiment / output, command, name
        raise ConfigError(f"no experiment records a command for the docs section {name!r}")
    result = Path(target)
    experiment = experiment_of(result, root)
    if experiment is None:
        raise ConfigError(f"{target} is not inside an experiment ({root / 'experiments'}/<name>/)")
    inside = result.resolve().relative_to(experiment.resolve()).as_posix()
    command = read_commands(experiment)["outputs"].get(inside)
    if command is None:
        raise ConfigError(f"{shown_path(experiment / 'commands.yaml')} records no command for {inside}")
    return result, command, _section_of(command, parse(command))


def parser_of(subparsers) -> callable:
    """A recorded command line's options, parsed by the CLI's own subcommand parsers."""

    def parse(command: str) -> argparse.Namespace:
        if not command.startswith(CLI + " "):
            raise ConfigError(f"not a {CLI} command: {command!r}")
        words = shlex.split(command[len(CLI) + 1 :])
        if not words or words[0] not in subparsers.choices:
            raise ConfigError(f"the recorded command {command!r} names no known subcommand")
        return subparsers.choices[words[0]].parse_args(words[1:])

    return parse


def _fills(command: str, parse) -> str | None:
    """The docs section a recorded command fills with --update-readme, if any."""
    if "--update-readme" not in shlex.split(command):
        return None
    try:
        return publishing_section(parse(command))
    except (ConfigError, SystemExit):
        return None


def _source_of(ns: argparse.Namespace) -> Path:
    source = getattr(ns, "source", None)
    if source is None:
        raise ConfigError("the recorded command names no result")
    return CHECKOUT / source


def _section_of(command: str, ns: argparse.Namespace) -> str:
    section = publishing_section(ns)
    if section is None:
        raise ConfigError(f"the recorded command {command!r} fills no docs section")
    return section


def cmd_publish(ns) -> int:
    result, command, section = resolve(ns.target, parser_of(ns.subparsers))
    render = renderer_of(command, section)
    if render is None:
        shown = sorted(RENDERERS) + [f"{c} --seeds" for c in sorted(SEEDS_RENDERERS)]
        raise ConfigError(
            f"publish renders the sections of {', '.join(shown)}; {section!r} comes from "
            f"`{command}`: run that command (make experiment NAME=... --only ...) to write it"
        )
    body = render(result if result.is_absolute() else CHECKOUT / result, command, section)
    if publish(None, section, body) is None:  # the section keeps its recorded producer
        raise ConfigError(f"no page holds a section {section!r} to fill")
    print(f"published {section} from {shown_path(result)} (`{command}`)")
    return 0


def _target_section(ns: argparse.Namespace) -> str:
    return resolve(ns.target, parser_of(ns.subparsers))[2]


def add_command(sub) -> None:
    p = sub.add_parser(
        "publish",
        help="write a docs section again from a committed result and its recorded command (nothing runs)",
    )
    p.add_argument("target", help="a result inside experiments/<name>/, or a recorded docs section's name")
    p.set_defaults(
        func=cmd_publish, update_readme=True, publishes=Publishes(section=_target_section), subparsers=sub
    )
