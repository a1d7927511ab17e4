"""A quick start: ``levelk-sumo --help`` and argument errors import neither torch, stable-baselines3,
numba nor the env (each command imports them when it runs).  No timing here: the figures come from
benchmarks (``time python -m levelk_sumo.cli --help``), not from tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "stable_baselines3", "numba", "levelk_sumo.envs.merge_env")


def run_python(*args: str) -> subprocess.CompletedProcess:
    """``python -X importtime ARGS`` on this checkout's package, in a fresh process."""
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])
    )
    return subprocess.run(
        [sys.executable, "-X", "importtime", *args], capture_output=True, text=True, env=env, timeout=120
    )


def imported(stderr: str) -> set[str]:
    """The top-level names of the modules ``-X importtime`` lists (``import time: self | total | name``)."""
    return {line.rsplit("|", 1)[1].strip() for line in stderr.splitlines() if line.startswith("import time:")}


def message(stderr: str) -> str:
    return "\n".join(line for line in stderr.splitlines() if not line.startswith("import time:"))


@pytest.mark.parametrize(
    "args, code, shown",
    [
        (["--help"], 0, "usage: levelk-sumo"),
        (["train-level", "--help"], 0, "usage: levelk-sumo train-level"),
        (["evaluate-level"], 2, "the following arguments are required: --level"),
        (["no-such-command"], 2, "invalid choice: 'no-such-command'"),
    ],
)
def test_help_and_argument_errors_import_no_heavy_module(args, code, shown):
    run = run_python("-m", "levelk_sumo.cli", *args)
    assert run.returncode == code, run.stderr[-2000:]
    text = run.stdout if code == 0 else message(run.stderr)
    assert shown in text and "usage: levelk-sumo" in text
    modules = imported(run.stderr)
    assert "levelk_sumo.cli.app" in modules  # the listing is the real one
    assert [m for m in HEAVY if m in modules] == []


def test_building_the_parser_imports_no_heavy_module():
    run = run_python(
        "-c",
        "import sys, levelk_sumo.cli.app as a; a.build_parser(); "
        f"print([m for m in {HEAVY!r} if m in sys.modules])",
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip() == "[]"


def test_the_agents_package_loads_its_torch_names_on_first_use():
    run = run_python(
        "-c",
        "import sys, levelk_sumo.agents, levelk_sumo.agents.store, levelk_sumo.training; "
        "print('torch' in sys.modules); from levelk_sumo.agents import LevelKDQN; "
        "print('torch' in sys.modules, LevelKDQN.__module__)",
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.split() == ["False", "True", "levelk_sumo.agents.dqn"]


def test_every_public_name_of_the_agents_package_is_importable():
    import levelk_sumo.agents as agents

    assert all(getattr(agents, name) is not None for name in agents.__all__)
    assert set(agents.__all__) <= set(dir(agents))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        agents.nope  # noqa: B018
