"""The policy-level x environment-level evaluation matrix (paper section V, ``make evaluate``).

Row ``p`` is the ego controller: the rule-based level 0 (``p = 0``) or the frozen level-p
policy of the store; column ``e`` is a level-e environment (50 cars of levels 0..e:
``curriculum_population(e + 1)``), or one ``custom`` column when the config sets its own
population (held-out traffic).  Episode ``i`` of cell ``(p, e)`` is reset with seed

    cell_seed(base_seed, p, e) + i = base_seed + 1_000_000 p + 100_000 e + i    (custom: e = 9)

so every cell is reproducible on its own, whichever backend or worker count ran it.
Cells fan out over local worker processes or Ray actors; each worker owns one env
(libsumo: one simulation per process), rebuilt only when the cell changes.  A finished cell
is written to ``<out>/cells/p<p>_e<e>-<key>.json`` (key: hash of the cell's config, policy
files, episodes and first seed) and never recomputed.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

from levelk_sumo.config import EnvConfig, PopulationParams, to_dict
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.evaluation import OUTCOMES, EpisodeResult, rule_based_ego, run_episode, summarise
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


@dataclass(frozen=True)
class CellSpec:
    """Everything a worker needs to run episodes of one cell (picklable, self-contained)."""

    policy: int
    env: int | str
    config: EnvConfig  # the cell's env: ego task/driver, population, scene
    policies: tuple[tuple[int, bytes, bytes], ...]  # (level, model.zip, metadata.json) of ego and background
    first_seed: int
    episodes: int

    @property
    def name(self) -> str:
        return cell_name(self.policy, self.env)

    @property
    def seeds(self) -> range:
        return range(self.first_seed, self.first_seed + self.episodes)

    @property
    def key(self) -> str:
        """Hash of what the cell's numbers depend on (config, policy files, episodes, seeds)."""
        blob = json.dumps({
            "config": to_dict(self.config), "policy": self.policy, "first_seed": self.first_seed, "episodes": self.episodes,
            "policies": {lv: hashlib.sha256(model).hexdigest() for lv, model, _ in self.policies},
        }, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def learned_levels(population: PopulationParams) -> list[int]:
    return sorted({lv for lv in population.bottom_levels + population.top_levels if lv > 0})


def cell_config(policy: int, env: int | str, base: EnvConfig) -> EnvConfig:
    """The env of cell (policy, env): the ego's task, the column's population, the rest from ``base``."""
    from levelk_sumo.cli import evaluation_env_config

    if env == CUSTOM:
        task = dataclasses.replace(base.task, task=task_of_level(policy)) if policy > 0 else base.task
        config = dataclasses.replace(base, task=task)
    else:
        config = evaluation_env_config(policy, int(env), base)
    return rule_based_ego(config) if policy == 0 else config


def make_spec(policy: int, env: int | str, base: EnvConfig, store: PolicyStore, episodes: int, base_seed: int) -> CellSpec:
    config = cell_config(policy, env, base)
    levels = sorted(set(learned_levels(config.population)) | ({policy} if policy > 0 else set()))
    files = tuple((lv, (store.level_dir(lv) / "model.zip").read_bytes(), (store.level_dir(lv) / "metadata.json").read_bytes())
                  for lv in levels)
    return CellSpec(policy, env, config, files, cell_seed(base_seed, policy, env), episodes)


# ------------------------------------------------------------------------ the worker


class CellRunner:
    """One worker's env: built for a cell on first use, kept for the cell's later chunks."""

    def __init__(self):
        import torch

        torch.set_num_threads(1)
        self.key = self.env = self.controller = self.store_dir = None

    def run(self, spec: CellSpec, seeds: Sequence[int]) -> tuple[str, list[EpisodeResult], float]:
        """Episodes of ``spec`` with the given seeds (in order), and the worker's wall time (s) for them."""
        t0 = time.perf_counter()
        if spec.key != self.key:
            self._build(spec)
        out = [run_episode(self.env, self.controller, seed) for seed in seeds]
        return spec.name, out, time.perf_counter() - t0

    def _build(self, spec: CellSpec) -> None:
        from levelk_sumo.env import LevelKMergeEnv
        from levelk_sumo.training import load_background_policies

        self.close()
        self.store_dir = tempfile.mkdtemp(prefix="levelk_matrix_store_")
        for level, model, meta in spec.policies:  # a private copy: no shared file system needed on a cluster
            folder = Path(self.store_dir) / f"level{level}"
            folder.mkdir()
            (folder / "model.zip").write_bytes(model)
            (folder / "metadata.json").write_bytes(meta)
        self.env = LevelKMergeEnv(spec.config, background_policies=load_background_policies(spec.config, self.store_dir))
        if spec.policy > 0:
            self.controller = PolicyStore(self.store_dir).load(spec.policy, expect_task=task_of_level(spec.policy))
        else:
            self.controller = lambda _obs: 0  # the rule-based ego ignores actions
        self.key = spec.key

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
        if self.store_dir:
            shutil.rmtree(self.store_dir, ignore_errors=True)
        self.key = self.env = self.controller = self.store_dir = None


_runner: CellRunner | None = None


def _pool_init(warm: CellSpec | None = None, barrier=None) -> None:
    global _runner
    from multiprocessing.util import Finalize

    _runner = CellRunner()
    Finalize(_runner, _runner.close, exitpriority=10)  # on the worker's normal exit: close SUMO, remove its files
    if warm is not None:  # one discarded episode: env built, SUMO started, kernels loaded
        _runner.run(warm, [warm.first_seed])
    if barrier is not None:
        barrier.wait()


def _pool_run(task: tuple[CellSpec, Sequence[int]]) -> tuple[str, list[EpisodeResult], float]:
    return _runner.run(*task)


# ------------------------------------------------------------------------ backends


class LocalBackend:
    """``workers`` spawned processes (default: all cores); 1 worker runs in this process unless ``in_process=False``.

    With ``warm`` (a cell), every worker first runs one discarded episode of it, and ``started``
    is when all are warm (for timing without start-up).
    """

    def __init__(self, workers: int | None = None, in_process: bool | None = None, warm: CellSpec | None = None):
        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers}")
        self.in_process = self.workers == 1 if in_process is None else in_process
        self.warm, self.started = warm, None
        self.label = f"local, {self.workers} worker process{'es' if self.workers > 1 else ''}"

    def map(self, tasks: list) -> Iterator[tuple[str, list[EpisodeResult], float]]:
        if self.in_process:
            runner = CellRunner()
            try:
                if self.warm is not None:
                    runner.run(self.warm, [self.warm.first_seed])
                self.started = time.perf_counter()
                for task in tasks:
                    yield runner.run(*task)
            finally:
                runner.close()
            return
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        barrier = ctx.Barrier(self.workers + 1) if self.warm is not None else None
        with ctx.Pool(self.workers, initializer=_pool_init, initargs=(self.warm, barrier)) as pool:
            if barrier is not None:
                barrier.wait(timeout=600)
            self.started = time.perf_counter()
            yield from pool.imap_unordered(_pool_run, tasks, chunksize=1)
            pool.close()
            pool.join()

    def close(self) -> None:
        pass


def import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError("a Ray cluster was asked for (--ray-address or RAY_ADDRESS) but ray is not installed; "
                          "install it with pip install -e \".[ray]\"") from None
    return ray


class RayBackend:
    """One Ray actor per worker (default: the cluster's CPUs), each owning one env.

    ``address`` goes to ``ray.init`` ("auto", "ray://host:10001", "local", or None to read
    RAY_ADDRESS); an already initialised Ray is used as it is.  Cluster nodes need this
    package installed; policies travel inside the tasks.
    """

    def __init__(self, address: str | None = None, workers: int | None = None):
        ray = import_ray()
        self.ray, self.owns = ray, not ray.is_initialized()
        if self.owns:
            ray.init(address=address, log_to_driver=False, **({"include_dashboard": False} if address == "local" else {}))
        self.workers = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        actor = ray.remote(num_cpus=1)(CellRunner)
        self.actors = [actor.remote() for _ in range(self.workers)]
        self.label = f"ray, {self.workers} actors"

    def map(self, tasks: list) -> Iterator[tuple[str, list[EpisodeResult], float]]:
        from ray.util import ActorPool

        yield from ActorPool(self.actors).map_unordered(lambda actor, task: actor.run.remote(*task), tasks)

    def close(self) -> None:
        try:
            self.ray.get([actor.close.remote() for actor in self.actors], timeout=60)
        except Exception:  # noqa: BLE001 - a dead actor has nothing left to close
            pass
        for actor in self.actors:
            self.ray.kill(actor)
        if self.owns:
            self.ray.shutdown()


def make_backend(workers: int | None = None, ray_address: str | None = None):
    """Ray when an address is given (argument or RAY_ADDRESS), else local processes."""
    address = ray_address or os.environ.get("RAY_ADDRESS")
    return RayBackend(address, workers) if address else LocalBackend(workers)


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


def _cell_file(out: Path, spec: CellSpec) -> Path:
    return out / "cells" / f"{spec.name}-{spec.key}.json"


def _write_json(path: Path, data: Any, indent: int | None = 1) -> None:
    """Written to a temporary name and renamed: a killed run leaves no half file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=indent))
    os.replace(tmp, path)


def cell_record(spec: CellSpec, results: list[EpisodeResult], worker_time: float) -> dict[str, Any]:
    results = sorted(results, key=lambda r: r.seed)
    return {"policy": spec.policy, "env": spec.env, "first_seed": spec.first_seed, "key": spec.key, **summarise(results),
            "worker_time_s": round(worker_time, 2), "results": [dataclasses.asdict(r) for r in results]}


def run_cells(specs: list[CellSpec], backend, out: Path | None = None, progress: bool = True,
              chunk: int | None = None) -> tuple[dict[str, dict], list[str]]:
    """Records of every cell (finished ones read from ``out/cells``), and the names of the cells computed now."""
    records, pending = {}, []
    for spec in specs:
        path = _cell_file(out, spec) if out is not None else None
        if path is not None and path.is_file():
            records[spec.name] = json.loads(path.read_text())
        else:
            pending.append(spec)
    if not pending:
        return records, []
    tasks = []
    for spec in pending:  # chunks of seeds, cell after cell: a worker rebuilds its env only between cells
        size = chunk or max(1, min(20, math.ceil(spec.episodes / (4 * backend.workers))))
        seeds = list(spec.seeds)
        tasks += [(spec, seeds[i:i + size]) for i in range(0, len(seeds), size)]
    by_name = {spec.name: spec for spec in pending}
    done: dict[str, list[EpisodeResult]] = {name: [] for name in by_name}
    worker_time = dict.fromkeys(by_name, 0.0)
    bar = _progress(sum(s.episodes for s in pending), f"matrix ({backend.label})") if progress else None
    try:
        for name, results, seconds in backend.map(tasks):
            done[name] += results
            worker_time[name] += seconds
            if bar:
                bar.update(len(results))
            if len(done[name]) == by_name[name].episodes:  # finished: on disk at once, kept if interrupted later
                records[name] = cell_record(by_name[name], done[name], worker_time[name])
                if out is not None:
                    _write_json(_cell_file(out, by_name[name]), records[name], indent=None)
    finally:
        if bar:
            bar.close()
    return records, [s.name for s in pending]


def _progress(total: int, description: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=description, unit="ep", dynamic_ncols=True)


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
        specs = [make_spec(p, e, base, store, episodes, base_seed) for p in rows for e in cols]
        records, computed = run_cells(specs, backend, out, progress)
    finally:
        backend.close()
    matrix = {
        "rows": rows, "columns": cols, "episodes": episodes, "base_seed": base_seed,
        "seed_rule": "episode i of cell (p, e): base_seed + 1_000_000 p + 100_000 e + i (custom column: e = 9)",
        "backend": backend.label, "wall_time_s": round(time.perf_counter() - t0, 1),
        "cells_computed": computed, "episodes_run": episodes * len(computed),
        "worker_time_s": round(sum(records[s.name]["worker_time_s"] for s in specs), 1),
        "store": str(store.root), "config": to_dict(base),
        "cells": [{k: v for k, v in records[s.name].items() if k != "results"} for s in specs],
    }
    if out is not None:
        write_matrix(matrix, out)
    return matrix


CSV_FIELDS = ["policy", "env", "episodes", "first_seed"] + [
    f"{o}_{f}" for o in OUTCOMES for f in ("rate", "ci_low", "ci_high", "count")] + ["mean_reward", "mean_time"]


def write_matrix(matrix: dict[str, Any], out: Path) -> None:
    """``out/matrix.json`` (everything) and ``out/matrix.csv`` (one row per cell)."""
    _write_json(out / "matrix.json", matrix)
    with (out / "matrix.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        writer.writeheader()
        for c in matrix["cells"]:
            row = {k: c[k] for k in ("policy", "env", "episodes", "first_seed", "mean_reward", "mean_time")}
            for o in OUTCOMES:
                row.update({f"{o}_rate": c[o]["rate"], f"{o}_ci_low": c[o]["ci95"][0], f"{o}_ci_high": c[o]["ci95"][1],
                            f"{o}_count": c[o]["count"]})
            writer.writerow(row)


def measure_speedup(spec: CellSpec, say=print) -> dict[str, float]:
    """Wall time (s) of one cell with 1 and with 2 warm worker processes, and their ratio (start-up shown apart)."""
    walls, results = {}, {}
    for workers in (1, 2):
        backend = LocalBackend(workers, in_process=False, warm=spec)
        t0 = time.perf_counter()
        records, _ = run_cells([spec], backend, out=None, progress=False)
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


def readme_body(matrix: dict[str, Any], command: str) -> str:
    return (markdown_table(matrix) + "\n\nEach cell: success / collision / time-out rate (%) over "
            f"{matrix['episodes']} episodes (95 % Wilson intervals in `results/matrix/matrix.csv`); "
            f"{matrix['config']['scene']['n_cars'][0]} cars; episode i of cell (p, e) has seed "
            f"{matrix['base_seed']} + 1000000 p + 100000 e + i.  `{command}`: {matrix['worker_time_s'] / 60:.0f} worker-minutes of episodes "
            f"({matrix['backend']}).\n\n"
            "![evaluation matrix](docs/matrix.png)\n\n![training curves](docs/training_curves.png)\n")


def standard_config() -> EnvConfig:
    """The paper's evaluation env: defaults with 50 cars."""
    from levelk_sumo.config import load_config

    return load_config(EnvConfig, None, {"scene.n_cars": "[50,50]"})


def cmd_evaluate(ns) -> int:
    from levelk_sumo.cli import README, REPO_ROOT, RESULTS_DIR, _env_config, replace_readme_section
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
    matrix = run_matrix(base, store, out, rows, cols, ns.episodes, ns.seed, make_backend(ns.workers, ns.ray_address),
                        progress=not ns.no_progress)
    print(markdown_table(matrix))
    print("(success / collision / time-out %)")
    print(f"wrote {out / 'matrix.json'} and {out / 'matrix.csv'}; {len(matrix['cells_computed'])} cell(s) computed, "
          f"{len(matrix['cells']) - len(matrix['cells_computed'])} read back from {out / 'cells'}")
    if not ns.no_plots:
        make_figures(matrix, store, figures)
    if ns.update_readme:
        if not standard:
            print("README not updated: only the standard 50-car matrix goes there")
        elif replace_readme_section("matrix", readme_body(matrix, "make evaluate"), README):
            print("updated README.md (matrix section)")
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
    from levelk_sumo.cli import _add_config_args

    p = sub.add_parser("evaluate", help="the policy-level x environment-level matrix (default 6 x 6, 500 episodes per cell)")
    _add_config_args(p)
    p.add_argument("--episodes", type=int, default=500, help="episodes per cell")
    p.add_argument("--levels", default=None, help="policy rows, e.g. 0,1 (default: 0..5, missing ones skipped)")
    p.add_argument("--env-levels", default=None, help="environment columns, e.g. 0,1 (default: 0..5, missing ones skipped)")
    p.add_argument("--seed", type=int, default=DEFAULT_BASE_SEED,
                   help="base seed: episode i of cell (p, e) uses seed + 1000000 p + 100000 e + i")
    p.add_argument("--workers", type=int, default=None, help="worker processes or Ray actors (default: all cores / cluster CPUs)")
    p.add_argument("--ray-address", default=None, help="run on a Ray cluster (e.g. auto, ray://host:10001, local; "
                   "default: RAY_ADDRESS if set, else local processes)")
    p.add_argument("--store", default=None, help="policy store folder (default: policies/)")
    p.add_argument("--out", default=None, help="results folder (default: results/matrix; a held-out config: results/matrix_<hash>)")
    p.add_argument("--figures", default=None, help="figures folder (default: docs/; a held-out config: its results folder)")
    p.add_argument("--speedup", action="store_true", help="time the first selected cell with 1 and 2 worker processes")
    p.add_argument("--update-readme", action="store_true", help="write the table into README.md's matrix section")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("plots", help="redraw docs/matrix.png and docs/training_curves.png from saved results")
    p.add_argument("--matrix", default=None, help="matrix JSON (default: results/matrix/matrix.json)")
    p.add_argument("--store", default=None, help="policy store folder with the training curves (default: policies/)")
    p.add_argument("--ablation", default=None, help="a store with a vanilla-DQN level 1: also draw docs/ablation_level1.png")
    p.add_argument("--figures", default=None, help="output folder (default: docs/)")
    p.set_defaults(func=cmd_plots)
