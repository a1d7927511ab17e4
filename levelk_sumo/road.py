"""Road geometry of the merge scenario, read from the SUMO network with sumolib.

Coordinates are SUMO's network coordinates in metres: +x points east along the road,
+y to the left of the driving direction. Lane 0 is the bottom (rightmost) lane.
This module does not import libsumo/traci (only :mod:`levelk_sumo.sumo_bridge` does).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from levelk_sumo.errors import ScenarioError

REBUILD_HINT = "rebuild it with `make net` (python -m levelk_sumo.scenario_build)"


@dataclass(frozen=True)
class RoadGeometry:
    """A straight multi-lane road along +x.

    Attributes:
        edge_id: SUMO edge id of the road.
        x_min, x_max: longitudinal extent of the road [m].
        lane_width: width of every lane [m].
        lane_centres_y: y of each lane's centre line [m], indexed by lane (0 = bottom).
    """

    edge_id: str
    x_min: float
    x_max: float
    lane_width: float
    lane_centres_y: tuple[float, ...]

    @property
    def n_lanes(self) -> int:
        """Number of lanes."""
        return len(self.lane_centres_y)

    @property
    def length(self) -> float:
        """Road length x_max - x_min [m]."""
        return self.x_max - self.x_min

    @property
    def y_min(self) -> float:
        """y of the road's bottom border [m]."""
        return self.lane_centres_y[0] - 0.5 * self.lane_width

    @property
    def y_max(self) -> float:
        """y of the road's top border [m]."""
        return self.lane_centres_y[-1] + 0.5 * self.lane_width

    def lane_of(self, y: np.ndarray | float) -> np.ndarray:
        """Lane index (int64) holding each lateral position ``y`` [m], clipped to 0..n_lanes-1.

        A point exactly on a lane border belongs to the upper lane.
        """
        y = np.asarray(y, dtype=float)
        lane = ((y - self.y_min) // self.lane_width).astype(np.int64)
        return np.minimum(np.maximum(lane, 0), self.n_lanes - 1)

    def centre_of(self, lane: np.ndarray | int) -> np.ndarray:
        """Centre-line y [m] of each lane index (clipped to valid lanes)."""
        idx = np.clip(np.asarray(lane, dtype=np.int64), 0, self.n_lanes - 1)
        return np.asarray(self.lane_centres_y, dtype=float)[idx]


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
