"""The vehicle record (levelk_sumo/sim/vehicle.py): both kernels' parameter records start with its fields and
hold the same values for a config, a record names every field once, and the lane of a lateral position."""

import dataclasses

import numpy as np
import pytest

from levelk_sumo.config import EnvConfig
from levelk_sumo.sim.physics import STEP_PARAMS_DTYPE, step_params
from levelk_sumo.sim.road import RoadGeometry
from levelk_sumo.sim.safety import SAFETY_PARAMS_DTYPE, safety_params
from levelk_sumo.sim.vehicle import VEHICLE_FIELDS, lane_index, params_record, vehicle_values

ROAD = RoadGeometry("road", 0.0, 1000.0, 3.2, (1.6, 4.8))


def test_both_kernels_records_start_with_the_vehicle_fields():
    for dtype in (STEP_PARAMS_DTYPE, SAFETY_PARAMS_DTYPE):
        assert dtype.descr[: len(VEHICLE_FIELDS)] == np.dtype(VEHICLE_FIELDS).descr
        assert len(set(dtype.names)) == len(dtype.names)


def test_the_step_and_the_safety_records_of_a_config_agree_on_every_vehicle_field():
    config = EnvConfig()
    config = dataclasses.replace(
        config, physics=dataclasses.replace(config.physics, reference_point="rear_axle")
    )
    values = vehicle_values(config, ROAD)
    assert list(values) == [name for name, _ in VEHICLE_FIELDS]
    step = step_params(**values, redraw_each_step=True)
    safety = safety_params(config, ROAD)
    for name in values:
        assert step[0][name] == safety[0][name] == values[name], name
    assert values["rear_offset"] == 0.5 * config.vehicle.wheelbase > 0.0
    assert values["y_min"] == 0.0 and values["lane_width"] == 3.2


def test_a_record_names_every_field_once():
    dtype = np.dtype([("a", np.float64), ("b", np.int64)])
    record = params_record(dtype, {"a": 1.5, "b": 2}, "test")
    assert record.shape == (1,) and record[0]["a"] == 1.5 and record[0]["b"] == 2
    with pytest.raises(TypeError, match=r"test: missing \['b'\], unknown \[\]"):
        params_record(dtype, {"a": 1.5}, "test")
    with pytest.raises(TypeError, match=r"unknown \['c'\]"):
        params_record(dtype, {"a": 1.5, "b": 2, "c": 0.0}, "test")


def test_the_lane_of_a_lateral_position():
    # lanes of 3.2 m from y = 0: a border belongs to the upper lane; off the road, the nearest lane
    assert [lane_index(y, 0.0, 3.2, 2) for y in (0.0, 3.1999, 3.2, 6.3, -1.0, 9.0)] == [0, 0, 1, 1, 0, 1]
