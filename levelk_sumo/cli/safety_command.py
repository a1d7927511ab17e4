"""The ``safety-table`` command: masked against unmasked merging levels in the same environments."""

from __future__ import annotations

import json
from pathlib import Path

from levelk_sumo.cli.common import SHIPPED_RESULTS, add_publish_arg, add_store_args, results_dir, store_of
from levelk_sumo.evaluation.fanout import make_backend
from levelk_sumo.evaluation.matrix import parse_levels
from levelk_sumo.evaluation.safety import compare, fill_unavoidable, read_matrix
from levelk_sumo.reporting.documents import replace_section
from levelk_sumo.reporting.tables import safety_tables
from levelk_sumo.agents.store import seed_store


def cmd_safety_table(ns) -> int:
    levels = parse_levels(ns.levels)
    store = store_of(ns)
    masked_store = seed_store(ns.policy_store, getattr(ns, "training_seed", 0))
    backend = lambda: make_backend(ns.workers, ns.ray_address)  # noqa: E731 - one backend per matrix, closed by each
    matrices = {}
    for name, folder, rows_store in (("unmasked", ns.unmasked, None), ("masked", ns.masked, masked_store)):
        matrix = read_matrix(folder)
        matrices[name] = fill_unavoidable(matrix, folder, store, levels or matrix["rows"], policy_store=rows_store,
                                          backend=backend())
    comparison = compare(matrices["unmasked"], matrices["masked"], levels)
    comparison.update(unmasked=str(ns.unmasked), masked=str(ns.masked), policy_store=str(ns.policy_store))
    text = safety_tables(comparison)
    print(text)
    out = Path(ns.out) if ns.out else results_dir(ns) / "safety" / "comparison.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(comparison, indent=1))
    print(f"wrote {out}")
    if ns.update_readme:
        replace_section(ns.readme_section, safety_section(comparison, out))
    return 0


def safety_section(comparison: dict, source: Path) -> str:
    """The docs/safety.md section: the tables and where they come from."""
    try:
        source = source.resolve().relative_to(SHIPPED_RESULTS.parent.resolve())
    except ValueError:
        pass
    return (safety_tables(comparison) + f"\n\n{comparison['episodes']} episodes per cell and variant (the matrix's seeds, "
            f"base {comparison['base_seed']}); unmasked: `{comparison['unmasked']}`, masked: `{comparison['masked']}`; "
            f"computed into `{source.as_posix()}` by `python -m levelk_sumo.cli safety-table`.\n")


def add_command(sub) -> None:
    p = sub.add_parser("safety-table", help="masked against unmasked merging levels in the same environments (docs/safety.md)")
    p.add_argument("--unmasked", default=str(SHIPPED_RESULTS / "matrix"), help="matrix folder of the unmasked levels "
                   "(default: the shipped results/matrix)")
    p.add_argument("--masked", required=True, help="matrix folder of the masked levels (evaluate --policy-store ... --out DIR)")
    p.add_argument("--policy-store", default="policies_masked", help="store root of the masked levels (default policies_masked)")
    p.add_argument("--levels", default=None, help="merging levels to compare (default: 1,3,5 where both matrices have them)")
    add_store_args(p)
    p.add_argument("--workers", type=int, default=None, help="worker processes for the episodes run again (default: all cores)")
    p.add_argument("--ray-address", default=None)
    p.add_argument("--out", default=None, help="comparison JSON (default: outputs/safety/comparison.json; "
                   "results/safety/ with --update-readme)")
    p.add_argument("--readme-section", default="safety", help="docs section to fill (default safety; safety_dense for the "
                   "denser traffic)")
    add_publish_arg(p, "results/safety/comparison.json and the safety section of docs/safety.md")
    p.set_defaults(func=cmd_safety_table)


__all__ = ["add_command", "cmd_safety_table", "safety_section"]
