"""Where a scenario's SUMO files live (``sumo_scenarios/<name>/``)."""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from levelk_sumo.errors import ScenarioError
from levelk_sumo.resources import scenario_root as shipped_scenario_root
from levelk_sumo.sim.road import REBUILD_HINT, RoadGeometry


def xml_root(path: Path, tag: str, error: type[Exception], what: str, hint: str = "") -> ET.Element:
    """The root element of an XML file SUMO will read, checked first (SUMO may crash on less): ``error``
    names ``what`` and ``path`` if the file is not well-formed XML or its root is not ``<tag>``;
    ``hint`` ends the message (e.g. how to rebuild the file)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise error(f"{what} {path} is corrupt ({exc}){hint}") from None
    if root.tag != tag:
        raise error(f"{what} {path} has root <{root.tag}>, expected <{tag}>{hint}")
    return root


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
    return Path(
        os.environ.get("LEVELK_SUMO_SCENARIOS") or shipped_scenario_root()
    )  # env var: another folder of scenarios


def scenario_files(name: str, root: str | Path | None = None) -> ScenarioFiles:
    """Locate scenario ``name``; a missing folder or file names what is missing and how to fix it."""
    base = scenario_root(root) / name
    if not base.is_dir():
        known = (
            sorted(p.name for p in scenario_root(root).glob("*") if p.is_dir())
            if scenario_root(root).is_dir()
            else []
        )
        raise ScenarioError(f"scenario {name!r} not found at {base}; known scenarios: {known or 'none'}")
    sumocfg, net, view = base / f"{name}.sumocfg", base / f"{name}.net.xml", base / f"{name}.view.xml"
    for path in (sumocfg, net):
        if not path.is_file():
            raise ScenarioError(f"scenario file missing: {path}; rebuild the network with `make net`")
    return ScenarioFiles(root=base, sumocfg=sumocfg, net=net, view_settings=view if view.is_file() else None)


def scenario_file_bytes(name: str, root: str | Path | None = None) -> tuple[tuple[str, bytes], ...]:
    """The files of scenario ``name`` under ``root`` (as :func:`scenario_root`), in name order: (name, bytes)."""
    folder = scenario_files(name, root).root
    return tuple((p.name, p.read_bytes()) for p in sorted(folder.iterdir()) if p.is_file())


def scenario_digest(name: str, root: str | Path | None = None, files=None) -> str:
    """sha256 of the files of scenario ``name`` under ``root`` (or of ``files``, :func:`scenario_file_bytes`):
    their names and bytes."""
    digest = hashlib.sha256()
    for file_name, data in files if files is not None else scenario_file_bytes(name, root):
        digest.update(file_name.encode() + b"\0" + data)
    return digest.hexdigest()


def other_scenario(name: str) -> tuple[str, tuple[tuple[str, bytes], ...]] | None:
    """(:func:`scenario_digest`, its files as (name, bytes)) of scenario ``name`` where it comes from another
    folder (``LEVELK_SUMO_SCENARIOS``) with other files than the shipped one: what results depend on
    beyond their config; None for the shipped scenario (or a byte-identical copy)."""
    root = scenario_root()
    if root.resolve() == shipped_scenario_root().resolve():
        return None
    files = scenario_file_bytes(name, root)  # read once: the digest and the files a spec carries
    digest = scenario_digest(name, files=files)
    shipped = shipped_scenario_root() / name
    if shipped.is_dir() and digest == scenario_digest(name, shipped_scenario_root()):
        return None
    return digest, files


def other_scenarios_folder() -> Path | None:
    """The folder of ``LEVELK_SUMO_SCENARIOS`` if a shipped scenario there has other files (or is missing);
    None when the scenarios are the shipped ones."""
    root = scenario_root()
    if root.resolve() == shipped_scenario_root().resolve():
        return None
    for folder in sorted(p for p in shipped_scenario_root().iterdir() if p.is_dir()):
        if not (root / folder.name).is_dir() or other_scenario(folder.name) is not None:
            return root
    return None


def write_scenario(name: str, files: tuple[tuple[str, bytes], ...], root: str | Path) -> Path:
    """Write a scenario's files (as :func:`other_scenario` carries them) to ``root/name``; returns ``root``."""
    folder = Path(root) / name
    folder.mkdir(parents=True, exist_ok=True)
    for file_name, data in files:
        (folder / file_name).write_bytes(data)
    return Path(root)


def load_road_geometry(net_file: str | Path, edge_id: str = "road") -> RoadGeometry:
    """Read the straight road ``edge_id`` from a SUMO ``.net.xml`` with sumolib.

    The lanes must be straight, parallel to +x, of equal width and ordered bottom to top.
    Raises :class:`ScenarioError` (naming the file and how to rebuild it) when the
    file is missing, unreadable, lacks the edge or is not such a road.
    """
    path = Path(net_file)
    if not path.is_file():
        raise ScenarioError(f"SUMO network {path} not found; {REBUILD_HINT}")
    try:
        import sumolib

        net = sumolib.net.readNet(str(path))
    except Exception as exc:  # noqa: BLE001 - sumolib raises assorted XML/parse errors
        raise ScenarioError(f"cannot read SUMO network {path} ({exc}); {REBUILD_HINT}") from exc
    if not net.hasEdge(edge_id):
        raise ScenarioError(f"SUMO network {path} has no edge '{edge_id}'; {REBUILD_HINT}")
    lanes = net.getEdge(edge_id).getLanes()
    if not lanes:
        raise ScenarioError(f"edge '{edge_id}' of {path} has no lanes; {REBUILD_HINT}")

    centres: list[float] = []
    widths: list[float] = []
    x_min, x_max = -np.inf, np.inf
    for lane in sorted(lanes, key=lambda ln: ln.getIndex()):
        shape = np.asarray(lane.getShape(), dtype=float)[:, :2]
        if shape.shape[0] < 2 or np.ptp(shape[:, 1]) > 1e-6 or shape[-1, 0] <= shape[0, 0]:
            raise ScenarioError(
                f"lane {lane.getID()} of {path} is not straight along +x (shape {shape.tolist()}); {REBUILD_HINT}"
            )
        centres.append(float(shape[0, 1]))
        widths.append(float(lane.getWidth()))
        x_min = max(x_min, float(shape[0, 0]))
        x_max = min(x_max, float(shape[-1, 0]))
    if max(widths) - min(widths) > 1e-6:
        raise ScenarioError(f"lanes of edge '{edge_id}' in {path} have unequal widths {widths}")
    if any(b <= a for a, b in zip(centres, centres[1:])):
        raise ScenarioError(f"lanes of edge '{edge_id}' in {path} are not ordered bottom to top: {centres}")
    return RoadGeometry(
        edge_id=edge_id,
        x_min=x_min,
        x_max=x_max,
        lane_width=widths[0],
        lane_centres_y=tuple(centres),
    )
