"""The generated sections of README.md and docs/*.md agree with the committed result files they were
written from, wherever each section stands: a number edited by hand, or a result rerun without
``--update-readme``, fails here."""

import argparse
import json

import pytest

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.cli.claims_section import claims_section_body, claims_sources, matrix_figure_link
from levelk_sumo.reporting.documents import documents, read_section, section_page
from levelk_sumo.reporting.tables import (
    RESULTS_PAGE_DIR,
    claims_readme_body,
    headroom_table,
    markdown_table,
    outcome_table,
    readme_body,
    wall_note,
)
from levelk_sumo.resources import CHECKOUT as REPO_ROOT


def section(name: str) -> str:
    """The body of section ``name`` in whichever page holds it."""
    body = read_section(name)
    assert body is not None, f"no page (README.md, docs/*.md) has a {name} section"
    return body


def shipped_evaluation(level: int) -> str:
    """The shipped level's own evaluation, wherever the policy store keeps it."""
    return (PolicyStore().level_dir(level) / "evaluation.json").relative_to(REPO_ROOT).as_posix()


def ablation_evaluation() -> str:
    """Level 1 of the vanilla-DQN store (``make ablation``), in whichever seed folder it stands."""
    found = sorted((REPO_ROOT / "experiments" / "ablation" / "policies").rglob("level1/evaluation.json"))
    assert len(found) == 1, f"expected one vanilla-DQN level-1 evaluation, found {found}"
    return found[0].relative_to(REPO_ROOT).as_posix()


EVALUATIONS = [
    ("baseline", lambda: "experiments/curriculum/results/baseline_level0.json"),
    ("ablation", ablation_evaluation),
]
EVALUATIONS += [(f"level{k}", lambda k=k: shipped_evaluation(k)) for k in range(1, 6)]


@pytest.mark.parametrize("name, result_file", EVALUATIONS, ids=[name for name, _ in EVALUATIONS])
def test_an_evaluation_section_is_its_result_file(name, result_file):
    result_file = result_file()
    summary = json.loads((REPO_ROOT / result_file).read_text())
    body = section(name)
    assert body.startswith(outcome_table(summary) + "\n\n"), f"{name} section differs from {result_file}"
    first, n = summary["first_seed"], summary["episodes"]
    assert f"{n} episodes (seeds {first}..{first + n - 1})" in body


def test_the_matrix_section_is_what_make_evaluate_writes():
    """The whole body, figure links included: ``make evaluate`` renders them relative to the results page."""
    matrix = json.loads(
        (REPO_ROOT / "experiments" / "curriculum" / "results" / "matrix" / "matrix.json").read_text()
    )
    page = section_page("matrix")
    assert page is not None and page.parent == REPO_ROOT / RESULTS_PAGE_DIR, page
    body = section("matrix")
    assert body.startswith(markdown_table(matrix) + "\n\n") and wall_note(matrix) in body
    assert body == readme_body(matrix, "make evaluate").rstrip()


def test_matrix_figures_link_relative_to_their_page():
    matrix = json.loads(
        (REPO_ROOT / "experiments" / "curriculum" / "results" / "matrix" / "matrix.json").read_text()
    )
    in_docs, in_root = readme_body(matrix, "make evaluate", "docs"), readme_body(matrix, "make evaluate", ".")
    assert "![evaluation matrix](matrix.png)" in in_docs and "(docs/matrix.png)" not in in_docs
    assert (
        "![evaluation matrix](docs/matrix.png)" in in_root
        and "![training curves](docs/training_curves.png)" in in_root
    )


@pytest.mark.parametrize("level", [1, 3, 5])
def test_a_headroom_section_is_its_verdicts(level):
    result_file = f"experiments/curriculum/results/headroom_level{level}.json"
    result = json.loads((REPO_ROOT / result_file).read_text())
    body = section(f"headroom{level}")
    assert body.startswith(headroom_table(result) + "\n\n") and f"`{result_file}`" in body
    assert (
        f"{result['episodes']} episodes" in body
        and f"{100 * result['unavoidable_rate']:.1f} % of the episodes" in body
    )


def test_the_claims_section_is_computed_from_the_results():
    matrix_file, store_root, footer, name = claims_sources(None)
    if (
        REPO_ROOT / "experiments" / "curriculum" / "results" / "matrix_seeds" / "matrix_seeds.json"
    ).is_file():  # three training seeds are published
        assert (
            "`experiments/curriculum/results/matrix_seeds/matrix_seeds.json` and `experiments/curriculum/results/seeds/level<k>.json`"
            in footer
        )
        assert "P(level 3 > level 1)" in section(
            name
        )  # the comparative claims carry their probability of improvement
    else:
        assert f"`{PolicyStore().root.relative_to(REPO_ROOT).as_posix()}/level<k>/evaluation.json`" in footer
    assert section(name) == claims_readme_body(matrix_file, store_root, footer).rstrip()


def test_the_policy_traffic_claims_section_is_computed_from_its_matrix():
    ns = argparse.Namespace(
        matrix="experiments/policy_traffic/results/matrix/matrix.json", readme_section="claims_policy_traffic"
    )
    matrix_file, store_root, footer, name = claims_sources(ns)
    assert store_root is None and name == "claims_policy_traffic"
    matrix = json.loads((REPO_ROOT / matrix_file).read_text())
    assert matrix["config"]["learned_after_passing"] == "policy"  # the traffic the page says it is
    assert section(name) == claims_section_body(ns)[1].rstrip()
    assert "![evaluation matrix](../experiments/policy_traffic/results/matrix/matrix.png)" in section(
        name
    )  # its figure, from docs/


def test_the_claims_of_a_matrix_alone_embed_its_figure_where_it_exists(tmp_path):
    from tests.evaluation.test_claims import matrix_of, paper_like

    folder = tmp_path / "experiments" / "sumo_traffic" / "results" / "matrix"
    folder.mkdir(parents=True)
    (folder / "matrix.json").write_text(json.dumps(matrix_of(paper_like, lambda p, e: 0.03)))
    page = tmp_path / "docs" / "traffic.md"
    assert matrix_figure_link(folder / "matrix.json", page, root=tmp_path) is None  # no figure (yet): no link
    (folder / "matrix.png").write_bytes(b"png")
    link = matrix_figure_link(folder / "matrix.json", page, root=tmp_path)
    assert link == "../experiments/sumo_traffic/results/matrix/matrix.png"
    assert (
        matrix_figure_link(folder / "matrix.json", page, root=tmp_path / "docs") is None
    )  # outside the repository
    body = claims_readme_body(folder / "matrix.json", None, "footer", with_matrix=True, figure=link)
    table, claims = body.split("![evaluation matrix](../experiments/sumo_traffic/results/matrix/matrix.png)")
    assert table.startswith("| policy \\ env |") and "| the paper (section V) |" in claims


def test_level_2_evaluates_the_same_in_both_traffics_as_the_results_page_says():
    """Why level 2 was not retrained with cruise: its shipped evaluation (cruise, the default) and the
    same episodes in policy traffic have the same outcomes."""
    cruise = json.loads((PolicyStore().level_dir(2) / "evaluation.json").read_text())
    policy = json.loads(
        (
            REPO_ROOT / "experiments" / "curriculum" / "results" / "evaluate_level" / "level2-53fda054.json"
        ).read_text()
    )
    assert policy["overrides"]["set"] == ["learned_after_passing=policy"] and not cruise["overrides"]["set"]
    assert policy["first_seed"] == cruise["first_seed"] and policy["episodes"] == cruise["episodes"] == 500
    for key in ("success", "collision", "timeout", "mean_reward", "mean_time"):
        assert policy[key] == cruise[key], key
    assert any(
        "`experiments/curriculum/results/evaluate_level/level2-53fda054.json`" in page.read_text()
        for page in documents()
    )


def test_the_lateral_resolution_section_is_its_measurement():
    """docs/traffic.md's table of what SUMO's lateral resolution changes, from experiments/sumo_traffic/results/lateral_resolution.json."""
    from levelk_sumo.performance.lateral_resolution import markdown

    result = json.loads(
        (REPO_ROOT / "experiments" / "sumo_traffic" / "results" / "lateral_resolution.json").read_text()
    )
    assert section("lateral_resolution") == markdown(result).rstrip()
    chosen = [r for r in result["rows"] if r["lateral_resolution"] == result["chosen"]]
    from levelk_sumo.config import EnvConfig

    assert (
        result["chosen"] == EnvConfig().sumo.lateral_resolution and len(chosen) == 1
    )  # the default is the measured choice


def test_the_sumo_traffic_sections_are_their_results_once_computed():
    """The SUMO-traffic matrix's claims and the two-by-two table, from their result files when the
    lead has run them (until then the sections name the command)."""
    from levelk_sumo.reporting.tables import traffic_table_body

    matrix_file = REPO_ROOT / "experiments" / "sumo_traffic" / "results" / "matrix" / "matrix.json"
    if matrix_file.is_file():
        ns = argparse.Namespace(
            matrix="experiments/sumo_traffic/results/matrix/matrix.json", readme_section="claims_sumo_traffic"
        )
        name, body = claims_section_body(ns)
        assert section(name) == body.rstrip()
        if (matrix_file.parent / "matrix.png").is_file():  # its figure, linked from docs/traffic.md
            assert "![evaluation matrix](../experiments/sumo_traffic/results/matrix/matrix.png)" in section(
                name
            )
    else:
        assert "traffic=sumo --update-readme" in section("claims_sumo_traffic")
    table_file = (
        REPO_ROOT / "experiments" / "sumo_traffic" / "results" / "traffic_table_level1" / "traffic_table.json"
    )
    if table_file.is_file():
        table = json.loads(table_file.read_text())
        body = section("traffic_table")
        assert body.startswith(traffic_table_body(table, "", "").split("\n\n")[0])
    else:
        assert "traffic-table --level 1" in section("traffic_table")


@pytest.mark.parametrize("name", ["safety", "safety_dense"])
def test_a_safety_section_is_its_comparison_file_or_not_computed_yet(name):
    """docs/safety.md's masked-against-unmasked tables: written by safety-table --update-readme from the
    comparison file they name, or the placeholder until the masked levels are trained."""
    import re
    from pathlib import Path

    from levelk_sumo.cli.safety_command import safety_section
    from levelk_sumo.reporting.documents import section_page

    body = section(name)
    if body.startswith("Not computed yet"):
        return
    source = re.search(r"computed into `([^`]+)`", body).group(1)
    comparison = json.loads((REPO_ROOT / source).read_text())
    page = section_page(name)
    assert body == safety_section(comparison, REPO_ROOT / Path(source), page).rstrip()


def test_the_own_population_section_is_its_comparison_file_or_not_computed_yet():
    """docs/safety.md's masked and shipped levels in their own training populations: written by
    safety-own --update-readme from the file it names, or the placeholder until they are trained."""
    import re
    from pathlib import Path

    from levelk_sumo.cli.safety_command import own_population_section

    body = section("safety_own")
    if body.startswith("Not computed yet"):
        assert "make evaluate-masked" in body
        return
    source = re.search(r"computed into `([^`]+)`", body).group(1)
    comparison = json.loads((REPO_ROOT / source).read_text())
    assert body == own_population_section(comparison, REPO_ROOT / Path(source)).rstrip()
