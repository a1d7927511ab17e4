"""The ``contact-causes`` command: a saved matrix's (or one evaluation's) background contacts by cause.

Nothing runs: the table is read from the summaries the evaluation wrote (each cell's
``background_contact_causes``).  With ``--update-readme --readme-section NAME`` the table goes into
the docs section NAME, which a page must already hold.
"""

from __future__ import annotations

from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.contact_causes import read_contact_causes
from levelk_sumo.reporting.documents import replace_section, section_page
from levelk_sumo.reporting.tables import contact_causes_table
from levelk_sumo.resources import shown_path


def cmd_contact_causes(ns) -> int:
    if ns.update_readme and not ns.readme_section:
        raise ConfigError(
            "--update-readme needs --readme-section NAME: the docs section to fill with the table"
        )
    if ns.update_readme and section_page(ns.readme_section) is None:
        raise ConfigError(f"no page of README.md or docs/ holds a section {ns.readme_section!r} to fill")
    report = read_contact_causes(ns.source)
    print(contact_causes_table(report))
    if ns.update_readme:
        replace_section(ns.readme_section, contact_causes_section(report, ns.readme_section))
    return 0


def contact_causes_section(report: dict, section: str) -> str:
    """The docs section of the table: the table, where it was read from, the command that wrote it."""
    source = shown_path(report["source"])
    return (
        contact_causes_table(report) + f"\n\nRead from `{source}` by "
        f"`python -m levelk_sumo.cli contact-causes {source} --readme-section {section} --update-readme`.\n"
    )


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
    p.set_defaults(func=cmd_contact_causes)
