"""The ``env-table`` command: levels of several policy stores (``--row NAME=STORE_ROOT``), each evaluated in
several env configs (``--column NAME=CONFIG_YAML``), over training seeds; the curriculum x environment table.

With ``--update-readme --readme-section NAME`` the table goes into that docs section (the command has no
default section: each table names its own)."""

from __future__ import annotations

import argparse
from pathlib import Path

from levelk_sumo.cli.common import (
    OUTPUTS,
    add_episode_args,
    add_fanout_args,
    add_publish_arg,
    command_line,
    env_config_of,
    results_dir,
    wrote,
)
from levelk_sumo.cli.publishing import Publishes, publish
from levelk_sumo.config import EnvConfig
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.fanout import make_backend
from levelk_sumo.resources import shown_path
from levelk_sumo.rules import check_level

#: The cars of every column unless ``--set`` says otherwise (as ``traffic-table``).
DEFAULTS = {"scene.n_cars": "[50,50]"}


def named_values(items: list[str] | None, option: str, what: str) -> dict[str, str | None]:
    """``["a=x", "b="]`` -> ``{"a": "x", "b": None}`` (an empty value: the default); a malformed or
    repeated item is a ConfigError naming it."""
    out: dict[str, str | None] = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ConfigError(f"{option} {item!r} must look like NAME={what} (e.g. {option} v0=...)")
        if name in out:
            raise ConfigError(f"{option} {name!r} given more than once")
        out[name] = value.strip() or None
    if not out:
        raise ConfigError(f"env-table needs at least one {option} NAME={what}")
    return out


def parse_levels(text: str) -> list[int]:
    """``"1,3,5"`` -> [1, 3, 5]; a level that is no level is named."""
    try:
        levels = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ConfigError(f"--levels is a comma-separated list of levels, e.g. 1,3,5, got {text!r}") from None
    if not levels or len(set(levels)) != len(levels):
        raise ConfigError(f"--levels must name distinct levels, got {text!r}")
    return [check_level(level) for level in levels]


def parse_training_seeds(text: str) -> list[int]:
    from levelk_sumo.agents.store import parse_seeds

    if text.strip() == "all":
        raise ConfigError(
            "env-table: name the training seeds (e.g. --training-seeds 0,1,2): rows may hold others"
        )
    return parse_seeds(text)


def column_configs(columns: dict[str, str | None], sets: list[str] | None) -> dict[str, EnvConfig]:
    """Each column's EnvConfig: its YAML (None: the default config), the shared ``--set`` on top."""
    configs = {}
    for name, path in columns.items():
        try:
            configs[name] = env_config_of(path, sets, DEFAULTS)
        except ConfigError as exc:
            raise ConfigError(f"--column {name}: {exc}") from None
    return configs


def default_out(ns: argparse.Namespace, rows: dict[str, str | None]) -> Path:
    """``outputs/env_table``; with --update-readme, in the results of the experiment holding the first row's
    store (the shipped curriculum's otherwise), a folder named as the section (prefixed ``env_table_``
    unless it starts so)."""
    first = next(iter(rows.values()))
    base = results_dir(argparse.Namespace(update_readme=ns.update_readme, store=first))
    if not ns.update_readme:
        return base / "env_table"
    section = ns.readme_section
    return base / (section if section.startswith("env_table") else f"env_table_{section}")


def rows_results(rows: dict[str, str | None]) -> list[Path]:
    """The results folders of the experiments holding the rows' stores (the shipped curriculum's for the
    shipped store): their cells of the same episodes are read instead of run again."""
    folders = [results_dir(argparse.Namespace(update_readme=True, store=root)) for root in rows.values()]
    return [f for f in dict.fromkeys(folders) if f.is_dir()]


def cmd_env_table(ns: argparse.Namespace) -> int:
    from levelk_sumo.evaluation.env_table import RECORD, run_env_table
    from levelk_sumo.reporting.tables import env_table, env_table_body

    rows = named_values(ns.row, "--row", "STORE_ROOT")
    columns = named_values(ns.column, "--column", "CONFIG_YAML")
    levels = parse_levels(ns.levels)
    seeds = parse_training_seeds(ns.training_seeds)
    configs = column_configs(columns, ns.set)  # every config read before any episode runs
    out = Path(ns.out) if ns.out else default_out(ns, rows)
    table = run_env_table(
        levels,
        rows,
        configs,
        seeds,
        ns.episodes,
        ns.seed,
        out,
        make_backend(ns.workers, ns.ray_address),
        progress=not ns.no_progress,
        column_files=columns,
        reuse_from=rows_results(rows),
    )
    print(env_table(table))
    reused = (
        f", {len(table['cells_reused'])} copied from other commands' cells" if table["cells_reused"] else ""
    )
    print(f"wrote {out / RECORD}; {len(table['cells_computed'])} cell(s) computed{reused}")
    wrote(ns, out)
    if ns.update_readme:
        body = env_table_body(table, command_line(ns), shown_path(out / RECORD))
        publish(ns, ns.readme_section, body, out)
    return 0


def add_command(sub) -> None:
    p = sub.add_parser(
        "env-table",
        help="levels of several policy stores (rows), each evaluated in several env configs (columns)",
    )
    p.add_argument(
        "--row",
        action="append",
        metavar="NAME=STORE_ROOT",
        help="a row: a policy store root (<root>/seed<s>/level<k>; empty: the shipped policies/); repeatable",
    )
    p.add_argument(
        "--column",
        action="append",
        metavar="NAME=CONFIG_YAML",
        help="a column: a YAML file of EnvConfig fields (empty: the default env); repeatable",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a config field of every column (repeatable; default scene.n_cars=[50,50])",
    )
    p.add_argument("--levels", default="1,3,5", help="comma-separated levels (default 1,3,5)")
    p.add_argument(
        "--training-seeds", default="0", help="comma-separated training seeds of every row (default 0)"
    )
    add_episode_args(p, per="per cell")
    p.add_argument(
        "--out",
        default=None,
        help=f"results folder (default: {OUTPUTS}/env_table; with --update-readme "
        "a folder named as the section, env_table_<section> unless it starts so, in the first row's "
        "experiment's results)",
    )
    add_fanout_args(p, record=False)
    add_publish_arg(p, "the results folder and the docs section --readme-section")
    p.add_argument("--readme-section", default=None, help="the docs section --update-readme fills")
    p.set_defaults(func=cmd_env_table, publishes=Publishes(section=None))
