"""Markdown tables of results: outcome rates, the matrix, the paper's claims, headroom."""

from __future__ import annotations

import posixpath
import re
from pathlib import Path
from typing import Any

from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.across_seeds import interval_label
from levelk_sumo.evaluation.claims import RULES, Claim, check_claims, read_claim_results
from levelk_sumo.evaluation.episodes import OUTCOMES, UNAVOIDABLE, cross_check_sentence
from levelk_sumo.evaluation.shield_causes import AT_THE_BLOCKED_CAR, TIMEOUT_TAIL
from levelk_sumo.resources import shown_path
from levelk_sumo.schema import read_record


def _interval(s: dict) -> str:
    return f"{100 * s['ci95'][0]:.1f}–{100 * s['ci95'][1]:.1f} %"


def outcome_table(summary: dict) -> str:
    """Markdown table of the three outcome rates with their 95 % intervals, and how much of those
    episodes the ego stood still; beside the collision rate the collisions unavoidable at spawn; below
    them, where recorded, the collisions by fault class, and the episodes in which two other cars touched."""
    unavoidable = summary[UNAVOIDABLE]
    rows = [
        "| outcome | rate | 95 % CI | ego standing (< 0.2 m/s) | unavoidable at spawn (95 % CI) |",
        "|---|---|---|---|---|",
    ]
    for name in ("success", "collision", "timeout"):
        s = summary[name]
        standing = s.get("mean_stopped_fraction")
        stood = f"{100 * standing:.0f} % of the decisions" if standing is not None and s["count"] else "–"
        row = f"| {name} | {100 * s['rate']:.1f} % | {_interval(s)} | {stood} |"
        row += (
            f" {100 * unavoidable['rate']:.1f} % ({_interval(unavoidable)}) |"
            if name == "collision"
            else " – |"
        )
        rows.append(row)
        if name == "collision":
            rows += [
                f"| collision: {fault.replace('_', ' ')} | {100 * f['rate']:.1f} % | {_interval(f)} | – | – |"
                for fault, f in summary.get("collision_faults", {}).items()
                if fault != UNAVOIDABLE  # the column beside
            ]
    b = summary["background_collisions"]
    rows.append(
        f"| two other cars touching (any outcome; {b['pairs']} pairs) | {100 * b['rate']:.1f} % | "
        f"{_interval(b)} | – | – |"
    )
    return "\n".join(rows)


#: What a cell of :func:`markdown_table` shows.
MATRIX_LEGEND = (
    "success / collision (of which unavoidable at spawn) / time-out; in brackets: episodes with two other "
    "cars touching"
)


def markdown_table(matrix: dict[str, Any]) -> str:
    """Success / collision / time-out % per cell, rows policy level, columns env level; the collisions
    unavoidable at spawn in parentheses after the collision rate, and the share of episodes in which two
    other cars touched in brackets after the cell."""
    cells = {(c["policy"], c["env"]): c for c in matrix["cells"]}
    head = "| policy \\ env | " + " | ".join(str(e) for e in matrix["columns"]) + " |"
    lines = [head, "|---" * (len(matrix["columns"]) + 1) + "|"]

    def text(c: dict[str, Any]) -> str:
        parts = [f"{100 * c[o]['rate']:.0f}" for o in OUTCOMES]
        parts[1] += f" ({100 * c[UNAVOIDABLE]['rate']:.0f})"
        return " / ".join(parts) + f" [{100 * c['background_collisions']['rate']:.0f}]"

    for p in matrix["rows"]:
        row = [text(cells[p, e]) if (p, e) in cells else "–" for e in matrix["columns"]]
        lines.append(f"| {p} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def wall_note(matrix: dict[str, Any]) -> str:
    """The run's wall time, what it computed, and the 1 -> 2 worker speed-up if it was measured."""
    computed, total = len(matrix["cells_computed"]), len(matrix["cells"])
    note = (
        f"{matrix['wall_time_s'] / 60:.1f} min wall time ({matrix['backend']}) for {computed} of {total} cells "
        f"({matrix['episodes_run']} episodes; {matrix['worker_time_s'] / 60:.0f} worker-minutes in all cells)"
    )
    if computed < total:
        note += f"; {total - computed} cell(s) were read back from an earlier run"
    s = matrix.get("speedup")
    if s:
        note += (
            f".  Speed-up from 1 to 2 worker processes on cell {s['cell']} ({s['episodes']} episodes, warm workers): "
            f"{s['wall_1_s']:.1f} s -> {s['wall_2_s']:.1f} s = {s['speedup']:.2f}x"
        )
    return note + "."


#: Where the committed figures are, relative to the repository root (``--update-readme`` draws them there).
FIGURES_DIR = "docs"
#: The folder of the page that holds the result sections (``docs/results.md``), relative to the repository root.
RESULTS_PAGE_DIR = "docs"


def figure_link(name: str, page_dir: str = RESULTS_PAGE_DIR) -> str:
    """The markdown link target of figure ``name`` from a page in ``page_dir`` (both relative to the
    repository root): ``matrix.png`` from ``docs/``, ``docs/matrix.png`` from the root's README."""
    return posixpath.relpath(posixpath.join(FIGURES_DIR, name), posixpath.normpath(page_dir or "."))


def readme_body(matrix: dict[str, Any], command: str, page_dir: str = RESULTS_PAGE_DIR) -> str:
    """The ``matrix`` section: the table, its seeds, the run's wall time and the figures, linked
    relative to the page's folder ``page_dir`` (default: docs/, where docs/results.md holds it)."""
    return (
        markdown_table(matrix) + f"\n\nEach cell: {MATRIX_LEGEND} rate (%) over "
        f"{matrix['episodes']} episodes (95 % Wilson intervals in `experiments/curriculum/results/matrix/matrix.csv`); "
        f"{matrix['config']['scene']['n_cars'][0]} cars; episode i of cell (p, e) has seed "
        f"{matrix['base_seed']} + 1000000 p + 100000 e + i.\n\n`{command}` on this machine: {wall_note(matrix)}\n\n"
        f"![evaluation matrix]({figure_link('matrix.png', page_dir)})\n\n"
        f"![training curves]({figure_link('training_curves.png', page_dir)})\n"
    )


def claims_table(claims: list[Claim], beside: tuple[str, list[Claim]] | None = None) -> str:
    """The claims, each with its measurement, its test, its verdict and the seeds it would need; ``beside``:
    (a head, the same claims judged on other results), whose verdicts go in a last column."""
    head = (
        "| the paper (section V) | measured here | test over training seeds | verdict | seeds for p < 0.05 |"
    )
    rule = "|---|---|---|---|---|"
    if beside is not None:
        label, others = beside
        if [c.paper for c in others] != [c.paper for c in claims]:
            raise ConfigError(
                f"the claims beside are not the same claims ({label}): are both judged on a matrix with every "
                "cell and on own-population evaluations?"
            )
        head, rule = head + f" verdict, {label} |", rule + "---|"
    rows = [head, rule]
    for k, c in enumerate(claims):
        row = f"| {c.paper} | {c.measured} | {c.test} | {c.verdict} | {c.seeds_needed} |"
        rows.append(row + (f" {beside[1][k].verdict} |" if beside is not None else ""))
    return "\n".join(rows)


def claims_readme_body(
    matrix_file: Path,
    store_root: Path | None,
    footer: str,
    with_matrix: bool = False,
    figure: str | None = None,
    beside: tuple[str, list[Claim]] | None = None,
) -> str:
    """The README section: the matrix table if asked (success / collision / time-out %) and its
    figure (``figure``: the link of its ``matrix.png``, relative to the page), the claims (``beside``: see
    :func:`claims_table`), then ``footer`` (which files, which command)."""
    matrix, own = read_claim_results(matrix_file, store_root)
    table = markdown_table(matrix) + f"\n\n({MATRIX_LEGEND} % per cell)\n\n" if with_matrix and matrix else ""
    if table and figure:
        table += f"![evaluation matrix]({figure})\n\n"
    return f"{table}{claims_table(check_claims(matrix, own), beside)}\n\n{RULES}\n\n{footer}\n"


def headroom_table(result: dict) -> str:
    """Markdown table of a ``headroom`` result: the policy's successes and each kind of failure."""
    rows = [
        "| episodes of the policy | count |",
        "|---|---|",
        f"| success | {round(result['success'] * result['episodes'])} |",
    ]
    rows += [f"| {name} | {count} |" for name, count in result["failures"].items()]
    return "\n".join(rows)


def format_across_seeds(across: dict[str, Any]) -> str:
    """One line per outcome: the mean over seeds, its bootstrap interval and each seed's rate."""
    lines = []
    for name in OUTCOMES + (UNAVOIDABLE,):
        o = across[name]
        seeds = ", ".join(f"{s}: {100 * r:.1f}" for s, r in o["per_seed"].items())
        lines.append(
            f"{name:>9}: {100 * o['mean']:5.1f} %  (95 % CI {100 * o['ci95'][0]:.1f}-{100 * o['ci95'][1]:.1f} %; "
            f"per seed {seeds})"
        )
    b = across["background_collisions"]
    lines.append(
        f"background collisions (two other cars touching): in {100 * b['mean']:.1f} % of the episodes "
        f"(95 % CI {100 * b['ci95'][0]:.1f}-{100 * b['ci95'][1]:.1f} %)"
    )
    return "\n".join(lines + [f"intervals: {interval_label(across)}"])


SHIPPED_SEEDS_COMMAND = (
    'make evaluate-level LEVEL=k ARGS="--seeds all"'  # the shipped levels' evaluations over seeds
)


def seeds_table(folder: Path, command: str | None = None) -> str:
    """Markdown table of every ``level<k>.json`` across-seed evaluation in ``folder``; ``command``: the
    command that wrote them (with ``--level k``; default the shipped levels' make target)."""
    paths = sorted(p for p in folder.glob("level*.json") if re.fullmatch(r"level\d+\.json", p.name))
    found = [read_record(path, "across_seeds") for path in paths]  # not a seed's level<k>.seed<s>.json
    rows = [
        "| level | training seeds | success (95 % CI) | collision (95 % CI) | unavoidable at spawn (95 % CI) |"
        " time-out (95 % CI) | success per seed | training per seed (min) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for a in found:

        def cell(o, a=a):
            return f"{100 * a[o]['mean']:.1f} % ({100 * a[o]['ci95'][0]:.1f}–{100 * a[o]['ci95'][1]:.1f})"

        per_seed = ", ".join(f"{100 * r:.1f}" for r in a["success"]["per_seed"].values())
        walls = (
            ", ".join(
                "–" if w is None else f"{w / 60:.0f}" for w in a.get("training_wall_time_s", {}).values()
            )
            or "–"
        )
        rows.append(
            f"| {a['level']} | {', '.join(map(str, a['seeds']))} | {cell('success')} | {cell('collision')} | "
            f"{cell(UNAVOIDABLE)} | {cell('timeout')} | {per_seed} | {walls} |"
        )
    labels = sorted({interval_label(a) for a in found})
    return "\n".join(rows) + (
        f"\n\nMean over training seeds; intervals: {'; '.join(labels)} "
        f"({len(rows) - 2} level(s); `{command or SHIPPED_SEEDS_COMMAND}`).\n"
    )


def improvement_table(matrix: dict[str, Any]) -> str:
    """P(success of level a > level b) over training seeds and environments, with its 95 % interval and the
    exact sign-flip test over training seeds; then each row's IQM over its seed x environment scores."""
    rows = [
        "| comparison | environments | P(improvement) | 95 % CI | success difference per seed (points) "
        "| sign-flip p (two-sided) |",
        "|---|---|---|---|---|---|",
    ]
    for c in matrix.get("probability_of_improvement", []):
        envs = c.get("environments", matrix["columns"])
        where = "all" if list(envs) == list(matrix["columns"]) else ", ".join(map(str, envs))
        diffs = ", ".join(f"{d:+.1f}" for d in c.get("per_seed_difference", {}).values()) or "–"
        p = f"{c['sign_flip_p']:.2f}" if "sign_flip_p" in c else "–"
        rows.append(
            f"| level {c['better']} over level {c['than']} | {where} | {c['probability']:.2f} | "
            f"{c['ci95'][0]:.2f}–{c['ci95'][1]:.2f} | {diffs} | {p} |"
        )
    iqm = matrix.get("row_success_iqm", {})
    if iqm:
        rows += ["", "| policy level | success IQM over seeds x environments (95 % CI) |", "|---|---|"]
        rows += [
            f"| {p} | {100 * v['iqm']:.1f} % ({100 * v['ci95'][0]:.1f}–{100 * v['ci95'][1]:.1f}) |"
            for p, v in iqm.items()
        ]
    return "\n".join(rows) + f"\n\nIntervals: {interval_label(matrix)}{IMPROVEMENT_NOTE}"


#: How the comparisons are computed, below their table.
IMPROVEMENT_NOTE = (
    "; for P(improvement) and the IQM the seeds are drawn once for every cell and row, so levels stay paired "
    "by training seed. P(improvement): rliable's probability that a random seed of level a beats a random "
    "seed of level b, averaged over the environments. Sign-flip p: the exact test over training seeds of "
    "the per-seed differences of mean success over those environments (all 2^n sign assignments; the "
    "episodes taken as fixed); with n seeds it cannot go below 2^(1 - n), 0.25 at 3 seeds."
)


def seeds_compute_note(matrix: dict[str, Any]) -> str:
    """What the across-seed matrix cost: the worker time in all its cells (read back or not), and this run's share."""
    cells = sum(len(matrix["cells"]) for _ in matrix["training_seeds"])
    computed = len(matrix["cells_computed"])
    note = f"{matrix['worker_time_s'] / 60:.0f} worker-minutes in all {cells} cells of the {len(matrix['training_seeds'])} seeds"
    if computed < cells:
        note += (
            f"; this run computed {computed} of them in {matrix['wall_time_s'] / 60:.1f} min of wall time, the rest were "
            "read back from earlier runs"
        )
    return note


def seeds_matrix_body(
    matrix: dict[str, Any],
    command: str,
    source: str = "experiments/curriculum/results/matrix_seeds/matrix_seeds.json",
    figures: str = "",
) -> str:
    """The docs section of the across-seed matrix: its table, the comparisons, how it was made;
    ``source``: its file as shown, ``figures``: the folder of its figures relative to the page (default:
    the page's own, docs/)."""
    folder = f"{figures}/" if figures else ""
    return (
        markdown_table(matrix) + f"\n\nEach cell: {MATRIX_LEGEND} rate (%), the mean over training seeds "
        f"{matrix['training_seeds']}, {matrix['episodes']} episodes per seed (the same episodes for every seed); "
        f"95 % intervals ({interval_label(matrix)}) in `{source}` and "
        "the figure.\n\n" + improvement_table(matrix) + f"\n\n`{command}`: {seeds_compute_note(matrix)}.\n\n"
        f"![across-seed matrix]({folder}matrix_seeds.png)\n\n"
        f"![training curves over seeds]({folder}training_curves_seeds.png)\n"
    )


def _rate(s: dict[str, Any]) -> str:
    return f"{100 * s['rate']:.1f} % ({100 * s['ci95'][0]:.1f}–{100 * s['ci95'][1]:.1f})"


def traffic_table(table: dict[str, Any]) -> str:
    """The 2 x 2 table: a level trained in each traffic (rows) evaluated in each traffic (columns)."""
    cells = {(c["trained_in"], c["traffic"]): c for c in table["cells"]}
    level = table["level"]
    rows = [f"| level {level} trained in \\ evaluated in | paper traffic | SUMO traffic |", "|---|---|---|"]
    for trained_in in ("paper", "sumo"):
        out = []
        for traffic in ("paper", "sumo"):
            c = cells.get((trained_in, traffic))
            if c is None:
                out.append("–")
                continue
            out.append(
                f"success {_rate(c['success'])}; collision {_rate(c['collision'])} (unavoidable at spawn "
                f"{_rate(c[UNAVOIDABLE])}); time-out {_rate(c['timeout'])}; background collisions in "
                f"{_rate(c['background_collisions'])} of the episodes"
            )
        rows.append(f"| {trained_in} traffic | " + " | ".join(out) + " |")
    return "\n".join(rows)


def traffic_table_body(table: dict[str, Any], command: str, source: str) -> str:
    """The docs/traffic.md section of the 2 x 2 table: the table, its episodes, where it came from."""
    first, n = table["first_seed"], table["episodes"]
    worker_minutes = sum(c.get("worker_time_s", 0.0) for c in table["cells"]) / 60
    return (
        traffic_table(table)
        + f"\n\nEach cell: {n} episodes (seeds {first}..{first + n - 1}, the same in every cell), "
        f"{table['config']['scene']['n_cars'][0]} cars of level 0, 95 % Wilson intervals; stores "
        + ", ".join(f"{name} traffic `{shown_path(root)}`" for name, root in table["stores"].items())
        + f"; `{source}`, written by `{command}` ({worker_minutes:.0f} worker-minutes over the four cells).\n"
    )


def _env_estimates(table: dict[str, Any]) -> dict[tuple[int, str, str], dict[str, Any]]:
    """Each (level, row, column)'s success and collision as (rate, interval): the across-seed estimate over
    several training seeds, the cell's own Wilson interval with one."""
    if table.get("across_seeds"):
        return {
            (a["level"], a["row"], a["column"]): {
                o: {"rate": a[o]["mean"], "ci95": a[o]["ci95"]} for o in ("success", "collision")
            }
            for a in table["across_seeds"]
        }
    return {
        (c["level"], c["row"], c["column"]): {o: c[o] for o in ("success", "collision")}
        for c in table["cells"]
    }


def env_interval_label(table: dict[str, Any]) -> str:
    """What the env table's intervals resample."""
    if table.get("across_seeds"):
        return interval_label(table) + ", the mean over training seeds"
    return f"95 % Wilson intervals over the episodes of training seed {table['training_seeds'][0]} alone"


def env_table(table: dict[str, Any]) -> str:
    """The curriculum x environment table: one row per (level, store), one column per env config."""
    found = _env_estimates(table)
    columns = list(table["columns"])
    rows = [
        "| level | policies \\ evaluated in | " + " | ".join(columns) + " |",
        "|---|---|" + "---|" * len(columns),
    ]
    for level in table["levels"]:
        for row in table["rows"]:
            out = []
            for column in columns:
                e = found.get((level, row, column))
                out.append(
                    "–"
                    if e is None
                    else f"success {_rate(e['success'])}, collision {100 * e['collision']['rate']:.1f} %"
                )
            rows.append(f"| {level} | {row} | " + " | ".join(out) + " |")
    return "\n".join(rows)


def env_table_body(table: dict[str, Any], command: str, source: str) -> str:
    """The docs section of the curriculum x environment table: the table, its episodes, seeds and stores,
    the columns' configs, and the command."""
    first, n = table["first_seed"], table["episodes"]
    files = table.get("column_files", {})
    columns = ", ".join(
        f"{name} `{files[name]}`" if files.get(name) else f"{name} the default env"
        for name in table["columns"]
    )
    cars = sorted({tuple(c["scene"]["n_cars"]) for c in table["columns"].values() if "scene" in c})
    return (
        env_table(table) + f"\n\nEach cell: level k of the row's policies, training seeds "
        f"{', '.join(map(str, table['training_seeds']))}, in the level's own training population, {n} episodes "
        f"(seeds {first}..{first + n - 1}, the same in every cell){_cars_note(cars)}; intervals: "
        f"{env_interval_label(table)}. Rows: "
        + ", ".join(f"{name} `{root}`" for name, root in table["rows"].items())
        + f"; columns: {columns}; `{source}`, written by `{command}`.\n"
    )


def _cars_note(cars: list[tuple]) -> str:
    return f", {cars[0][0]} cars" if len(cars) == 1 else ""


def safety_tables(comparison: dict[str, Any]) -> str:
    """Per merging level, its unmasked, masked (and shielded) outcomes
    (:func:`levelk_sumo.evaluation.safety.compare`): pooled over the environments, then environment by
    environment, each rate with its 95 % interval, and the fault classes of the variants that record them
    (– for the others)."""
    from levelk_sumo.evaluation.safety import BACKGROUND, COLUMNS, FAULT_NAMES, VARIANTS

    heads = {
        "success": "success",
        "collision": "collision",
        UNAVOIDABLE: "unavoidable at spawn",
        "timeout": "time-out",
        BACKGROUND: "background collisions",
        "ego_at_fault": "ego at fault",
        "struck": "struck",
        "other_at_fault": "other at fault",
    }
    parts = []
    variants = tuple(comparison.get("variants", VARIANTS))  # records from before the shielded rows: two
    pooled = next(iter(comparison["by_level"].values()))["pooled"]
    columns = COLUMNS + tuple(f for f in FAULT_NAMES if any(f in pooled[v] for v in variants)) + (BACKGROUND,)
    for level, rows in comparison["by_level"].items():
        lines = [
            f"**Level {level}**",
            "",
            "| environment | variant | " + " | ".join(f"{heads[c]} (95 % CI)" for c in columns) + " |",
            "|---|---|" + "---|" * len(columns),
        ]
        for env, entries in rows.items():
            where = f"all {len(comparison['columns'])} (pooled)" if env == "pooled" else env
            for k, v in enumerate(variants):
                e = entries[v]
                cells = " | ".join(
                    f"{100 * e[c]['rate']:.1f} % ({_interval(e[c])})" if c in e else "–" for c in columns
                )
                lines.append(f"| {where if k == 0 else ''} | {v} | {cells} |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def own_population_table(comparison: dict[str, Any]) -> str:
    """Per merging level, its variants (unmasked, masked, and shielded where the comparison has them) in
    their own training populations (:func:`levelk_sumo.evaluation.safety.own_population_comparison`): each
    rate with its 95 % interval (and those of the collisions' fault classes where every entry has them),
    the paired success differences, and the verdicts."""
    from levelk_sumo.evaluation.safety import (
        AVOIDABLE,
        FAULT_NAMES,
        OWN_COLUMNS,
        OWN_VARIANTS,
        SHIELD_BAR_EPISODES,
    )

    heads = {
        "success": "success",
        "collision": "collision",
        UNAVOIDABLE: "unavoidable at spawn",
        AVOIDABLE: "collision, spawn apart",
        "timeout": "time-out",
        "ego_at_fault": "ego at fault",
        "struck": "struck",
        "other_at_fault": "other at fault",
    }
    variants = [v for v in OWN_VARIANTS if all(v in entry for entry in comparison["by_level"].values())]
    entries = [entry[v] for entry in comparison["by_level"].values() for v in variants]
    columns = OWN_COLUMNS + tuple(c for c in FAULT_NAMES if all(c in e for e in entries))
    target = 100 * comparison["avoidable_target"]
    lines = [
        "| level | variant | " + " | ".join(f"{heads[c]} (95 % CI)" for c in columns) + " |",
        "|---|---|" + "---|" * len(columns),
    ]
    verdicts = []

    def points(d: dict[str, Any]) -> str:
        return (
            f"{100 * d['mean']:+.1f} points (paired over the same episodes, 95 % CI {100 * d['ci95'][0]:+.1f} to "
            f"{100 * d['ci95'][1]:+.1f})"
        )

    for level, entry in comparison["by_level"].items():
        for k, v in enumerate(variants):
            e = entry[v]
            cells = " | ".join(f"{100 * e[c]['rate']:.1f} % ({_interval(e[c])})" for c in columns)
            lines.append(f"| {level if k == 0 else ''} | {v} | {cells} |")
        verdicts.append(
            f"- Level {level}: collisions with spawn collisions apart "
            f"{100 * entry['masked'][AVOIDABLE]['rate']:.1f} % masked, "
            f"{'under' if entry['avoidable_under_target'] else 'not under'} {target:.0f} %; success masked minus unmasked "
            f"{points(entry['success_difference'])}: {'no lower' if entry['success_no_lower'] else 'lower'}."
        )
        if "shield_bar" in entry:
            bar = entry["shield_bar"]
            broken = [f"{b.replace('_', ' ')} {k}" for b, k in bar.get("breaches", {}).items() if k]
            verdicts.append(
                f"- Level {level}, shielded: {bar['ego_at_fault']} ego-at-fault collisions in "
                f"{entry['shielded']['episodes']} episodes"
                + (f" (by the assumption they break: {', '.join(broken)})" if broken else "")
                + f" (the bar: none in {SHIELD_BAR_EPISODES}): "
                f"{bar['no_ego_at_fault']}; success shielded minus unmasked "
                f"{points(entry['shielded_success_difference'])}, not lower: {bar['success_not_lower']}; "
                f"shielded minus masked {points(entry['shielded_minus_masked_success'])}."
            )
    if any("shield_bar" in entry for entry in comparison["by_level"].values()):
        verdicts.append(
            "\nThe shield's bar: no ego-at-fault collision holds with none in at least "
            f"{SHIELD_BAR_EPISODES} episodes (none in fewer: undetermined); success not lower holds if the "
            "paired 95 % interval of shielded minus unmasked lies at or above 0, does not hold if it lies "
            "below, and is undetermined otherwise."
        )
    return "\n".join(lines) + "\n\n" + "\n".join(verdicts)


CAUSE_HEADS = {
    "unavoidable_at_spawn": "unavoidable at spawn",
    "trapped_from_the_start": "no safe action from the first decision on",
    "contact_within_the_horizon": "contact within the horizon although none was predicted",
    "beyond_the_horizon": "beyond the horizon (the chosen plan touches later than the horizon)",
    "left_the_plan_in_fallback": "left the plan in the fallback (the plan itself stayed free of contact)",
}


def _count_rows(level, counts: dict[str, dict], heads: dict[str, str]) -> list[str]:
    """One level's table rows, a row per class: the level (first row only), its head, count and rate (95 % CI)."""
    return [
        f"| {level if k == 0 else ''} | {heads.get(name, name)} | {c['count']} | {100 * c['rate']:.1f} % ({_interval(c)}) |"
        for k, (name, c) in enumerate(counts.items())
    ]


def collision_causes_table(report: dict[str, Any]) -> str:
    """Per masked level, its collisions by cause (:mod:`levelk_sumo.evaluation.collision_causes`): count,
    rate of all episodes with its 95 % interval; then who was touched and how far past the horizon."""
    lines = ["| level | cause | collisions | of all episodes (95 % CI) |", "|---|---|---|---|"]
    notes = []
    for level, entry in report["by_level"].items():
        lines += _count_rows(level, entry["causes"], CAUSE_HEADS)
        total = sum(c["count"] for c in entry["causes"].values())
        partners = ", ".join(f"{name} {count}" for name, count in sorted(entry["partners"].items()))
        later = entry["beyond_the_horizon_contact_after_s"]
        notes.append(
            f"- Level {level}: {total} collisions in {entry['episodes']} episodes "
            f"({', '.join(f'{o} {n}' for o, n in sorted(entry['outcomes'].items()))}). Cars touched, spawn "
            f"collisions apart: {partners or 'none'}; {entry['partner_behind']} of them were behind the ego "
            f"at the last safe decision."
            + (
                f" Beyond the horizon, the plan's contact came after {', '.join(f'{t:g}' for t in later)} s."
                if later
                else ""
            )
        )
    return "\n".join(lines) + "\n\n" + "\n".join(notes)


SHIELD_CIRCUMSTANCE_HEADS = {
    "unavoidable_at_spawn": "unavoidable at spawn",
    "ego_at_fault": "ego at fault",
    "before_a_verified_start": "before a verified start",
    "standing_across_its_lane_line": "standing, across its lane line",
    "standing_in_its_lane": "standing, in its lane",
    "moving": "moving",
}


def shield_causes_table(report: dict[str, Any]) -> str:
    """Per shielded level, its collisions by circumstance (:mod:`levelk_sumo.evaluation.shield_causes`):
    count and rate of all episodes with its 95 % interval; then who hit the ego standing across its lane line."""
    lines = ["| level | circumstance | collisions | of all episodes (95 % CI) |", "|---|---|---|---|"]
    notes = []
    for level, entry in report["by_level"].items():
        lines += _count_rows(level, entry["by_circumstance"], SHIELD_CIRCUMSTANCE_HEADS)
        across = entry["by_circumstance"]["standing_across_its_lane_line"]["count"]
        mean_c = entry["across_partner_mean_cooperation"]
        notes.append(
            f"- Level {level}: {entry['collisions']} collisions in {entry['episodes']} episodes. Of the "
            f"{across} with the ego standing across its lane line, {entry['across_hit_by_level0_of_the_lane_reached_into']} "
            "were hit by a level-0 car of the lane it reached into"
            + (f" (their mean cooperation c {mean_c:.2f})." if mean_c is not None else ".")
        )
    return (
        "\n".join(lines)
        + "\n\n"
        + "\n".join(notes)
        + _shield_timeouts_table(report)
        + _beside_unmasked_table(report)
    )


TIMEOUT_PLACE_HEADS = {
    "at_the_blocked_car": f"in the merging lane, within {AT_THE_BLOCKED_CAR:g} car lengths of the blocked car",
    "behind_in_the_merging_lane": "in the merging lane, further back",
    "in_another_lane": "in another lane",
}


def _shield_timeouts_table(report: dict[str, Any]) -> str:
    """The shielded levels' time-outs by the place they ended in, and how often the shield stepped in during
    them ("" for a report without them)."""
    entries = {level: e for level, e in report["by_level"].items() if "timeouts_by_place" in e}
    if not entries:
        return ""
    lines = [
        "| level | where the time-out ended | time-outs | of all episodes (95 % CI) |",
        "|---|---|---|---|",
    ]
    notes = []
    for level, entry in entries.items():
        lines += _count_rows(level, entry["timeouts_by_place"], TIMEOUT_PLACE_HEADS)
        if not entry["timeouts"]:
            notes.append(f"- Level {level}: no time-out in {entry['episodes']} episodes.")
            continue
        gaps = entry["timeout_gap_to_blocked_m_quartiles"]
        notes.append(
            f"- Level {level}: {entry['timeouts']} time-outs in {entry['episodes']} episodes. In their decisions the "
            f"shield stepped in (replaced the requested action, or took over with its fail-safe plan) in "
            f"{100 * entry['timeout_decisions_replaced']:.1f} %, and verified no action at all in "
            f"{100 * entry['timeout_decisions_no_verified_action']:.1f} %"
            + (
                f"; the gap from the ego's front to the blocked car at the end, in the merging lane: median "
                f"{gaps[1]:.1f} m (quartiles {gaps[0]:.1f} and {gaps[2]:.1f} m)."
                if gaps
                else "."
            )
        )
    return "\n\n" + "\n".join(lines) + "\n\n" + "\n".join(notes) + _shield_timeout_endings_table(entries)


TIMEOUT_ENDING_HEADS = {
    "shield_refused_a_move": "the shield refused a move the policy asked for",
    "stopped_with_moves_verified": "the policy asked to stop, with a move verified in every decision",
    "stopped_moves_refused": "the policy asked to stop, with no move verified in some decision",
    "moved_as_asked": "the policy asked for moves, and the shield let every one through",
}


def _shield_timeout_endings_table(entries: dict[str, Any]) -> str:
    """The shielded levels' time-outs by how their last decisions went (``timeouts_by_ending``; "" for a
    report made before the endings were recorded)."""
    entries = {level: e for level, e in entries.items() if "timeouts_by_ending" in e}
    if not entries:
        return ""
    lines = [
        f"| level | the time-out's last {TIMEOUT_TAIL} decisions | time-outs | of all episodes (95 % CI) |",
        "|---|---|---|---|",
    ]
    for level, entry in entries.items():
        lines += _count_rows(level, entry["timeouts_by_ending"], TIMEOUT_ENDING_HEADS)
    return "\n\n" + "\n".join(lines)


def _ending_head(ending: str) -> str:
    """A shielded episode's ending (``success``, ``timeout:<ending>``, ``collision:<circumstance>``) as a row head."""
    kind, _, name = ending.partition(":")
    if kind == "timeout":
        return f"timed out: {TIMEOUT_ENDING_HEADS.get(name, name)}"
    if kind == "collision":
        return f"collided: {SHIELD_CIRCUMSTANCE_HEADS.get(name, name)}"
    return "succeeded"


def _beside_unmasked_table(report: dict[str, Any]) -> str:
    """The shielded levels' episodes by their ending and the unmasked level's outcome on the same episode
    (``beside_unmasked``, :func:`levelk_sumo.evaluation.shield_causes.endings_beside`; endings of no
    episode left out), and per level the episodes lost and gained; "" for a report without it."""
    entries = {
        level: e["beside_unmasked"] for level, e in report["by_level"].items() if "beside_unmasked" in e
    }
    if not entries:
        return ""
    lines = [
        "| level | the shielded level's episode | episodes | the unmasked level on it: succeeded | timed out | collided |",
        "|---|---|---|---|---|---|",
    ]
    notes = []
    for level, beside in entries.items():
        rows = [(e, c) for e, c in beside["by_ending"].items() if sum(c.values())]
        lines += [
            f"| {level if k == 0 else ''} | {_ending_head(e)} | {sum(c.values())} | {c['success']} | "
            f"{c['timeout']} | {c['collision']} |"
            for k, (e, c) in enumerate(rows)
        ]
        lost, gained, n = beside["lost"], beside["gained"], beside["episodes"]
        notes.append(
            f"- Level {level}: the shielded level did not succeed in {lost} of the episodes the unmasked level "
            f"succeeded in, and succeeded in {gained} of those it did not: {gained - lost:+d} of {n} episodes "
            f"({100 * (gained - lost) / n:+.1f} points of success)."
        )
    return "\n\n" + "\n".join(lines) + "\n\n" + "\n".join(notes)


def _count(k: int, n: int) -> str:
    return f"{k} ({100 * k / n:.1f} %)" if n else f"{k}"


def contact_causes_table(report: dict[str, Any]) -> str:
    """The background contacts of a matrix (one row per cell) or of one evaluation, by cause
    (:func:`levelk_sumo.evaluation.contact_causes.read_contact_causes`): the episodes, those with two
    other cars touching, and those with a contact of each cause (each with its share of the row's
    episodes); for a matrix a totals row over the cells with causes.  Below it the pairs of each cause,
    the cells without recorded causes, and SUMO's cross-check where the rows have it."""
    from levelk_sumo.sim.contacts import (
        CAUSE_LABELS,  # here: the sim package loads numba, which --help does without
    )

    rows, totals = report["rows"], report["totals"]
    causes = list(totals["causes"])
    lines = [
        "| policy level | env level | episodes | any contact | "
        + " | ".join(CAUSE_LABELS.get(c, c) for c in causes)
        + " |",
        "|---|---|---|---|" + "---|" * len(causes),
    ]
    for r in rows:
        n = r["episodes"]
        seen = _count(r["any"]["episodes"], n)
        per_cause = [
            _count(r["causes"][c]["episodes"], n) if r["causes"] is not None and c in r["causes"] else "–"
            for c in causes
        ]
        lines.append(f"| {r['policy']} | {r['env']} | {n} | {seen} | " + " | ".join(per_cause) + " |")
    n = totals["episodes"]
    if report["kind"] == "matrix":
        seen = _count(totals["any"]["episodes"], n)
        counted = "all" if not report["without_causes"] else f"{totals['cells']} cells"
        lines.append(
            f"| **{counted}** | | {n} | {seen} | "
            + " | ".join(_count(totals["causes"][c]["episodes"], n) for c in causes)
            + " |"
        )
    notes = [
        "Episodes with at least one contact of two other cars (any contact) and with one of each cause (a pair's cause "
        "is decided at its first touch, by the rules of `levelk_sumo/sim/contacts.py`); pairs in all: "
        + ", ".join(f"{CAUSE_LABELS.get(c, c)} {totals['causes'][c]['pairs']}" for c in causes)
        + "."
    ]
    if report["without_causes"]:
        notes.append(
            f"Computed without the causes of background contacts (none recorded; left out of the totals): "
            f"{', '.join(report['without_causes'])}."
        )
    x = totals.get("sumo_cross_check")
    if x is not None:
        notes.append(cross_check_sentence(x) + ".")
    return "\n".join(lines) + "\n\n" + "\n\n".join(notes)
