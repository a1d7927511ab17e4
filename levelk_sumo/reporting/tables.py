"""Markdown tables of results: outcome rates, the matrix, the paper's claims, headroom."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from levelk_sumo.evaluation.claims import Claim, check_claims, read_results
from levelk_sumo.evaluation.episodes import OUTCOMES


def outcome_table(summary: dict) -> str:
    """Markdown table of the three outcome rates with their 95 % intervals, and how much of those
    episodes the ego stood still."""
    rows = ["| outcome | rate | 95 % CI | ego standing (< 0.2 m/s) |", "|---|---|---|---|"]
    for name in ("success", "collision", "timeout"):
        s = summary[name]
        standing = s.get("mean_stopped_fraction")
        stood = f"{100 * standing:.0f} % of the decisions" if standing is not None and s["count"] else "–"
        rows.append(f"| {name} | {100 * s['rate']:.1f} % | {100 * s['ci95'][0]:.1f}–{100 * s['ci95'][1]:.1f} % | {stood} |")
    return "\n".join(rows)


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


def claims_table(claims: list[Claim]) -> str:
    rows = ["| the paper (section V) | measured here | holds |", "|---|---|---|"]
    rows += [f"| {c.paper} | {c.measured} | {c.verdict} |" for c in claims]
    return "\n".join(rows)


def claims_readme_body(matrix_file: Path, store_root: Path | None, footer: str, with_matrix: bool = False) -> str:
    """The README section: the matrix table if asked (success / collision / time-out %), the claims,
    then ``footer`` (which files, which command)."""
    matrix, own = read_results(matrix_file, store_root)
    table = markdown_table(matrix) + "\n\n(success / collision / time-out % per cell)\n\n" if with_matrix and matrix else ""
    return f"{table}{claims_table(check_claims(matrix, own))}\n\n{footer}\n"


def headroom_table(result: dict) -> str:
    """Markdown table of a ``headroom`` result: the policy's successes and each kind of failure."""
    rows = ["| episodes of the policy | count |", "|---|---|", f"| success | {round(result['success'] * result['episodes'])} |"]
    rows += [f"| {name} | {count} |" for name, count in result["failures"].items()]
    return "\n".join(rows)
