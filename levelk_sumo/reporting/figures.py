"""Figures of the paper's section V: the evaluation matrix heat maps and the training curves.

Both are drawn from saved files only (``experiments/curriculum/results/matrix/matrix.json``, each level's
``policies/level<k>/metadata.json``), with matplotlib's Agg backend (no display needed).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.episodes import OUTCOMES, wilson_interval
from levelk_sumo.rules import MERGING_LEVELS
from levelk_sumo.schema import read_record

CMAPS = {"success": "Greens", "collision": "Reds", "timeout": "Blues"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def load_matrix(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(
            f"no matrix at {path}; run `make evaluate` (python -m levelk_sumo.cli evaluate) first"
        )
    return read_record(path, "matrix_seeds" if path.name == "matrix_seeds.json" else "matrix")


def matrix_arrays(matrix: dict[str, Any]) -> dict[str, np.ndarray]:
    """Per outcome, (rows, columns, 3) arrays of [rate, ci low, ci high] in %; NaN where a cell is absent."""
    rows, cols = matrix["rows"], matrix["columns"]
    out = {o: np.full((len(rows), len(cols), 3), np.nan) for o in OUTCOMES}
    for c in matrix["cells"]:
        i, j = rows.index(c["policy"]), cols.index(c["env"])
        for o in OUTCOMES:
            out[o][i, j] = [100 * c[o]["rate"], 100 * c[o]["ci95"][0], 100 * c[o]["ci95"][1]]
    return out


def plot_matrix(matrix: dict[str, Any], out: str | Path, title_suffix: str = "") -> Path:
    """Heat maps of success, collision and time-out rates (rows: policy level, columns: env level), annotated in %."""
    plt = _pyplot()
    rows, cols = matrix["rows"], matrix["columns"]
    data = matrix_arrays(matrix)
    fig, axes = plt.subplots(1, 3, figsize=(4.2 * 3, 0.55 * len(rows) + 2.2), constrained_layout=True)
    for ax, outcome in zip(axes, OUTCOMES):
        rate = data[outcome][..., 0]
        cmap = plt.get_cmap(CMAPS[outcome]).with_extremes(bad="#d9d9d9")  # grey: cells not evaluated
        im = ax.imshow(np.ma.masked_invalid(rate), cmap=cmap, vmin=0, vmax=100, aspect="auto")
        for i in range(len(rows)):
            for j in range(len(cols)):
                v, lo, hi = data[outcome][i, j]
                if np.isnan(v):
                    continue
                d = 1 if 0 < v < 10 else 0  # one decimal for small rates (collisions)
                ax.text(
                    j,
                    i,
                    f"{v:.{d}f} %\n{lo:.{d}f}–{hi:.{d}f}",
                    ha="center",
                    va="center",
                    fontsize=7.5,
                    color="white" if v > 60 else "black",
                )
        ax.set_xticks(range(len(cols)), [str(c) for c in cols])
        ax.set_yticks(range(len(rows)), [str(r) for r in rows])
        ax.set_xlabel("environment level")
        ax.set_ylabel("policy level")
        ax.set_title(f"{outcome} rate (%)")
        fig.colorbar(im, ax=ax, shrink=0.8)
    interval = (
        "bootstrap interval over training seeds and episodes"
        if "training_seeds" in matrix
        else "Wilson interval"
    )
    fig.suptitle(
        f"Policy level x environment level: {matrix['episodes']} episodes per cell{title_suffix} "
        f"(95 % {interval} below each rate)",
        fontsize=10,
    )
    return _save(fig, out)


def training_curves(
    store: PolicyStore, levels: Iterable[int] = MERGING_LEVELS
) -> dict[int, list[dict[str, float]]]:
    """``metadata.json["evaluations"]`` of each level found in the store (rows: timesteps, success, ...)."""
    return {lv: store.metadata(lv).get("evaluations", []) for lv in levels if store.has(lv)}


def plot_training_curves(
    curves: dict[Any, list[dict[str, float]]],
    out: str | Path,
    title: str = "Training curves of the merging levels",
) -> Path:
    """Success rate (%) against environment interactions, one line per level (95 % Wilson band where episodes are known)."""
    plt = _pyplot()
    if not any(curves.values()):
        raise ConfigError(
            "no training evaluations to plot (levels 1, 3, 5 missing from the store or without evaluations)"
        )
    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    for level, rows in sorted(curves.items(), key=lambda item: str(item[0])):
        if not rows:
            continue
        t = np.array([r["timesteps"] for r in rows], dtype=float)
        success = np.array([r["success"] for r in rows], dtype=float)
        (line,) = ax.plot(
            t,
            100 * success,
            marker="o",
            ms=3,
            label=f"level {level}" if isinstance(level, int) else str(level),
        )
        if all("episodes" in r for r in rows):
            band = np.array(
                [wilson_interval(round(s * r["episodes"]), int(r["episodes"])) for s, r in zip(success, rows)]
            )
            ax.fill_between(t, 100 * band[:, 0], 100 * band[:, 1], color=line.get_color(), alpha=0.15, lw=0)
    ax.set_xlabel("environment interactions (decisions)")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title(title)
    return _save(fig, out)


def plot_training_curve_bands(
    stores: dict[int, PolicyStore], out: str | Path, levels: Iterable[int] = MERGING_LEVELS
) -> Path:
    """Success rate (%) against environment interactions of each level over training seeds: the mean
    of the seeds' periodic evaluations at each step they share, and a band from the lowest to the highest seed."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    drawn = 0
    for level in levels:
        curves = {
            s: {int(r["timesteps"]): r["success"] for r in training_curves(store, [level]).get(level, [])}
            for s, store in stores.items()
        }
        curves = {s: c for s, c in curves.items() if c}
        if not curves:
            continue
        steps = sorted(set.intersection(*(set(c) for c in curves.values())))
        values = np.array([[c[t] for t in steps] for c in curves.values()]) * 100  # (seeds, steps)
        (line,) = ax.plot(
            steps, values.mean(axis=0), marker="o", ms=3, label=f"level {level} ({len(curves)} seeds)"
        )
        ax.fill_between(
            steps, values.min(axis=0), values.max(axis=0), color=line.get_color(), alpha=0.2, lw=0
        )
        drawn += 1
    if not drawn:
        raise ConfigError("no training evaluations to plot for levels 1, 3, 5 in any seed's store")
    ax.set_xlabel("environment interactions (decisions)")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title(
        f"Training curves over training seeds {sorted(stores)}\n(mean; band: lowest to highest seed)"
    )
    return _save(fig, out)


def _save(fig, out: str | Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    _pyplot().close(fig)
    return out


def make_figures(
    matrix: dict[str, Any] | None, store: PolicyStore, folder: str | Path, say=print
) -> list[Path]:
    """``folder/matrix.png`` from the matrix and ``folder/training_curves.png`` from the store (when it has levels 1, 3, 5)."""
    written = []
    if matrix is not None:
        written.append(plot_matrix(matrix, Path(folder) / "matrix.png"))
        say(f"wrote {written[-1]}")
    curves = training_curves(store)
    if any(curves.values()):
        written.append(plot_training_curves(curves, Path(folder) / "training_curves.png"))
        say(f"wrote {written[-1]}")
    else:
        say(f"no training curves: levels 1, 3, 5 have no evaluations in {store.root}")
    return written
