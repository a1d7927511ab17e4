"""The background contacts of a saved matrix or evaluation, by cause (``python -m levelk_sumo.cli contact-causes``).

Every episode recorded since the causes were kept carries, per cause of
:data:`levelk_sumo.sim.contacts.CAUSES`, how many pairs of other cars first touched so
(``EpisodeResult.background_contact_causes``), and every summary of such episodes the episodes
with at least one contact of each cause (``summarise``: ``background_contact_causes``).  This
module reads those summaries back from a matrix (its folder or its ``matrix.json``: one row per
cell) or from one evaluation summary (e.g. ``evaluate-level --out X.json``, or one cell's record
in ``cells/``), brought to the current schema, and pools the rows.  Cells whose causes were not recorded
are named, and left out of the totals.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.episodes import OUTCOMES, wilson_interval
from levelk_sumo.evaluation.matrix import cell_name
from levelk_sumo.resources import CHECKOUT
from levelk_sumo.schema import migrate

CROSS_CHECK_COUNTS = (
    "pairs",
    "sumo_only",
    "footprint_only",
    "episodes_with_disagreement",
    "ego_reported",
    "ego_disagreements",
)
_CELL_LABEL = re.compile(r"p(\d+)_(?:e(\d+)|custom)$")


def read_contact_causes(path: str | Path) -> dict[str, Any]:
    """The rows of the matrix or summary at ``path`` (a matrix folder, its ``matrix.json``, or one
    evaluation summary JSON), their totals over the rows with causes, and the rows without them.

    An across-seed matrix (``matrix_seeds.json``, or its folder) pools each cell over its training seeds'
    matrices.  Raises ConfigError for a path that holds neither, for a seed's matrix that is missing, and
    when no row has causes."""
    file = _json_file(Path(path))
    try:
        data = json.loads(file.read_text())
    except ValueError:
        raise ConfigError(f"{file} is not a JSON file") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{file} is neither a matrix nor an evaluation summary")
    if "training_seeds" in data:
        kind, rows = "matrix", seed_pooled_rows(file, data)
    elif "cells" in data:
        kind, rows = "matrix", matrix_rows(file, data)
    elif "episodes" in data and all(isinstance(data.get(o), dict) for o in OUTCOMES):
        data = migrate(data, "batch" if "results" in data else "summary", file)
        kind, rows = "summary", [summary_row(data)]
    else:
        raise ConfigError(f"{file} is neither a matrix nor an evaluation summary")
    if not rows:
        raise ConfigError(f"{file} holds no cells")
    without = [r["name"] for r in rows if r["causes"] is None]
    if len(without) == len(rows):
        what = "this evaluation" if kind == "summary" else f"every cell ({', '.join(without)})"
        raise ConfigError(
            f"{file} was computed without the causes of background contacts: {what} lacks them; evaluate it "
            "again with another --out to record them (in its own folder its cells are read back, not run again)"
        )
    return {
        "source": str(file),
        "kind": kind,
        "rows": rows,
        "without_causes": without,
        "totals": pooled([r for r in rows if r["causes"] is not None]),
    }


def matrix_rows(file: Path, data: dict[str, Any]) -> list[dict[str, Any]]:
    """The cause rows of a matrix record ``data`` read from ``file``, one per cell."""
    if not all(isinstance(c, dict) and "policy" in c and "env" in c for c in data["cells"]):
        raise ConfigError(f"{file} is not a matrix of policy and environment levels (its cells lack them)")
    data = migrate(data, "matrix", file)
    return [cause_row(cell_name(c["policy"], c["env"]), c["policy"], c["env"], c) for c in data["cells"]]


def seed_pooled_rows(file: Path, data: dict[str, Any]) -> list[dict[str, Any]]:
    """The cause rows of an across-seed matrix (``matrix_seeds.json``): per cell, its rows in every training
    seed's matrix pooled (episodes and counts summed; no causes where a seed lacks them).  Each seed's
    matrix is the folder the record names (``seed_matrices``), else ``seed<s>/`` beside it."""
    named = data.get("seed_matrices", {})
    per_seed = []
    for s in data["training_seeds"]:
        folder = _seed_folder(file, s, named.get(str(s)))
        record = json.loads((folder / "matrix.json").read_text())
        if record.get("episodes") != data.get("episodes"):
            raise ConfigError(
                f"{file}: training seed {s}'s matrix ({folder}) played {record.get('episodes')} episodes per cell, "
                f"the matrix over seeds {data.get('episodes')}"
            )
        per_seed.append({r["name"]: r for r in matrix_rows(folder / "matrix.json", record)})
    rows = []
    for name, policy, env in [(cell_name(p, e), p, e) for p in data["rows"] for e in data["columns"]]:
        same = [seed.get(name) for seed in per_seed]
        if any(r is None for r in same):
            raise ConfigError(f"{file}: cell {name} is not in every training seed's matrix")
        row = {"name": name, "policy": policy, "env": env}
        if all(r["causes"] is not None for r in same):
            total = pooled(same)
            rows.append(row | {k: total.get(k) for k in ("episodes", "any", "causes", "sumo_cross_check")})
        else:
            n, k = sum(r["episodes"] for r in same), sum(r["any"]["episodes"] for r in same)
            touched = {
                "episodes": k,
                "pairs": sum(r["any"]["pairs"] for r in same),
                "rate": k / n if n else 0.0,
            }
            rows.append(row | {"episodes": n, "any": touched, "causes": None, "sumo_cross_check": None})
    return rows


def _seed_folder(file: Path, seed: int, named: str | None) -> Path:
    """Training seed ``seed``'s matrix folder of the across-seed matrix ``file``: the one the record names,
    else ``seed<s>/`` beside it, else for seed 0 the sibling matrix folder it was read from in place
    (``matrix_seeds<tag>/`` beside ``matrix<tag>/``)."""
    candidates = [Path(named)] if named else []
    candidates.append(file.parent / f"seed{seed}")
    if seed == 0:
        candidates.append(file.parent.with_name(file.parent.name.replace("matrix_seeds", "matrix", 1)))
    for folder in candidates:
        if not folder.is_absolute() and not folder.exists():
            folder = CHECKOUT / folder  # named relative to the checkout
        if (folder / "matrix.json").is_file():
            return folder
    raise ConfigError(
        f"{file}: training seed {seed}'s matrix is missing (looked in {', '.join(map(str, candidates))})"
    )


def _json_file(path: Path) -> Path:
    if path.is_dir():
        if (path / "matrix.json").is_file():
            return path / "matrix.json"
        if (path / "matrix_seeds.json").is_file():
            return path / "matrix_seeds.json"  # named as an across-seed matrix by the caller
        raise ConfigError(f"no matrix.json in {path} (python -m levelk_sumo.cli evaluate writes one)")
    if not path.is_file():
        raise ConfigError(f"no matrix folder or summary JSON at {path}")
    return path


def cause_row(name: str, policy: Any, env: Any, summary: dict[str, Any]) -> dict[str, Any]:
    """One row: the summary's episodes, the episodes with any contact of two other cars, those of each
    cause (None where they were not recorded) and SUMO's cross-check (None outside SUMO traffic)."""
    b = summary["background_collisions"]
    return {
        "name": name,
        "policy": policy,
        "env": env,
        "episodes": int(summary["episodes"]),
        "any": {"episodes": int(b["count"]), "pairs": int(b["pairs"]), "rate": b["rate"]},
        "causes": summary.get("background_contact_causes"),
        "sumo_cross_check": summary.get("sumo_cross_check"),
    }


def summary_row(summary: dict[str, Any]) -> dict[str, Any]:
    """The row of one evaluation summary: ``evaluate-level`` (its level; the environment of ``--env-level``,
    else the level's own population), ``baseline`` (the rule-based level 0), or a cell's record (its label)."""
    label = str(summary.get("label", ""))
    cell = _CELL_LABEL.match(label)
    policy = summary.get("level", summary.get("policy", 0))
    env_level = (summary.get("overrides") or {}).get("env_level")
    if cell:
        env = int(cell.group(2)) if cell.group(2) is not None else "custom"
    elif env_level is not None:
        env = env_level
    else:
        env = "own" if "level" in summary else "–"
    name = label or (f"level{policy}" if "level" in summary else "evaluation")
    return cause_row(name, policy, env, summary)


def pooled(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The rows' episodes summed: the episodes with any contact and with each cause (rate of all the
    episodes, 95 % Wilson interval), the pairs of each cause, SUMO's cross-check where every row has it."""
    n = sum(r["episodes"] for r in rows)

    def share(k: int) -> dict[str, Any]:
        return {"episodes": k, "rate": k / n if n else 0.0, "ci95": list(wilson_interval(k, n))}

    out: dict[str, Any] = {"episodes": n, "cells": len(rows)}
    out["any"] = share(sum(r["any"]["episodes"] for r in rows)) | {
        "pairs": sum(r["any"]["pairs"] for r in rows)
    }
    causes = list(dict.fromkeys(c for r in rows for c in r["causes"]))  # every row has CAUSES, in its order
    none = {"episodes": 0, "pairs": 0}
    out["causes"] = {
        c: share(sum(r["causes"].get(c, none)["episodes"] for r in rows))
        | {"pairs": sum(r["causes"].get(c, none)["pairs"] for r in rows)}
        for c in causes
    }
    if rows and all(r["sumo_cross_check"] is not None for r in rows):
        out["sumo_cross_check"] = {
            k: sum(int(r["sumo_cross_check"][k]) for r in rows) for k in CROSS_CHECK_COUNTS
        }
    return out
