"""Road geometry read from the built merge network, and the network builder."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from levelk_sumo.errors import ScenarioError, SumoNotFoundError
from levelk_sumo.sim.road import RoadGeometry
from levelk_sumo.sumo.netbuild import SOURCES, build_net, find_sumo_tool
from levelk_sumo.sumo.scenarios import load_road_geometry

MERGE_DIR = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "merge"
NET = MERGE_DIR / "merge.net.xml"


@pytest.fixture(scope="module")
def road() -> RoadGeometry:
    return load_road_geometry(NET)


def test_built_net_geometry(road: RoadGeometry) -> None:
    assert road.edge_id == "road"
    assert road.n_lanes == 2
    assert road.lane_width == pytest.approx(3.0)
    assert road.lane_centres_y == pytest.approx((1.5, 4.5))
    assert (road.x_min, road.x_max) == pytest.approx((0.0, 1000.0))
    assert (road.y_min, road.y_max) == pytest.approx((0.0, 6.0))
    assert road.length == pytest.approx(1000.0)


def test_lane_of_and_centre_of(road: RoadGeometry) -> None:
    y = np.array([-2.0, 0.0, 1.5, 2.99, 3.0, 4.4, 6.0, 9.0])
    assert road.lane_of(y).tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    assert road.lane_of(y).dtype.kind == "i"
    assert road.centre_of(np.array([0, 1, 1, 0])).tolist() == [1.5, 4.5, 4.5, 1.5]
    assert road.centre_of(np.array([-3, 7])).tolist() == [1.5, 4.5]  # clipped
    assert np.array_equal(road.centre_of(road.lane_of(y)), np.where(y < 3.0, 1.5, 4.5))


def test_missing_net_names_file_and_fix(tmp_path: Path) -> None:
    missing = tmp_path / "nope.net.xml"
    with pytest.raises(ScenarioError, match="make net") as info:
        load_road_geometry(missing)
    assert str(missing) in str(info.value)


def test_broken_net(tmp_path: Path) -> None:
    broken = tmp_path / "broken.net.xml"
    broken.write_text("<net><edge id='road'")
    with pytest.raises(ScenarioError, match="make net"):
        load_road_geometry(broken)
    with pytest.raises(ScenarioError, match="no edge 'ramp'"):
        load_road_geometry(NET, edge_id="ramp")


def test_builder_reproduces_committed_net(tmp_path: Path) -> None:
    for name in SOURCES:
        shutil.copy(MERGE_DIR / name, tmp_path / name)
    built = build_net(tmp_path)
    assert load_road_geometry(built) == load_road_geometry(NET)


def test_builder_missing_netconvert(tmp_path: Path) -> None:
    for name in SOURCES:
        shutil.copy(MERGE_DIR / name, tmp_path / name)
    with pytest.raises(SumoNotFoundError, match="netconvert.*pip install eclipse-sumo"):
        build_net(tmp_path, netconvert=tmp_path / "no-netconvert")
    with pytest.raises(SumoNotFoundError, match="no-such-sumo-tool"):
        find_sumo_tool("no-such-sumo-tool")
    with pytest.raises(ScenarioError, match="merge.nod.xml"):
        build_net(tmp_path / "empty")
