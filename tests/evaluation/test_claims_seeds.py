"""The claims judged on estimates over training seeds: the comparative claims by P(improvement)."""

from __future__ import annotations

import json

from levelk_sumo.evaluation.claims import check_claims, read_claim_results
from levelk_sumo.schema import stamped
from tests.evaluation.test_claims import by_start, matrix_of, paper_like


def across_seed_matrix(p31, p51, p53) -> dict:
    matrix = matrix_of(paper_like, lambda p, e: 0.03)
    matrix["training_seeds"] = [0, 1, 2]
    matrix["probability_of_improvement"] = [
        {"better": a, "than": b, "probability": p, "ci95": ci}
        for (a, b), (p, ci) in {(3, 1): p31, (5, 1): p51, (5, 3): p53}.items()
    ]
    return matrix


def own_seeds(rates: dict[int, float]) -> dict:
    return {
        k: {"episodes": 500, "seeds": [0, 1, 2], "success": {"rate": r, "ci95": [r - 0.03, r + 0.03]}}
        for k, r in rates.items()
    }


def test_generalising_better_needs_every_interval_of_p_improvement_above_one_half():
    own = own_seeds({1: 0.93, 3: 0.94, 5: 0.935})
    clear = check_claims(across_seed_matrix((0.9, [0.7, 1.0]), (0.8, [0.6, 0.95]), (0.5, [0.2, 0.8])), own)
    claim = by_start(clear, "Levels 3 and 5 generalize better")
    assert claim.verdict == "yes" and "P(level 3 > level 1) = 0.90 (95 % CI 0.70–1.00)" in claim.measured
    unclear = check_claims(across_seed_matrix((0.9, [0.7, 1.0]), (0.6, [0.4, 0.9]), (0.5, [0.2, 0.8])), own)
    assert by_start(unclear, "Levels 3 and 5 generalize better").verdict.startswith("no")


def test_similar_success_of_levels_3_and_5_is_an_interval_containing_one_half():
    own = own_seeds({1: 0.93, 3: 0.94, 5: 0.935})
    similar = by_start(
        check_claims(across_seed_matrix((0.9, [0.7, 1.0]), (0.8, [0.6, 0.95]), (0.45, [0.2, 0.7])), own),
        "The success of levels 3 and 5",
    )
    assert similar.verdict.startswith("yes") and "P(level 5 > level 3) = 0.45" in similar.measured
    apart = by_start(
        check_claims(across_seed_matrix((0.9, [0.7, 1.0]), (0.8, [0.6, 0.95]), (0.1, [0.0, 0.3])), own),
        "The success of levels 3 and 5",
    )
    assert apart.verdict == "no"
    own_claim = by_start(
        check_claims(across_seed_matrix((0.9, [0.7, 1.0]), (0.8, [0.6, 0.95]), (0.5, [0.2, 0.8])), own),
        "Levels 1, 3 and 5 learn",
    )
    assert "mean of training seeds [0, 1, 2]" in own_claim.measured


def test_the_across_seed_files_are_read_in_the_claims_form(tmp_path):
    (tmp_path / "matrix_seeds.json").write_text(
        json.dumps(stamped(across_seed_matrix((0.9, [0.7, 1.0]), (0.8, [0.6, 0.9]), (0.5, [0.2, 0.8]))))
    )
    seeds = tmp_path / "seeds"
    seeds.mkdir()
    (seeds / "level3.json").write_text(
        json.dumps(
            stamped(
                {
                    "level": 3,
                    "seeds": [0, 1, 2],
                    "episodes": 500,
                    **{o: {"mean": 0.3, "ci95": [0.2, 0.4]} for o in ("success", "collision", "timeout")},
                }
            )
        )
    )
    matrix, own = read_claim_results(tmp_path / "matrix_seeds.json", seeds)
    assert matrix["training_seeds"] == [0, 1, 2] and own[3]["success"] == {"rate": 0.3, "ci95": [0.2, 0.4]}
    assert read_claim_results(tmp_path / "matrix_seeds.json", None)[1] == {}
