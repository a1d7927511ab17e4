"""The commands of SUMO traffic: ``traffic-table`` (a level trained in each traffic, evaluated in
each) and ``lateral-resolution`` (the measurement behind ``sumo.lateral_resolution``)."""

from __future__ import annotations

from pathlib import Path

from levelk_sumo.agents.store import seed_store
from levelk_sumo.cli.common import (
    OUTPUTS,
    add_config_args,
    add_episode_args,
    add_publish_arg,
    command_line,
    env_config_from_args,
    results_dir,
    wrote,
)
from levelk_sumo.cli.publishing import Publishes, publish
from levelk_sumo.config import EnvConfig, parse_overrides
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.fanout import make_backend
from levelk_sumo.reporting.tables import traffic_table, traffic_table_body
from levelk_sumo.resources import experiment_dir, shown_path
from levelk_sumo.rules import check_level
from levelk_sumo.schema import write_record

#: Where `make train-level` puts the levels trained in SUMO traffic (experiments/sumo_traffic/train.yaml).
SUMO_STORE = "experiments/sumo_traffic/policies"


def cmd_traffic_table(ns) -> int:
    level = check_level(ns.level)
    base = env_config_from_args(ns, {"scene.n_cars": "[50,50]"})
    if "traffic" in parse_overrides(ns.set or []) or base.traffic != EnvConfig().traffic:
        raise ConfigError(
            f"traffic-table sets the traffic of each cell itself (paper and sumo); leave traffic out of "
            f"--set and --config (got traffic={base.traffic})"
        )
    stores = {
        "paper": seed_store(ns.paper_store, ns.training_seed),
        "sumo": seed_store(ns.sumo_store, ns.training_seed),
    }
    for store in stores.values():
        store.require([level])  # named before any worker starts
    out = Path(ns.out) if ns.out else results_dir(ns) / f"traffic_table_level{level}"
    from levelk_sumo.evaluation.traffic_table import run_traffic_table

    table = run_traffic_table(
        level,
        stores,
        base,
        ns.episodes,
        ns.seed,
        out,
        make_backend(ns.workers, ns.ray_address),
        progress=not ns.no_progress,
    )
    print(traffic_table(table))
    print(f"wrote {out / 'traffic_table.json'}; {len(table['cells_computed'])} cell(s) computed")
    wrote(ns, out)
    if ns.update_readme:
        body = traffic_table_body(table, command_line(ns), shown_path(out / "traffic_table.json"))
        publish(ns, "traffic_table", body, out)
    return 0


def cmd_lateral_resolution(ns) -> int:
    from levelk_sumo.performance.lateral_resolution import markdown, run

    result = run(ns)
    outs = [Path(ns.json)] if ns.json else []
    if ns.update_readme:
        outs.append(experiment_dir("sumo_traffic") / "results" / "lateral_resolution.json")
    for out in outs:
        write_record(out, result)
        print(f"wrote {out}")
        wrote(ns, out)
    if ns.update_readme:
        publish(ns, "lateral_resolution", markdown(result), outs[-1])
    return 0


def add_commands(sub) -> None:
    from levelk_sumo.cli.common import add_fanout_args
    from levelk_sumo.performance.lateral_resolution import add_arguments

    p = sub.add_parser(
        "traffic-table", help="a level trained in paper and in SUMO traffic, each evaluated in both traffics"
    )
    add_config_args(p)
    p.add_argument("--level", type=int, default=1)
    add_episode_args(p, per="per cell")
    p.add_argument(
        "--paper-store",
        default=None,
        help="store root of the level trained in paper traffic (default: policies/)",
    )
    p.add_argument(
        "--sumo-store",
        default=SUMO_STORE,
        help=f"store root of the level trained in SUMO traffic (default: {SUMO_STORE})",
    )
    p.add_argument("--training-seed", type=int, default=0)
    p.add_argument(
        "--out",
        default=None,
        help=f"results folder (default: {OUTPUTS}/traffic_table_level<k>; results/ with --update-readme)",
    )
    add_fanout_args(p, record=False)
    add_publish_arg(p, "results/traffic_table_level<k>/ and the traffic_table section of docs/traffic.md")
    p.set_defaults(func=cmd_traffic_table, publishes=Publishes(section="traffic_table"))

    p = sub.add_parser(
        "lateral-resolution", help="what SUMO's lateral resolution changes: the yield margin, the cost"
    )
    add_arguments(p)
    add_publish_arg(
        p,
        "experiments/sumo_traffic/results/lateral_resolution.json and the lateral_resolution section of docs/traffic.md",
    )
    p.set_defaults(func=cmd_lateral_resolution, publishes=Publishes(section="lateral_resolution"))
