"""A run copies another store's lower levels (the shipped ones) only into the env they were trained in:
the same traffic, road, kinematics, drivers, observation and actions (no SUMO needed)."""

from __future__ import annotations

import re
import shutil

import pytest

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.config import load_config
from levelk_sumo.errors import PolicyError
from levelk_sumo.resources import scenario_root
from levelk_sumo.training.seeds import provide_lower_levels, seed_plan
from levelk_sumo.training.trainer import TrainConfig


def level3_plan(tmp_path, sets):
    config = load_config(TrainConfig, None, {"level": "3", **sets})
    return seed_plan(0, [config], tmp_path / "store", tmp_path / "runs", skip_trained=False)


def copied(plan) -> list[int]:
    return [lv for lv in (1, 2) if PolicyStore(plan.store_dir).has(lv)]


@pytest.mark.parametrize(
    "sets, named",
    [
        ({"env.driver_set": "lineage_headway"}, "driver_set 'lineage_headway' (theirs 'paper')"),
        ({"env.traffic": "sumo"}, "traffic 'sumo' (theirs 'paper')"),
        (
            {"env.physics.reference_point": "rear_axle"},
            "physics.reference_point 'rear_axle' (theirs 'centre')",
        ),
        ({"env.observation.n_slots": "4"}, "observation.n_slots 4 (theirs"),
    ],
)
def test_lower_levels_are_not_copied_into_another_env(tmp_path, sets, named):
    plan = level3_plan(tmp_path, sets)
    with pytest.raises(
        PolicyError,
        match=rf"another env than the shipped levels \(.*{re.escape(named)}.*lower level\(s\) \[1, 2\]",
    ):
        provide_lower_levels(plan, PolicyStore().root.parent, say=lambda _: None)
    assert copied(plan) == []  # refused before anything was copied


def test_lower_levels_are_not_copied_onto_another_road(tmp_path, monkeypatch):
    road = shutil.copytree(scenario_root() / "merge", tmp_path / "roads" / "merge")
    (road / "merge.edg.xml").write_text(
        (road / "merge.edg.xml").read_text().replace('width="3.0"', 'width="3.5"')
    )
    monkeypatch.setenv("LEVELK_SUMO_SCENARIOS", str(tmp_path / "roads"))
    plan = level3_plan(tmp_path, {})
    with pytest.raises(PolicyError, match="the scenario files of LEVELK_SUMO_SCENARIOS"):
        provide_lower_levels(plan, PolicyStore().root.parent, say=lambda _: None)
    assert copied(plan) == []


@pytest.mark.parametrize(
    "sets",
    [
        {"env.scene.n_cars": "[20,30]"},  # the scene: how many cars, not how a lower level drives
        {"env.sumo.lateral_resolution": "0.4"},  # SUMO's settings, unused in paper traffic
    ],
)
def test_lower_levels_are_copied_where_only_what_they_do_not_depend_on_differs(tmp_path, sets, monkeypatch):
    monkeypatch.delenv("LEVELK_SUMO_SCENARIOS", raising=False)
    plan = level3_plan(tmp_path, sets)
    provide_lower_levels(plan, PolicyStore().root.parent, say=lambda _: None)
    assert copied(plan) == [1, 2]
