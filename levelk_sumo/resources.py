"""Where the shipped files are: the SUMO scenarios, the trained policies, the training configs.

Installed from a wheel they are package data (``levelk_sumo/_data/...``, read through
:mod:`importlib.resources`); in a checkout they are the repository's own folders
(``sumo_scenarios/``, ``experiments/curriculum/policies/``, ``configs/``).  Outputs never go here:
commands write under the current directory or ``--out``.

An experiment is a folder ``experiments/<name>/`` of a checkout: its config, its recorded commands
(``commands.yaml``), its policy stores (``policies/``) and its results (``results/``).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

CHECKOUT = Path(__file__).resolve().parent.parent  # the repository root, when run from a checkout

EXPERIMENTS = "experiments"  # the experiments' folder of a checkout
SHIPPED_EXPERIMENT = "curriculum"  # the experiment whose policies the package ships

# package-data name -> the repository folder it is built from (pyproject.toml maps one to the other)
DATA_FOLDERS = {
    "scenarios": "sumo_scenarios",
    "policies": f"{EXPERIMENTS}/{SHIPPED_EXPERIMENT}/policies",
    "configs": "configs",
}


def data_folder(name: str) -> Path:
    """The folder of shipped data ``name`` (one of ``DATA_FOLDERS``)."""
    if name not in DATA_FOLDERS:
        raise KeyError(f"unknown data folder {name!r}; known: {sorted(DATA_FOLDERS)}")
    checkout = CHECKOUT / DATA_FOLDERS[name]
    if (CHECKOUT / "pyproject.toml").is_file() and checkout.is_dir():
        return checkout
    installed = resources.files("levelk_sumo") / "_data" / name  # the wheel's package data
    return Path(str(installed)) if installed.is_dir() else checkout


def scenario_root() -> Path:
    return data_folder("scenarios")


def shipped_policies() -> Path:
    """The shipped policy store."""
    return data_folder("policies")


def experiment_dir(name: str, root: Path = CHECKOUT) -> Path:
    """The folder of experiment ``name`` in the checkout ``root``."""
    return root / EXPERIMENTS / name


def experiment_of(path, root: Path = CHECKOUT) -> Path | None:
    """The experiment folder (``experiments/<name>``) that holds ``path``, or None outside every one."""
    inside = relative_to_checkout(path, root / EXPERIMENTS)
    if inside is None or inside in ("", "."):
        return None
    return root / EXPERIMENTS / inside.split("/", 1)[0]


def train_configs() -> Path:
    """``configs/train/``: the YAML settings of each level's shipped training run."""
    return data_folder("configs") / "train"


def relative_to_checkout(path, root: Path = CHECKOUT) -> str | None:
    """``path`` relative to the repository ``root`` (posix), or None when it lies outside."""
    path, root = Path(path).resolve(), Path(root).resolve()
    return path.relative_to(root).as_posix() if path.is_relative_to(root) else None


def shown_path(path) -> str:
    """``path`` as the pages name it: relative to the repository (posix) when it is inside it."""
    return relative_to_checkout(path) or Path(path).resolve().as_posix()


def in_checkout() -> bool:
    """True when the package runs from the repository (not from an installed wheel)."""
    return (CHECKOUT / "pyproject.toml").is_file() and (CHECKOUT / "levelk_sumo").is_dir()
