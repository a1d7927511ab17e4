"""Masked against unmasked: each merging level's outcomes with and without the safety layer, in the
same environments (``python -m levelk_sumo.cli safety-table``, docs/safety.md), and in each one's
own training population (``safety-own``: the masked level among the masked lower levels it was
trained against, the shipped one among the shipped levels, and with ``--shield-store`` the shielded
level among its own lower levels, its ego shielded as in training; all on the same episodes).

The inputs are two matrices run on the same environments and seeds: the unmasked levels' (the
shipped ``experiments/curriculum/results/matrix/``) and the masked levels' (``evaluate --policy-store``).  Per merging
level and environment, and pooled over the environments both matrices hold, each variant gets its
success, collision, unavoidable-at-spawn and time-out counts with 95 % Wilson intervals.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.config import EnvConfig, SafetyParams, from_dict, to_dict
from levelk_sumo.errors import ConfigError
from levelk_sumo.evaluation.episodes import (
    OUTCOMES,
    UNAVOIDABLE,
    EpisodeResult,
    breach_counts,
    fault_summary,
    faults_recorded,
    own_population_config,
    wilson_interval,
)
from levelk_sumo.evaluation.fanout import build_spec, episode_results, run_specs
from levelk_sumo.resources import shown_path
from levelk_sumo.rules import MERGING_LEVELS
from levelk_sumo.schema import read_record, write_record

VARIANTS = ("unmasked", "masked")
SHIELDED = "shielded"  # the own-population variant of levels trained with the fail-safe shield
OWN_VARIANTS = (*VARIANTS, SHIELDED)  # the own-population comparison's variants, in the order shown
COLUMNS = ("success", "collision", UNAVOIDABLE, "timeout")


def read_matrix(folder: str | Path) -> dict[str, Any]:
    """``<folder>/matrix.json`` (a folder or the file itself), brought to the current schema."""
    path = Path(folder)
    path = path / "matrix.json" if path.is_dir() else path
    if not path.is_file():
        raise ConfigError(f"no matrix at {path} (python -m levelk_sumo.cli evaluate writes one)")
    return read_record(path, "matrix")


BACKGROUND = "background_collisions"  # episodes with two other cars touching


#: the fault classes of the ego's collisions shown beside the outcomes (levelk_sumo.sim.fault.FAULTS; the
#: collisions unavoidable at spawn have their own column)
FAULT_NAMES = ("ego_at_fault", "struck", "other_at_fault")


def _entry(counts: dict[str, int], n: int) -> dict[str, Any]:
    return {
        name: {
            "count": counts[name],
            "rate": counts[name] / n if n else 0.0,
            "ci95": list(wilson_interval(counts[name], n)),
        }
        for name in counts
    } | {"episodes": n}


def _cell_counts(cell: dict[str, Any], faults: bool) -> dict[str, int]:
    """A matrix cell's counts of :data:`COLUMNS` and background collisions, and with ``faults`` of
    :data:`FAULT_NAMES`."""
    counts = {name: int(cell[name]["count"]) for name in COLUMNS + (BACKGROUND,)}
    if faults:
        counts |= {f: int(cell["collision_faults"][f]["count"]) for f in FAULT_NAMES}
    return counts


def compare(
    unmasked: dict[str, Any],
    masked: dict[str, Any],
    levels: list[int] | None = None,
    shielded: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Per merging level: each environment column every matrix holds, and the pool of them, with the
    outcome counts and 95 % intervals of the unmasked and the masked level (and the shielded one, with
    ``shielded``: the matrix of levels trained with the fail-safe shield); a variant's collisions by fault
    class too where every one of its cells compared records them."""
    matrices = {"unmasked": unmasked, "masked": masked} | ({SHIELDED: shielded} if shielded else {})
    variants = tuple(matrices)
    rows_of = ", ".join(f"{v} rows {m['rows']}" for v, m in matrices.items())
    levels = [lv for lv in (levels or MERGING_LEVELS) if all(lv in m["rows"] for m in matrices.values())]
    if not levels:
        raise ConfigError(f"no merging level is a row of every matrix ({rows_of})")
    if len({(m["base_seed"], m["episodes"]) for m in matrices.values()}) > 1:
        raise ConfigError("the matrices played other episodes (base seed or episodes per cell differ)")
    columns = [e for e in unmasked["columns"] if all(e in m["columns"] for m in matrices.values())]
    cells = {v: {(c["policy"], c["env"]): c for c in m["cells"]} for v, m in matrices.items()}
    # a variant's fault classes where every cell of it compared records them (the shipped cells predate them)
    faults = {
        v: all("collision_faults" in cells[v][lv, e] for lv in levels for e in columns) for v in variants
    }
    out: dict[str, Any] = {
        "variants": list(variants),
        "levels": levels,
        "columns": columns,
        "episodes": unmasked["episodes"],
        "base_seed": unmasked["base_seed"],
        "by_level": {},
    }
    for level in levels:
        rows: dict[str, Any] = {}
        pooled: dict[str, dict[str, int]] = {}
        pooled_n = dict.fromkeys(variants, 0)
        for e in columns:
            rows[str(e)] = {}
            for v in variants:
                c = cells[v][level, e]
                counts = _cell_counts(c, faults[v])
                rows[str(e)][v] = _entry(counts, c["episodes"])
                pooled[v] = {k: pooled.get(v, {}).get(k, 0) + n for k, n in counts.items()}
                pooled_n[v] += c["episodes"]
        out["by_level"][str(level)] = {
            "pooled": {v: _entry(pooled[v], pooled_n[v]) for v in variants},
            **rows,
        }
    return out


assert set(OUTCOMES) <= set(COLUMNS)


# ------------------------------------------------------------------ in their own training populations

AVOIDABLE = "avoidable_collision"  # a collision that is not unavoidable at spawn
OWN_COLUMNS = ("success", "collision", UNAVOIDABLE, AVOIDABLE, "timeout")
AVOIDABLE_TARGET = 0.01  # the bar: masked levels collide in < 1 % of episodes, spawn collisions apart
SHIELD_BAR_EPISODES = 2000  # the shield's bar: no ego-at-fault collision in this many own-population episodes
HOLDS, FAILS, UNDETERMINED = "holds", "does not hold", "undetermined"  # a verdict's three states


def trained_shield_settings(meta: dict[str, Any]) -> dict[str, Any]:
    """The ``safety.shield_*`` settings the level of metadata ``meta`` was trained with (those its
    metadata lacks: the defaults)."""
    trained = meta.get("env_config", {}).get("safety", {})
    return to_dict(from_dict(SafetyParams, {k: v for k, v in trained.items() if k.startswith("shield_")}))


def with_shield_settings(config: EnvConfig, settings: dict[str, Any], shielded: bool) -> EnvConfig:
    """``config`` with the ``shield_*`` fields of ``settings`` (:func:`trained_shield_settings`), its ego
    shielded (``safety.mode`` shield) if ``shielded``: every variant of a comparison with a shielded level
    takes that level's settings, so that the collisions' fault classes use the same timing."""
    fields = {k: v for k, v in settings.items() if k.startswith("shield_")}
    mode = {"mode": "shield"} if shielded else {}
    return dataclasses.replace(
        config, safety=from_dict(SafetyParams, {**to_dict(config.safety), **fields, **mode})
    )


def own_population_specs(
    level: int, base: EnvConfig, stores: dict[str, PolicyStore], episodes: int, first_seed: int
) -> dict[str, Any]:
    """Per variant of ``stores`` (unmasked: the shipped store, masked: the masked store, shielded: the
    shielded store, its ego shielded as in training), the spec of level ``level`` in its own training
    population as that store holds it, on the same episodes; with a shielded variant every variant takes
    its shield settings (:func:`with_shield_settings`)."""
    config = own_population_config(level, None, base, "safety-own")
    if SHIELDED in stores:
        settings = trained_shield_settings(stores[SHIELDED].metadata(level))
    return {
        v: build_spec(
            level,
            f"level{level}_{v}_own_population",
            with_shield_settings(config, settings, v == SHIELDED) if SHIELDED in stores else config,
            stores[v],
            first_seed,
            episodes,
        )
        for v in OWN_VARIANTS
        if v in stores
    }


def own_population_entry(results: list[EpisodeResult]) -> dict[str, Any]:
    """Counts, rates and 95 % Wilson intervals of :data:`OWN_COLUMNS` over one variant's episodes, and where
    its episodes record them, of the collisions of each fault class (``ego_at_fault``, ``struck``,
    ``other_at_fault``; levelk_sumo.sim.fault)."""
    counts = {
        "success": sum(r.outcome == "success" for r in results),
        "collision": sum(r.outcome == "collision" for r in results),
        UNAVOIDABLE: sum(r.outcome == "collision" and r.unavoidable_at_spawn for r in results),
        "timeout": sum(r.outcome == "timeout" for r in results),
    }
    counts[AVOIDABLE] = counts["collision"] - counts[UNAVOIDABLE]
    n = len(results)
    entry = {
        name: {
            "count": counts[name],
            "rate": counts[name] / n,
            "ci95": list(wilson_interval(counts[name], n)),
        }
        for name in OWN_COLUMNS
    } | {"episodes": n}
    if n and faults_recorded(results):  # the other fault classes
        entry |= {k: v for k, v in fault_summary(results).items() if k != UNAVOIDABLE}
    if n and all(r.shield_start_verified is not None for r in results):  # shielded episodes
        entry["shield_breaches"] = breach_counts(results)
    return entry


def paired_difference(
    masked: list[EpisodeResult],
    unmasked: list[EpisodeResult],
    outcome: str,
    reps: int = 10_000,
    seed: int = 0,
) -> dict[str, float]:
    """Mean over the shared episodes of [masked had ``outcome``] - [unmasked had it], with a 95 %
    percentile bootstrap interval over episodes (the pairs resampled together); ``masked`` and
    ``unmasked`` stand for any two variants."""
    by_seed = {r.seed: r for r in unmasked}
    if sorted(by_seed) != sorted(r.seed for r in masked):
        raise ConfigError("the two variants compared played other episodes")
    d = np.array([(r.outcome == outcome) - (by_seed[r.seed].outcome == outcome) for r in masked], dtype=float)
    rng = np.random.default_rng(seed)
    boot = d[rng.integers(0, d.size, size=(reps, d.size))].mean(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return {"mean": float(d.mean()), "ci95": [float(lo), float(hi)]}


def interval_verdict(ci95: list[float]) -> str:
    """ "Not lower" judged on a paired 95 % interval of a difference: :data:`HOLDS` if it lies at or above
    0, :data:`FAILS` if wholly below, else :data:`UNDETERMINED`."""
    return HOLDS if ci95[0] >= 0 else FAILS if ci95[1] < 0 else UNDETERMINED


def shield_bar(entry: dict[str, Any], success_difference: dict[str, Any]) -> dict[str, Any]:
    """The shield's bar on a shielded level's own-population entry: no ego-at-fault collision
    (:data:`HOLDS` with none in at least :data:`SHIELD_BAR_EPISODES` episodes, :data:`UNDETERMINED` with
    none in fewer, :data:`FAILS` with one), and success no lower than the unmasked level's on the paired
    interval (:func:`interval_verdict`)."""
    n = entry["episodes"]
    ego = entry.get("ego_at_fault", {}).get("count")
    if ego is None:
        raise ConfigError("the shielded episodes record no fault classes; run them again")
    return {
        "episodes_needed": SHIELD_BAR_EPISODES,
        "ego_at_fault": ego,
        "no_ego_at_fault": FAILS if ego else HOLDS if n >= SHIELD_BAR_EPISODES else UNDETERMINED,
        "success_not_lower": interval_verdict(success_difference["ci95"]),
        "breaches": entry.get("shield_breaches", {}),  # the assumptions those collisions break
    }


def own_population_comparison(results: dict[int, dict[str, list[EpisodeResult]]]) -> dict[str, Any]:
    """Per level, each variant's outcomes in their own training populations (unmasked and masked, and
    shielded where given), the paired success differences (masked - unmasked; shielded - unmasked and
    shielded - masked), and the verdicts: avoidable collisions of the masked level under
    :data:`AVOIDABLE_TARGET`, its success no lower than the unmasked level's, and the shield's bar
    (:func:`shield_bar`)."""
    out: dict[str, Any] = {"avoidable_target": AVOIDABLE_TARGET, "by_level": {}}
    for level, variants in sorted(results.items()):
        entries = {v: own_population_entry(variants[v]) for v in OWN_VARIANTS if v in variants}
        diff = paired_difference(variants["masked"], variants["unmasked"], "success")
        row = {
            **entries,
            "success_difference": diff,
            "avoidable_under_target": entries["masked"][AVOIDABLE]["rate"] < AVOIDABLE_TARGET,
            "success_no_lower": entries["masked"]["success"]["rate"]
            >= entries["unmasked"]["success"]["rate"],
        }
        if SHIELDED in variants:
            shielded = paired_difference(variants[SHIELDED], variants["unmasked"], "success")
            row |= {
                "shielded_success_difference": shielded,
                "shielded_minus_masked_success": paired_difference(
                    variants[SHIELDED], variants["masked"], "success"
                ),
                "shield_bar": shield_bar(entries[SHIELDED], shielded),
            }
        out["by_level"][str(level)] = row
    return out


def run_own_population(
    levels: list[int],
    base: EnvConfig,
    stores: dict[str, PolicyStore],
    episodes: int,
    first_seed: int,
    out: Path | None,
    backend,
    about: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run (or read back from ``out/cells``) each level's two variants and compare them; ``about``
    (the command's settings) is saved with the comparison."""
    specs = {level: own_population_specs(level, base, stores, episodes, first_seed) for level in levels}
    try:
        records, computed = run_specs(
            [s for pair in specs.values() for s in pair.values()], backend, out, description="own populations"
        )
    finally:
        backend.close()
    comparison = own_population_comparison(
        {
            level: {v: episode_results(records[s.name]) for v, s in pair.items()}
            for level, pair in specs.items()
        }
    )
    comparison.update(
        episodes=episodes,
        first_seed=first_seed,
        cells_computed=computed,
        stores={v: shown_path(stores[v].root) for v in OWN_VARIANTS if v in stores},  # repository-relative
        **(about or {}),
    )
    if out is not None:
        write_record(Path(out) / "own_population.json", comparison)
    return comparison
