"""``publish``: a docs section written again from a committed result and its recorded command."""

import pytest

from levelk_sumo.cli import main
from levelk_sumo.cli.app import build_parser
from levelk_sumo.cli.publish_command import parser_of, renderer_of, resolve
from levelk_sumo.experiments import experiment_names, read_commands
from levelk_sumo.reporting.documents import read_section
from levelk_sumo.resources import CHECKOUT, experiment_dir


def recorded_publishable():
    for name in experiment_names():
        for output, command in read_commands(experiment_dir(name))["outputs"].items():
            if renderer_of(command) is not None:
                yield name, output


@pytest.mark.parametrize(("experiment", "output"), list(recorded_publishable()))
def test_every_published_section_is_its_result_and_recorded_command(experiment, output):
    """Publishing again from the committed result and its recorded command changes nothing."""
    target = output if output.startswith("section:") else str(experiment_dir(experiment) / output)
    result, command, section = resolve(target, parser_of(build_parser()._subparsers._group_actions[0]))
    render = renderer_of(command, section)
    if render is None:  # a per-level section of a run over seeds: not rendered from files
        assert section.startswith("level"), (output, section)
        return
    body = render(result if result.is_absolute() else CHECKOUT / result, command, section)
    assert read_section(section) is not None, section
    assert read_section(section).rstrip() == body.rstrip()


def test_publish_writes_the_section_and_names_bad_targets(monkeypatch, capsys):
    import levelk_sumo.cli.publish_command as command

    written = {}

    def publish(ns, section, body):
        assert ns is None  # publishing again records nothing: the section keeps its recorded producer
        return written.setdefault(section, body)

    monkeypatch.setattr(command, "publish", publish)
    assert main(["publish", "experiments/masked/results/safety/safety_causes_idm.json"]) == 0
    assert list(written) == ["safety_causes_idm"] and written["safety_causes_idm"].startswith("|")
    assert "published safety_causes_idm" in capsys.readouterr().out
    assert main(["publish", "outputs/x.json"]) == 2
    assert "is not inside an experiment" in capsys.readouterr().err
    assert main(["publish", "experiments/masked/results/nothing.json"]) == 2
    assert "records no command for results/nothing.json" in capsys.readouterr().err
    assert main(["publish", "no_such_section"]) == 2
    assert "no experiment records a command for the docs section 'no_such_section'" in capsys.readouterr().err
    assert (
        main(["publish", "experiments/curriculum/results/matrix"]) == 2
    )  # the matrix: its own command writes it
    assert "run that command" in capsys.readouterr().err
    written.clear()  # over seeds, the sections are computed from committed files: nothing runs
    assert main(["publish", "seeds"]) == 0 and list(written) == ["seeds"]
    assert main(["publish", "section:matrix_seeds"]) == 0 and "matrix_seeds" in written


def test_a_run_over_seeds_renders_its_seeds_table_and_not_its_level_sections():
    command = "python -m levelk_sumo.cli evaluate-level --level 2 --episodes 500 --seeds all --update-readme"
    assert renderer_of(command, "seeds") is not None
    assert renderer_of(command, "level2") is None  # the seed-0 table comes from the run, not from the files


def test_a_named_matrix_seeds_section_links_the_figures_its_command_wrote():
    """``publish`` of a named across-seed matrix section (e.g. matrix_seeds_v1): its figures beside the matrix,
    or in the command's --figures folder, linked from the page that holds the section."""
    from pathlib import Path

    from levelk_sumo.reporting.documents import section_page

    folder = CHECKOUT / "experiments/curriculum/results/matrix_seeds"
    command = (
        "python -m levelk_sumo.cli evaluate --seeds 0,1,2 --readme-section matrix_seeds_v1 --update-readme"
    )
    render = renderer_of(command, "matrix_seeds_v1")
    page_dir = section_page("matrix_seeds_v1").resolve().parent
    for cmd, figures in ((command, folder), (f"{command} --figures docs", CHECKOUT / "docs")):
        body = render(folder, cmd, "matrix_seeds_v1")
        (link,) = [
            line[line.index("(") + 1 : -1] for line in body.splitlines() if line.startswith("![across-seed")
        ]
        assert (page_dir / Path(link)).resolve() == (figures / "matrix_seeds.png").resolve()
        assert "`experiments/curriculum/results/matrix_seeds/matrix_seeds.json`" in body and cmd in body
    assert (
        renderer_of(command.replace("--seeds 0,1,2 ", ""), "matrix_seeds_v1") is None
    )  # one seed: no such section
