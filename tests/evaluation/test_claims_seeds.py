"""The claims judged on estimates over training seeds: the files read in the claims' form, and the
P(improvement) entries of each comparison's environments shown beside its test."""

from __future__ import annotations

import json

from levelk_sumo.evaluation.claims import check_claims, read_claim_results
from levelk_sumo.schema import stamped
from tests.evaluation.test_claims import by_start, matrix_of, own_of, paper_like


def across_seed_matrix() -> dict:
    matrix = matrix_of(paper_like, lambda p, e: 0.03, seeds=3)
    matrix["training_seeds"] = [0, 1, 2]
    matrix["probability_of_improvement"] = [
        {
            "better": 3,
            "than": 1,
            "environments": envs,
            "probability": p,
            "ci95": [p - 0.2, 1.0],
            "sign_flip_p": 0.25,
        }
        for envs, p in (([0, 1, 2, 3, 4, 5], 0.6), ([4, 5], 0.9))
    ]
    return matrix


def test_each_comparison_shows_the_p_improvement_of_its_own_environments():
    claims = check_claims(across_seed_matrix(), own_of({1: 0.95, 3: 0.96, 5: 0.955}, seeds=3))
    better = by_start(claims, "Levels 3 and 5 generalize").measured
    assert "P(level 3 > level 1) = 0.90 (95 % CI 0.70–1.00, seeds and shared episodes) over 4, 5" in better
    assert "= 0.60" not in better  # the comparison over every environment is not this claim's
    assert "mean of seeds" not in by_start(claims, "Levels 1, 3 and 5 learn").measured  # no seeds key


def test_the_across_seed_files_are_read_in_the_claims_form(tmp_path):
    (tmp_path / "matrix_seeds.json").write_text(json.dumps(stamped(across_seed_matrix())))
    seeds = tmp_path / "seeds"
    seeds.mkdir()
    level = {
        "level": 3,
        "seeds": [0, 1, 2],
        "episodes": 500,
        **{
            o: {"mean": 0.3, "ci95": [0.2, 0.4], "per_seed": {"0": 0.2, "1": 0.3, "2": 0.4}}
            for o in ("success", "collision", "timeout")
        },
    }
    (seeds / "level3.json").write_text(json.dumps(stamped(level)))
    matrix, own = read_claim_results(tmp_path / "matrix_seeds.json", seeds)
    assert matrix["training_seeds"] == [0, 1, 2]
    assert own[3]["success"] == {"rate": 0.3, "ci95": [0.2, 0.4], "per_seed": {"0": 0.2, "1": 0.3, "2": 0.4}}
    assert read_claim_results(tmp_path / "matrix_seeds.json", None)[1] == {}
