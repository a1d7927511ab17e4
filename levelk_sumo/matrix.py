"""The policy-level x environment-level evaluation matrix (paper section V, ``make evaluate``).

Row ``p`` is the ego controller: the rule-based level 0 (``p = 0``) or the frozen level-p
policy of the store; column ``e`` is a level-e environment (50 cars of levels 0..e:
``curriculum_population(e + 1)``), or one ``custom`` column when the config sets its own
population (held-out traffic).  Episode ``i`` of cell ``(p, e)`` is reset with seed

    cell_seed(base_seed, p, e) + i = base_seed + 1_000_000 p + 100_000 e + i    (custom: e = 9)

so every cell is reproducible on its own, whichever backend or worker count ran it.
Cells fan out over local worker processes or Ray actors (:mod:`levelk_sumo.fanout`); each
worker owns one env (libsumo: one simulation per process), rebuilt only when the cell changes.  A finished cell
is written to ``<out>/cells/p<p>_e<e>-<key>.json`` (key: hash of the cell's config, policy
files, episodes and first seed) and never recomputed.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import time
from pathlib import Path
from typing import Any

from levelk_sumo.config import EnvConfig, PopulationParams, to_dict
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.evaluation import OUTCOMES, rule_based_ego
from levelk_sumo.fanout import EpisodeBatchSpec, LocalBackend, build_spec, learned_levels, make_backend, run_specs, write_json
from levelk_sumo.policy_store import MAX_LEVEL, PolicyStore, task_of_level

LEVELS = tuple(range(MAX_LEVEL + 1))
CUSTOM = "custom"  # column of a config-given (held-out) population
DEFAULT_BASE_SEED = 3_000_000  # training evaluations use 1_000_000 + i, evaluate-level 2_000_000 + i
MAX_EPISODES = 100_000  # per cell: seeds of different cells never overlap


def cell_seed(base_seed: int, policy: int, env: int | str) -> int:
    """Seed of episode 0 of cell (policy, env); episode i uses ``cell_seed + i``."""
    column = 9 if env == CUSTOM else int(env)
    return int(base_seed) + 1_000_000 * int(policy) + 100_000 * column


def cell_name(policy: int, env: int | str) -> str:
    return f"p{policy}_e{env}" if env != CUSTOM else f"p{policy}_{CUSTOM}"


def cell_config(policy: int, env: int | str, base: EnvConfig) -> EnvConfig:
    """The env of cell (policy, env): the ego's task, the column's population, the rest from ``base``."""
    from levelk_sumo.cli import evaluation_env_config

    if env == CUSTOM:
        task = dataclasses.replace(base.task, task=task_of_level(policy)) if policy > 0 else base.task
        config = dataclasses.replace(base, task=task)
    else:
        config = evaluation_env_config(policy, int(env), base)
    return rule_based_ego(config) if policy == 0 else config


def make_spec(policy: int, env: int | str, base: EnvConfig, store: PolicyStore, episodes: int, base_seed: int,
              check: bool = False) -> EpisodeBatchSpec:
    """The spec of cell (policy, env): its env config, the policy files it needs, its seeds."""
    return build_spec(policy, cell_name(policy, env), cell_config(policy, env, base), store,
                      cell_seed(base_seed, policy, env), episodes, check=check)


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


def select_cells(store: PolicyStore, base: EnvConfig, rows: list[int] | None, cols: list[int] | None,
                 say=print) -> tuple[list[int], list[int | str]]:
    """Rows and columns to run: missing policies skip default ones (with a message), and raise for asked ones."""
    def check_task(lv):
        if store.metadata(lv).get("task") != task_of_level(lv):
            raise PolicyError(f"level {lv} in {store.level_dir(lv)} is not a {task_of_level(lv)!r} policy")

    custom = base.population != PopulationParams()
    if custom and cols is not None and list(cols) != [CUSTOM]:
        raise ConfigError("the config sets its own population (one 'custom' column): drop --env-levels")
    if rows is not None:
        store.require([p for p in rows if p > 0])
    else:
        rows = [p for p in LEVELS if p == 0 or store.has(p)]
        if len(rows) < len(LEVELS):
            say(f"skipping policy rows {sorted(set(LEVELS) - set(rows))}: not in the policy store {store.root}")
    if custom:
        store.require(learned_levels(base.population))
        out_cols: list[int | str] = [CUSTOM]
    elif cols is not None:
        for e in cols:
            missing = [lv for lv in range(1, e + 1) if not store.has(lv)]
            if missing:
                raise PolicyError(f"environment level {e} draws levels 1..{e}, but level(s) {missing} are missing in "
                                  f"{store.root}; train them first (make train-level LEVEL={missing[0]})")
        out_cols = list(cols)
    else:
        out_cols = [e for e in LEVELS if all(store.has(lv) for lv in range(1, e + 1))]
        if len(out_cols) < len(LEVELS):
            say(f"skipping environment columns {sorted(set(LEVELS) - set(out_cols))}: their levels are not all in {store.root}")
    for lv in sorted({p for p in rows if p > 0} | {lv for e in out_cols if e != CUSTOM for lv in range(1, e + 1)}
                     | set(learned_levels(base.population))):
        check_task(lv)
    return rows, out_cols


def run_matrix(base: EnvConfig, store: PolicyStore, out: Path | None, rows: list[int] | None = None,
               cols: list[int] | None = None, episodes: int = 500, base_seed: int = DEFAULT_BASE_SEED,
               backend=None, progress: bool = True, say=print) -> dict[str, Any]:
    """Run (or read back) every selected cell; write ``matrix.json`` and ``matrix.csv`` to ``out``."""
    if not 1 <= episodes <= MAX_EPISODES:
        raise ConfigError(f"episodes must be in 1..{MAX_EPISODES}, got {episodes}")
    backend = backend or LocalBackend()
    t0 = time.perf_counter()
    try:
        rows, cols = select_cells(store, base, rows, cols, say)
        cells = [(p, e) for p in rows for e in cols]
        specs = [make_spec(p, e, base, store, episodes, base_seed) for p, e in cells]
        records, computed = run_specs(specs, backend, out, progress, description="matrix")
    finally:
        backend.close()
    matrix = {
        "rows": rows, "columns": cols, "episodes": episodes, "base_seed": base_seed,
        "seed_rule": "episode i of cell (p, e): base_seed + 1_000_000 p + 100_000 e + i (custom column: e = 9)",
        "backend": backend.label, "wall_time_s": round(time.perf_counter() - t0, 1),
        "cells_computed": computed, "episodes_run": episodes * len(computed),
        "worker_time_s": round(sum(records[s.name]["worker_time_s"] for s in specs), 1),
        "store": str(store.root), "config": to_dict(base),
        "cells": [{"policy": p, "env": e, **{k: v for k, v in records[s.name].items() if k not in ("results", "policy", "label")}}
                  for (p, e), s in zip(cells, specs)],
    }
    if out is not None:
        write_matrix(matrix, out)
    return matrix


CSV_FIELDS = ["policy", "env", "episodes", "first_seed"] + [
    f"{o}_{f}" for o in OUTCOMES for f in ("rate", "ci_low", "ci_high", "count")] + ["mean_reward", "mean_time"]


def write_matrix(matrix: dict[str, Any], out: Path) -> None:
    """``out/matrix.json`` (everything) and ``out/matrix.csv`` (one row per cell)."""
    write_json(out / "matrix.json", matrix)
    with (out / "matrix.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        writer.writeheader()
        for c in matrix["cells"]:
            row = {k: c[k] for k in ("policy", "env", "episodes", "first_seed", "mean_reward", "mean_time")}
            for o in OUTCOMES:
                row.update({f"{o}_rate": c[o]["rate"], f"{o}_ci_low": c[o]["ci95"][0], f"{o}_ci_high": c[o]["ci95"][1],
                            f"{o}_count": c[o]["count"]})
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
        say(f"cell {spec.name}, {spec.episodes} episodes, {workers} worker(s): {walls[workers]:.1f} s "
            f"(+ {backend.started - t0:.1f} s start-up and warm-up episode)")
    if results[1] != results[2]:
        raise RuntimeError(f"cell {spec.name} gave different episodes with 1 and 2 workers")
    result = {"wall_1_s": walls[1], "wall_2_s": walls[2], "speedup": walls[1] / walls[2]}
    say(f"speed-up 1 -> 2 workers: {result['speedup']:.2f}x")
    return result


# ------------------------------------------------------------------------ commands (cli.py: evaluate, plots)


def markdown_table(matrix: dict[str, Any]) -> str:
    """Success / collision / time-out % per cell; rows policy level, columns env level."""
    cells = {(c["policy"], c["env"]): c for c in matrix["cells"]}
    head = "| policy \\ env | " + " | ".join(str(e) for e in matrix["columns"]) + " |"
    lines = [head, "|---" * (len(matrix["columns"]) + 1) + "|"]
    for p in matrix["rows"]:
        row = [" / ".join(f"{100 * cells[p, e][o]['rate']:.0f}" for o in OUTCOMES) if (p, e) in cells else "–"
               for e in matrix["columns"]]
        lines.append(f"| {p} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def wall_note(matrix: dict[str, Any]) -> str:
    """The run's wall time, what it computed, and the 1 -> 2 worker speed-up if it was measured."""
    computed, total = len(matrix["cells_computed"]), len(matrix["cells"])
    note = (f"{matrix['wall_time_s'] / 60:.1f} min wall time ({matrix['backend']}) for {computed} of {total} cells "
            f"({matrix['episodes_run']} episodes; {matrix['worker_time_s'] / 60:.0f} worker-minutes in all cells)")
    if computed < total:
        note += f"; {total - computed} cell(s) were read back from an earlier run"
    s = matrix.get("speedup")
    if s:
        note += (f".  Speed-up from 1 to 2 worker processes on cell {s['cell']} ({s['episodes']} episodes, warm workers): "
                 f"{s['wall_1_s']:.1f} s -> {s['wall_2_s']:.1f} s = {s['speedup']:.2f}x")
    return note + "."


def readme_body(matrix: dict[str, Any], command: str) -> str:
    return (markdown_table(matrix) + "\n\nEach cell: success / collision / time-out rate (%) over "
            f"{matrix['episodes']} episodes (95 % Wilson intervals in `results/matrix/matrix.csv`); "
            f"{matrix['config']['scene']['n_cars'][0]} cars; episode i of cell (p, e) has seed "
            f"{matrix['base_seed']} + 1000000 p + 100000 e + i.\n\n`{command}` on this machine: {wall_note(matrix)}\n\n"
            "![evaluation matrix](docs/matrix.png)\n\n![training curves](docs/training_curves.png)\n")


def standard_config() -> EnvConfig:
    """The paper's evaluation env: defaults with 50 cars."""
    from levelk_sumo.config import load_config

    return load_config(EnvConfig, None, {"scene.n_cars": "[50,50]"})


def cmd_evaluate(ns) -> int:
    from levelk_sumo.cli import README, REPO_ROOT, RESULTS_DIR, _env_config, refresh_claims_section, replace_readme_section
    from levelk_sumo.plots import make_figures

    t0 = time.perf_counter()
    base = _env_config(ns, {"scene.n_cars": "[50,50]"})
    standard = to_dict(base) == to_dict(standard_config())
    tag = "" if standard else "_" + hashlib.sha256(json.dumps(to_dict(base), sort_keys=True).encode()).hexdigest()[:8]
    out = Path(ns.out) if ns.out else RESULTS_DIR / f"matrix{tag}"  # a held-out config gets its own folder
    figures = Path(ns.figures) if ns.figures else (REPO_ROOT / "docs" if standard else out)
    store = PolicyStore(ns.store)
    rows, cols = select_cells(store, base, parse_levels(ns.levels), parse_levels(ns.env_levels))  # before any worker starts
    if ns.speedup:
        measure_speedup(make_spec(rows[0], cols[0], base, store, ns.episodes, ns.seed))
        print(f"total wall time: {time.perf_counter() - t0:.1f} s")
        return 0
    backend = make_backend(ns.workers, ns.ray_address)
    matrix = run_matrix(base, store, out, rows, cols, ns.episodes, ns.seed, backend, progress=not ns.no_progress)
    if ns.speedup_episodes > 0 and isinstance(backend, LocalBackend):
        # the last cell (highest levels: the most learned cars) timed again with 1 and 2 workers
        spec = make_spec(rows[-1], cols[-1], base, store, min(ns.speedup_episodes, ns.episodes), ns.seed)
        matrix["speedup"] = {"cell": spec.name, "episodes": spec.episodes,
                             **{k: round(v, 3) for k, v in measure_speedup(spec).items()}}
        write_matrix(matrix, out)
    print(markdown_table(matrix))
    print("(success / collision / time-out %)")
    print(wall_note(matrix))
    print(f"wrote {out / 'matrix.json'} and {out / 'matrix.csv'}; {len(matrix['cells_computed'])} cell(s) computed, "
          f"{len(matrix['cells']) - len(matrix['cells_computed'])} read back from {out / 'cells'}")
    if not ns.no_plots:
        make_figures(matrix, store, figures)
    if ns.update_readme:
        if not standard:
            print("README not updated: only the standard 50-car matrix goes there")
        elif replace_readme_section("matrix", readme_body(matrix, "make evaluate"), README):
            print("updated README.md (matrix section)")
            refresh_claims_section()
    print(f"total wall time: {time.perf_counter() - t0:.1f} s ({matrix['backend']}, {matrix['episodes_run']} episodes run)")
    return 0


def cmd_plots(ns) -> int:
    from levelk_sumo.cli import REPO_ROOT, RESULTS_DIR
    from levelk_sumo.plots import load_matrix, make_figures

    path = Path(ns.matrix) if ns.matrix else RESULTS_DIR / "matrix" / "matrix.json"
    if ns.matrix is None and not path.is_file():
        print(f"no matrix at {path} yet (make evaluate): drawing the training curves only")
        matrix = None
    else:
        matrix = load_matrix(path)
    folder = Path(ns.figures) if ns.figures else REPO_ROOT / "docs"
    make_figures(matrix, PolicyStore(ns.store), folder)
    if ns.ablation:
        from levelk_sumo.plots import plot_training_curves

        curves = {"full agent (double Q, PER, dueling)": PolicyStore(ns.store).metadata(1).get("evaluations", []),
                  "vanilla DQN": PolicyStore(ns.ablation).metadata(1).get("evaluations", [])}
        print(f"wrote {plot_training_curves(curves, folder / 'ablation_level1.png', title='Level 1: full agent vs vanilla DQN')}")
    return 0


def add_matrix_commands(sub) -> None:
    """The ``evaluate`` and ``plots`` subcommands of ``levelk_sumo.cli``."""
    from levelk_sumo.cli import _add_config_args, add_fanout_args

    p = sub.add_parser("evaluate", help="the policy-level x environment-level matrix (default 6 x 6, 500 episodes per cell)")
    _add_config_args(p)
    p.add_argument("--episodes", type=int, default=500, help="episodes per cell")
    p.add_argument("--levels", default=None, help="policy rows, e.g. 0,1 (default: 0..5, missing ones skipped)")
    p.add_argument("--env-levels", default=None, help="environment columns, e.g. 0,1 (default: 0..5, missing ones skipped)")
    p.add_argument("--seed", type=int, default=DEFAULT_BASE_SEED,
                   help="base seed: episode i of cell (p, e) uses seed + 1000000 p + 100000 e + i")
    add_fanout_args(p, record=False)
    p.add_argument("--store", default=None, help="policy store folder (default: policies/)")
    p.add_argument("--out", default=None, help="results folder (default: results/matrix; a held-out config: results/matrix_<hash>)")
    p.add_argument("--figures", default=None, help="figures folder (default: docs/; a held-out config: its results folder)")
    p.add_argument("--speedup", action="store_true", help="only time the first selected cell with 1 and 2 worker processes")
    p.add_argument("--speedup-episodes", type=int, default=100,
                   help="after the matrix, time its last cell's first N episodes with 1 and 2 local workers (0: skip)")
    p.add_argument("--update-readme", action="store_true", help="write the table into README.md's matrix section")
    p.add_argument("--no-plots", action="store_true")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("plots", help="redraw docs/matrix.png and docs/training_curves.png from saved results")
    p.add_argument("--matrix", default=None, help="matrix JSON (default: results/matrix/matrix.json)")
    p.add_argument("--store", default=None, help="policy store folder with the training curves (default: policies/)")
    p.add_argument("--ablation", default=None, help="a store with a vanilla-DQN level 1: also draw docs/ablation_level1.png")
    p.add_argument("--figures", default=None, help="output folder (default: docs/)")
    p.set_defaults(func=cmd_plots)
