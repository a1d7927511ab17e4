"""docs/results.md's table over training seeds is what experiments/curriculum/results/seeds/level<k>.json render to."""

from levelk_sumo.evaluation.stats import CROSSED
from levelk_sumo.experiments import read_commands
from levelk_sumo.reporting.documents import read_section
from levelk_sumo.reporting.tables import seeds_table
from levelk_sumo.resources import CHECKOUT


def test_the_seeds_section_is_its_result_files_or_not_computed_yet():
    body = read_section("seeds")
    folder = CHECKOUT / "experiments" / "curriculum" / "results" / "seeds"
    if not list(folder.glob("level*.json")):
        assert body.startswith("Not computed yet")
        return
    assert body.rstrip() == seeds_table(folder).rstrip()


def test_the_matrix_seeds_section_is_its_result_file_or_not_computed_yet():
    """docs/results.md's across-seed matrix is what experiments/curriculum/results/matrix_seeds/matrix_seeds.json renders to
    (``make evaluate ARGS="--seeds all"``) and the command recorded for it, once that file exists."""
    import json

    from levelk_sumo.reporting.tables import seeds_matrix_body

    body = read_section("matrix_seeds")
    source = CHECKOUT / "experiments" / "curriculum" / "results" / "matrix_seeds" / "matrix_seeds.json"
    if not source.is_file():
        assert body.startswith("Not computed yet")
        return
    matrix = json.loads(source.read_text())
    assert matrix["bootstrap"]["resamples"] == CROSSED and matrix["bootstrap"]["reps"] >= 10_000
    assert {tuple(c["environments"]) for c in matrix["probability_of_improvement"]} == {
        (0, 1, 2, 3, 4, 5),
        (4, 5),
    }
    command = read_commands(source.parents[2])["outputs"]["results/matrix_seeds"]  # as it was run
    assert body.rstrip() == seeds_matrix_body(matrix, command).rstrip()
