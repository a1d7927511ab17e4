"""The ``safety-table`` command: masked against unmasked merging levels in the same environments."""

from __future__ import annotations

import os
from pathlib import Path

from levelk_sumo.agents.store import PolicyStore, seed_store, trained_masked, trained_variant
from levelk_sumo.cli.common import (
    SHIPPED_RESULTS,
    add_config_args,
    add_episode_args,
    add_publish_arg,
    add_store_args,
    command_line,
    env_config_from_args,
    positive_int,
    results_dir,
    store_of,
    wrote,
)
from levelk_sumo.cli.publishing import Publishes, publish
from levelk_sumo.config import EnvConfig
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.fanout import make_backend
from levelk_sumo.evaluation.matrix import parse_levels
from levelk_sumo.evaluation.safety import SHIELDED, compare, read_matrix, run_own_population
from levelk_sumo.reporting.documents import section_page
from levelk_sumo.reporting.tables import (
    collision_causes_table,
    own_population_table,
    safety_tables,
    shield_causes_table,
)
from levelk_sumo.resources import CHECKOUT, relative_to_checkout, shown_path
from levelk_sumo.rules import MERGING_LEVELS
from levelk_sumo.schema import read_record, write_record


def cmd_safety_table(ns) -> int:
    levels = parse_levels(ns.levels)
    if bool(ns.shielded) != bool(ns.shield_store):
        raise ConfigError(
            "--shielded (the shielded levels' matrix) and --shield-store (their store) go together"
        )
    if ns.shielded and ns.update_readme and ns.readme_section in ("safety", "safety_dense"):
        raise ConfigError(
            f"--shielded: the {ns.readme_section} section of docs/safety.md holds the masked levels alone; "
            "name the shielded one's section (e.g. --readme-section safety_shield)"
        )
    shielded = read_matrix(ns.shielded) if ns.shielded else None
    comparison = compare(read_matrix(ns.unmasked), read_matrix(ns.masked), levels, shielded)
    out = Path(ns.out) if ns.out else results_dir(ns) / "safety" / default_comparison_name(ns.readme_section)
    comparison.update(
        unmasked=shown_path(ns.unmasked),
        masked=shown_path(ns.masked),
        **({SHIELDED: shown_path(ns.shielded), "shield_store": str(ns.shield_store)} if shielded else {}),
        policy_store=str(ns.policy_store),
        command=command_line(ns),
    )
    text = safety_tables(comparison)
    print(text)
    write_record(out, comparison)
    print(f"wrote {out}")
    wrote(ns, out)
    if ns.update_readme:
        publish(ns, ns.readme_section, safety_section(comparison, out, section_page(ns.readme_section)), out)
    return 0


def default_comparison_name(section: str) -> str:
    """The comparison file of a docs section: comparison.json for ``safety``, comparison_dense.json for ``safety_dense``."""
    return (
        f"comparison{section[len('safety') :]}.json"
        if section.startswith("safety")
        else f"comparison_{section}.json"
    )


def safety_section(comparison: dict, source: Path, page: Path | None = None) -> str:
    """A comparison's docs section: the tables and where they come from, with the command that made
    it, and its heat maps linked from ``page`` (the page holding the section; default docs/)."""
    command = comparison.get("command", "python -m levelk_sumo.cli safety-table")
    return (
        safety_tables(comparison)
        + f"\n\n{comparison['episodes']} episodes per cell and variant (the matrix's seeds, "
        f"base {comparison['base_seed']}); unmasked: `{comparison['unmasked']}`, masked: "
        f"`{comparison['masked']}`"
        + (f", shielded: `{comparison[SHIELDED]}`" if SHIELDED in comparison else "")
        + f"; computed into `{shown_path(source)}` by `{command}`.\n"
        + matrix_figures(comparison, page)
    )


def matrix_figures(comparison: dict, page: Path | None = None) -> str:
    """Image links from ``page`` (default: a page of docs/) to the heat maps ``evaluate --out`` drew
    beside the two matrices, where they exist."""
    page_dir = (page or CHECKOUT / "docs" / "safety.md").parent
    links = []
    for variant in ("unmasked", "masked", SHIELDED):
        if variant not in comparison:
            continue
        folder = Path(
            comparison[variant]
        )  # as the comparison names it: relative to the checkout when inside it
        figure = (folder if folder.is_absolute() else CHECKOUT / folder) / "matrix.png"
        # outside the checkout being published: no link the docs could follow
        if figure.is_file() and relative_to_checkout(figure, CHECKOUT) is not None:
            link = Path(os.path.relpath(figure.resolve(), page_dir.resolve())).as_posix()
            links.append(f"![the {variant} levels' matrix]({link})")
    return ("\n" + "\n".join(links) + "\n") if links else ""


def cmd_safety_own(ns) -> int:
    """Masked and unmasked merging levels (and shielded ones, with ``--shield-store``), each in its own
    training population, on the same episodes."""
    stores = {
        "unmasked": store_of(ns),
        "masked": seed_store(ns.policy_store, getattr(ns, "training_seed", 0)),
    }
    levels = masked_levels(ns, stores["masked"])
    if getattr(ns, "shield_store", None):
        refuse_shield_settings(ns)
        stores[SHIELDED] = seed_store(ns.shield_store, getattr(ns, "training_seed", 0))
        require_shielded(levels, stores[SHIELDED])
    section = ns.readme_section
    base = env_config_from_args(ns, {"scene.n_cars": "[50,50]"})
    default_out = "own_population" if section == "safety_own" else section
    out = Path(ns.out) if ns.out else results_dir(ns) / "safety" / default_out
    about = {
        "readme_section": section,
        "overrides": list(ns.set or []),
        "config_file": ns.config,
        "policy_store": str(ns.policy_store),
        **({"shield_store": str(ns.shield_store)} if SHIELDED in stores else {}),
        "n_cars": list(base.scene.n_cars),
        "command": command_line(ns),
    }
    comparison = run_own_population(
        levels, base, stores, ns.episodes, ns.seed, out, make_backend(ns.workers, ns.ray_address), about=about
    )
    text = own_population_table(comparison)
    print(text)
    print(f"wrote {out / 'own_population.json'}")
    wrote(ns, out)
    if ns.update_readme:
        publish(ns, section, own_population_section(comparison, out / "own_population.json"), out)
    return 0


def own_population_section(comparison: dict, source: Path) -> str:
    """The docs/safety.md section of the levels in their own training populations, with the command that made it."""
    stores = comparison["stores"]
    episodes = (
        f"per level and variant (seeds {comparison['first_seed']}.., the same for "
        f"{'all' if SHIELDED in stores else 'both'})"
    )
    named = f"masked: `{stores['masked']}`" + (
        f"; shielded: `{stores[SHIELDED]}`" if SHIELDED in stores else ""
    )
    return _section(own_population_table(comparison), comparison, episodes, named, source)


def _section(table: str, record: dict, episodes: str, stores: str, source: Path) -> str:
    """A results table and what made it: the episodes, the cars, the stores (``stores``: e.g. "masked:
    `<root>`"), the command."""
    return (
        f"{table}\n\n{record['episodes']} episodes {episodes}, {cars_text(record)}; {stores}; "
        f"computed into `{shown_path(source)}` by `{record['command']}`.\n"
    )


def _settings_departures(ns) -> list[str]:
    """Other settings than the default section's: ``--set``, ``--config`` and ``--shield-store``, as typed."""
    return (
        [f"--set {kv}" for kv in ns.set or []]
        + ([f"--config {ns.config}"] if ns.config else [])
        + ([f"--shield-store {ns.shield_store}"] if getattr(ns, "shield_store", None) else [])
    )


def cars_text(record: dict) -> str:
    """The cars per episode of a recorded run, e.g. "50 cars"."""
    lo, hi = record.get("n_cars", [50, 50])
    return f"{lo} cars" if lo == hi else f"{lo}–{hi} cars"


def cmd_safety_causes(ns) -> int:
    """Each masked level's collisions in its own training population, by cause."""
    from levelk_sumo.evaluation.collision_causes import causes_key, run_collision_causes
    from levelk_sumo.evaluation.episodes import own_population_config
    from levelk_sumo.evaluation.fanout import build_spec

    if getattr(ns, "shield_store", None):
        return cmd_shield_causes(ns)
    if getattr(ns, "beside_unmasked", None):
        raise ConfigError("--beside-unmasked pairs a shielded level's episodes: it needs --shield-store")
    masked_store = seed_store(ns.policy_store, getattr(ns, "training_seed", 0))
    levels = masked_levels(ns, masked_store)
    base = env_config_from_args(ns, {"scene.n_cars": "[50,50]"})
    if base.traffic != "paper":
        raise ConfigError("safety-causes replays the project's own kinematics: it takes traffic: paper only")
    if base.background_collisions != "pass":
        raise ConfigError(
            "safety-causes replays decisions without SUMO and without wrecks: it takes "
            "background_collisions: pass only"
        )

    def masked_spec(level: int):
        config = own_population_config(level, None, base, "safety-causes")
        return build_spec(level, f"level{level}_masked_causes", config, masked_store, ns.seed, ns.episodes)

    report = causes_report(ns, masked_store, base, "policy_store")
    run = (masked_spec, causes_key, run_collision_causes)
    return causes_command(ns, report, levels, run)


def refuse_shield_settings(ns) -> None:
    """A ConfigError for ``--set safety.shield_*`` with ``--shield-store``: the shielded levels are played with
    the shield settings they were trained with, so such a --set would not be applied."""
    set_here = [kv for kv in ns.set or [] if kv.split("=", 1)[0].startswith("safety.shield_")]
    if set_here:
        raise ConfigError(
            f"{', '.join(set_here)}: with --shield-store every variant takes the shield settings the "
            "shielded level was trained with; a --set of them is not applied"
        )


def cmd_shield_causes(ns) -> int:
    """Each shielded level's collisions in its own training population, by circumstance
    (:mod:`levelk_sumo.evaluation.shield_causes`), on the episodes ``safety-own`` plays."""
    from levelk_sumo.evaluation.safety import own_population_specs
    from levelk_sumo.evaluation.shield_causes import circumstances_key, endings_beside, run_shield_causes

    refuse_shield_settings(ns)
    shield_store = seed_store(ns.shield_store, getattr(ns, "training_seed", 0))
    levels = parse_levels(ns.levels) or [lv for lv in MERGING_LEVELS if shield_store.has(lv)]
    wrong = [lv for lv in levels if lv not in MERGING_LEVELS]
    if wrong:
        raise ConfigError(
            f"level(s) {wrong} are not merging levels; the shield's levels are {list(MERGING_LEVELS)}"
        )
    if not levels:
        raise ConfigError(
            f"{shield_store.root} holds no shielded merging level (see experiments/shield/commands.yaml)"
        )
    require_shielded(levels, shield_store)
    base = env_config_from_args(ns, {"scene.n_cars": "[50,50]"})
    if ns.readme_section == "safety_causes":  # the masked levels' default: not overwritten by a shielded run
        ns.readme_section = "safety_causes_shield"

    def shielded_spec(level: int):
        return own_population_specs(level, base, {SHIELDED: shield_store}, ns.episodes, ns.seed)[SHIELDED]

    report = causes_report(ns, shield_store, base, "shield_store")
    run = (shielded_spec, circumstances_key, run_shield_causes)
    beside = getattr(ns, "beside_unmasked", None)
    # the unmasked level's episodes, read (or refused) before any shielded episode is played
    unmasked = {
        level: unmasked_episodes(Path(beside), level, base, shield_store, ns.episodes, ns.seed)
        for level in (levels if beside else [])
    }
    if beside:
        report["beside_unmasked"] = shown_path(beside)

    def pair_with_unmasked(report: dict) -> None:  # each level's endings beside the unmasked level's outcomes
        for level in levels:
            entry = report["by_level"][str(level)]
            entry.pop("beside_unmasked", None)  # a level read back keeps no pairing this run did not ask for
            if level in unmasked:
                seeds = range(ns.seed, ns.seed + ns.episodes)
                entry["beside_unmasked"] = endings_beside(entry, unmasked[level], seeds)

    return causes_command(ns, report, levels, run, pair_with_unmasked)


def unmasked_episodes(
    folder: Path, level: int, base: EnvConfig, shield_store: PolicyStore, episodes: int, first_seed: int
) -> list[dict]:
    """The unmasked level's episodes that ``safety-own --shield-store`` left in ``folder/cells``, on the
    episodes a ``safety-causes --shield-store`` run plays (the same settings, seeds and shielded store); a
    ConfigError naming what differs or is missing."""
    from levelk_sumo.evaluation.fanout import read_batch, spec_file
    from levelk_sumo.evaluation.safety import own_population_specs

    try:
        record = read_record(folder / "own_population.json", "own_population")
    except (OSError, ValueError) as e:
        raise ConfigError(
            f"--beside-unmasked {folder}: no readable own_population.json of safety-own ({e})"
        ) from e
    if (record.get("episodes"), record.get("first_seed")) != (episodes, first_seed):
        raise ConfigError(
            f"--beside-unmasked {folder}: its episodes are {record.get('episodes')} from seed "
            f"{record.get('first_seed')}, this run's {episodes} from seed {first_seed}"
        )
    named = record.get("stores") if isinstance(record.get("stores"), dict) else {}
    if "unmasked" not in named or SHIELDED not in named:
        raise ConfigError(
            f"--beside-unmasked {folder}: its own_population.json names no unmasked and shielded stores "
            "(a safety-own run with --shield-store writes them)"
        )
    shielded_there = Path(named[SHIELDED])
    if (shielded_there if shielded_there.is_absolute() else CHECKOUT / shielded_there).resolve() != (
        shield_store.root.resolve()
    ):
        raise ConfigError(
            f"--beside-unmasked {folder}: its shielded levels are {named[SHIELDED]}, this run's "
            f"{shown_path(shield_store.root)}"
        )
    root = Path(named["unmasked"])
    stores = {
        "unmasked": PolicyStore(root if root.is_absolute() else CHECKOUT / root),
        SHIELDED: shield_store,
    }
    spec = own_population_specs(level, base, stores, episodes, first_seed)["unmasked"]
    cell = read_batch(spec_file(folder, spec))
    if cell is None:
        raise ConfigError(
            f"--beside-unmasked {folder}: no cell of the unmasked level {level} on these episodes "
            f"({shown_path(spec_file(folder, spec))}); run safety-own with the same settings into it first"
        )
    return cell["results"]


def causes_report(ns, store, base, store_option: str) -> dict:
    """The header of a ``safety-causes`` report (no level yet), naming the store by ``--<store_option>``."""
    return {
        "episodes": ns.episodes,
        "first_seed": ns.seed,
        "store": shown_path(store.root),
        "n_cars": list(base.scene.n_cars),
        "overrides": list(ns.set or []),
        "config_file": ns.config,
        "readme_section": ns.readme_section,
        store_option: str(getattr(ns, store_option)),
        "command": command_line(ns),
        "by_level": {},
    }


def causes_command(ns, report: dict, levels, run, extend=None) -> int:
    """Fill ``report`` level by level (:func:`fill_levels` with ``run`` = (spec_of, key_of, run_level)),
    then ``extend(report)`` if given, print its table, and with ``--update-readme`` publish it as the
    section ``--readme-section``."""
    out = Path(ns.out) if ns.out else results_dir(ns) / "safety" / f"{ns.readme_section}.json"
    fill_levels(ns, out, report, levels, *run)
    if extend is not None:
        extend(report)
        write_record(out, report)
    print(causes_table(report))
    print(f"wrote {out}")
    wrote(ns, out)
    if ns.update_readme:
        publish(ns, ns.readme_section, causes_section(report, out), out)
    return 0


def fill_levels(ns, out: Path, report: dict, levels, spec_of, key_of, run) -> None:
    """Each level's report into ``report["by_level"]``: read back from ``out`` when it explains the same
    episodes (``key_of(spec)`` equal), else ``run(spec, backend)``; ``out`` is written after each level, so
    an interrupted run keeps the levels it finished."""
    out.parent.mkdir(parents=True, exist_ok=True)
    finished = finished_levels(out)
    for level in levels:
        spec = spec_of(level)
        key = key_of(spec)
        if finished.get(str(level), {}).get("spec_key") == key:
            print(f"level {level}: read back from {shown_path(out)} (the same episodes of the same policies)")
            report["by_level"][str(level)] = finished[str(level)]
        else:
            report["by_level"][str(level)] = run(spec, make_backend(ns.workers, ns.ray_address)) | {
                "spec_key": key
            }
        write_record(out, report)


def finished_levels(out: Path) -> dict[str, dict]:
    """The levels a ``safety-causes`` report at ``out`` already holds (by level), each with the key of
    the episodes it explains (``spec_key``); none if there is no readable report."""
    try:
        return read_record(out, "safety_causes").get("by_level", {})
    except (OSError, ValueError, AttributeError):  # no readable report (a SchemaError is a ValueError)
        return {}


def causes_table(report: dict) -> str:
    """A ``safety-causes`` report's table: the masked levels' collisions by cause, or a shielded run's
    (its report names ``shield_store``) by circumstance."""
    return shield_causes_table(report) if "shield_store" in report else collision_causes_table(report)


def causes_section(report: dict, source: Path) -> str:
    """The docs section of a ``safety-causes`` report (:func:`causes_table`), with its episodes, its store
    and the command that made it."""
    episodes = f"per level (seeds {report['first_seed']}..)"
    variant = "shielded" if "shield_store" in report else "masked"
    return _section(causes_table(report), report, episodes, f"{variant}: `{report['store']}`", source)


def masked_levels(ns, masked_store) -> list[int]:
    """The merging levels of ``--levels`` (default: those the masked store holds), each trained with the mask."""
    levels = parse_levels(ns.levels) or [lv for lv in MERGING_LEVELS if masked_store.has(lv)]
    if not levels:
        raise ConfigError(
            f"{masked_store.root} holds no masked merging level (experiments/masked/commands.yaml records how each was trained: make experiment NAME=masked)"
        )
    wrong = [lv for lv in levels if lv not in MERGING_LEVELS]
    if wrong:
        raise ConfigError(
            f"level(s) {wrong} are not merging levels; the safety layer's levels are {list(MERGING_LEVELS)}"
        )
    for lv in levels:
        if not masked_store.has(lv):
            raise ConfigError(
                f"{masked_store.level_dir(lv)} holds no trained level {lv} (see experiments/masked/commands.yaml)"
            )
        if not trained_masked(masked_store.metadata(lv)):
            raise ConfigError(
                f"level {lv} in {masked_store.level_dir(lv)} was not trained with the safety layer"
            )
    return levels


def require_shielded(levels: list[int], store) -> None:
    """Each of ``levels`` is in ``store`` and was trained with the fail-safe shield, or a ConfigError names it."""
    for lv in levels:
        if not store.has(lv):
            raise ConfigError(
                f"{store.level_dir(lv)} holds no trained level {lv} (experiments/shield/commands.yaml "
                "records how each is trained: make experiment NAME=shield)"
            )
        if trained_variant(store.metadata(lv)) != SHIELDED:
            raise ConfigError(
                f"level {lv} in {store.level_dir(lv)} was not trained with the fail-safe shield"
            )


def add_own_population_args(p) -> None:
    """The arguments of the commands that play the masked levels in their own training populations."""
    add_config_args(p)
    p.add_argument(
        "--policy-store",
        default="experiments/masked/policies",
        help="store root of the masked levels (default experiments/masked/policies)",
    )
    p.add_argument(
        "--levels", default=None, help="merging levels (default: those of 1,3,5 the masked store holds)"
    )
    add_episode_args(p)
    add_store_args(p)
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="worker processes or Ray actors (default: all cores / cluster CPUs)",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        help="run on a Ray cluster (default: RAY_ADDRESS if set, else local processes)",
    )


def add_command(sub) -> None:
    p = sub.add_parser(
        "safety-table",
        help="masked against unmasked merging levels in the same environments (docs/safety.md)",
    )
    p.add_argument(
        "--unmasked",
        default=str(SHIPPED_RESULTS / "matrix"),
        help="matrix folder of the unmasked levels (default: the shipped experiments/curriculum/results/matrix)",
    )
    p.add_argument(
        "--masked",
        required=True,
        help="matrix folder of the masked levels (evaluate --policy-store ... --out DIR)",
    )
    p.add_argument(
        "--shielded",
        default=None,
        help="matrix folder of levels trained with the fail-safe shield (evaluate --policy-store "
        "experiments/shield/policies --set safety.mode=shield --out DIR): their rows beside the other two",
    )
    p.add_argument(
        "--shield-store",
        default=None,
        help="store root of the shielded levels (with --shielded; e.g. experiments/shield/policies: the "
        "comparison is then written into that experiment's results/)",
    )
    p.add_argument(
        "--policy-store",
        default="experiments/masked/policies",
        help="store root of the masked levels (default experiments/masked/policies)",
    )
    p.add_argument(
        "--levels",
        default=None,
        help="merging levels to compare (default: 1,3,5 where both matrices have them)",
    )
    add_store_args(p)
    p.add_argument(
        "--out",
        default=None,
        help="comparison JSON (default: outputs/safety/comparison.json, "
        "comparison_dense.json for --readme-section safety_dense; in experiments/masked/results/ with --update-readme)",
    )
    p.add_argument(
        "--readme-section",
        default="safety",
        help="docs section to fill (default safety; safety_dense for the denser traffic)",
    )
    add_publish_arg(
        p, "experiments/masked/results/safety/comparison.json and the safety section of docs/safety.md"
    )
    p.set_defaults(func=cmd_safety_table, publishes=Publishes(prefix="safety"))

    p = sub.add_parser(
        "safety-own",
        help="masked and unmasked merging levels, each in its own training population (docs/safety.md)",
    )
    add_own_population_args(p)
    p.add_argument(
        "--shield-store",
        default=None,
        help="store root of levels trained with the fail-safe shield (e.g. experiments/shield/policies): "
        "adds them as a third variant, each with its ego shielded as in training, and the shield's bar",
    )
    p.add_argument(
        "--out",
        default=None,
        help="folder of its cells and own_population.json (default: "
        "outputs/safety/own_population; experiments/masked/results/safety/own_population with --update-readme; "
        "experiments/masked/results/<section> for another --readme-section; in the shield store's experiment "
        "with --shield-store)",
    )
    p.add_argument(
        "--readme-section",
        default="safety_own",
        help="docs/safety.md section to fill (default safety_own; "
        "safety_own_NAME for a run with other settings)",
    )
    add_publish_arg(
        p, "experiments/masked/results/safety/own_population/ and the safety_own section of docs/safety.md"
    )
    p.set_defaults(
        func=cmd_safety_own,
        publishes=Publishes("safety_own", departures=_settings_departures, prefix="safety_own"),
    )

    p = sub.add_parser(
        "safety-causes",
        help="the masked levels' collisions in their own training populations, by cause (docs/safety.md)",
    )
    add_own_population_args(p)
    p.add_argument(
        "--shield-store",
        default=None,
        help="store root of levels trained with the fail-safe shield (e.g. experiments/shield/policies): "
        "their collisions, each shielded as in training, by circumstance instead (--levels: those of 1,3,5 it "
        "holds; the section: safety_causes_shield, on the shield experiment's page)",
    )
    p.add_argument(
        "--beside-unmasked",
        default=None,
        metavar="FOLDER",
        help="with --shield-store: the folder a safety-own --shield-store run on the same episodes wrote (its "
        "own_population.json and cells/); each shielded episode's ending is counted by the unmasked level's "
        "outcome on the same episode (where success is lost and gained)",
    )
    p.add_argument(
        "--out",
        default=None,
        help="report JSON (default: outputs/safety/<section>.json; with --update-readme in the results/safety/ "
        "of the store's experiment: experiments/masked/, or the shield store's with --shield-store)",
    )
    p.add_argument(
        "--readme-section",
        default="safety_causes",
        help="docs section to fill (default safety_causes of docs/safety.md; with --shield-store "
        "safety_causes_shield, which --update-readme needs named)",
    )
    add_publish_arg(
        p,
        "experiments/masked/results/safety/<section>.json (the shield experiment's with --shield-store) and that "
        "section of its page",
    )
    p.set_defaults(
        func=cmd_safety_causes,
        publishes=Publishes("safety_causes", departures=_settings_departures, prefix="safety_causes"),
    )


__all__ = [
    "add_command",
    "causes_section",
    "cmd_safety_causes",
    "cmd_safety_own",
    "cmd_safety_table",
    "cmd_shield_causes",
    "masked_levels",
    "own_population_section",
    "safety_section",
]
