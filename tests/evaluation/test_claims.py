"""The paper's claims, checked from results: each verdict is an exact test over training seeds in three
states (holds, does not hold, undetermined at n seeds), and follows the numbers it is computed from."""

import numpy as np
import pytest

from levelk_sumo.evaluation.claims import (
    FAILS,
    HOLDS,
    RULES,
    UNDETERMINED,
    Comparison,
    check_claims,
    judge,
    judge_equivalent,
)
from levelk_sumo.reporting.tables import claims_table

SPREAD = (-0.01, 0.0, 0.01, -0.005, 0.005, 0.002)  # per-seed offsets of every rate


def summary(rate: float, seeds: int | None = None, low: float | None = None) -> dict:
    ci = (rate - 0.02 if low is None else low, rate + 0.02)
    out = {"count": round(rate * 500), "rate": rate, "ci95": list(ci)}
    if seeds is not None:
        out["per_seed"] = {str(s): rate + SPREAD[s] for s in range(seeds)}
    return out


def matrix_of(success, collision, timeout=None, seeds: int | None = None) -> dict:
    """A 6 x 6 matrix whose cell rates are ``success(p, e)`` and so on (per seed: offset by ``SPREAD``)."""
    timeout = timeout or (lambda p, e: 1.0 - success(p, e) - collision(p, e))
    cells = [
        {
            "policy": p,
            "env": e,
            "success": summary(success(p, e), seeds),
            "collision": summary(collision(p, e), seeds),
            "timeout": summary(timeout(p, e), seeds),
            "unavoidable_at_spawn": summary(0.0),
            "background_collisions": summary(0.0),
        }
        for p in range(6)
        for e in range(6)
    ]
    return {"rows": list(range(6)), "columns": list(range(6)), "cells": cells}


def own_of(rates: dict[int, float], seeds: int | None = None) -> dict:
    return {k: {"episodes": 500, "success": summary(r, seeds)} for k, r in rates.items()}


def by_start(claims, words: str):
    found = [c for c in claims if c.paper.startswith(words)]
    assert len(found) == 1, words
    return found[0]


def paper_like(p, e):  # merging levels at 95 %, keep-lane 85 %, level 0 never merging
    return 0.0 if p == 0 else 0.95 if p % 2 else 0.85


def test_the_paper_s_picture_holds_claim_by_claim_with_six_seeds():
    claims = check_claims(
        matrix_of(paper_like, lambda p, e: 0.01 if p == 0 else 0.04, seeds=6),
        own_of({1: 0.95, 2: 0.85, 3: 0.96, 4: 0.86, 5: 0.955}, seeds=6),
    )
    assert by_start(claims, "Levels 1, 3 and 5 learn").state == HOLDS
    assert by_start(claims, "… regardless").state == HOLDS
    assert by_start(claims, "None of the learned").state == HOLDS
    assert by_start(claims, "The hand-engineered").state == HOLDS
    safer = by_start(claims, "The learned policies are safer")  # level 0 collides 1 %, they 4 %: against it,
    assert safer.state == UNDETERMINED and safer.seeds_needed == "≈ 9 to not hold"  # but 2**-6 > 0.05 / 18
    assert by_start(claims, "… and have fewer time-outs").state == HOLDS
    assert by_start(claims, "The success of levels 3 and 5").state == HOLDS  # the same rates: equivalent
    assert by_start(claims, "Levels 3 and 5 generalize").state == UNDETERMINED  # level 1 as good as they are
    assert len(claims) == 8 and claims_table(claims).count("\n") == 9  # header, rule, one row per claim


def test_three_seeds_leave_every_claim_undetermined_and_say_how_many_seeds_would_do():
    claims = check_claims(
        matrix_of(paper_like, lambda p, e: 0.01 if p == 0 else 0.04, seeds=3),
        own_of({1: 0.95, 2: 0.85, 3: 0.96, 4: 0.86, 5: 0.955}, seeds=3),
    )
    assert {c.state for c in claims} == {UNDETERMINED}
    own = by_start(claims, "Levels 1, 3 and 5 learn")
    assert own.verdict == "undetermined at 3 seeds (point estimate: yes)"
    assert own.seeds_needed == "≈ 5 to hold"  # a clear effect: the smallest n with 2**-n < 0.05
    safer = by_start(claims, "The learned policies are safer")
    assert (
        safer.verdict == "undetermined at 3 seeds (point estimate: no)"
        and "to not hold" in safer.seeds_needed
    )


def test_one_run_is_undetermined_at_one_seed_with_its_point_estimate():
    claims = check_claims(matrix_of(paper_like, lambda p, e: 0.04), own_of({1: 0.95, 3: 0.96, 5: 0.89}))
    own = by_start(claims, "Levels 1, 3 and 5 learn")
    assert own.verdict == "undetermined at 1 seed (point estimate: no)"  # level 5 under 90 %
    assert own.seeds_needed == "–"  # one seed has no spread to plan with
    assert "level 5: 89.0 % (445 of 500, 95 % CI 87.0–91.0 %)" in own.measured


def test_better_against_the_higher_level_environments_is_judged_on_environments_4_and_5():
    def generalising(p, e):  # level 1 better in environments 0-3, worse in 4 and 5
        return (0.80 if e >= 4 else 0.99) if p == 1 else paper_like(p, e)

    claims = check_claims(matrix_of(generalising, lambda p, e: 0.04, seeds=6), {})
    claim = by_start(claims, "Levels 3 and 5 generalize")
    assert claim.state == HOLDS and "environments 4, 5" in claim.test
    assert "mean over them minus level 1's, per seed: level 3 +15.0" in claim.measured


def test_similar_is_an_equivalence_test_with_a_margin_of_three_points():
    def apart(gap):
        return lambda p, e: paper_like(p, e) - (gap if p == 5 else 0.0)

    own = own_of({3: 0.96, 5: 0.95}, seeds=6)
    close = by_start(check_claims(matrix_of(apart(0.01), lambda p, e: 0.04, seeds=6), own), "The success")
    assert close.state == HOLDS and "±3 points (TOST)" in close.test
    far = by_start(check_claims(matrix_of(apart(0.10), lambda p, e: 0.04, seeds=6), own), "The success")
    assert far.state == FAILS
    edge = by_start(check_claims(matrix_of(apart(0.025), lambda p, e: 0.04, seeds=3), own), "The success")
    assert edge.state == UNDETERMINED and edge.seeds_needed.endswith("to hold")


def test_the_rules_of_a_claim_of_several_comparisons():
    up, down, flat = np.array([5.0] * 6), np.array([-5.0] * 6), np.array([1.0, -1.0, 2.0, -2.0, 0.5, -0.5])
    assert judge([Comparison("a", up), Comparison("b", up)])[0] == HOLDS  # every one significant
    assert judge([Comparison("a", up), Comparison("b", flat)])[0] == UNDETERMINED
    # one against it at 2**-6 < 0.05 / 2 (Bonferroni over two comparisons): does not hold
    assert judge([Comparison("a", up), Comparison("b", down)])[0] == FAILS
    five_down = np.array([-5.0] * 5)  # 2**-5 = 0.031: below 0.05, not below 0.05 / 2
    assert judge([Comparison("a", five_down)])[0] == FAILS
    assert judge([Comparison("a", five_down), Comparison("b", five_down)])[0] == UNDETERMINED
    assert judge_equivalent(np.array([0.5, -0.5, 1.0, 0.0, 0.2, -0.3]))[0] == HOLDS
    assert "Bonferroni" in RULES and "±3 points" in RULES and "environments 4 and 5 minus level 1" in RULES


@pytest.mark.parametrize("missing", [1, 3])
def test_a_missing_level_drops_the_claims_it_would_answer(missing):
    own = own_of({k: 0.93 for k in (1, 2, 3, 4, 5) if k != missing})
    claims = check_claims(None, own)
    assert not [c for c in claims if c.paper.startswith("Levels 1, 3 and 5 learn")]
    partial = matrix_of(paper_like, lambda p, e: 0.03)
    partial["cells"] = [c for c in partial["cells"] if c["policy"] != missing]
    assert not [c for c in check_claims(partial, {}) if c.paper.startswith("… regardless")]
