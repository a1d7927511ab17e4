"""docs/model.md stays true to the code.

* Every row of a parameter table (``| field | value | unit | source | meaning |``) names a
  config field as ``env.<EnvConfig path>`` or ``train.<TrainConfig path>`` and documents its
  default value; every leaf field of both configs has exactly one row.
* Every row of the constants table (``| constant | value | unit | source | where in the code |``)
  is checked against the module, signature, source literal or scenario file it names.
* The curriculum, evaluation-population and driver-set tables match the code and
  ``configs/train/level<k>.yaml``.
* Every file and module the page names exists.

Each check collects all of its problems, so one run lists every stale row.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import inspect
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from levelk_sumo.config import _dotted

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "model.md"

PARAM_HEADER = ("field", "value", "unit", "source", "meaning")
CONST_HEADER = ("constant", "value", "unit", "source", "where in the code")
CURRICULUM_HEADER = ("level", "task", "bottom-lane levels", "top-lane levels", "warm start from")
EVAL_POP_HEADER = ("environment level", "bottom-lane levels", "top-lane levels")
DRIVER_SET_HEADER = ("driver_set", "differs from table i in")
SOURCES = ("paper", "lineage", "assumption")
PAPER_PLACES = ("§", "Table", "eq.", "Algorithm", "Fig.")

# Leaf fields allowed to have no row.  Keep it empty: strings and switches are documented too.
UNDOCUMENTED_OK: frozenset[str] = frozenset()

# Names that must never appear in the page (spelled in pieces so that this file does not contain them either).
FORBIDDEN = ("shared" + "/", "DESIGN" + ".md", "design" + " reference")

BACKTICKED = re.compile(r"`([^`]+)`")


# ----------------------------------------------------------------------------- locating the code


def _find(name: str, *modules: str) -> Any:
    """``name`` from the first of ``modules`` that defines it (the package is being reorganised)."""
    for module in modules:
        try:
            found = getattr(importlib.import_module(module), name, None)
        except ImportError:
            continue
        if found is not None:
            return found
    raise AssertionError(f"{name} is in none of {modules}; update tests/test_model_doc.py")


def env_config():
    return _find("EnvConfig", "levelk_sumo.config")()


def train_config():
    return _find("TrainConfig", "levelk_sumo.training_config", "levelk_sumo.training.trainer")()


def curriculum_population(level: int):
    return _find(
        "curriculum_population", "levelk_sumo.rules", "levelk_sumo.training", "levelk_sumo.training.trainer"
    )(level)


def task_of_level(level: int) -> str:
    return _find(
        "task_of_level", "levelk_sumo.rules", "levelk_sumo.agents.store", "levelk_sumo.policy_store"
    )(level)


# ----------------------------------------------------------------------------- reading the page


def doc_text() -> str:
    return DOC.read_text(encoding="utf-8")


def split_row(line: str) -> list[str]:
    return [cell.strip() for cell in line.strip().strip("|").split("|")]


def tables(text: str) -> Iterator[tuple[tuple[str, ...], list[tuple[int, list[str]]]]]:
    """(header cells lower-cased, [(line number, cells)]) of every markdown table."""
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        if (
            lines[i].lstrip().startswith("|")
            and i + 1 < len(lines)
            and re.match(r"^\s*\|[\s:|-]+\|\s*$", lines[i + 1])
        ):
            header = tuple(cell.lower() for cell in split_row(lines[i]))
            rows = []
            j = i + 2
            while j < len(lines) and lines[j].lstrip().startswith("|"):
                rows.append((j + 1, split_row(lines[j])))
                j += 1
            yield header, rows
            i = j
        else:
            i += 1


def rows_of(text: str, header: tuple[str, ...], prefix: bool = False) -> list[tuple[int, list[str]]]:
    out = []
    for head, rows in tables(text):
        if head == header or (prefix and head[: len(header)] == header):
            out += rows
    return out


def complete_rows(text: str, header: tuple[str, ...], table: str, problems: list[str]):
    """(line, cells) of each row of the ``table`` table (``header``) that has every cell; no such table, or
    a row with another number of cells, is added to ``problems``."""
    rows = rows_of(text, header)
    if not rows:
        problems.append(f"no {table} table (header | {' | '.join(header)} |) found")
    for line, cells in rows:
        if len(cells) == len(header):
            yield line, cells
        else:
            problems.append(f"docs/model.md:{line}: {len(cells)} cells, expected {len(header)}: {cells}")


def parse_value(cell: str) -> Any:
    """A value cell as YAML (``[1.0, 6.0]``, ``true``, ``null``, ``merge``); number-like strings as floats."""
    text = cell.strip().strip("`")
    value = yaml.safe_load(text)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def same(documented: Any, actual: Any) -> bool:
    """Equal up to float rounding; tuples, lists and arrays element-wise; bools only equal bools."""
    if hasattr(actual, "tolist"):
        actual = actual.tolist()
    if isinstance(actual, type):
        return documented == actual.__name__
    if isinstance(documented, bool) or isinstance(actual, bool):
        return isinstance(documented, bool) and isinstance(actual, bool) and documented == actual
    if documented is None or actual is None:
        return documented is None and actual is None
    if isinstance(actual, (tuple, list)):
        return (
            isinstance(documented, (tuple, list))
            and len(documented) == len(actual)
            and all(same(d, a) for d, a in zip(documented, actual))
        )
    if isinstance(actual, (int, float)):
        return (
            isinstance(documented, (int, float))
            and not isinstance(documented, bool)
            and math.isclose(float(documented), float(actual), rel_tol=1e-9, abs_tol=1e-12)
        )
    return documented == actual


def show(value: Any) -> str:
    """A default as the page would write it (YAML flow style)."""
    if isinstance(value, str):
        return value
    if isinstance(value, tuple):
        value = list(value)
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


# ----------------------------------------------------------------------------- parameter tables


def leaf_fields(obj: Any, prefix: str, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """``{dotted path: default}`` of every non-dataclass field below ``obj``."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        path = f"{prefix}{f.name}"
        if path in skip:
            continue
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out.update(leaf_fields(value, path + ".", skip))
        else:
            out[path] = value
    return out


def all_fields() -> dict[str, Any]:
    """Every documented field: EnvConfig under ``env.``, TrainConfig under ``train.`` (its ``env`` is EnvConfig's)."""
    return {**leaf_fields(env_config(), "env."), **leaf_fields(train_config(), "train.", skip=("train.env",))}


def check_parameter_rows(text: str) -> list[str]:
    """Problems of the parameter rows: format, unknown fields, duplicates, values unlike the defaults."""
    fields = all_fields()
    problems, seen = [], {}
    for line, cells in complete_rows(text, PARAM_HEADER, "parameter", problems):
        where = f"docs/model.md:{line}"
        name_cell, value_cell, unit, source, meaning = cells
        match = re.fullmatch(r"`((?:env|train)\.[A-Za-z_][\w.]*)`", name_cell)
        if not match:
            problems.append(f"{where}: first cell {name_cell!r} is not a backticked `env.`/`train.` field")
            continue
        name = match.group(1)
        if name.startswith("train.env."):
            problems.append(f"{where}: document {name} as env.{name[len('train.env.') :]}")
            continue
        if name in seen:
            problems.append(f"{where}: {name} is documented twice (also line {seen[name]})")
            continue
        seen[name] = line
        if name not in fields:
            problems.append(f"{where}: {name} is not a config field (renamed or removed?)")
            continue
        if not same(parse_value(value_cell), fields[name]):
            problems.append(
                f"{where}: {name} is documented as {value_cell!r}, its default is {show(fields[name])}"
            )
        if not unit:
            problems.append(f"{where}: {name} has no unit (write '-' for none)")
        if not source.startswith(SOURCES):
            problems.append(f"{where}: {name}: source {source!r} must start with one of {SOURCES}")
        elif source.startswith("paper") and not any(p in source for p in PAPER_PLACES):
            problems.append(
                f"{where}: {name}: a paper source must say where ({', '.join(PAPER_PLACES)}): {source!r}"
            )
        if not meaning:
            problems.append(f"{where}: {name} has no meaning")
    return problems


def documented_fields(text: str) -> set[str]:
    out = set()
    for _, cells in rows_of(text, PARAM_HEADER):
        match = re.fullmatch(r"`([\w.]+)`", cells[0]) if cells else None
        if match:
            out.add(match.group(1))
    return out


def check_coverage(text: str) -> list[str]:
    missing = sorted(set(all_fields()) - documented_fields(text) - UNDOCUMENTED_OK)
    return [
        f"{name} (default {show(value)}) has no row in docs/model.md"
        for name, value in all_fields().items()
        if name in missing
    ]


# ----------------------------------------------------------------------------- constants table


def _module_cell(cell: str) -> str | None:
    for token in BACKTICKED.findall(cell):
        if token.startswith("levelk_sumo."):
            return token
    return None


def _xml_value(name: str, path: Path) -> Any:
    tree = ET.parse(path).getroot()
    if path.name.endswith(".net.xml"):
        lanes = sorted(tree.find("edge[@id='road']").findall("lane"), key=lambda ln: int(ln.get("index")))
        if name == "road length":
            return float(lanes[0].get("length"))
        if name == "lane width":
            widths = {float(ln.get("width")) for ln in lanes}
            return widths.pop() if len(widths) == 1 else sorted(widths)
        if name == "lane centre lines":
            return [float(ln.get("shape").split()[0].split(",")[1]) for ln in lanes]
    if path.name.endswith(".rou.xml"):
        attribute = {
            "SUMO car length": "length",
            "SUMO car width": "width",
            "SUMO minimum gap": "minGap",
        }.get(name)
        if attribute:
            values = {float(vt.get(attribute)) for vt in tree.findall("vType")}
            return values.pop() if len(values) == 1 else sorted(values)
    raise KeyError(name)


def check_constant_rows(text: str) -> list[str]:
    """Each constants row: a module constant, a signature default, a source literal or a scenario-file value."""
    problems = []
    for line, cells in complete_rows(text, CONST_HEADER, "constants", problems):
        where = f"docs/model.md:{line}"
        name, value_cell, unit, source, location = cells
        if not unit or not source.startswith(SOURCES):
            problems.append(
                f"{where}: {name}: needs a unit (or '-') and a source starting with one of {SOURCES}"
            )
        documented = parse_value(value_cell)
        xml_files = [t for t in BACKTICKED.findall(location) if t.endswith(".xml")]
        module_name = _module_cell(location)
        try:
            if xml_files:
                actual = _xml_value(name, ROOT / xml_files[0])
            elif module_name is None:
                problems.append(
                    f"{where}: {name}: 'where in the code' names no `levelk_sumo.<module>` or scenario file"
                )
                continue
            else:
                module = importlib.import_module(module_name)
                constant = re.fullmatch(r"`([A-Za-z_]\w*)`", name)
                parameter = re.fullmatch(r"`([A-Za-z_]\w*)\((\w+)\)`", name)
                if constant:
                    if not hasattr(module, constant.group(1)):
                        problems.append(f"{where}: {module_name} has no {constant.group(1)} (moved?)")
                        continue
                    actual = getattr(module, constant.group(1))
                elif parameter:
                    target = getattr(module, parameter.group(1))
                    actual = inspect.signature(target).parameters[parameter.group(2)].default
                elif "literal" in location:
                    source_text = inspect.getsource(module)
                    literal = value_cell.strip("`")
                    variants = {literal}
                    if isinstance(documented, (int, float)) and float(documented).is_integer():
                        variants |= {str(int(documented)), f"{int(documented):_}"}
                    edge = (
                        r"[\w.]" if isinstance(documented, (int, float)) else r"\w"
                    )  # 0.5 must not match 10.5
                    if not any(
                        re.search(rf"(?<!{edge}){re.escape(v)}(?!{edge})", source_text) for v in variants
                    ):
                        problems.append(f"{where}: {name}: literal {literal} not found in {module_name}")
                    continue
                else:
                    problems.append(
                        f"{where}: {name!r} is neither `NAME`, `callable(parameter)` nor a literal row"
                    )
                    continue
        except (ImportError, AttributeError, KeyError) as exc:
            problems.append(f"{where}: {name}: cannot resolve it ({type(exc).__name__}: {exc})")
            continue
        if not same(documented, actual):
            problems.append(f"{where}: {name} is documented as {value_cell!r}, the code has {show(actual)}")
    return problems


# ----------------------------------------------------------------------------- the other tables


def parse_levels(cell: str) -> tuple[int, ...]:
    return tuple(yaml.safe_load(cell))


def is_population(bottom_cell: str, top_cell: str, pop) -> bool:
    """Do the cells list the levels ``pop`` draws in the bottom and the top lane?"""
    return parse_levels(bottom_cell) == tuple(pop.bottom_levels) and parse_levels(top_cell) == tuple(
        pop.top_levels
    )


def backticked_settings(cell: str) -> dict[str, Any]:
    """The cell's backticked ``key=value`` tokens, values parsed."""
    settings = {}
    for token in BACKTICKED.findall(cell):
        key, _, value = token.partition("=")
        settings[key] = parse_value(value)
    return settings


def check_curriculum_table(text: str) -> list[str]:
    problems = []
    rows = rows_of(text, CURRICULUM_HEADER, prefix=True)
    levels = [int(cells[0]) for _, cells in rows]
    if levels != [1, 2, 3, 4, 5]:
        problems.append(f"curriculum table lists levels {levels}, expected 1..5")
    for line, cells in rows:
        level = int(cells[0])
        where = f"docs/model.md:{line} (level {level})"
        pop = curriculum_population(level)
        if cells[1] != task_of_level(level):
            problems.append(f"{where}: task {cells[1]!r}, the code says {task_of_level(level)!r}")
        if not is_population(cells[2], cells[3], pop):
            problems.append(
                f"{where}: population {cells[2]} / {cells[3]}, the code draws "
                f"{list(pop.bottom_levels)} / {list(pop.top_levels)}"
            )
        expected_start = str(level - 2) if level >= 3 and train_config().warm_start else "none"
        if cells[4] != expected_start:
            problems.append(f"{where}: warm start from {cells[4]!r}, expected {expected_start!r}")
        overrides = backticked_settings(cells[5])
        shipped = _dotted(
            yaml.safe_load((ROOT / "configs" / "train" / f"level{level}.yaml").read_text()) or {}
        )
        if set(overrides) != set(shipped):
            problems.append(
                f"{where}: overrides name {sorted(overrides)}, configs/train/level{level}.yaml sets {sorted(shipped)}"
            )
        for key in set(overrides) & set(shipped):
            if not same(overrides[key], shipped[key]):
                problems.append(
                    f"{where}: {key}={overrides[key]!r}, configs/train/level{level}.yaml has {shipped[key]!r}"
                )
    return problems


def check_evaluation_populations(text: str) -> list[str]:
    problems = []
    rows = rows_of(text, EVAL_POP_HEADER)
    if [int(cells[0]) for _, cells in rows] != [0, 1, 2, 3, 4, 5]:
        problems.append("the evaluation-population table must list environment levels 0..5")
    for line, cells in rows:
        pop = curriculum_population(int(cells[0]) + 1)  # a level-e environment is what level e + 1 trains in
        if not is_population(cells[1], cells[2], pop):
            problems.append(
                f"docs/model.md:{line}: environment level {cells[0]} is {cells[1]} / {cells[2]}, "
                f"the code has {list(pop.bottom_levels)} / {list(pop.top_levels)}"
            )
    return problems


def check_driver_sets(text: str) -> list[str]:
    config = importlib.import_module("levelk_sumo.config")
    table_i = config.DriverParams()
    problems, named = [], set()
    for line, cells in rows_of(text, DRIVER_SET_HEADER):
        name = cells[0].strip("`")
        named.add(name)
        if name == "custom":
            continue
        if name not in config.DRIVER_PARAM_SETS:
            problems.append(f"docs/model.md:{line}: driver set {name!r} does not exist")
            continue
        params = config.DRIVER_PARAM_SETS[name]
        expected = {
            f.name: getattr(params, f.name)
            for f in dataclasses.fields(params)
            if getattr(params, f.name) != getattr(table_i, f.name)
        }
        documented = backticked_settings(cells[1])
        if set(documented) != set(expected) or not all(same(documented[k], expected[k]) for k in expected):
            problems.append(
                f"docs/model.md:{line}: {name} documented as {documented}, the code has {expected}"
            )
    missing = (set(config.DRIVER_PARAM_SETS) | {"custom"}) - named
    if missing:
        problems.append(f"driver sets without a row: {sorted(missing)}")
    return problems


def check_references(text: str) -> list[str]:
    """Every backticked repository path and ``levelk_sumo.*`` module the page names exists."""
    problems = []
    for token in sorted(set(BACKTICKED.findall(text))):
        if "<" in token or " " in token:
            continue
        if re.fullmatch(r"[\w./-]+\.(py|xml|yaml|md|sumocfg)", token) and "/" in token:
            if not (ROOT / token).exists():
                problems.append(f"`{token}` does not exist")
        elif re.fullmatch(r"levelk_sumo(\.\w+)+", token):
            try:
                found = importlib.util.find_spec(token) is not None
            except ModuleNotFoundError:
                found = False
            if not found:
                parent, _, attribute = token.rpartition(".")
                try:
                    found = hasattr(importlib.import_module(parent), attribute)
                except ImportError:
                    found = False
            if not found:
                problems.append(f"`{token}` is neither a module nor a module attribute")
    return problems


# ----------------------------------------------------------------------------- the tests


def test_the_page_names_no_outside_files():
    text = doc_text()
    for name in FORBIDDEN:
        assert name.lower() not in text.lower(), f"docs/model.md must not mention {name!r}"


@pytest.mark.parametrize(
    "check",
    [
        check_parameter_rows,
        check_coverage,
        check_constant_rows,
        check_curriculum_table,
        check_evaluation_populations,
        check_driver_sets,
        check_references,
    ],
    ids=[
        "every_documented_value_is_the_default",
        "every_config_field_is_documented",
        "the_constants_are_the_code_s",
        "the_curriculum_table_matches_the_code_and_the_level_configs",
        "the_evaluation_populations_match_the_code",
        "the_driver_sets_match_the_code",
        "named_files_and_modules_exist",
    ],
)
def test_the_page_is_true_to_the_code(check):
    problems = check(doc_text())
    assert not problems, "docs/model.md is out of date:\n  " + "\n  ".join(problems)


# The checks themselves: an edited value, a dropped row and an edited constant must be caught.


def _edit_row(text: str, first_cell: str, column: int, new: str) -> str:
    lines = text.splitlines()
    for i, line in enumerate(lines):
        cells = split_row(line) if line.lstrip().startswith("|") else []
        if cells and cells[0] == first_cell:
            cells[column] = new
            lines[i] = "| " + " | ".join(cells) + " |"
            return "\n".join(lines)
    raise AssertionError(f"no row {first_cell} in docs/model.md")


@pytest.mark.parametrize(
    "field, edited",
    [
        ("`env.scene.gap`", "[1.0, 7.0]"),
        ("`env.vehicle.kp_lat`", "3.5"),
        ("`env.yield_redraw_each_step`", "false"),
        ("`train.agent.gamma`", "0.99"),
        ("`env.task.task`", "keep_lane"),
    ],
)
def test_an_edited_value_is_caught(field, edited):
    problems = check_parameter_rows(_edit_row(doc_text(), field, 1, edited))
    assert any(field.strip("`") in p and "default" in p for p in problems), problems


def test_a_dropped_row_is_caught():
    text = "\n".join(
        line for line in doc_text().splitlines() if not line.startswith("| `env.vehicle.wheelbase`")
    )
    assert any("env.vehicle.wheelbase" in p for p in check_coverage(text))


@pytest.mark.parametrize(
    "constant, edited", [("`MIN_GAP`", "0.02"), ("lane width", "3.5"), ("restart seed offset", "7920")]
)
def test_an_edited_constant_is_caught(constant, edited):
    assert check_constant_rows(_edit_row(doc_text(), constant, 1, edited))
