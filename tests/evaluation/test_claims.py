"""The paper's claims, checked from results: each verdict follows the numbers it is computed from."""

import pytest

from levelk_sumo.evaluation.claims import check_claims
from levelk_sumo.reporting.tables import claims_table


def summary(rate: float, episodes: int = 500, low: float | None = None) -> dict:
    count = round(rate * episodes)
    ci = (rate - 0.02 if low is None else low, rate + 0.02)
    return {"count": count, "rate": rate, "ci95": list(ci)}


def matrix_of(success, collision, timeout=None) -> dict:
    """A 6 x 6 matrix whose cell rates are ``success(p, e)`` and so on."""
    timeout = timeout or (lambda p, e: 1.0 - success(p, e) - collision(p, e))
    cells = [
        {
            "policy": p,
            "env": e,
            "success": summary(success(p, e)),
            "collision": summary(collision(p, e)),
            "timeout": summary(timeout(p, e)),
            "unavoidable_at_spawn": summary(0.0),
            "background_collisions": summary(0.0),
        }
        for p in range(6)
        for e in range(6)
    ]
    return {"rows": list(range(6)), "columns": list(range(6)), "cells": cells}


def own_of(rates: dict[int, float], episodes: int = 500) -> dict:
    return {k: {"episodes": episodes, "success": summary(r, episodes)} for k, r in rates.items()}


def by_start(claims, words: str):
    found = [c for c in claims if c.paper.startswith(words)]
    assert len(found) == 1, words
    return found[0]


def paper_like(p, e):  # merging levels at 93 %, keep-lane 85 %, level 0 never merging
    return 0.0 if p == 0 else 0.93 if p % 2 else 0.85


def test_the_paper_s_picture_holds_claim_by_claim():
    claims = check_claims(
        matrix_of(paper_like, lambda p, e: 0.01 if p == 0 else 0.03),
        own_of({1: 0.93, 2: 0.85, 3: 0.94, 4: 0.86, 5: 0.935}),
    )
    assert by_start(claims, "Levels 1, 3 and 5 learn").verdict == "yes"
    assert by_start(claims, "… regardless").verdict == "yes"
    assert by_start(claims, "None of the learned").verdict == "yes"
    assert by_start(claims, "The hand-engineered").verdict.startswith("yes")
    assert (
        by_start(claims, "The learned policies are safer").verdict == "no"
    )  # level 0 collides 1 %, they 3 %
    assert by_start(claims, "… and have fewer time-outs").verdict == "yes"
    assert by_start(claims, "The success of levels 3 and 5").verdict.startswith("yes")
    assert by_start(claims, "Levels 3 and 5 generalize").verdict == "no"  # level 1 is as good as they are
    assert len(claims) == 8 and claims_table(claims).count("\n") == 9  # header, rule, one row per claim


def test_each_verdict_turns_with_its_numbers():
    own = own_of({1: 0.93, 3: 0.94, 5: 0.89})
    assert by_start(check_claims(None, own), "Levels 1, 3 and 5 learn").verdict == "no"  # level 5 under 90 %
    own[5]["success"] = summary(0.90, low=0.88)
    assert by_start(check_claims(None, own), "Levels 1, 3 and 5 learn").verdict == (
        "yes; the 95 % interval of level 5 reaches below 90 %"
    )
    second = matrix_of(lambda p, e: 0.89 if (p, e) == (5, 4) else paper_like(p, e), lambda p, e: 0.03)
    claim = by_start(
        check_claims(second, own), "Levels 1, 3 and 5 learn"
    )  # the matrix's own-population cell: other seeds
    assert (
        claim.verdict
        == "yes; the 95 % interval of level 5 reaches below 90 %; on the matrix's seeds, level 5 below 90 %"
    )
    assert (
        "level 5: 90.0 % (450 of 500, 95 % CI 88.0–92.0 %), 89.0 % on the matrix's seeds (environment 4)"
        in claim.measured
    )

    def generalising(p, e):  # level 1 falls in the higher environments, levels 3 and 5 do not
        return 0.80 if p == 1 and e >= 4 else paper_like(p, e)

    claims = check_claims(matrix_of(generalising, lambda p, e: 0.03 if p % 2 else 0.015), {})
    assert by_start(claims, "Levels 3 and 5 generalize").verdict == "yes"
    assert by_start(claims, "… regardless").verdict == "no"
    assert (
        "level 1: ≥ 90 % in 4 of 6, lowest 80.0 % (environment 4)"
        in by_start(claims, "… regardless").measured
    )
    assert by_start(claims, "None of the learned").verdict == "for the merging levels"  # keep-lane at 1.5 %
    safer = check_claims(matrix_of(paper_like, lambda p, e: 0.05 if p == 0 else 0.03), {})
    assert by_start(safer, "The learned policies are safer").verdict == "yes"
    assert "in 18 of 18" in by_start(safer, "The learned policies are safer").measured


def test_levels_3_and_5_far_apart_are_not_similar():
    far = own_of({3: 0.95, 5: 0.80})
    assert by_start(check_claims(None, far), "The success of levels 3 and 5").verdict == "no"


@pytest.mark.parametrize("missing", [1, 3])
def test_a_missing_level_drops_the_claims_it_would_answer(missing):
    own = own_of({k: 0.93 for k in (1, 2, 3, 4, 5) if k != missing})
    claims = check_claims(None, own)
    assert not [c for c in claims if c.paper.startswith("Levels 1, 3 and 5 learn")]
    partial = matrix_of(paper_like, lambda p, e: 0.03)
    partial["cells"] = [c for c in partial["cells"] if c["policy"] != missing]
    assert not [c for c in check_claims(partial, {}) if c.paper.startswith("… regardless")]
