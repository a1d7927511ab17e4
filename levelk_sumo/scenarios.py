"""Where a scenario's SUMO files live (``sumo_scenarios/<name>/``)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from levelk_sumo.errors import ScenarioError

#: Repository folder of the shipped scenarios; ``LEVELK_SUMO_SCENARIOS`` points elsewhere.
DEFAULT_SCENARIO_ROOT = Path(__file__).resolve().parent.parent / "sumo_scenarios"


@dataclass(frozen=True)
class ScenarioFiles:
    """The files of one scenario: ``<name>.sumocfg``, ``<name>.net.xml`` and ``<name>.view.xml``."""

    root: Path
    sumocfg: Path
    net: Path
    view_settings: Path | None


def scenario_root(override: str | Path | None = None) -> Path:
    if override is not None:
        return Path(override)
    return Path(os.environ.get("LEVELK_SUMO_SCENARIOS", DEFAULT_SCENARIO_ROOT))


def scenario_files(name: str, root: str | Path | None = None) -> ScenarioFiles:
    """Locate scenario ``name``; a missing folder or file names what is missing and how to fix it."""
    base = scenario_root(root) / name
    if not base.is_dir():
        known = sorted(p.name for p in scenario_root(root).glob("*") if p.is_dir()) if scenario_root(root).is_dir() else []
        raise ScenarioError(f"scenario {name!r} not found at {base}; known scenarios: {known or 'none'}")
    sumocfg, net, view = base / f"{name}.sumocfg", base / f"{name}.net.xml", base / f"{name}.view.xml"
    for path in (sumocfg, net):
        if not path.is_file():
            raise ScenarioError(f"scenario file missing: {path}; rebuild the network with `make net`")
    return ScenarioFiles(root=base, sumocfg=sumocfg, net=net, view_settings=view if view.is_file() else None)
