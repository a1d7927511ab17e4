"""The policy-level x environment-level evaluation matrix (paper section V, ``make evaluate``).

Row ``p`` is the ego controller: the rule-based level 0 (``p = 0``) or the frozen level-p
policy of the store; column ``e`` is a level-e environment (50 cars of levels 0..e:
``curriculum_population(e + 1)``), or one ``custom`` column when the config sets its own
population (held-out traffic).  Episode ``i`` of cell ``(p, e)`` is reset with seed

    cell_seed(base_seed, p, e) + i = base_seed + 1_000_000 p + 100_000 e + i    (custom: e = 9)

so every cell is reproducible on its own, whichever backend or worker count ran it.
Cells fan out over local worker processes or Ray actors (:mod:`levelk_sumo.evaluation.fanout`); each
worker owns one env (libsumo: one simulation per process), rebuilt only when the cell changes.  A finished cell
is written to ``<out>/cells/p<p>_e<e>-<key>.json`` (key: hash of the cell's config, policy
files, episodes and first seed) and never recomputed.
"""

from __future__ import annotations

import csv
import dataclasses
import time
from pathlib import Path
from typing import Any

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.config import EnvConfig, PopulationParams, to_dict
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.evaluation.across_seeds import bootstrap_record, matrix_statistics, outcome_blocks
from levelk_sumo.evaluation.episodes import OUTCOMES, UNAVOIDABLE, evaluation_env_config, rule_based_ego
from levelk_sumo.evaluation.fanout import (
    EpisodeBatchSpec,
    LocalBackend,
    build_spec,
    episode_results,
    read_batch,
    reuse_records,
    run_specs,
    spec_file,
)
from levelk_sumo.evaluation.stats import CROSSED
from levelk_sumo.resources import shown_path
from levelk_sumo.rules import LEVELS, MATRIX_SEED, MAX_LEVEL, learned_levels, task_of_level
from levelk_sumo.schema import read_record, write_record

CUSTOM = "custom"  # column of a config-given (held-out) population
DEFAULT_BASE_SEED = MATRIX_SEED
MAX_EPISODES = 100_000  # per cell: seeds of different cells never overlap


def cell_seed(base_seed: int, policy: int, env: int | str) -> int:
    """Seed of episode 0 of cell (policy, env); episode i uses ``cell_seed + i``."""
    column = 9 if env == CUSTOM else int(env)
    return int(base_seed) + 1_000_000 * int(policy) + 100_000 * column


def cell_name(policy: int, env: int | str) -> str:
    return f"p{policy}_e{env}" if env != CUSTOM else f"p{policy}_{CUSTOM}"


def cell_config(policy: int, env: int | str, base: EnvConfig) -> EnvConfig:
    """The env of cell (policy, env): the ego's task, the column's population, the rest from ``base``."""
    if env == CUSTOM:
        task = dataclasses.replace(base.task, task=task_of_level(policy)) if policy > 0 else base.task
        config = dataclasses.replace(base, task=task)
    else:
        config = evaluation_env_config(policy, int(env), base)
    return rule_based_ego(config) if policy == 0 else config


def make_spec(
    policy: int,
    env: int | str,
    base: EnvConfig,
    store: PolicyStore,
    episodes: int,
    base_seed: int,
    check: bool = False,
    policy_store: PolicyStore | None = None,
) -> EpisodeBatchSpec:
    """The spec of cell (policy, env): its env config, the policy files it needs, its seeds; the row's
    policy from ``policy_store`` if given (the environment's levels always from ``store``)."""
    return build_spec(
        policy,
        cell_name(policy, env),
        cell_config(policy, env, base),
        store,
        cell_seed(base_seed, policy, env),
        episodes,
        check=check,
        ego_store=policy_store,
    )


# ------------------------------------------------------------------------ running the matrix


def parse_levels(text: str | None) -> list[int] | None:
    """``"0,1,3"`` -> [0, 1, 3] (levels 0..5)."""
    if text is None:
        return None
    try:
        levels = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ConfigError(f"levels must be comma-separated integers like 0,1,3, got {text!r}") from None
    bad = [lv for lv in levels if lv not in LEVELS]
    if bad or not levels:
        raise ConfigError(f"levels must be in 0..{MAX_LEVEL}, got {text!r}")
    return sorted(set(levels))


def select_cells(
    store: PolicyStore,
    base: EnvConfig,
    rows: list[int] | None,
    cols: list[int] | None,
    say=print,
    policy_store: PolicyStore | None = None,
) -> tuple[list[int], list[int | str]]:
    """Rows and columns to run: missing policies skip default ones (with a message), and raise for asked
    ones.  The rows' policies are looked for in ``policy_store`` if given, the columns' levels in ``store``."""
    row_store = policy_store or store

    def check_task(lv, where=store):
        if where.metadata(lv).get("task") != task_of_level(lv):
            raise PolicyError(f"level {lv} in {where.level_dir(lv)} is not a {task_of_level(lv)!r} policy")

    custom = base.population != PopulationParams()
    if custom and cols is not None and list(cols) != [CUSTOM]:
        raise ConfigError("the config sets its own population (one 'custom' column): drop --env-levels")
    if rows is not None:
        row_store.require([p for p in rows if p > 0])
    else:
        rows = [p for p in LEVELS if p == 0 or row_store.has(p)]
        if len(rows) < len(LEVELS):
            say(
                f"skipping policy rows {sorted(set(LEVELS) - set(rows))}: not in the policy store {row_store.root}"
            )
    if custom:
        store.require(learned_levels(base.population))
        out_cols: list[int | str] = [CUSTOM]
    elif cols is not None:
        for e in cols:
            missing = [lv for lv in range(1, e + 1) if not store.has(lv)]
            if missing:
                raise PolicyError(
                    f"environment level {e} draws levels 1..{e}, but level(s) {missing} are missing in "
                    f"{store.root}; train them first (make train-level LEVEL={missing[0]})"
                )
        out_cols = list(cols)
    else:
        out_cols = [e for e in LEVELS if all(store.has(lv) for lv in range(1, e + 1))]
        if len(out_cols) < len(LEVELS):
            say(
                f"skipping environment columns {sorted(set(LEVELS) - set(out_cols))}: their levels are not all in {store.root}"
            )
    for lv in sorted(
        {lv for e in out_cols if e != CUSTOM for lv in range(1, e + 1)}
        | set(learned_levels(base.population))
        | ({p for p in rows if p > 0} if policy_store is None else set())
    ):
        check_task(lv)
    if policy_store is not None:
        for p in rows:
            if p > 0:
                check_task(p, policy_store)
    return rows, out_cols


def run_matrix(
    base: EnvConfig,
    store: PolicyStore,
    out: Path | None,
    rows: list[int] | None = None,
    cols: list[int] | None = None,
    episodes: int = 500,
    base_seed: int = DEFAULT_BASE_SEED,
    backend=None,
    progress: bool = True,
    say=print,
    policy_store: PolicyStore | None = None,
) -> dict[str, Any]:
    """Run (or read back) every selected cell; write ``matrix.json`` and ``matrix.csv`` to ``out``.  With
    ``policy_store`` the rows' policies come from there (e.g. masked levels) and the environments'
    levels from ``store``: the same environments, other rows."""
    if not 1 <= episodes <= MAX_EPISODES:
        raise ConfigError(f"episodes must be in 1..{MAX_EPISODES}, got {episodes}")
    backend = backend or LocalBackend()
    t0 = time.perf_counter()
    try:
        rows, cols = select_cells(store, base, rows, cols, say, policy_store)
        cells = [(p, e) for p in rows for e in cols]
        specs = [
            make_spec(p, e, base, store, episodes, base_seed, policy_store=policy_store) for p, e in cells
        ]
        records, computed = run_specs(specs, backend, out, progress, description="matrix")
    finally:
        backend.close()
    matrix = {
        "rows": rows,
        "columns": cols,
        "episodes": episodes,
        "base_seed": base_seed,
        "seed_rule": "episode i of cell (p, e): base_seed + 1_000_000 p + 100_000 e + i (custom column: e = 9)",
        "backend": backend.label,
        "wall_time_s": round(time.perf_counter() - t0, 1),
        "cells_computed": computed,
        "episodes_run": episodes * len(computed),
        "worker_time_s": round(sum(records[s.name]["worker_time_s"] for s in specs), 1),
        "store": shown_path(store.root),
        "config": to_dict(base),
        **({"policy_store": shown_path(policy_store.root)} if policy_store is not None else {}),
        "cells": [
            {
                "policy": p,
                "env": e,
                **{k: v for k, v in records[s.name].items() if k not in ("results", "policy", "label")},
            }
            for (p, e), s in zip(cells, specs)
        ],
    }
    if out is not None:
        write_matrix(matrix, out)
    return matrix


CSV_FIELDS = (
    ["policy", "env", "episodes", "first_seed"]
    + [f"{o}_{f}" for o in OUTCOMES for f in ("rate", "ci_low", "ci_high", "count")]
    + ["mean_reward", "mean_time"]
)
#: Episodes with two other cars touching, and the pairs in all.
CSV_BACKGROUND_FIELDS = [
    "background_collision_rate",
    "background_collision_ci_low",
    "background_collision_ci_high",
    "background_collision_count",
    "background_collision_pairs",
]


def write_matrix(matrix: dict[str, Any], out: Path) -> None:
    """``out/matrix.json`` (everything) and ``out/matrix.csv`` (one row per cell: the outcomes, the collisions
    unavoidable at spawn, the background collisions, and where a cell recorded them the episodes and pairs
    of each cause of contact between other cars and the collisions of each fault class)."""
    write_record(out / "matrix.json", matrix)
    names = OUTCOMES + (UNAVOIDABLE,)
    fields = CSV_FIELDS + [f"{UNAVOIDABLE}_{f}" for f in ("rate", "ci_low", "ci_high", "count")]
    causes = next(
        (list(c["background_contact_causes"]) for c in matrix["cells"] if "background_contact_causes" in c),
        [],
    )
    cause_fields = [f"contact_{cause}_{f}" for cause in causes for f in ("episodes", "pairs")]
    faults = next((list(c["collision_faults"]) for c in matrix["cells"] if "collision_faults" in c), [])
    fault_fields = [f"fault_{fault}_{f}" for fault in faults for f in ("rate", "ci_low", "ci_high", "count")]
    with (out / "matrix.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields + CSV_BACKGROUND_FIELDS + cause_fields + fault_fields)
        writer.writeheader()
        for c in matrix["cells"]:
            row = {k: c[k] for k in ("policy", "env", "episodes", "first_seed", "mean_reward", "mean_time")}
            for o in names:
                row.update(
                    {
                        f"{o}_rate": c[o]["rate"],
                        f"{o}_ci_low": c[o]["ci95"][0],
                        f"{o}_ci_high": c[o]["ci95"][1],
                        f"{o}_count": c[o]["count"],
                    }
                )
            b = c["background_collisions"]
            row.update(
                zip(CSV_BACKGROUND_FIELDS, (b["rate"], b["ci95"][0], b["ci95"][1], b["count"], b["pairs"]))
            )
            for cause, s in c.get("background_contact_causes", {}).items():  # none where none were recorded
                row.update({f"contact_{cause}_episodes": s["episodes"], f"contact_{cause}_pairs": s["pairs"]})
            for fault, s in c.get("collision_faults", {}).items():  # none where the classes were not recorded
                row.update(
                    {
                        f"fault_{fault}_rate": s["rate"],
                        f"fault_{fault}_ci_low": s["ci95"][0],
                        f"fault_{fault}_ci_high": s["ci95"][1],
                        f"fault_{fault}_count": s["count"],
                    }
                )
            writer.writerow(row)


def measure_speedup(spec: EpisodeBatchSpec, say=print) -> dict[str, float]:
    """Wall time (s) of one cell with 1 and with 2 warm worker processes, and their ratio (start-up shown apart)."""
    walls, results = {}, {}
    for workers in (1, 2):
        backend = LocalBackend(workers, in_process=False, warm=spec)
        t0 = time.perf_counter()
        records, _ = run_specs([spec], backend, out=None, progress=False)
        end = time.perf_counter()
        walls[workers], results[workers] = end - backend.started, records[spec.name]["results"]
        say(
            f"cell {spec.name}, {spec.episodes} episodes, {workers} worker(s): {walls[workers]:.1f} s "
            f"(+ {backend.started - t0:.1f} s start-up and warm-up episode)"
        )
    if results[1] != results[2]:
        raise RuntimeError(f"cell {spec.name} gave different episodes with 1 and 2 workers")
    result = {"wall_1_s": walls[1], "wall_2_s": walls[2], "speedup": walls[1] / walls[2]}
    say(f"speed-up 1 -> 2 workers: {result['speedup']:.2f}x")
    return result


def standard_config() -> EnvConfig:
    """The paper's evaluation env: defaults with 50 cars."""
    from levelk_sumo.config import load_config

    return load_config(EnvConfig, None, {"scene.n_cars": "[50,50]"})


# ------------------------------------------------------------------------ over training seeds

#: P(row a's success > row b's) over every environment: the paper's comparative claims.
COMPARISONS = ((3, 1), (5, 1), (5, 3))
#: "The higher-level environments" against which levels 3 and 5 are said to generalise better than level 1.
HIGH_ENVS = (4, 5)
HIGH_COMPARISONS = ((3, 1), (5, 1))


def comparisons_of(rows: list[int], cols: list[int | str]) -> list[tuple[int, int, list[int | str]]]:
    """The comparisons (a, b, environments) a matrix of ``rows`` x ``cols`` holds: ``COMPARISONS`` over
    every column, and ``HIGH_COMPARISONS`` over ``HIGH_ENVS`` where the matrix has more columns than those."""
    found = [(a, b, list(cols)) for a, b in COMPARISONS if a in rows and b in rows]
    high = [e for e in cols if e in HIGH_ENVS]
    if high and high != list(cols):
        found += [(a, b, high) for a, b in HIGH_COMPARISONS if a in rows and b in rows]
    return found


def select_cells_over_seeds(
    stores: dict[int, PolicyStore], base: EnvConfig, rows: list[int] | None, cols: list[int] | None, say=print
) -> tuple[list[int], list[int | str]]:
    """The rows and columns every seed's store can fill (asked-for ones must be in every store)."""
    chosen = [select_cells(store, base, rows, cols, say=lambda line: None) for store in stores.values()]
    common_rows = [p for p in chosen[0][0] if all(p in c[0] for c in chosen)]
    common_cols = [e for e in chosen[0][1] if all(e in c[1] for c in chosen)]
    if rows is None and len(common_rows) < len(LEVELS):
        say(f"policy rows held by every seed {sorted(stores)}: {common_rows}")
    if cols is None and len(common_cols) < len(LEVELS):
        say(f"environment columns every seed {sorted(stores)} can fill: {common_cols}")
    return common_rows, common_cols


def read_seed_matrix(folder: Path, specs: list) -> dict[str, Any]:
    """A seed's complete matrix read back in place: its cells (policy, env, key, background
    collisions) for ``specs``, nothing computed this time, and the worker time its cells took when
    they ran (as a matrix whose cells were read back reports it)."""
    saved = read_record(folder / "matrix.json", "matrix")
    keys = {spec_file(folder, spec).name for spec in specs}
    cells = [c for c in saved["cells"] if f"{cell_name(c['policy'], c['env'])}-{c['key']}.json" in keys]
    return {
        "cells": cells,
        "cells_computed": [],
        "wall_time_s": 0.0,
        "episodes_run": 0,
        "worker_time_s": round(sum(c.get("worker_time_s", 0.0) for c in cells), 1),
        "backend": saved.get("backend", "local"),
    }


def run_matrix_over_seeds(
    base: EnvConfig,
    stores: dict[int, PolicyStore],
    out: Path,
    rows: list[int] | None = None,
    cols: list[int] | None = None,
    episodes: int = 500,
    base_seed: int = DEFAULT_BASE_SEED,
    make_backend=LocalBackend,
    progress: bool = True,
    say=print,
    reuse: dict[int, Path] | None = None,
) -> dict[str, Any]:
    """The matrix of every training seed (``out/seed<s>/``, each cell on the same episodes for every
    seed), and ``out/matrix_seeds.json``: per cell the across-seed estimate of each outcome (as a
    matrix whose cell rates are the means over seeds and whose intervals are the crossed bootstrap's), per
    row the IQM of success over seeds x environments, and P(success of row a > row b) beside the sign-flip
    test over training seeds (:func:`levelk_sumo.evaluation.across_seeds.matrix_statistics`).  ``reuse``:
    per seed, a matrix folder whose cells of the very same specs are copied instead of run again
    (seed 0's shipped ``experiments/curriculum/results/matrix/``)."""
    rows, cols = select_cells_over_seeds(stores, base, rows, cols, say)
    folders = {s: out / f"seed{s}" for s in stores}  # each seed's matrix
    per_seed = {}
    for s, source in (reuse or {}).items():
        if s in stores:
            specs = [make_spec(p, e, base, stores[s], episodes, base_seed) for p in rows for e in cols]
            if all(read_batch(spec_file(Path(source), spec)) is not None for spec in specs):
                # the seed's own matrix holds every cell: read in place, not copied (no duplicate files)
                folders[s], per_seed[s] = Path(source), read_seed_matrix(Path(source), specs)
                say(f"seed {s}: every cell read from {source}, not run again")
                continue
            copied = reuse_records(specs, Path(source), folders[s])
            if copied:
                say(f"seed {s}: {len(copied)} cell(s) of the same episodes read from {source}, not run again")
    for s, store in stores.items():
        if s not in per_seed:
            per_seed[s] = run_matrix(
                base, store, folders[s], rows, cols, episodes, base_seed, make_backend(), progress, say
            )
    per_seed = {s: per_seed[s] for s in stores}
    blocks = {}
    for p in rows:
        for e in cols:
            by_seed = {}
            for s, m in per_seed.items():
                cell = next(c for c in m["cells"] if c["policy"] == p and c["env"] == e)
                record = read_record(folders[s] / "cells" / f"{cell_name(p, e)}-{cell['key']}.json", "batch")
                by_seed[s] = episode_results(record)
            blocks[p, e] = outcome_blocks(by_seed)
    stats = matrix_statistics(blocks, rows, cols, sorted(stores), comparisons_of(rows, cols))
    cells = [
        {
            "policy": p,
            "env": e,
            "episodes": episodes,
            "first_seed": cell_seed(base_seed, p, e),
            **stats["cells"][p, e],
        }
        for p in rows
        for e in cols
    ]
    matrix = {
        "rows": rows,
        "columns": cols,
        "episodes": episodes,
        "base_seed": base_seed,
        "training_seeds": sorted(stores),
        # each seed's matrix folder (seed 0's may be its own matrix, read in place)
        "seed_matrices": {str(s): shown_path(folders[s]) for s in sorted(stores)},
        "estimate": f"mean over training seeds; 95 % percentile intervals resampling {CROSSED}",
        "bootstrap": bootstrap_record(),
        "config": to_dict(base),
        "cells": cells,
        "row_success_iqm": stats["row_success_iqm"],
        "probability_of_improvement": stats["probability_of_improvement"],
        "wall_time_s": round(sum(m["wall_time_s"] for m in per_seed.values()), 1),
        "backend": next(iter(per_seed.values()))["backend"],
        "cells_computed": [f"seed{s}/{c}" for s, m in per_seed.items() for c in m["cells_computed"]],
        "episodes_run": sum(m["episodes_run"] for m in per_seed.values()),
        "worker_time_s": round(sum(m["worker_time_s"] for m in per_seed.values()), 1),
    }
    write_record(out / "matrix_seeds.json", matrix)
    return matrix
