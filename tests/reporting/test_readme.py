"""The README's generated sections agree with the committed result files they were written from:
a number edited by hand, or a result rerun without ``--update-readme``, fails here."""

import json
import re

import pytest

from levelk_sumo.reporting.tables import headroom_table, markdown_table, outcome_table, wall_note
from levelk_sumo.resources import CHECKOUT as REPO_ROOT

README = REPO_ROOT / "README.md"


def section(name: str) -> str:
    found = re.search(rf"<!-- {name}:start -->\n(.*?)<!-- {name}:end -->", README.read_text(), re.S)
    assert found, f"README.md has no {name} section"
    return found.group(1)


EVALUATIONS = [("baseline", "results/baseline_level0.json"), ("ablation", "results/ablation/vanilla/level1/evaluation.json")]
EVALUATIONS += [(f"level{k}", f"policies/level{k}/evaluation.json") for k in range(1, 6)]


@pytest.mark.parametrize("name, result_file", EVALUATIONS)
def test_an_evaluation_section_is_its_result_file(name, result_file):
    summary = json.loads((REPO_ROOT / result_file).read_text())
    body = section(name)
    assert body.startswith(outcome_table(summary) + "\n\n"), f"README {name} section differs from {result_file}"
    first, n = summary["first_seed"], summary["episodes"]
    assert f"{n} episodes (seeds {first}..{first + n - 1})" in body


def test_the_matrix_section_is_matrix_json():
    matrix = json.loads((REPO_ROOT / "results" / "matrix" / "matrix.json").read_text())
    body = section("matrix")
    assert body.startswith(markdown_table(matrix) + "\n\n") and wall_note(matrix) in body


@pytest.mark.parametrize("level", [1, 3, 5])
def test_a_headroom_section_is_its_verdicts(level):
    result_file = f"results/headroom_level{level}.json"
    result = json.loads((REPO_ROOT / result_file).read_text())
    body = section(f"headroom{level}")
    assert body.startswith(headroom_table(result) + "\n\n") and f"`{result_file}`" in body
    assert f"{result['episodes']} episodes" in body and f"{100 * result['unavoidable_rate']:.1f} % of the episodes" in body


def test_the_claims_section_is_computed_from_the_results():
    from levelk_sumo.cli.claims_section import claims_sources as _claims_sources
    from levelk_sumo.reporting.tables import claims_readme_body

    matrix_file, store_root, footer, name = _claims_sources(None)
    assert section(name) == claims_readme_body(matrix_file, store_root, footer)


def test_the_policy_traffic_claims_section_is_computed_from_its_matrix():
    import argparse

    from levelk_sumo.cli.claims_section import claims_sources as _claims_sources
    from levelk_sumo.reporting.tables import claims_readme_body

    ns = argparse.Namespace(matrix="results/matrix_a4750c21/matrix.json", readme_section="claims_policy_traffic")
    matrix_file, store_root, footer, name = _claims_sources(ns)
    assert store_root is None and name == "claims_policy_traffic"
    matrix = json.loads((REPO_ROOT / matrix_file).read_text())
    assert matrix["config"]["learned_after_passing"] == "policy"  # the traffic the README says it is
    assert section(name) == claims_readme_body(REPO_ROOT / matrix_file, None, footer, with_matrix=True)


def test_level_2_evaluates_the_same_in_both_traffics_as_the_readme_says():
    """Why level 2 was not retrained with cruise: its shipped evaluation (cruise, the default) and the
    same episodes in policy traffic have the same outcomes."""
    cruise = json.loads((REPO_ROOT / "policies" / "level2" / "evaluation.json").read_text())
    policy = json.loads((REPO_ROOT / "results" / "evaluate_level" / "level2-53fda054.json").read_text())
    assert policy["overrides"]["set"] == ["learned_after_passing=policy"] and not cruise["overrides"]["set"]
    assert policy["first_seed"] == cruise["first_seed"] and policy["episodes"] == cruise["episodes"] == 500
    for key in ("success", "collision", "timeout", "mean_reward", "mean_time"):
        assert policy[key] == cruise[key], key
    assert "`results/evaluate_level/level2-53fda054.json`" in README.read_text()
