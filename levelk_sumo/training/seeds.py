"""Several independent curricula, one per training seed, run in turn, in parallel processes, or
as Ray tasks on a cluster.

Training seed s owns ``<store root>/seed<s>/`` and ``<runs root>/seed<s>/``; its level k
trains against levels 0..k-1 of ``seed<s>`` and warm-starts from level k-2 of ``seed<s>``,
with ``TrainConfig.seed = s``.  :func:`seed_plan` is the only place that builds those paths
and that config, so a level cannot be trained against another seed's lower levels; the
policy store refuses a level whose recorded seed is not its folder's
(:func:`levelk_sumo.agents.store.check_same_seed`), and one whose recorded lower-level hashes are not
its store's files (:func:`levelk_sumo.agents.provenance.check_provenance`).
"""

from __future__ import annotations

import dataclasses
import io
import shutil
import tarfile
import tempfile
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

from levelk_sumo.agents.provenance import mark_copied
from levelk_sumo.agents.store import PolicyStore, safety_variant, seed_store, trained_variant
from levelk_sumo.config import EnvConfig, read_yaml
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.evaluation.fanout import import_ray
from levelk_sumo.rules import curriculum_population, learned_levels, task_of_level
from levelk_sumo.sumo.scenarios import other_scenario, scenario_root
from levelk_sumo.training.progress import print_flushed
from levelk_sumo.training.trainer import train_level
from levelk_sumo.training_config import TrainConfig, recorded_train_config


@dataclass(frozen=True)
class SeedPlan:
    """What one training seed's run trains, and where."""

    seed: int
    configs: tuple[TrainConfig, ...]  # one per level, in training order, each with config.seed == seed
    store_dir: Path  # <store root>/seed<s>: the levels of this seed
    runs_dir: Path  # <runs root>/seed<s>: checkpoints and logs of this seed
    skip_trained: bool  # curriculum: a level the store holds is skipped

    def describe(self) -> str:
        levels = ", ".join(str(c.level) for c in self.configs)
        return (
            f"training seed {self.seed}: level(s) {levels}; checkpoints and logs in {self.runs_dir}/level<k>, "
            f"policies to {self.store_dir}/level<k>"
        )


def seed_plan(
    seed: int, configs: list[TrainConfig], store_root: Path, runs_root: Path, skip_trained: bool
) -> SeedPlan:
    """The plan of training seed ``seed``: every config gets ``seed``, every path ``seed<s>``."""
    for config in configs:
        if config.seed not in (0, seed):
            raise ConfigError(
                f"training seed {seed} was asked for, but the config sets seed={config.seed}; "
                f"give training seeds with --seeds only"
            )
    store = seed_store(store_root, seed)
    return SeedPlan(
        seed=seed,
        configs=tuple(dataclasses.replace(c, seed=seed) for c in configs),
        store_dir=store.root,
        runs_dir=Path(runs_root) / f"seed{seed}",
        skip_trained=skip_trained,
    )


def lower_levels(plan: SeedPlan) -> list[int]:
    """The learned levels the plan's first level trains against (and warm-starts from)."""
    first = plan.configs[0].level
    return learned_levels(curriculum_population(first))


def run_seed(plan: SeedPlan, say: Callable[[str], None] = print_flushed) -> list[Path]:
    """Train the plan's levels in order (resuming from checkpoints); the store folders written.  ``say``
    gets what it does and each level's progress lines (default: stdout, flushed at once, also into a file)."""
    store = PolicyStore(plan.store_dir)
    written = []
    for config in plan.configs:
        if plan.skip_trained and store.has(config.level):
            say(
                f"seed {plan.seed}, level {config.level}: already trained ({store.level_dir(config.level)}), skipped"
            )
            continue
        state = "resuming" if (plan.runs_dir / f"level{config.level}" / "checkpoint").is_dir() else "fresh"
        say(f"seed {plan.seed}, level {config.level}: training ({state})")
        written.append(train_level(config, run_root=plan.runs_dir, store_root=plan.store_dir, say=say))
    return written


# ------------------------------------------------------------------------ on other processes or machines


def _pack(folder: Path, keep: Callable[[Path], bool] = lambda p: True) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for path in sorted(folder.rglob("*")):
            if path.is_file() and keep(path):
                tar.add(path, arcname=str(path.relative_to(folder)))
    return buf.getvalue()


def _unpack(data: bytes, folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        tar.extractall(folder, filter="data")


def run_seed_packed(plan: SeedPlan, store_tar: bytes, runs_tar: bytes) -> tuple[bytes, bytes, list[str]]:
    """A Ray task: the seed's store and runs travel in as archives, train in a scratch folder, and
    travel back (the store whole; of the runs, everything but the replay buffers)."""
    with tempfile.TemporaryDirectory(prefix=f"levelk_seed{plan.seed}_") as tmp:
        store_dir, runs_dir = Path(tmp) / "store", Path(tmp) / "runs"
        _unpack(store_tar, store_dir)
        _unpack(runs_tar, runs_dir)
        local = dataclasses.replace(plan, store_dir=store_dir, runs_dir=runs_dir)
        lines: list[str] = []
        run_seed(local, say=lines.append)
        return _pack(store_dir), _pack(runs_dir, keep=lambda p: not p.name.startswith("replay_buffer")), lines


def run_seeds(
    plans: list[SeedPlan],
    parallel: int = 1,
    ray_address: str | None = None,
    say: Callable[[str], None] = print_flushed,
) -> None:
    """Every plan: one after another (``parallel`` 1), ``parallel`` at a time in processes, or as Ray
    tasks (``ray_address``; each with the CPUs its env processes and learner need)."""
    for plan in plans:
        say(plan.describe())
    if ray_address is not None:
        ray = import_ray()
        owns = not ray.is_initialized()
        if owns:
            ray.init(
                address=ray_address,
                log_to_driver=False,
                **({"include_dashboard": False} if ray_address == "local" else {}),
            )
        try:
            futures = []
            for plan in plans:
                cpus = max(c.n_envs for c in plan.configs) + 1
                task = ray.remote(num_cpus=cpus)(run_seed_packed)
                plan.runs_dir.mkdir(parents=True, exist_ok=True)
                plan.store_dir.mkdir(parents=True, exist_ok=True)
                futures.append(task.remote(plan, _pack(plan.store_dir), _pack(plan.runs_dir)))
            for plan, future in zip(plans, futures):
                store_tar, runs_tar, lines = ray.get(future)
                for line in lines:
                    say(line)
                _unpack(store_tar, plan.store_dir)
                _unpack(runs_tar, plan.runs_dir)
                say(f"seed {plan.seed}: its store and runs are back in {plan.store_dir} and {plan.runs_dir}")
        finally:
            if owns:
                ray.shutdown()
        return
    if parallel <= 1 or len(plans) == 1:
        for plan in plans:
            run_seed(plan, say)
        return
    with ProcessPoolExecutor(max_workers=parallel, mp_context=get_context("spawn")) as pool:
        for plan, written in zip(plans, pool.map(run_seed, plans)):
            say(f"seed {plan.seed}: wrote {', '.join(str(p) for p in written) or 'nothing (all trained)'}")


def _require_own_kind(plan: SeedPlan, store: PolicyStore, variant: str) -> None:
    """A masked or shielded level's lower levels of its own task must be in its store, trained there as
    ``variant`` levels (not copied in, not of another kind); PolicyError naming them and how to train them."""
    first = plan.configs[0]
    own = [lv for lv in lower_levels(plan) if task_of_level(lv) == task_of_level(first.level)]
    missing = [lv for lv in own if not store.has(lv)]
    wrong = [
        lv
        for lv in own
        if store.has(lv)
        and (store.metadata(lv).get("copied_from") or trained_variant(store.metadata(lv)) != variant)
    ]
    if not missing and not wrong:
        return
    problems = ([f"{store.root} lacks level(s) {missing}"] if missing else []) + (
        [f"level(s) {wrong} in {store.root} are not {variant} levels trained there (move them away)"]
        if wrong
        else []
    )
    level = (missing + wrong)[0]
    root = Path(plan.store_dir).parent
    config = (
        root.parent / "train" / f"level{level}.yaml"
    )  # an experiment's folder: its configs beside its store
    config_text = str(config) if config.is_file() else f"<the {variant} level {level}'s config>"
    raise PolicyError(
        f"{variant} level {first.level} trains against (and starts from) {variant} levels of its task only: "
        f"{'; '.join(problems)}. Train them first into the same store, in order, e.g. python -m "
        f"levelk_sumo.cli train-level --level {level} --seeds {plan.seed} --store {root} --config {config_text}"
    )


#: The env fields a lower level's driving depends on: the traffic, road, kinematics and drivers it trained
#: among, what it observes and how its actions drive it.  A level trains against copies of another store's
#: lower levels only where these are the same as theirs.  The population, task, scene, safety layer, ego
#: driver and ``learned_after_passing`` may differ (the shipped levels record the last differently: it only
#: concerns learned cars of the traffic they trained in); ``sumo`` counts under SUMO traffic only.
LOWER_LEVEL_FIELDS = (
    "traffic",
    "physics",
    "sumo",
    "scenario",
    "vehicle",
    "driver_set",
    "driver",
    "mobil",
    "yield_redraw_each_step",
    "background_collisions",
    "ego_idm",
    "observation",
    "action_speeds",
    "sim_step",
    "decision_period",
)


def env_departures(env: EnvConfig, store: PolicyStore, level: int) -> list[str]:
    """How ``env`` departs, in :data:`LOWER_LEVEL_FIELDS`, from the env ``store``'s level ``level`` was
    trained in (its recorded ``config.yaml``): ``field value (theirs value)``, per sub-field of a group."""
    path = store.level_dir(level) / "config.yaml"
    trained = recorded_train_config(read_yaml(path), path).env
    out = []
    for name in LOWER_LEVEL_FIELDS:
        if name == "sumo" and env.traffic != "sumo" and trained.traffic != "sumo":
            continue
        here, there = getattr(env, name), getattr(trained, name)
        if here == there:
            continue
        if dataclasses.is_dataclass(here):
            out += [
                f"{name}.{f.name} {getattr(here, f.name)!r} (theirs {getattr(there, f.name)!r})"
                for f in dataclasses.fields(here)
                if getattr(here, f.name) != getattr(there, f.name)
            ]
        else:
            out.append(f"{name} {here!r} (theirs {there!r})")
    return out


def provide_lower_levels(
    plan: SeedPlan, source_root: Path, say: Callable[[str], None] = print_flushed
) -> None:
    """Copy the lower levels of the plan's seed that its store lacks from ``source_root``'s same
    seed (the shipped store), so the new store holds exactly what its level trains against.

    A plan trained with the safety layer (:func:`safety_variant`: masked or shielded) copies only the levels
    of the other task: its own task's lower levels (and the level it warm-starts from) must be of its
    variant, trained into the same store first, never the shipped ones."""
    store, source = PolicyStore(plan.store_dir), seed_store(source_root, plan.seed)
    if store.root.resolve() == source.root.resolve():
        return
    first = plan.configs[0]
    own = [lv for lv in lower_levels(plan) if not store.has(lv)]
    departures = sorted({d for lv in own if source.has(lv) for d in env_departures(first.env, source, lv)})
    if own and other_scenario(first.env.scenario) is not None:
        departures.append(f"the scenario files of LEVELK_SUMO_SCENARIOS={scenario_root()}")
    if departures:
        # another env than the source's levels (e.g. Merge-v1): its lower levels are its own, never copies
        raise PolicyError(
            f"level {first.level} trains in another env than the shipped levels ({'; '.join(departures)}) against its own "
            f"lower level(s) {own}, which {store.root} lacks; train them first into the same store (the "
            f"curriculum command trains every level in order)"
        )
    variant = safety_variant(first.agent.safety, first.env.safety.mode)
    if variant is not None:
        _require_own_kind(plan, store, variant)
    missing = [lv for lv in lower_levels(plan) if not store.has(lv)]
    copied = []
    for level in missing:
        if source.has(level):
            shutil.copytree(source.level_dir(level), store.level_dir(level))
            # its records name its origin's files, not this store's
            mark_copied(store.level_dir(level), source.level_dir(level))
            copied.append(level)
    if copied:
        say(
            f"seed {plan.seed}: level(s) {copied} copied from {source.root} into {store.root} (what this run trains against)"
        )
    still = [lv for lv in missing if lv not in copied]
    if still:
        raise PolicyError(
            f"training seed {plan.seed} lacks level(s) {still} in {store.root} and in {source.root}; "
            f"train them first for the same seed (make train-level LEVEL={still[0]} SEEDS={plan.seed})"
        )
