"""The pages (README.md, docs/*.md, the experiments' READMEs, CHANGELOG.md) hold together: the README
and docs/safety.md stay short, every relative link resolves, each generated section stands in the page the others link to,
and no measurement is typed by hand outside a generated section."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from levelk_sumo.reporting.documents import documents, section_names
from levelk_sumo.resources import CHECKOUT as ROOT

README = ROOT / "README.md"
README_LIMIT = 12_000  # bytes: a product page; depth goes to docs/
SAFETY = ROOT / "docs" / "safety.md"
SAFETY_LIMIT = 15_000  # bytes: the design and the main tables; the variants live in their experiments' pages

# Where each generated section stands (the commands find it by name in whichever page holds it;
# the pages link to it there).
SECTION_PAGES = {
    "README.md": ["claims", "gif"],
    "docs/results.md": [
        "baseline",
        "level1",
        "headroom1",
        "ablation",
        "level2",
        "level3",
        "headroom3",
        "level4",
        "level5",
        "headroom5",
        "claims_policy_traffic",
        "matrix",
        "seeds",
        "matrix_seeds",
    ],
    "docs/performance.md": ["bench"],
    "docs/traffic.md": ["lateral_resolution", "claims_sumo_traffic", "traffic_table"],
    "docs/safety.md": ["safety", "safety_own", "safety_causes"],
    "experiments/masked/README.md": [
        "safety_causes_idm",
        "safety_causes_h4",
        "safety_causes_keep_plan",
        "safety_dense",
    ],
    "experiments/masked_h4/README.md": [
        "safety_own_h4",
        "safety_causes_trained_h4",
        "safety_causes_trained_h4_idm",
        "safety_own_h4_idm",
        "safety_causes_trained_h4_idm_any",
        "safety_own_h4_idm_any",
    ],
    "experiments/shield/README.md": [
        "safety_own_shield",
        "safety_causes_shield",
        "safety_shield",
        "safety_shield_dense",
    ],
    "experiments/merge_v1/README.md": [
        "seeds_v1",
        "matrix_seeds_v1",
        "claims_v1",
        "contacts_v1",
        "env_table_v0_v1",
    ],
}

# Files a project command produces that a page may link to before the command has run.
PRODUCED_BY_A_COMMAND = {
    "docs/matrix_seeds.png": 'make evaluate ARGS="--seeds all"',
    "docs/training_curves_seeds.png": 'make evaluate ARGS="--seeds all"',
    "docs/merge.gif": "python -m levelk_sumo.cli replay RECORDING --gif docs/merge.gif",
    "experiments/sumo_traffic/results/matrix/matrix.png": "python -m levelk_sumo.cli evaluate --set traffic=sumo --update-readme",
}

# Names that no page may mention (spelled in pieces so that this file does not contain them either).
FORBIDDEN = ("../" + "shared", "shared" + "/", "DESIGN" + ".md")

FENCE = re.compile(r"^(```|~~~).*?^\1[ \t]*$", re.S | re.M)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$", re.M)
GENERATED = re.compile(r"<!-- ([\w.-]+):start -->\n.*?<!-- \1:end -->", re.S)


def pages() -> list[Path]:
    return documents() + [
        p for p in [ROOT / "experiments" / "README.md", ROOT / "CHANGELOG.md"] if p.is_file()
    ]


def prose(text: str) -> str:
    """``text`` without fenced code blocks and inline code."""
    return INLINE_CODE.sub("", FENCE.sub("", text))


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]", "", re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)).strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    return {anchor(h) for h in HEADING.findall(FENCE.sub("", page.read_text()))}


def relative_links(page: Path) -> list[str]:
    return [t for t in LINK.findall(prose(page.read_text())) if not re.match(r"[a-z][a-z0-9+.-]*:", t, re.I)]


def test_the_readme_is_a_short_product_page():
    size = len(README.read_bytes())
    assert size <= README_LIMIT, f"README.md is {size} bytes, over {README_LIMIT}: move depth into docs/"


def test_the_safety_page_holds_the_design_and_the_main_tables_only():
    size = len(SAFETY.read_bytes())
    assert size <= SAFETY_LIMIT, (
        f"docs/safety.md is {size} bytes, over {SAFETY_LIMIT}: move variants into experiments/<name>/README.md"
    )


def test_the_experiments_index_lists_every_experiment():
    index = (ROOT / "experiments" / "README.md").read_text()
    folders = sorted(p.name for p in (ROOT / "experiments").iterdir() if (p / "commands.yaml").is_file())
    assert folders and [name for name in folders if f"[{name}]({name}/" not in index] == []


@pytest.mark.parametrize("page", pages(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(page):
    broken = []
    for target in relative_links(page):
        path, _, fragment = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        shown = file.relative_to(ROOT).as_posix() if file.is_relative_to(ROOT) else str(file)
        if not file.exists():
            if shown not in PRODUCED_BY_A_COMMAND:
                broken.append(f"{target}: no file {shown}")
        elif fragment and file.suffix == ".md" and fragment not in anchors(file):
            broken.append(f"{target}: {shown} has no heading #{fragment}")
    assert not broken, f"{page.relative_to(ROOT)}: broken links:\n  " + "\n  ".join(broken)


def test_the_link_check_sees_broken_links(tmp_path):
    page = tmp_path / "page.md"
    page.write_text(
        "# A title\n[ok](#a-title) [gone](missing.md) `[code](nope.md)` ![x](img.png)\n"
        "```\n[in a block](nope.md)\n```\n[web](https://example.org)\n"
    )
    assert relative_links(page) == ["#a-title", "missing.md", "img.png"]
    assert anchors(page) == {"a-title"}
    assert anchor("The paper's claims") == "the-papers-claims"
    assert anchor("7. The agent and the curriculum") == "7-the-agent-and-the-curriculum"


def test_each_generated_section_stands_in_its_page_once():
    found: dict[str, list[str]] = {}
    for page in documents():
        text = page.read_text()
        for name in section_names(text):
            found.setdefault(name, []).append(page.relative_to(ROOT).as_posix())
            assert text.count(f"<!-- {name}:start -->") == 1 and text.count(f"<!-- {name}:end -->") == 1, name
    assert {name: where for name, where in found.items() if len(where) > 1} == {}
    expected = {name: [page] for page, names in SECTION_PAGES.items() for name in names}
    assert {name: found.get(name) for name in expected} == expected


def test_no_page_names_files_outside_the_repository():
    for page in pages():
        text = page.read_text()
        for name in FORBIDDEN:
            assert name not in text, f"{page.relative_to(ROOT)} mentions {name!r}"


# A measurement: a number with a unit of what the commands measure (95 % names the intervals).
MEASUREMENT = re.compile(
    r"(?<![\w.])(?!95 %)\d[\d.,]*\s?(%|min\b|s\b|ms\b|x\b|episodes\b|decisions/s\b|steps/s\b)"
)


def typed_measurements(text: str) -> list[str]:
    return [m.group(0) for m in MEASUREMENT.finditer(prose(GENERATED.sub("", text)))]


@pytest.mark.parametrize(
    "page", [p for p in documents() if p.name != "model.md"], ids=lambda p: p.relative_to(ROOT).as_posix()
)
def test_no_measurement_is_typed_outside_a_generated_section(page):
    """Results are quoted only by the sections the commands write (docs/model.md's numbers are the
    model's parameters, checked by tests/test_model_doc.py)."""
    assert typed_measurements(page.read_text()) == []


def test_the_measurement_check_sees_typed_numbers():
    text = "level 1 reaches 90.0 % in 52 min\n<!-- x:start -->\n91.8 %\n<!-- x:end -->\n`3 s` with 95 % intervals"
    assert typed_measurements(text) == ["90.0 %", "52 min"]
