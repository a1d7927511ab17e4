"""docs/extending.md stays true to the code.

* Every Python block of the guide runs, in order, in a scratch folder: with few cars, a handful of
  training steps and episodes (``SHRINK``: each cut names the guide's text it replaces, so a changed
  example fails here until its cut is updated).
* Every command line of its shell blocks parses with the CLI's parser, and its ``--set`` keys exist.
* Every config field it names in inline code exists, and every ``field: value`` it names validates.
* Every ``make`` target it names exists, and the page stays short.
"""

from __future__ import annotations

import re
import shlex
import tempfile
import traceback

import pytest

from levelk_sumo.resources import CHECKOUT as ROOT

GUIDE = ROOT / "docs" / "extending.md"
GUIDE_LIMIT = 10_000  # bytes: a guide to the extension points; depth stays in the pages it links
BLOCK = re.compile(r"^```(\w*)\n(.*?)^```[ \t]*$", re.S | re.M)
INLINE_CODE = re.compile(r"`([^`\n]+)`")

# What the guide's examples cost at its own numbers, cut for the test: guide text -> text run.
SHRINK = {
    '"n_cars": [10, 50]': '"n_cars": [5, 5]',
    '"n_cars": [50, 50]': '"n_cars": [5, 5]',
    '"n_cars": [10, 20]': '"n_cars": [5, 5]',
    '"n_cars": [10, 10]': '"n_cars": [5, 5]',
    '{"n_cars": 12}': '{"n_cars": 6}',
    "learning_starts=1_000": "learning_starts=16",
    "total_timesteps=100_000": "total_timesteps=32",  # a few gradient steps (SB3's train_freq 4)
    "range(500)": "range(2)",  # episodes
}
MAX_CARS_RUN = 10  # no block may run more background cars than this
REGISTERED_BY_THE_GUIDE = ("my/MergePast-v0",)


def guide() -> str:
    return GUIDE.read_text()


def blocks(language: str) -> list[str]:
    return [body for lang, body in BLOCK.findall(guide()) if lang == language]


def shrunk(code: str) -> str:
    for text, run in SHRINK.items():
        code = code.replace(text, run)
    return code


def test_the_guide_is_short():
    size = len(GUIDE.read_bytes())
    assert size <= GUIDE_LIMIT, (
        f"docs/extending.md is {size} bytes, over {GUIDE_LIMIT}: link to the docs instead"
    )


def test_every_cut_of_the_examples_still_applies():
    code = "\n".join(blocks("python"))
    assert blocks("python"), "docs/extending.md has no python block"
    assert len(blocks("python")) == guide().count("```python"), "a python block the test does not see"
    assert [text for text in SHRINK if text not in code] == [], "SHRINK names text the guide no longer has"
    run = shrunk(code)
    cars = [
        int(high or count) for high, count in re.findall(r'"n_cars": \[\d+, (\d+)\]|"n_cars": (\d+)', run)
    ]
    assert cars and max(cars) <= MAX_CARS_RUN, f"a block would run {max(cars)} cars: add its cut to SHRINK"
    for name in ("total_timesteps", "range"):
        for count in re.findall(rf"{name}=?\(?(\d[\d_]*)", run):
            assert int(count) <= 64, f"{name} {count} in a block: add its cut to SHRINK"


@pytest.mark.sumo  # starts SUMO (traffic: sumo)
@pytest.mark.slow  # trains an SB3 agent, if only for a few steps
@pytest.mark.filterwarnings(
    "ignore:.*is out of date:DeprecationWarning"
)  # -v0 beside -v1 (the guide says why)
def test_every_python_block_runs(tmp_path, monkeypatch):
    import gymnasium

    monkeypatch.chdir(tmp_path)  # what the examples save (the SB3 model) stays in the scratch folder
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # and what they make with tempfile
    try:
        for k, code in enumerate(blocks("python"), 1):
            try:
                exec(
                    compile(shrunk(code), f"docs/extending.md, python block {k}", "exec"),
                    {"__name__": "guide"},
                )
            except Exception:  # noqa: BLE001 - name the block, then fail
                last = code.strip().splitlines()[-1]
                pytest.fail(
                    f"python block {k} of docs/extending.md (ending {last!r}) fails:\n{traceback.format_exc()}"
                )
    finally:
        for env_id in REGISTERED_BY_THE_GUIDE:
            gymnasium.registry.pop(env_id, None)


def cli_lines() -> list[list[str]]:
    lines = []
    for body in blocks("bash"):
        for line in body.splitlines():
            words = shlex.split(line, comments=True)
            if words[:3] == ["python", "-m", "levelk_sumo.cli"]:
                lines.append(words[3:])
    return lines


def test_every_command_line_parses_and_its_settings_exist():
    from levelk_sumo.cli.app import build_parser, train_config_files
    from levelk_sumo.cli.common import env_config_of
    from levelk_sumo.config import load_config, parse_overrides
    from levelk_sumo.training_config import TrainConfig

    lines = cli_lines()
    assert lines, "docs/extending.md shows no command line"
    parser = build_parser()
    for words in lines:
        ns = parser.parse_args(words)  # an unknown command or option exits here
        if ns.command in ("train-level", "curriculum"):
            level = getattr(ns, "level", None) or 1
            load_config(TrainConfig, train_config_files(level, ns.config), parse_overrides(ns.set or []))
        elif hasattr(ns, "set"):
            env_config_of(ns.config, ns.set)


def test_every_config_field_it_names_exists():
    import dataclasses
    import typing

    from levelk_sumo.config import EnvConfig, load_config

    problems, checked = [], 0
    for span in sorted(set(INLINE_CODE.findall(guide()))):
        m = re.fullmatch(r"([a-z_][a-z0-9_]*(?:\.[a-z_][a-z0-9_]*)*)(?::\s*(\S+))?", span)
        if not m or m.group(1).split(".")[0] not in typing.get_type_hints(EnvConfig):
            continue  # not a config field (a file, a value, a name of the code)
        path, value = m.groups()
        node: typing.Any = EnvConfig
        for part in path.split("."):
            hints = typing.get_type_hints(node) if dataclasses.is_dataclass(node) else {}
            if part not in hints:
                problems.append(f"`{span}`: EnvConfig has no field {path}")
                break
            node = hints[part]
        checked += 1
        if value is not None:
            try:
                load_config(EnvConfig, None, {path: value})
            except Exception as exc:  # noqa: BLE001 - collect every bad value
                problems.append(f"`{span}`: {exc}")
    assert checked and problems == []


def test_every_make_target_it_names_exists():
    makefile = (ROOT / "Makefile").read_text()
    targets = set(re.findall(r"^([\w-]+):", makefile, re.M))
    named = set(re.findall(r"`make ([\w-]+)", guide()))
    assert named and sorted(named - targets) == []
