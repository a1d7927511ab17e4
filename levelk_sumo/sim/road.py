"""Road geometry of the merge scenario, read from the SUMO network with sumolib.

Coordinates are SUMO's network coordinates in metres: +x points east along the road,
+y to the left of the driving direction. Lane 0 is the bottom (rightmost) lane.
This module does not import libsumo/traci (only :mod:`levelk_sumo.sumo.bridge` does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REBUILD_HINT = "rebuild it with `make net` (python -m levelk_sumo.sumo.netbuild)"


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
