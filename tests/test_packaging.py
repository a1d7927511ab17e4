"""The wheel: built from a checkout, it carries the scenario, the shipped policies and the training
configs as package data, and installed (not editable) it runs from any directory."""

from __future__ import annotations

import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(out),
            str(REPO),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    (built,) = out.glob("levelk_sumo-*.whl")
    return built


@pytest.mark.slow
def test_the_wheel_holds_the_code_the_scenario_and_the_policies(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    code = {str(p.relative_to(REPO)) for p in (REPO / "levelk_sumo").rglob("*.py")}
    assert code - names == set(), "modules missing from the wheel (list the package in pyproject.toml)"
    data = {
        f"levelk_sumo/_data/scenarios/{p.relative_to(REPO / 'sumo_scenarios')}"
        for p in (REPO / "sumo_scenarios").rglob("*")
        if p.is_file()
    }
    data |= {
        f"levelk_sumo/_data/policies/{p.relative_to(REPO / 'experiments' / 'curriculum' / 'policies')}"
        for p in (REPO / "experiments" / "curriculum" / "policies").rglob("model.zip")
    }
    data |= {
        f"levelk_sumo/_data/configs/{p.relative_to(REPO / 'configs')}"
        for p in (REPO / "configs").rglob("*.yaml")
    }
    assert any("policies/seed0/level1/model.zip" in n for n in data) and any(
        n.endswith("merge.net.xml") for n in data
    )
    assert data - names == set()


@pytest.mark.slow
@pytest.mark.sumo
def test_the_installed_wheel_runs_from_another_directory(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.create(
        env_dir, system_site_packages=True, with_pip=True
    )  # the dependencies from this machine; the package from the wheel
    python = env_dir / "bin" / "python"
    subprocess.run(
        [str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)], check=True
    )
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = subprocess.run(
        [
            str(python),
            "-c",
            "import levelk_sumo, levelk_sumo.resources as r; print(levelk_sumo.__file__); "
            "print(r.scenario_root()); print(r.shipped_policies())",
        ],
        cwd=work,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    assert all(str(env_dir) in line for line in where), (
        where
    )  # the installed copy and its package data, not the checkout
    run = subprocess.run(
        [
            str(env_dir / "bin" / "levelk-sumo"),
            "baseline",
            "--episodes",
            "3",
            "--set",
            "scene.n_cars=[10,10]",
            "--workers",
            "1",
            "--no-progress",
        ],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert "episodes: 3" in run.stdout
    quickstart = (
        "import gymnasium as gym, levelk_sumo\n"
        "env = gym.make('levelk_sumo/Merge-v0', config={'scene': {'n_cars': [10, 10]}})\n"
        "obs, info = env.reset(seed=0)\n"
        "for _ in range(5):\n"
        "    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())\n"
        "env.close()\n"
        "print('ok', obs.shape)\n"
    )
    run = subprocess.run(
        [str(python), "-c", quickstart], cwd=work, capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0 and run.stdout.startswith("ok"), run.stderr
    package = Path(where[0]).parent
    assert not [
        p for p in package.rglob("*") if p.suffix in (".json", ".csv", ".png") and "_data" not in p.parts
    ]


def test_the_installed_wheel_passes_a_newcomers_checks(wheel, tmp_path):
    """From a wheel, outside a checkout: publishing is refused before anything runs and nothing in the
    package changes; claims and plots name the results they miss instead of printing a partial table."""
    env_dir = tmp_path / "venv"
    venv.create(env_dir, system_site_packages=True, with_pip=True)
    python = env_dir / "bin" / "python"
    subprocess.run(
        [str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)], check=True
    )
    work = tmp_path / "elsewhere"
    work.mkdir()
    cli = str(env_dir / "bin" / "levelk-sumo")
    package = Path(
        subprocess.run(
            [str(python), "-c", "import levelk_sumo; print(levelk_sumo.__file__)"],
            cwd=work,
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    ).parent
    before = {
        p: p.read_bytes()
        for p in package.rglob("*")
        if p.is_file() and p.suffix in (".json", ".zip", ".yaml")
    }

    def run(*args):
        return subprocess.run([cli, *args], cwd=work, capture_output=True, text=True, timeout=300)

    published = run("evaluate-level", "--level", "1", "--episodes", "1", "--workers", "1", "--update-readme")
    assert published.returncode == 2 and "run it from a checkout" in published.stderr
    assert "episodes:" not in published.stdout  # refused before any episode ran
    claims = run("claims")
    assert claims.returncode == 2 and "the claims need results that are missing" in claims.stderr
    assert "matrix.json" in claims.stderr
    plots = run("plots")
    assert plots.returncode == 2 and "does not exist" in plots.stderr
    assert run("evaluate", "--workers", "0").returncode == 2  # --workers 0 is an error, not "all cores"
    malformed = run("baseline", "--episodes", "1", "--set", "scene.n_cars=[10,10")
    assert (
        malformed.returncode == 2
        and "scene.n_cars" in malformed.stderr
        and "Traceback" not in malformed.stderr
    )
    after = {
        p: p.read_bytes()
        for p in package.rglob("*")
        if p.is_file() and p.suffix in (".json", ".zip", ".yaml")
    }
    assert after == before  # nothing written into the installed package
    assert not (work / "outputs").exists() or not any((work / "outputs").rglob("*.json"))
