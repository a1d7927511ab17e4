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

    Raises ConfigError for a path that holds neither, for an across-seed matrix (its cells pool no
    causes: read one seed's matrix folder), and when no row has causes."""
    file = _json_file(Path(path))
    try:
        data = json.loads(file.read_text())
    except ValueError:
        raise ConfigError(f"{file} is not a JSON file") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{file} is neither a matrix nor an evaluation summary")
    if "training_seeds" in data:
        raise ConfigError(
            f"{file} is an across-seed matrix, whose cells pool no causes: pass one seed's matrix "
            f"({file.parent}/seed<s>/)"
        )
    if "cells" in data:
        if not all(isinstance(c, dict) and "policy" in c and "env" in c for c in data["cells"]):
            raise ConfigError(
                f"{file} is not a matrix of policy and environment levels (its cells lack them)"
            )
        data = migrate(data, "matrix", file)
        kind, rows = (
            "matrix",
            [cause_row(cell_name(c["policy"], c["env"]), c["policy"], c["env"], c) for c in data["cells"]],
        )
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
