"""The ``evaluate`` (the policy x environment matrix) and ``plots`` commands."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import time
from pathlib import Path

from levelk_sumo.agents.store import parse_seeds, require_seeds, seed_store
from levelk_sumo.cli.claims_section import refresh_claims_section
from levelk_sumo.cli.common import (
    DOCS,
    OUTPUTS,
    SHIPPED_RESULTS,
    add_config_args,
    add_fanout_args,
    add_publish_arg,
    add_store_args,
    command_line,
    env_config_from_args,
    results_dir,
    store_of,
    wrote,
)
from levelk_sumo.cli.publishing import Publishes, publish
from levelk_sumo.config import identity_dict, to_dict
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.fanout import LocalBackend, make_backend
from levelk_sumo.evaluation.matrix import (
    DEFAULT_BASE_SEED,
    make_spec,
    measure_speedup,
    parse_levels,
    run_matrix,
    run_matrix_over_seeds,
    select_cells,
    select_cells_over_seeds,
    standard_config,
    write_matrix,
)
from levelk_sumo.reporting.documents import section_page
from levelk_sumo.reporting.figures import (
    load_matrix,
    make_figures,
    plot_matrix,
    plot_training_curve_bands,
    plot_training_curves,
)
from levelk_sumo.reporting.tables import (
    MATRIX_LEGEND,
    improvement_table,
    markdown_table,
    readme_body,
    seeds_matrix_body,
    wall_note,
)
from levelk_sumo.resources import shown_path
from levelk_sumo.schema import read_record

#: The results folder suffix of the standard matrix in SUMO traffic (docs/traffic.md).
SUMO_TRAFFIC_TAG = "_sumo_traffic"


def results_tag(base) -> str:
    """The suffix of a non-standard matrix's results folder: ``_sumo_traffic`` for the standard
    matrix in SUMO traffic, else a hash of the config (``_<8 hex digits>``)."""
    if identity_dict(base) == identity_dict(dataclasses.replace(standard_config(), traffic="sumo")):
        return SUMO_TRAFFIC_TAG
    return "_" + hashlib.sha256(json.dumps(identity_dict(base), sort_keys=True).encode()).hexdigest()[:8]


def cmd_evaluate(ns) -> int:
    t0 = time.perf_counter()
    if ns.readme_section and ns.seeds is None:
        raise ConfigError("--readme-section names the section of a matrix over training seeds: add --seeds")
    base = env_config_from_args(ns, {"scene.n_cars": "[50,50]"})
    standard = to_dict(base) == to_dict(standard_config())
    tag = "" if standard else results_tag(base)
    rows_tag = (
        f"_{Path(ns.policy_store).name}" if ns.policy_store else ""
    )  # rows of another store: a folder of their own
    out = (
        Path(ns.out) if ns.out else results_dir(ns) / f"matrix{tag}{rows_tag}"
    )  # a held-out config gets its own folder
    figures = (
        Path(ns.figures)
        if ns.figures
        else (DOCS if standard and ns.update_readme and not ns.policy_store else out)
    )
    if ns.seeds is not None:
        if ns.policy_store:
            raise ConfigError("--policy-store takes one training seed's rows (--training-seed), not --seeds")
        return evaluate_over_seeds(ns, base, standard, tag, t0)
    store = store_of(ns)
    policy_store = seed_store(ns.policy_store, ns.training_seed) if ns.policy_store else None
    rows, cols = select_cells(
        store, base, parse_levels(ns.levels), parse_levels(ns.env_levels), policy_store=policy_store
    )  # before any worker starts
    if ns.speedup:
        measure_speedup(
            make_spec(rows[0], cols[0], base, store, ns.episodes, ns.seed, policy_store=policy_store)
        )
        print(f"total wall time: {time.perf_counter() - t0:.1f} s")
        return 0
    backend = make_backend(ns.workers, ns.ray_address)
    previous = previous_speedup(out)
    matrix = run_matrix(
        base,
        store,
        out,
        rows,
        cols,
        ns.episodes,
        ns.seed,
        backend,
        progress=not ns.no_progress,
        policy_store=policy_store,
    )
    # the last cell (highest levels: the most learned cars) timed with 1 and 2 local workers when this run computed
    # cells; a matrix read back whole keeps the timing of the run that computed it (the same cell spec)
    spec = make_spec(
        rows[-1],
        cols[-1],
        base,
        store,
        max(1, min(ns.speedup_episodes, ns.episodes)),
        ns.seed,
        policy_store=policy_store,
    )
    if matrix["cells_computed"] and ns.speedup_episodes > 0 and isinstance(backend, LocalBackend):
        matrix["speedup"] = {
            "cell": spec.name,
            "episodes": spec.episodes,
            "spec_key": spec.key,
            **{k: round(v, 3) for k, v in measure_speedup(spec).items()},
        }
        write_matrix(matrix, out)
    elif not matrix["cells_computed"] and previous and previous.get("spec_key") == spec.key:
        matrix["speedup"] = previous
        write_matrix(matrix, out)
    print(markdown_table(matrix))
    print(f"({MATRIX_LEGEND} %)")
    print(wall_note(matrix))
    print(
        f"wrote {out / 'matrix.json'} and {out / 'matrix.csv'}; {len(matrix['cells_computed'])} cell(s) computed, "
        f"{len(matrix['cells']) - len(matrix['cells_computed'])} read back from {out / 'cells'}"
    )
    wrote(ns, out)
    if not ns.no_plots:
        make_figures(matrix, policy_store or store, figures)  # the training curves of the rows' levels
    if ns.update_readme:
        if (
            tag == SUMO_TRAFFIC_TAG and ns.out is None and policy_store is None
        ):  # the standard matrix in SUMO traffic: its claims in docs/traffic.md
            matrix_file = shown_path(out / "matrix.json")
            refresh_claims_section(
                argparse.Namespace(matrix=matrix_file, readme_section="claims_sumo_traffic")
            )
        elif not standard or policy_store is not None:
            print("docs not updated: only the standard 50-car matrix of the shipped store goes there")
        elif publish(ns, "matrix", readme_body(matrix, command_line(ns)), out):
            refresh_claims_section()
    print(
        f"total wall time: {time.perf_counter() - t0:.1f} s ({matrix['backend']}, {matrix['episodes_run']} episodes run)"
    )
    return 0


def previous_speedup(out: Path) -> dict | None:
    """The speed-up record of the matrix saved in ``out`` before this run, if any."""
    try:
        return read_record(out / "matrix.json", "matrix").get("speedup")
    except (OSError, ValueError, AttributeError):  # no readable matrix (a SchemaError is a ValueError)
        return None


def evaluate_over_seeds(ns, base, standard: bool, tag: str, t0: float) -> int:
    """``evaluate --seeds``: the matrix of every training seed, and the across-seed matrix."""
    seeds = parse_seeds(ns.seeds, ns.store)
    require_seeds(ns.store, seeds)
    stores = {s: seed_store(ns.store, s) for s in seeds}
    out = Path(ns.out) if ns.out else results_dir(ns) / f"matrix_seeds{tag}"
    figures = (
        Path(ns.figures)
        if ns.figures
        else (DOCS if standard and ns.update_readme and not ns.readme_section else out)
    )  # a named section's figures stay beside its matrix
    select_cells_over_seeds(
        stores, base, parse_levels(ns.levels), parse_levels(ns.env_levels)
    )  # named before any worker starts
    matrix = run_matrix_over_seeds(
        base,
        stores,
        out,
        parse_levels(ns.levels),
        parse_levels(ns.env_levels),
        ns.episodes,
        ns.seed,
        lambda: make_backend(ns.workers, ns.ray_address),
        progress=not ns.no_progress,
        reuse={0: results_dir(ns) / f"matrix{tag}"},
    )  # seed 0's own matrix: the same cells
    print(markdown_table(matrix))
    print(f"({MATRIX_LEGEND} %, mean over training seeds {seeds})")
    print(improvement_table(matrix))
    print(f"wrote {out / 'matrix_seeds.json'} and each seed's matrix in {out}/seed<s>/")
    wrote(ns, out)
    if not ns.no_plots:
        print(
            f"wrote {plot_matrix(matrix, figures / 'matrix_seeds.png', title_suffix=f' (mean of training seeds {seeds})')}"
        )
        print(f"wrote {plot_training_curve_bands(stores, figures / 'training_curves_seeds.png')}")
    if ns.update_readme:
        if ns.readme_section:  # another config's or store's matrix: its own section, the figures beside it
            body = named_seeds_matrix_body(matrix, command_line(ns), out, figures, ns.readme_section)
            publish(ns, ns.readme_section, body, out)
        elif not standard:
            print(
                "docs not updated: only the standard 50-car matrix goes there (or name a section: --readme-section)"
            )
        else:
            publish(ns, "matrix_seeds", seeds_matrix_body(matrix, command_line(ns)), out)
            refresh_claims_section()
    print(f"total wall time: {time.perf_counter() - t0:.1f} s")
    return 0


def named_seeds_matrix_body(matrix: dict, command: str, out: Path, figures: Path, section: str) -> str:
    """The body of a named across-seed matrix section (e.g. matrix_seeds_v1) of the matrix in ``out``: its
    figures in ``figures``, linked from the page that holds ``section``."""
    page = section_page(section)
    links = Path(os.path.relpath(figures.resolve(), page.resolve().parent)).as_posix()
    return seeds_matrix_body(matrix, command, shown_path(out / "matrix_seeds.json"), links)


def cmd_plots(ns) -> int:
    path = Path(ns.matrix) if ns.matrix else SHIPPED_RESULTS / "matrix" / "matrix.json"
    if not path.is_file():
        raise ConfigError(
            f"plots draws the matrix of {shown_path(path)}, which does not exist: compute it with "
            "`make evaluate` (the shipped one is in a checkout's experiments/curriculum/results/matrix/), "
            "or name one with --matrix"
        )
    matrix = load_matrix(path)
    folder = Path(ns.figures) if ns.figures else (DOCS if ns.update_readme else OUTPUTS / "figures")
    make_figures(matrix, store_of(ns), folder)
    if ns.ablation:
        curves = {
            "full agent (double Q, PER, dueling)": store_of(ns).metadata(1).get("evaluations", []),
            "vanilla DQN": seed_store(ns.ablation, 0).metadata(1).get("evaluations", []),
        }
        print(
            f"wrote {plot_training_curves(curves, folder / 'ablation_level1.png', title='Level 1: full agent vs vanilla DQN')}"
        )
    return 0


def add_commands(sub) -> None:
    """The ``evaluate`` and ``plots`` subcommands."""
    p = sub.add_parser(
        "evaluate", help="the policy-level x environment-level matrix (default 6 x 6, 500 episodes per cell)"
    )
    add_config_args(p)
    p.add_argument("--episodes", type=int, default=500, help="episodes per cell")
    p.add_argument(
        "--levels", default=None, help="policy rows, e.g. 0,1 (default: 0..5, missing ones skipped)"
    )
    p.add_argument(
        "--env-levels",
        default=None,
        help="environment columns, e.g. 0,1 (default: 0..5, missing ones skipped)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=DEFAULT_BASE_SEED,
        help="base seed: episode i of cell (p, e) uses seed + 1000000 p + 100000 e + i",
    )
    add_fanout_args(p, record=False)
    add_store_args(p)
    p.add_argument(
        "--policy-store",
        default=None,
        help="store root of the rows' policies (default: --store), e.g. the "
        "masked levels of experiments/masked/policies in the environments of the shipped levels",
    )
    p.add_argument(
        "--out",
        default=None,
        help="results folder (default: outputs/matrix, with --update-readme the committed "
        "experiments/curriculum/results/matrix; a held-out config: matrix_<hash>)",
    )
    p.add_argument(
        "--figures",
        default=None,
        help="figures folder (default: the results folder; docs/ with --update-readme)",
    )
    p.add_argument(
        "--seeds",
        default=None,
        help="training seeds, e.g. 0,1,2 or all: every seed's matrix on the same "
        "episodes and the across-seed matrix (means, bootstrap CIs, P(improvement)) in matrix_seeds/",
    )
    p.add_argument(
        "--speedup",
        action="store_true",
        help="only time the first selected cell with 1 and 2 worker processes",
    )
    p.add_argument(
        "--speedup-episodes",
        type=int,
        default=100,
        help="after the matrix, time its last cell's first N episodes with 1 and 2 local workers (0: skip)",
    )
    add_publish_arg(
        p,
        "experiments/curriculum/results/matrix/, docs/matrix.png, docs/training_curves.png and the matrix and claims sections",
    )
    p.add_argument(
        "--readme-section",
        default=None,
        help="with --seeds and --update-readme: the docs section (matrix_seeds...) to fill with the matrix over "
        "seeds of another config or store (e.g. matrix_seeds_v1 of experiments/merge_v1/README.md); its figures "
        "stay in the results folder",
    )
    p.add_argument("--no-plots", action="store_true")
    p.set_defaults(
        func=cmd_evaluate,
        publishes=Publishes(
            section=lambda ns: "matrix_seeds" if ns.seeds is not None else "matrix", prefix="matrix_seeds"
        ),
    )

    p = sub.add_parser("plots", help="redraw docs/matrix.png and docs/training_curves.png from saved results")
    p.add_argument(
        "--matrix",
        default=None,
        help="matrix JSON (default: experiments/curriculum/results/matrix/matrix.json)",
    )
    add_store_args(p)
    p.add_argument(
        "--ablation",
        default=None,
        help="a store with a vanilla-DQN level 1: also draw docs/ablation_level1.png",
    )
    p.add_argument(
        "--figures", default=None, help="output folder (default: outputs/figures; docs/ with --update-readme)"
    )
    add_publish_arg(p, "the figures into docs/")
    p.set_defaults(func=cmd_plots)
