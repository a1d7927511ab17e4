"""The one guard of publishing (``--update-readme``), checked by ``main`` before any episode runs
or any file is written.

A command that publishes declares what it fills with ``p.set_defaults(publishes=Publishes(...))``:
its default docs section, and which options make a run another one than that section's (such a run
must name its own section with ``--readme-section``).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from levelk_sumo.cli.common import published
from levelk_sumo.errors import ConfigError
from levelk_sumo.reporting.documents import replace_section, section_page
from levelk_sumo.resources import in_checkout
from levelk_sumo.sumo.scenarios import other_scenarios_folder


@dataclass(frozen=True)
class Publishes:
    """What a command's ``--update-readme`` fills.

    ``section``: its default docs section (a name, or a function of the options; None: the run must
    name one with ``--readme-section``).  ``departures``: the options, as typed, that make this run
    another one than the default section's.  ``prefix``: a named section must start with it.
    """

    section: str | Callable[[argparse.Namespace], str | None] | None = None
    departures: Callable[[argparse.Namespace], list[str]] | None = None
    prefix: str | None = None

    def default_section(self, ns: argparse.Namespace) -> str | None:
        return self.section(ns) if callable(self.section) else self.section


def publishing_section(ns: argparse.Namespace) -> str | None:
    """The docs section this run fills with ``--update-readme`` (None where the command names none)."""
    rule = getattr(ns, "publishes", None)
    named = getattr(ns, "readme_section", None)
    return named or (rule.default_section(ns) if rule else None)


def check_publishing(ns: argparse.Namespace) -> None:
    """Refuse, naming the problem, a publishing run that could not or should not publish."""
    rule = getattr(ns, "publishes", None)
    named = getattr(ns, "readme_section", None)
    if rule is not None and named and rule.prefix and not named.startswith(rule.prefix):
        raise ConfigError(f"--readme-section {named!r}: this command fills sections named {rule.prefix}...")
    if not getattr(ns, "update_readme", False):
        return
    if not in_checkout():
        raise ConfigError(
            "--update-readme writes the repository's README.md, docs/ and experiments/: run it from a "
            "checkout (an installed package is never written; without --update-readme results go to outputs/)"
        )
    if getattr(ns, "agent", None):
        raise ConfigError(
            "--update-readme publishes the project's levels; an --agent's results go to outputs/ or --out"
        )
    road = other_scenarios_folder()
    if road is not None:
        raise ConfigError(
            f"--update-readme publishes results of the shipped scenarios, and LEVELK_SUMO_SCENARIOS={road} holds "
            "other files: unset it, or leave out --update-readme (results go to outputs/ or --out)"
        )
    if rule is None:
        return
    default = rule.default_section(ns)
    section = named or default
    if section is None:
        raise ConfigError("--update-readme needs --readme-section NAME: the docs section to fill")
    departures = rule.departures(ns) if rule.departures else []
    if section == default and departures:
        raise ConfigError(
            f"--update-readme with {', '.join(departures)} would fill the docs section {default!r} of the "
            "default run with another one: pass --readme-section NAME (the docs section to fill)"
        )
    if section_page(section) is None:
        raise ConfigError(f"no page of README.md, docs/ or experiments/ holds a section {section!r} to fill")


def publish(
    ns: argparse.Namespace | None, section: str, body: str, source: Path | None = None
) -> Path | None:
    """The one writer of a docs section: ``body`` into ``section`` (on whichever page holds it); for a
    result ``source`` inside an experiment, this run's command is recorded there as the section's
    publisher.  The page written, or None if no page holds the section."""
    page = replace_section(section, body)
    if ns is not None and source is not None:
        published(ns, section, Path(source))
    return page
