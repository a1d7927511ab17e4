"""A level trained in each traffic, evaluated in each traffic: the 2 x 2 table of docs/traffic.md.

Rows: the level's policy trained in paper traffic (the shipped one) and the one trained in SUMO
traffic (``experiments/sumo_traffic/train.yaml``, its own store); columns: evaluated in paper and in
SUMO traffic.  Every cell plays the same episodes (seeds ``first_seed + i``, by default those of
``evaluate-level``) in the level's own training population, 50 cars, and reports each outcome
with its 95 % Wilson interval and the episodes with a background collision.  Cells are saved to
``<out>/cells/`` as they finish and read back instead of recomputed (keyed as matrix cells).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.config import TRAFFICS, EnvConfig, identity_dict
from levelk_sumo.evaluation.episodes import own_population_config
from levelk_sumo.evaluation.fanout import build_spec, cell_summary, run_specs, write_record
from levelk_sumo.rules import EVALUATION_SEED

TRAINED_IN = TRAFFICS  # the rows: where each policy was trained


def cell_label(level: int, trained_in: str, traffic: str) -> str:
    return f"level{level}_trained_{trained_in}_in_{traffic}"


def traffic_table_specs(
    level: int,
    stores: dict[str, PolicyStore],
    base: EnvConfig,
    episodes: int,
    first_seed: int = EVALUATION_SEED,
) -> list[tuple[str, str, Any]]:
    """(trained in, evaluated in, spec) of every cell; ``stores`` maps each row (paper, sumo) to its store."""
    cells = []
    for trained_in in TRAINED_IN:
        for traffic in TRAFFICS:
            config = own_population_config(
                level, None, dataclasses.replace(base, traffic=traffic), "traffic-table"
            )
            spec = build_spec(
                level,
                cell_label(level, trained_in, traffic),
                config,
                stores[trained_in],
                first_seed,
                episodes,
            )
            cells.append((trained_in, traffic, spec))
    return cells


def run_traffic_table(
    level: int,
    stores: dict[str, PolicyStore],
    base: EnvConfig,
    episodes: int = 500,
    first_seed: int = EVALUATION_SEED,
    out: Path | None = None,
    backend=None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or read back) the four cells; write ``<out>/traffic_table.json``."""
    from levelk_sumo.evaluation.fanout import LocalBackend

    backend = backend or LocalBackend()
    t0 = time.perf_counter()
    try:
        cells = traffic_table_specs(level, stores, base, episodes, first_seed)
        records, computed = run_specs(
            [spec for _, _, spec in cells], backend, out, progress, description="traffic table"
        )
    finally:
        backend.close()
    table = {
        "level": level,
        "episodes": episodes,
        "first_seed": first_seed,
        "backend": backend.label,
        "wall_time_s": round(time.perf_counter() - t0, 1),
        "cells_computed": computed,
        "stores": {name: str(store.root) for name, store in stores.items()},
        "config": identity_dict(base),
        "cells": [
            {
                "trained_in": trained_in,
                "traffic": traffic,
                **cell_summary(records[spec.name], drop=("policy", "label")),
            }
            for trained_in, traffic, spec in cells
        ],
    }
    if out is not None:
        write_record(out / "traffic_table.json", table)
    return table
