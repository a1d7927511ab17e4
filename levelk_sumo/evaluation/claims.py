"""The paper's claims (section V) checked against this project's results (``python -m levelk_sumo.cli claims``).

Every row is computed from result files: over training seeds, the across-seed matrix
(``experiments/curriculum/results/matrix_seeds/matrix_seeds.json``) and each level's across-seed
evaluation in its own training population (``experiments/curriculum/results/seeds/level<k>.json``); for
one training seed, a matrix (``experiments/<name>/results/matrix/matrix.json``) and each level's own
evaluation in its store (``<store>/seed<s>/level<k>/evaluation.json``).  The commands that rewrite those
results there rewrite the table of claims too, so the verdicts are never typed.

Each verdict has three states (:data:`HOLDS`, :data:`FAILS`, :data:`UNDETERMINED`) and comes from an
exact sign-flip test over training seeds (:mod:`levelk_sumo.evaluation.stats`), by the rules of
:data:`RULES`, stated below the table; an undetermined verdict says how many seeds its measured effect
would need (:func:`levelk_sumo.evaluation.stats.seeds_needed`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from levelk_sumo.evaluation.across_seeds import interval_label
from levelk_sumo.evaluation.stats import seeds_needed, sign_flip_p, tost_p
from levelk_sumo.rules import KEEP_LANE_LEVELS, LEARNED_LEVELS, MERGING_LEVELS
from levelk_sumo.schema import read_record

SUCCESS_LINE = 0.90  # "more than 90 % success"
SAFE_COLLISION_RATE = 0.02  # "the collision rate is higher than 2 %"
ALPHA = 0.05  # the level of every test
EQUIVALENCE_MARGIN = 3.0  # points of success: "very similar" means within ±3 points
HIGH_ENVS = (4, 5)  # "the higher-level environments"

HOLDS, FAILS, UNDETERMINED = "holds", "does not hold", "undetermined"

#: The rules of the verdicts, as the table's footer states them.
RULES = (
    "Verdicts (`docs/statistics.md`): exact sign-flip tests over training seeds at 0.05, levels paired "
    "by seed. **Holds**: every comparison of the claim "
    "significant for it (one-sided); **does not hold**: one significant against it (Bonferroni over the "
    "claim's comparisons); otherwise **undetermined at n seeds** (one-sided p ≥ 2^-n). "
    'Thresholds: success − 90 %, collision − 2 %. "Better against the higher-level environments": mean '
    f'success over environments {" and ".join(map(str, HIGH_ENVS))} minus level 1\'s. "Very similar": '
    f"within ±{EQUIVALENCE_MARGIN:g} points of mean success over every environment (two one-sided tests). "
    "Seeds for p < 0.05: at the measured mean and spread of the differences."
)


@dataclass(frozen=True)
class Claim:
    paper: str  # the paper's words, shortened
    measured: str  # what this project's results say
    verdict: str  # the state, with its seed count where undetermined
    state: str = UNDETERMINED  # HOLDS, FAILS or UNDETERMINED
    test: str = ""  # the comparisons it is judged on
    seeds_needed: str = "–"  # how many seeds the measured effect would need for p < 0.05


@dataclass(frozen=True)
class Comparison:
    """Per training seed, a difference in points that the claim says is positive."""

    name: str
    differences: np.ndarray


# ---------------------------------------------------------------------------------------------- judging


def _state_text(state: str, n: int, point_holds: bool | None) -> str:
    if state != UNDETERMINED:
        return state
    seeds = f"{n} seed{'s' if n != 1 else ''}"
    return f"undetermined at {seeds}" + (
        f" (point estimate: {'yes' if point_holds else 'no'})" if point_holds is not None else ""
    )


def _needed(n: int | None, what: str) -> str:
    return f"≈ {n} {what}" if n is not None else "–"


def judge(comparisons: Sequence[Comparison]) -> tuple[str, str, str]:
    """(state, verdict, seeds needed) of a claim that every comparison's difference is positive."""
    n, m = len(comparisons[0].differences), len(comparisons)
    for_it = [sign_flip_p(c.differences, "greater") for c in comparisons]
    against = [sign_flip_p(c.differences, "less") for c in comparisons]
    means = [float(c.differences.mean()) for c in comparisons]
    if all(p < ALPHA for p in for_it):
        state = HOLDS
    elif any(p < ALPHA / m for p in against):
        state = FAILS
    else:
        state = UNDETERMINED
    needed = "–"
    if state == UNDETERMINED and n > 1:
        if all(x > 0 for x in means):
            counts = [seeds_needed(c.differences, "greater", ALPHA) for c in comparisons]
            needed = _needed(None if None in counts else max(counts), "to hold")
        else:
            counts = [
                seeds_needed(c.differences, "less", ALPHA / m)
                for c in comparisons
                if c.differences.mean() < 0
            ]
            found = [k for k in counts if k is not None]
            needed = _needed(min(found) if found else None, "to not hold")
    return state, _state_text(state, n, all(x > 0 for x in means)), needed


def judge_equivalent(differences: np.ndarray, margin: float = EQUIVALENCE_MARGIN) -> tuple[str, str, str]:
    """(state, verdict, seeds needed) of a claim that the mean difference lies within ``±margin`` points."""
    n = len(differences)
    beyond = min(sign_flip_p(differences - margin, "greater"), sign_flip_p(differences + margin, "less"))
    if tost_p(differences, margin) < ALPHA:
        state = HOLDS
    elif beyond < ALPHA / 2:
        state = FAILS
    else:
        state = UNDETERMINED
    needed = "–"
    inside = abs(float(differences.mean())) < margin
    if state == UNDETERMINED and n > 1:
        if inside:
            needed = _needed(seeds_needed(differences, margin=margin), "to hold")
        else:
            side = "greater" if differences.mean() > 0 else "less"
            shifted = differences - margin if side == "greater" else differences + margin
            needed = _needed(seeds_needed(shifted, side, ALPHA / 2), "to not hold")
    return state, _state_text(state, n, inside), needed


# ---------------------------------------------------------------------------------------------- reading rates


def _per_seed(summary: dict[str, Any]) -> dict[str, float]:
    """A rate per training seed: an across-seed entry's ``per_seed``, or one run's rate as seed "0"."""
    return dict(summary.get("per_seed") or {"0": summary["rate"]})


def _paired(a: dict[str, float], b: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    seeds = sorted(set(a) & set(b), key=int)
    return np.array([a[s] for s in seeds]), np.array([b[s] for s in seeds])


def _pct(rate: float) -> str:
    return f"{100 * rate:.1f} %"


def _span(rates: list[float]) -> str:
    return f"{100 * min(rates):.1f}–{100 * max(rates):.1f} %"


def _ci(summary: dict[str, Any]) -> str:
    lo, hi = summary["ci95"]
    return f"95 % CI {100 * lo:.1f}–{100 * hi:.1f} %"


def _claim(paper: str, measured: str, test: str, judged: tuple[str, str, str]) -> Claim:
    state, verdict, needed = judged
    return Claim(paper, measured, verdict, state, test, needed)


# ---------------------------------------------------------------------------------------------- the claims


def _own_success_claim(own: dict[int, dict[str, Any]], matrix: dict[str, Any] | None) -> Claim | None:
    """Levels 1, 3 and 5 in their own training populations; the matrix cell of the same population
    (other episodes) is shown beside each as a second sample."""
    if not all(k in own for k in MERGING_LEVELS):
        return None
    cells = {(c["policy"], c["env"]): c for c in matrix["cells"]} if matrix else {}
    parts = []
    for k in MERGING_LEVELS:
        s = own[k]["success"]
        sample = (
            f"mean of seeds {', '.join(map(str, own[k]['seeds']))}"
            if "seeds" in own[k]
            else f"{s['count']} of {own[k]['episodes']}"
        )
        part = f"level {k}: {_pct(s['rate'])} ({sample}, {_ci(s)})"
        if (k, k - 1) in cells:
            part += f", {_pct(cells[k, k - 1]['success']['rate'])} in the matrix (environment {k - 1})"
        parts.append(part)
    labels = sorted({interval_label(own[k]) for k in MERGING_LEVELS if "bootstrap" in own[k]})
    if labels:
        parts[-1] += f" (intervals: {'; '.join(labels)})"
    comparisons = [
        Comparison(f"level {k}", 100 * (np.array(list(_per_seed(own[k]["success"]).values())) - SUCCESS_LINE))
        for k in MERGING_LEVELS
    ]
    return _claim(
        "Levels 1, 3 and 5 learn policies with more than 90 % success (here: each in its own training "
        "population, ≥ 90 %)",
        "; ".join(parts),
        "success − 90 %, per level",
        judge(comparisons),
    )


def _comparisons(matrix: dict[str, Any], *pairs: tuple[int, int], envs: Sequence[Any] | None = None) -> list:
    """The across-seed matrix's P(row a > row b) entries for ``pairs`` over ``envs`` (default: every column;
    none for a single-run matrix)."""
    envs = list(matrix["columns"] if envs is None else envs)
    found = {
        (c["better"], c["than"]): c
        for c in matrix.get("probability_of_improvement", [])
        if list(c.get("environments", matrix["columns"])) == envs
    }
    return [found[p] for p in pairs if p in found]


def _improvements(matrix: dict[str, Any], *pairs: tuple[int, int], envs: Sequence[Any] | None = None) -> str:
    where = "every environment" if envs is None else f"{', '.join(map(str, envs))}"
    return "; ".join(
        f"P(level {c['better']} > level {c['than']}) = {c['probability']:.2f} "
        f"(95 % CI {c['ci95'][0]:.2f}–{c['ci95'][1]:.2f}, seeds and shared episodes) over {where}"
        for c in _comparisons(matrix, *pairs, envs=envs)
    )


def _similar_claim(own: dict[int, dict[str, Any]], matrix: dict[str, Any] | None) -> Claim | None:
    """Levels 3 and 5: equivalence of their mean success over the matrix's environments (of their own
    training populations where there is no matrix)."""
    if 3 not in own or 5 not in own:
        return None
    measured = (
        f"own populations: level 3 {_pct(own[3]['success']['rate'])} ({_ci(own[3]['success'])}), level 5 "
        f"{_pct(own[5]['success']['rate'])} ({_ci(own[5]['success'])})"
    )
    paper = "The success of levels 3 and 5 is very similar: higher levels might not be needed"
    cells = {(c["policy"], c["env"]): c["success"] for c in matrix["cells"]} if matrix else {}
    envs = [e for e in (matrix or {}).get("columns", []) if (3, e) in cells and (5, e) in cells]
    if not envs:
        five, three = _paired(_per_seed(own[5]["success"]), _per_seed(own[3]["success"]))
        return _claim(
            paper, measured, "level 5 − level 3, own populations", judge_equivalent(100 * (five - three))
        )
    pairs = [_paired(_per_seed(cells[5, e]), _per_seed(cells[3, e])) for e in envs]
    differences = 100 * np.mean([five - three for five, three in pairs], axis=0)
    gaps = [cells[5, e]["rate"] - cells[3, e]["rate"] for e in envs]
    measured += (
        f"; level 5 minus level 3 over the {len(envs)} environments of the matrix: "
        f"{100 * min(gaps):+.1f} to {100 * max(gaps):+.1f} points, mean per seed "
        + ", ".join(f"{d:+.1f}" for d in differences)
    )
    if _comparisons(matrix, (5, 3)):
        measured += "; " + _improvements(matrix, (5, 3))
    return _claim(
        paper,
        measured,
        f"level 5 − level 3 within ±{EQUIVALENCE_MARGIN:g} points (TOST)",
        judge_equivalent(differences),
    )


def _matrix_claims(matrix: dict[str, Any]) -> list[Claim]:
    """Claims about the policy-level x environment-level matrix."""
    cells = {(c["policy"], c["env"]): c for c in matrix["cells"]}
    envs = [e for e in matrix["columns"] if isinstance(e, int)]
    if not envs or not all((p, e) in cells for p in (0, *LEARNED_LEVELS) for e in envs):
        return []  # a partial matrix answers none of them

    def rate(p: int, e: int, outcome: str) -> float:
        return cells[p, e][outcome]["rate"]

    def seeds(p: int, e: int, outcome: str) -> dict[str, float]:
        return _per_seed(cells[p, e][outcome])

    def above(p: int, e: int, outcome: str, line: float) -> Comparison:
        return Comparison(f"({p}, {e})", 100 * (np.array(list(seeds(p, e, outcome).values())) - line))

    def below(low: int, high: int, e: int, outcome: str) -> Comparison:  # row ``high`` minus row ``low``
        a, b = _paired(seeds(high, e, outcome), seeds(low, e, outcome))
        return Comparison(f"{high} − {low} in {e}", 100 * (a - b))

    claims = []
    worst = {k: min(envs, key=lambda e: rate(k, e, "success")) for k in MERGING_LEVELS}
    count = {k: sum(rate(k, e, "success") >= SUCCESS_LINE for e in envs) for k in MERGING_LEVELS}
    claims.append(
        _claim(
            "… regardless of the environment (levels 1, 3 and 5 above 90 % in every column)",
            "; ".join(
                f"level {k}: ≥ 90 % in {count[k]} of {len(envs)}, lowest {_pct(rate(k, worst[k], 'success'))} "
                f"(environment {worst[k]})"
                for k in MERGING_LEVELS
            ),
            "success − 90 %, per level and environment",
            judge([above(k, e, "success", SUCCESS_LINE) for k in MERGING_LEVELS for e in envs]),
        )
    )

    high = [e for e in envs if e in HIGH_ENVS] or envs[-2:]

    def over_high(k: int) -> Comparison:
        pairs = [_paired(seeds(k, e, "success"), seeds(1, e, "success")) for e in high]
        return Comparison(f"{k} − 1", 100 * np.mean([a - b for a, b in pairs], axis=0))

    measured = "; ".join(
        f"environment {e}: level 3 {_pct(rate(3, e, 'success'))}, level 5 {_pct(rate(5, e, 'success'))}, "
        f"level 1 {_pct(rate(1, e, 'success'))}"
        for e in high
    )
    differences = {k: over_high(k) for k in (3, 5)}
    if len(differences[3].differences) > 1:
        measured += "; mean over them minus level 1's, per seed: " + "; ".join(
            f"level {k} " + ", ".join(f"{d:+.1f}" for d in c.differences) for k, c in differences.items()
        )
    if _comparisons(matrix, (3, 1), (5, 1), envs=high):
        measured += "; " + _improvements(matrix, (3, 1), (5, 1), envs=high)
    claims.append(
        _claim(
            "Levels 3 and 5 generalize better than level 1: better against the higher-level environments",
            measured,
            f"level 3 and level 5 − level 1, mean over environments {', '.join(map(str, high))}",
            judge(list(differences.values())),
        )
    )

    def lowest(levels: tuple[int, ...]) -> tuple[float, int, int]:
        return min((rate(k, e, "collision"), k, e) for k in levels for e in envs)

    (merge_rate, mk, me), (keep_rate, kk, ke) = lowest(MERGING_LEVELS), lowest(KEEP_LANE_LEVELS)
    claims.append(
        _claim(
            "None of the learned policies is safe: collision rates above 2 %",
            f"lowest collision rate of a merging level {_pct(merge_rate)} (level {mk}, environment {me}), "
            f"of a keep-lane level {_pct(keep_rate)} (level {kk}, environment {ke})",
            "collision − 2 %, per level 1–5 and environment",
            judge([above(k, e, "collision", SAFE_COLLISION_RATE) for k in LEARNED_LEVELS for e in envs]),
        )
    )

    claims.append(
        _claim(
            "The hand-engineered (level-0) policy does not perform well",
            f"level 0: success {_span([rate(0, e, 'success') for e in envs])}, time-outs "
            f"{_span([rate(0, e, 'timeout') for e in envs])}",
            "success of levels 1, 3, 5 − level 0's, per environment",
            judge([below(0, k, e, "success") for k in MERGING_LEVELS for e in envs]),
        )
    )

    pairs = [(k, e) for k in MERGING_LEVELS for e in envs]
    for outcome, paper, noun in (
        ("collision", "The learned policies are safer than the rule-based method", "collisions"),
        ("timeout", "… and have fewer time-outs", "time-outs"),
    ):
        fewer = sum(rate(k, e, outcome) < rate(0, e, outcome) for k, e in pairs)
        claims.append(
            _claim(
                paper,
                f"{noun}: level 0 {_span([rate(0, e, outcome) for e in envs])}, merging levels "
                f"{_span([rate(k, e, outcome) for k, e in pairs])}; fewer than level 0's in {fewer} of {len(pairs)} "
                "(level, environment) pairs",
                f"{noun} of level 0 − levels 1, 3, 5, per environment",
                judge([below(k, 0, e, outcome) for k, e in pairs]),
            )
        )
    return claims


def check_claims(matrix: dict[str, Any] | None, own: dict[int, dict[str, Any]]) -> list[Claim]:
    """The paper's claims that these results can answer, in the paper's order."""
    claims = [
        _own_success_claim(own, matrix),
        *(_matrix_claims(matrix) if matrix else []),
        _similar_claim(own, matrix),
    ]
    return [c for c in claims if c is not None]


# ---------------------------------------------------------------------------------------------- result files


def read_seed_results(
    matrix_file: Path, seeds_dir: Path
) -> tuple[dict[str, Any] | None, dict[int, dict[str, Any]]]:
    """The across-seed matrix and each level's across-seed evaluation (``seeds_dir/level<k>.json``), in the
    form of :func:`read_results` (rate: the mean over seeds; ci95: the record's bootstrap interval; per_seed)."""
    matrix = read_record(matrix_file, "matrix_seeds") if matrix_file.is_file() else None
    own = {}
    for k in LEARNED_LEVELS:
        path = seeds_dir / f"level{k}.json"
        if path.is_file():
            a = read_record(path, "across_seeds")
            own[k] = {
                "episodes": a["episodes"],
                "seeds": a["seeds"],
                "bootstrap": a.get("bootstrap", {}),
                **{
                    o: {
                        "rate": a[o]["mean"],
                        "ci95": a[o]["ci95"],
                        **({"per_seed": a[o]["per_seed"]} if "per_seed" in a[o] else {}),
                    }
                    for o in ("success", "collision", "timeout")
                },
            }
    return matrix, own


def read_results(
    matrix_file: Path, store_root: Path | None
) -> tuple[dict[str, Any] | None, dict[int, dict[str, Any]]]:
    """The matrix (None if not computed yet) and each level's own evaluation found in the store
    (none without a store: a matrix of other traffic is not compared with the levels' own evaluations)."""
    matrix = read_record(matrix_file, "matrix") if matrix_file.is_file() else None
    own = {}
    for k in LEARNED_LEVELS if store_root is not None else ():
        path = store_root / f"level{k}" / "evaluation.json"
        if path.is_file():
            own[k] = read_record(path, "summary")
    return matrix, own


ACROSS_SEEDS_MATRIX = "matrix_seeds.json"


def read_claim_results(
    matrix_file: Path, source: Path | None
) -> tuple[dict[str, Any] | None, dict[int, dict[str, Any]]]:
    """The results the claims are judged on: an across-seed matrix (``matrix_seeds.json``) with the
    across-seed evaluations in folder ``source``, or one run's matrix with the store ``source``."""
    if Path(matrix_file).name != ACROSS_SEEDS_MATRIX:
        return read_results(matrix_file, source)
    if source is None:  # the matrix alone (claims --matrix)
        return (read_record(matrix_file, "matrix_seeds") if Path(matrix_file).is_file() else None), {}
    return read_seed_results(Path(matrix_file), Path(source))
