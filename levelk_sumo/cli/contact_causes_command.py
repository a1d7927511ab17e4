"""The ``contact-causes`` command: a saved matrix's (or one evaluation's) background contacts by cause.

Nothing runs: the table is read from the summaries the evaluation wrote (each cell's
``background_contact_causes``).  With ``--update-readme --readme-section NAME`` the table goes into
the docs section NAME, which a page must already hold.
"""

from __future__ import annotations

from pathlib import Path

from levelk_sumo.cli.common import command_line
from levelk_sumo.cli.publishing import Publishes, publish
from levelk_sumo.evaluation.contact_causes import read_contact_causes
from levelk_sumo.reporting.tables import contact_causes_table
from levelk_sumo.resources import shown_path


def cmd_contact_causes(ns) -> int:
    report = read_contact_causes(ns.source)
    print(contact_causes_table(report))
    if ns.update_readme:
        publish(
            ns, ns.readme_section, contact_causes_section(report, command_line(ns)), Path(report["source"])
        )
    return 0


def contact_causes_section(report: dict, command: str) -> str:
    """The docs section of the table: the table, where it was read from, the command that wrote it."""
    return contact_causes_table(report) + f"\n\nRead from `{shown_path(report['source'])}` by `{command}`.\n"


def add_command(sub) -> None:
    p = sub.add_parser(
        "contact-causes", help="a matrix's (or one evaluation's) contacts between other cars, by cause"
    )
    p.add_argument(
        "source",
        metavar="MATRIX_DIR_OR_JSON",
        help="a matrix folder (or its matrix.json), or one evaluation "
        "summary JSON (e.g. of evaluate-level --out X.json)",
    )
    p.add_argument(
        "--readme-section",
        default=None,
        help="the docs section to fill with --update-readme (required with it)",
    )
    p.add_argument(
        "--update-readme",
        action="store_true",
        help="publish: the table into the docs section --readme-section",
    )
    p.set_defaults(func=cmd_contact_causes, publishes=Publishes())
