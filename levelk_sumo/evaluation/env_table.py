"""A curriculum x environment table: levels of several policy stores (rows), each evaluated in several env
configs (columns), over training seeds.

A cell is (level, row, column, training seed): level k of ``<row store>/seed<s>`` evaluated in the column's
env, in level k's own training population (:func:`evaluation_env_config`), on the same episodes (seeds
``first_seed + i``) as every other cell.  Cells are saved to ``<out>/cells/`` as they finish and read back
instead of recomputed (:func:`run_specs`).  Over several training seeds each (level, row, column) also gets
the across-seed estimate of :mod:`levelk_sumo.evaluation.across_seeds` (the crossed bootstrap over training
seeds and shared episodes); with one seed, each cell's own 95 % Wilson intervals stand.
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from levelk_sumo.agents.store import PolicyStore, seed_store
from levelk_sumo.config import EnvConfig, identity_dict
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.evaluation.across_seeds import bootstrap_record, summarise_across_seeds
from levelk_sumo.evaluation.episodes import own_population_config
from levelk_sumo.evaluation.fanout import (
    build_spec,
    cell_summary,
    cells_by_key,
    episode_results,
    reuse_by_key,
    run_specs,
)
from levelk_sumo.resources import shown_path
from levelk_sumo.rules import EVALUATION_SEED, check_level
from levelk_sumo.schema import write_record

#: A row's or a column's name: it goes into the cells' file names.
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
RECORD = "env_table.json"


def check_names(names: Sequence[str], what: str) -> None:
    """A ConfigError naming a bad or repeated row or column name."""
    for name in names:
        if not NAME.fullmatch(name):
            raise ConfigError(
                f"{what} name {name!r}: use letters, digits, '_', '.' or '-' (it names the cells' files)"
            )
    repeated = sorted({n for n in names if list(names).count(n) > 1})
    if repeated:
        raise ConfigError(f"{what} name(s) {repeated} given more than once")


def cell_label(level: int, row: str, column: str, seed: int) -> str:
    return f"level{level}_{row}_seed{seed}_in_{column}"


def row_stores(
    rows: Mapping[str, str | Path | None], seeds: Sequence[int]
) -> dict[tuple[str, int], PolicyStore]:
    """The store of each (row, training seed)."""
    return {(row, s): seed_store(root, s) for row, root in rows.items() for s in seeds}


def require_levels(stores: Mapping[tuple[str, int], PolicyStore], levels: Sequence[int]) -> None:
    """A PolicyError naming the row and every level a row's seed lacks, before any spec is built."""
    for (row, _), store in stores.items():
        try:
            store.require(levels)
        except PolicyError as exc:
            raise PolicyError(f"row {row!r}: {exc}") from None


def env_table_specs(
    levels: Sequence[int],
    stores: Mapping[tuple[str, int], PolicyStore],
    columns: Mapping[str, EnvConfig],
    seeds: Sequence[int],
    episodes: int,
    first_seed: int = EVALUATION_SEED,
) -> list[tuple[dict[str, Any], Any]]:
    """((level, row, column, seed), spec) of every cell, levels, rows, columns, seeds in order."""
    rows = list(dict.fromkeys(row for row, _ in stores))
    cells = []
    for level in levels:
        for row in rows:
            for column, base in columns.items():
                config = own_population_config(level, None, base, "env-table")
                for s in seeds:
                    spec = build_spec(
                        level, cell_label(level, row, column, s), config, stores[row, s], first_seed, episodes
                    )
                    cells.append(({"level": level, "row": row, "column": column, "seed": s}, spec))
    return cells


def run_env_table(
    levels: Sequence[int],
    rows: Mapping[str, str | Path | None],
    columns: Mapping[str, EnvConfig],
    seeds: Sequence[int] = (0,),
    episodes: int = 500,
    first_seed: int = EVALUATION_SEED,
    out: Path | None = None,
    backend=None,
    progress: bool = True,
    column_files: Mapping[str, str | None] | None = None,
    reuse_from: Sequence[Path] = (),
) -> dict[str, Any]:
    """Run (or read back) every cell; write ``<out>/env_table.json``.  ``rows``: name -> store root (None:
    the shipped one); ``columns``: name -> the env config; ``column_files``: name -> the YAML it was read
    from (None: the default config), as the record shows it; ``reuse_from``: folders whose cells of the
    same key (the same episodes of the same policies in the same env, such as a level's own-population
    evaluation over seeds) are copied in instead of run again."""
    from levelk_sumo.evaluation.fanout import LocalBackend

    backend = backend or LocalBackend()
    t0 = time.perf_counter()
    try:
        levels = [check_level(level) for level in levels]
        check_names(list(rows), "row")
        check_names(list(columns), "column")
        if not levels or not rows or not columns or not seeds:
            raise ConfigError(
                "an env table needs at least one level, one row, one column and one training seed"
            )
        stores = row_stores(rows, seeds)
        require_levels(stores, levels)  # named before any spec is built or episode runs
        cells = env_table_specs(levels, stores, columns, seeds, episodes, first_seed)
        reused = []
        if out is not None and reuse_from:
            reused = reuse_by_key([spec for _, spec in cells], cells_by_key(reuse_from), out)
        records, computed = run_specs(
            [spec for _, spec in cells], backend, out, progress, description="env table"
        )
    finally:
        backend.close()
    table: dict[str, Any] = {
        "levels": list(levels),
        "episodes": episodes,
        "first_seed": first_seed,
        "training_seeds": list(seeds),
        "backend": backend.label,
        "wall_time_s": round(time.perf_counter() - t0, 1),
        "cells_computed": computed,
        "cells_reused": reused,  # copied from another command's cells of the same key
        "rows": {row: shown_path(seed_store(root, 0).root.parent) for row, root in rows.items()},
        "columns": {name: identity_dict(config) for name, config in columns.items()},
        "column_files": {
            name: (shown_path(f) if f else None)
            for name, f in (column_files or dict.fromkeys(columns)).items()
        },
        "cells": [{**where, **cell_summary(records[spec.name])} for where, spec in cells],
    }
    if len(seeds) > 1:
        table["bootstrap"] = bootstrap_record()
        table["across_seeds"] = [
            {
                "level": level,
                "row": row,
                "column": column,
                **summarise_across_seeds(
                    {
                        where["seed"]: episode_results(records[spec.name])
                        for where, spec in cells
                        if (where["level"], where["row"], where["column"]) == (level, row, column)
                    }
                ),
            }
            for level in levels
            for row in rows
            for column in columns
        ]
    if out is not None:
        write_record(out / RECORD, table)
    return table
