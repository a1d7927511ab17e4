"""The claims section: which results it is computed from, and its rewrite."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.cli.common import SHIPPED_RESULTS
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.claims import check_claims, read_claim_results
from levelk_sumo.reporting.documents import section_page
from levelk_sumo.reporting.tables import claims_readme_body
from levelk_sumo.resources import CHECKOUT, shown_path
from levelk_sumo.rules import MERGING_LEVELS


def across_seed_results_complete() -> bool:
    """The across-seed matrix and the across-seed evaluations of levels 1, 3 and 5 are all published."""
    return (SHIPPED_RESULTS / "matrix_seeds" / "matrix_seeds.json").is_file() and all(
        (SHIPPED_RESULTS / "seeds" / f"level{k}.json").is_file() for k in MERGING_LEVELS
    )


def missing_claim_inputs(matrix_file: Path, source: Path | None) -> list[Path]:
    """The files the claims would be judged on that do not exist (a partial table is refused)."""
    if not Path(matrix_file).is_file():
        return [Path(matrix_file)]
    if source is None:
        return []
    if Path(matrix_file).name == "matrix_seeds.json":
        return [p for p in (Path(source) / f"level{k}.json" for k in MERGING_LEVELS) if not p.is_file()]
    store = PolicyStore(source)
    return [
        store.level_dir(k) / "evaluation.json"
        for k in MERGING_LEVELS
        if not (store.level_dir(k) / "evaluation.json").is_file()
    ]


def claims_sources(ns: argparse.Namespace | None) -> tuple[Path, Path | None, str, str]:
    """Matrix file, store (None for a matrix of other traffic), README footer and section of ``claims``."""
    if (ns is None or ns.matrix is None) and across_seed_results_complete():
        return (
            SHIPPED_RESULTS / "matrix_seeds" / "matrix_seeds.json",
            SHIPPED_RESULTS / "seeds",
            "Judged on the estimates over training seeds: `experiments/curriculum/results/matrix_seeds/matrix_seeds.json` and "
            "`experiments/curriculum/results/seeds/level<k>.json`, by `python -m levelk_sumo.cli claims --update-readme`.",
            "claims",
        )
    if ns is None or ns.matrix is None:
        store = PolicyStore().root
        return (
            SHIPPED_RESULTS / "matrix" / "matrix.json",
            store,
            f"Computed from `experiments/curriculum/results/matrix/matrix.json` and `{shown_path(store)}/level<k>/evaluation.json` by "
            "`python -m levelk_sumo.cli claims --update-readme` (which `make evaluate` and `make evaluate-level` "
            "also run).",
            "claims",
        )
    section = ns.readme_section or "claims"
    evaluations = getattr(ns, "evaluations", None)
    if evaluations:
        return (
            Path(ns.matrix),
            Path(evaluations),
            f"Judged on the estimates over training seeds: `{ns.matrix}` and `{evaluations}/level<k>.json`, by "
            f"`python -m levelk_sumo.cli claims --matrix {ns.matrix} --evaluations {evaluations}"
            f"{' --beside-shipped' if getattr(ns, 'beside_shipped', False) else ''} "
            f"--readme-section {section} --update-readme`.",
            section,
        )
    return (
        Path(ns.matrix),
        None,
        f"Computed from `{ns.matrix}` alone by `python -m levelk_sumo.cli claims --matrix {ns.matrix} "
        f"--readme-section {section} --update-readme`.",
        section,
    )


def matrix_figure_link(matrix_file: Path, page: Path | None, root: Path = CHECKOUT) -> str | None:
    """The link from ``page`` to the ``matrix.png`` beside ``matrix_file`` (e.g.
    ``../experiments/sumo_traffic/results/matrix/matrix.png`` from docs/), if both are in the repository and the figure exists."""
    matrix_file = Path(
        matrix_file
    )  # read as the claims read it: from the current directory (or the repository)
    figure = (
        matrix_file if matrix_file.is_absolute() or matrix_file.exists() else root / matrix_file
    ).resolve()
    figure = figure.with_name("matrix.png")
    if page is None or not figure.is_file() or not figure.is_relative_to(Path(root).resolve()):
        return None
    return Path(os.path.relpath(figure, Path(page).resolve().parent)).as_posix()


SHIPPED_BESIDE = "v0: the shipped curriculum"  # the head of the verdicts ``--beside-shipped`` adds


def shipped_claims_beside(ns: argparse.Namespace | None) -> tuple[str, list] | None:
    """With ``--beside-shipped`` (and ``--matrix``): the shipped curriculum's claims over its training seeds,
    to show each verdict beside the matrix's (:data:`SHIPPED_BESIDE`); else None.  Refused without ``--matrix``
    (the shipped claims beside themselves) or while the shipped estimates over seeds are not all computed."""
    if ns is None or not getattr(ns, "beside_shipped", False):
        return None
    if ns.matrix is None or not getattr(ns, "evaluations", None):
        raise ConfigError(
            "--beside-shipped sets the shipped claims over seeds beside another curriculum's: it needs --matrix "
            "(a matrix_seeds.json) and --evaluations, so that both judge the same claims"
        )
    if not across_seed_results_complete():
        raise ConfigError(
            "--beside-shipped: the shipped estimates over training seeds are not all computed "
            "(experiments/curriculum/results/matrix_seeds/ and seeds/level<k>.json)"
        )
    matrix_file, store_root, _, _ = claims_sources(None)
    # claims_table refuses beside claims that are not the same ones (a matrix without every cell)
    return SHIPPED_BESIDE, check_claims(*read_claim_results(matrix_file, store_root))


def claims_section_body(ns: argparse.Namespace | None = None) -> tuple[str, str]:
    """The claims section ``claims_sources`` names, and its body: for the claims of a matrix alone
    (``--matrix``), the matrix table and its figure above the claims; with ``--beside-shipped`` the shipped
    curriculum's verdicts beside."""
    matrix_file, store_root, footer, section = claims_sources(ns)
    figure = matrix_figure_link(matrix_file, section_page(section)) if store_root is None else None
    return section, claims_readme_body(
        matrix_file,
        store_root,
        footer,
        with_matrix=store_root is None,
        figure=figure,
        beside=shipped_claims_beside(ns),
    )


def refresh_claims_section(ns: argparse.Namespace | None = None) -> None:
    """Rewrite the table of the paper's claims from the results it names (levelk_sumo.evaluation.claims)."""
    from levelk_sumo.cli.publishing import publish  # publishing imports the commands' common helpers

    publish(ns, *claims_section_body(ns))
