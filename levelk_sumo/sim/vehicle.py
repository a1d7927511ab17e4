"""The vehicle record: the scalars of the cars and the road that every kernel reads, declared once.

The step kernel (:data:`~levelk_sumo.sim.physics.STEP_PARAMS_DTYPE`) and the safety kernel
(:data:`~levelk_sumo.sim.safety.SAFETY_PARAMS_DTYPE`) each take one numpy record (an array of shape
(1,): it crosses into numba faster than a namedtuple of scalars) made of :data:`VEHICLE_FIELDS`
followed by the kernel's own fields.  :func:`vehicle_values` gives those fields' values for an env
config on a road, :func:`params_record` builds a record and checks its fields by name.
"""

from __future__ import annotations

import numpy as np

from levelk_sumo.config import EnvConfig, rear_offset
from levelk_sumo.sim.kernels import njit  # numba's, with the first-run compilation notice
from levelk_sumo.sim.road import RoadGeometry

__all__ = ["VEHICLE_FIELDS", "VEHICLE_PARAMS_DTYPE", "lane_index", "params_record", "vehicle_values"]

#: The fields of every kernel's record: the kinematics, the PD law and the IDM clip of every car, its
#: size, the simulation step, and the lanes' grid.
VEHICLE_FIELDS = [
    ("kp", np.float64),  # 1/s^2, PD lateral gain on the offset from the target lane centre
    ("kd", np.float64),  # 1/s, PD lateral gain on vy
    ("max_brake", np.float64),  # m/s^2, IDM outputs are clipped at -max_brake
    ("dt", np.float64),  # s, the simulation step
    ("wheelbase", np.float64),  # m
    ("max_steering", np.float64),  # rad
    ("max_steering_rate", np.float64),  # rad/s
    ("max_heading", np.float64),  # rad
    ("settle_factor", np.float64),  # -, 0 disables the settling bound of the heading
    ("length", np.float64),  # m, car length
    ("width", np.float64),  # m, car width
    ("y_min", np.float64),  # m, lower edge of the road (lane k spans y_min + [k, k + 1) lane_width)
    ("lane_width", np.float64),  # m
    ("rear_offset", np.float64),  # m, the point the cars turn about, behind their centres (0: the centre)
]
VEHICLE_PARAMS_DTYPE = np.dtype(VEHICLE_FIELDS)


def vehicle_values(config: EnvConfig, road: RoadGeometry) -> dict[str, float]:
    """The values of :data:`VEHICLE_FIELDS` for an env config on a road, by field name."""
    veh = config.vehicle
    return {
        "kp": veh.kp_lat,
        "kd": veh.kd_lat,
        "max_brake": veh.max_brake,
        "dt": config.sim_step,
        "wheelbase": veh.wheelbase,
        "max_steering": veh.max_steering,
        "max_steering_rate": veh.max_steering_rate,
        "max_heading": veh.max_lane_change_heading,
        "settle_factor": veh.settle_factor,
        "length": veh.length,
        "width": veh.width,
        "y_min": road.y_min,
        "lane_width": road.lane_width,
        "rear_offset": rear_offset(config),
    }


def params_record(dtype: np.dtype, values: dict[str, float | bool | int], name: str) -> np.ndarray:
    """A record array of shape (1,) of ``dtype`` holding ``values``, which must name every field once
    (TypeError naming the missing and unknown ones; ``name``: the builder, for the message)."""
    names = set(dtype.names)
    if set(values) != names:
        raise TypeError(
            f"{name}: missing {sorted(names - set(values))}, unknown {sorted(set(values) - names)}"
        )
    params = np.zeros(1, dtype=dtype)
    for field, value in values.items():
        params[field] = value
    return params


@njit(cache=True)
def lane_index(y, y_min, lane_width, n_lanes):
    """The lane (0..n_lanes - 1) holding the lateral position ``y`` (m) on lanes of ``lane_width`` (m)
    from ``y_min`` (m) up; a point on a border belongs to the upper lane."""
    lane = int(np.floor((y - y_min) / lane_width))
    return min(max(lane, 0), n_lanes - 1)
