"""The paper's claims (section V) checked against this project's results (``python -m levelk_sumo.cli claims``).

Every row is computed from the result files: the evaluation matrix (``experiments/curriculum/results/matrix/matrix.json``)
and each level's evaluation in its own training population (``policies/level<k>/evaluation.json``).
``evaluate`` and ``evaluate-level`` rewrite the README's table of claims whenever they rewrite one of
those results there, so the verdicts are never typed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from levelk_sumo.rules import KEEP_LANE_LEVELS, LEARNED_LEVELS, MERGING_LEVELS
from levelk_sumo.schema import read_record

SUCCESS_LINE = 0.90  # "more than 90 % success"
SAFE_COLLISION_RATE = 0.02  # "the collision rate is higher than 2 %"


@dataclass(frozen=True)
class Claim:
    paper: str  # the paper's words, shortened
    measured: str  # what this project's results say
    verdict: str  # "yes", "no", or a qualified answer


def _pct(rate: float) -> str:
    return f"{100 * rate:.1f} %"


def _span(rates: list[float]) -> str:
    return f"{100 * min(rates):.1f}–{100 * max(rates):.1f} %"


def _ci(summary: dict[str, Any]) -> str:
    lo, hi = summary["ci95"]
    return f"95 % CI {100 * lo:.1f}–{100 * hi:.1f} %"


def _own_success_claim(own: dict[int, dict[str, Any]], matrix: dict[str, Any] | None) -> Claim | None:
    """Levels 1, 3 and 5 in their own training populations; the matrix cell of the same population
    (other seeds) is shown beside each as a second sample."""
    if not all(k in own for k in MERGING_LEVELS):
        return None
    cells = {(c["policy"], c["env"]): c for c in matrix["cells"]} if matrix else {}
    parts = []
    for k in MERGING_LEVELS:
        s = own[k]["success"]
        sample = (
            f"mean of training seeds {own[k]['seeds']}"
            if "seeds" in own[k]
            else f"{s['count']} of {own[k]['episodes']}"
        )
        part = f"level {k}: {_pct(s['rate'])} ({sample}, {_ci(s)})"
        if (k, k - 1) in cells:
            part += (
                f", {_pct(cells[k, k - 1]['success']['rate'])} on the matrix's seeds (environment {k - 1})"
            )
        parts.append(part)
    holds = all(own[k]["success"]["rate"] >= SUCCESS_LINE for k in MERGING_LEVELS)
    low = [str(k) for k in MERGING_LEVELS if own[k]["success"]["ci95"][0] < SUCCESS_LINE]
    below = [
        str(k)
        for k in MERGING_LEVELS
        if (k, k - 1) in cells and cells[k, k - 1]["success"]["rate"] < SUCCESS_LINE
    ]
    verdict = "yes" if holds else "no"
    if holds and low:
        verdict += (
            f"; the 95 % intervals of levels {', '.join(low)} reach below 90 %"
            if len(low) > 1
            else f"; the 95 % interval of level {low[0]} reaches below 90 %"
        )
    if holds and below:
        verdict += (
            f"; on the matrix's seeds, level{'s' if len(below) > 1 else ''} {', '.join(below)} below 90 %"
        )
    return Claim(
        "Levels 1, 3 and 5 learn policies with more than 90 % success (here: each in its own training "
        "population, ≥ 90 %)",
        "; ".join(parts),
        verdict,
    )


def _similar_claim(own: dict[int, dict[str, Any]], matrix: dict[str, Any] | None) -> Claim | None:
    """Levels 3 and 5 in their own training populations (the paper reads it off its training curves),
    and how far apart they are in each environment of the matrix."""
    if 3 not in own or 5 not in own:
        return None
    (lo3, hi3), (lo5, hi5) = own[3]["success"]["ci95"], own[5]["success"]["ci95"]
    overlap = lo3 <= hi5 and lo5 <= hi3
    measured = (
        f"own populations: level 3 {_pct(own[3]['success']['rate'])} ({_ci(own[3]['success'])}), level 5 "
        f"{_pct(own[5]['success']['rate'])} ({_ci(own[5]['success'])})"
    )
    cells = {(c["policy"], c["env"]): c["success"]["rate"] for c in matrix["cells"]} if matrix else {}
    gaps = [
        cells[5, e] - cells[3, e]
        for e in (matrix or {}).get("columns", [])
        if (3, e) in cells and (5, e) in cells
    ]
    if gaps:
        measured += (
            f"; level 5 minus level 3 over the {len(gaps)} environments of the matrix: "
            f"{100 * min(gaps):+.1f} to {100 * max(gaps):+.1f} points"
        )
    if matrix and _comparisons(matrix, (5, 3)):
        (c,) = _comparisons(matrix, (5, 3))
        measured += "; " + _improvements(matrix, (5, 3))
        similar = c["ci95"][0] <= 0.5 <= c["ci95"][1]
        return Claim(
            "The success of levels 3 and 5 is very similar: higher levels might not be needed",
            measured,
            "yes (the 95 % interval of P(level 5 > level 3) contains 0.5)" if similar else "no",
        )
    return Claim(
        "The success of levels 3 and 5 is very similar: higher levels might not be needed",
        measured,
        "yes (the 95 % intervals overlap)" if overlap else "no",
    )


def _comparisons(matrix: dict[str, Any], *pairs: tuple[int, int]) -> list[dict[str, Any]]:
    """The across-seed matrix's P(row a > row b) entries for ``pairs`` (none for a single-run matrix)."""
    found = {(c["better"], c["than"]): c for c in matrix.get("probability_of_improvement", [])}
    return [found[p] for p in pairs if p in found]


def _improvements(matrix: dict[str, Any], *pairs: tuple[int, int]) -> str:
    return "; ".join(
        f"P(level {c['better']} > level {c['than']}) = {c['probability']:.2f} "
        f"(95 % CI {c['ci95'][0]:.2f}–{c['ci95'][1]:.2f}) over seeds and environments"
        for c in _comparisons(matrix, *pairs)
    )


def _matrix_claims(matrix: dict[str, Any]) -> list[Claim]:
    """Claims about the policy-level x environment-level matrix."""
    cells = {(c["policy"], c["env"]): c for c in matrix["cells"]}
    envs = [e for e in matrix["columns"] if isinstance(e, int)]
    if not envs or not all((p, e) in cells for p in (0, *LEARNED_LEVELS) for e in envs):
        return []  # a partial matrix answers none of them

    def rate(p: int, e: int, outcome: str) -> float:
        return cells[p, e][outcome]["rate"]

    claims = []
    worst = {k: min(envs, key=lambda e: rate(k, e, "success")) for k in MERGING_LEVELS}
    above = {k: sum(rate(k, e, "success") >= SUCCESS_LINE for e in envs) for k in MERGING_LEVELS}
    claims.append(
        Claim(
            "… regardless of the environment (levels 1, 3 and 5 above 90 % in every column)",
            "; ".join(
                f"level {k}: ≥ 90 % in {above[k]} of {len(envs)}, lowest {_pct(rate(k, worst[k], 'success'))} "
                f"(environment {worst[k]})"
                for k in MERGING_LEVELS
            ),
            "yes" if all(above[k] == len(envs) for k in MERGING_LEVELS) else "no",
        )
    )

    high = envs[-2:]
    better = all(rate(k, e, "success") > rate(1, e, "success") for k in (3, 5) for e in high)
    claims.append(
        Claim(
            "Levels 3 and 5 generalize better than level 1: better against the higher-level environments",
            "; ".join(
                f"environment {e}: level 3 {_pct(rate(3, e, 'success'))}, level 5 {_pct(rate(5, e, 'success'))}, "
                f"level 1 {_pct(rate(1, e, 'success'))}"
                for e in high
            ),
            "yes" if better else "no",
        )
        if not _improvements(matrix, (3, 1), (5, 1))
        else Claim(
            "Levels 3 and 5 generalize better than level 1: better against the higher-level environments",
            "; ".join(
                f"environment {e}: level 3 {_pct(rate(3, e, 'success'))}, level 5 {_pct(rate(5, e, 'success'))}, "
                f"level 1 {_pct(rate(1, e, 'success'))}"
                for e in high
            )
            + "; "
            + _improvements(matrix, (3, 1), (5, 1)),
            "yes"
            if all(c["ci95"][0] > 0.5 for c in _comparisons(matrix, (3, 1), (5, 1)))
            else "no: a 95 % interval of P(improvement) reaches 0.5 or below",
        )
    )

    def lowest(levels: tuple[int, ...]) -> tuple[float, int, int]:
        return min((rate(k, e, "collision"), k, e) for k in levels for e in envs)

    (merge_rate, mk, me), (keep_rate, kk, ke) = lowest(MERGING_LEVELS), lowest(KEEP_LANE_LEVELS)
    verdict = (
        "yes"
        if min(merge_rate, keep_rate) > SAFE_COLLISION_RATE
        else "for the merging levels"
        if merge_rate > SAFE_COLLISION_RATE
        else "no"
    )
    claims.append(
        Claim(
            "None of the learned policies is safe: collision rates above 2 %",
            f"lowest collision rate of a merging level {_pct(merge_rate)} (level {mk}, environment {me}), "
            f"of a keep-lane level {_pct(keep_rate)} (level {kk}, environment {ke})",
            verdict,
        )
    )

    poor = all(rate(0, e, "success") < min(rate(k, e, "success") for k in MERGING_LEVELS) for e in envs)
    claims.append(
        Claim(
            "The hand-engineered (level-0) policy does not perform well",
            f"level 0: success {_span([rate(0, e, 'success') for e in envs])}, time-outs "
            f"{_span([rate(0, e, 'timeout') for e in envs])}",
            "yes (below every merging level in every environment)" if poor else "no",
        )
    )

    pairs = [(k, e) for k in MERGING_LEVELS for e in envs]
    for outcome, paper, noun in (
        ("collision", "The learned policies are safer than the rule-based method", "collisions"),
        ("timeout", "… and have fewer time-outs", "time-outs"),
    ):
        fewer = sum(rate(k, e, outcome) < rate(0, e, outcome) for k, e in pairs)
        claims.append(
            Claim(
                paper,
                f"{noun}: level 0 {_span([rate(0, e, outcome) for e in envs])}, merging levels "
                f"{_span([rate(k, e, outcome) for k, e in pairs])}; fewer than level 0's in {fewer} of {len(pairs)} "
                "(level, environment) pairs",
                "yes" if fewer == len(pairs) else "no",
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


def read_seed_results(
    matrix_file: Path, seeds_dir: Path
) -> tuple[dict[str, Any] | None, dict[int, dict[str, Any]]]:
    """The across-seed matrix and each level's across-seed evaluation (``experiments/curriculum/results/seeds/level<k>.json``), in
    the form of :func:`read_results` (rate: the mean over seeds; ci95: the bootstrap interval)."""
    matrix = read_record(matrix_file, "matrix_seeds") if matrix_file.is_file() else None
    own = {}
    for k in LEARNED_LEVELS:
        path = seeds_dir / f"level{k}.json"
        if path.is_file():
            a = read_record(path, "across_seeds")
            own[k] = {
                "episodes": a["episodes"],
                "seeds": a["seeds"],
                **{
                    o: {"rate": a[o]["mean"], "ci95": a[o]["ci95"]}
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
