"""SUMO driving its own cars (traffic: sumo) through the bridge: their IDM, their reaction to
external cars placed in front of them (also partly, by the ghost), collisions, saved states."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from levelk_sumo.config import EnvConfig, load_config
from levelk_sumo.performance.lateral_resolution import follower_stays_behind
from levelk_sumo.sim.drivers import IdmArrays
from levelk_sumo.sumo import traffic
from levelk_sumo.sumo.bridge import SumoBridge

pytestmark = [pytest.mark.sumo]

REPO = Path(__file__).resolve().parents[2]
CFG = REPO / "sumo_scenarios" / "merge" / "merge.sumocfg"
TEMPLATE = traffic.template_attributes(REPO / "sumo_scenarios" / "merge" / "merge.rou.xml")
L, DT, MAX_BRAKE = 4.0, 0.1, 8.0
#: m/s^2: SUMO's acceleration of a follower against the IDM formula with its own draw (doubles
#: through SUMO's state; measured differences are below 1e-9).
IDM_TOLERANCE = 1e-6


def sumo_bridge(**kw) -> SumoBridge:
    return SumoBridge(
        CFG, lateral_resolution=EnvConfig().sumo.lateral_resolution, collisions=True, lane_box=True, **kw
    )


def idm_row(v_des, time_headway, s_min, a_max, d_cmf, delta) -> IdmArrays:
    return IdmArrays(*(np.array([v]) for v in (v_des, time_headway, s_min, a_max, d_cmf, delta)))


def start_with_cars(sim: SumoBridge, p: IdmArrays, draw: float, cars) -> None:
    """Start SUMO and add ``cars``, rows (id, vehicle type, lane, speed, control), departing now; the car
    SUMO drives keeps its lane and is of its own vehicle type (IDM draw ``p`` and ``draw``; type None)."""
    ids, types, lanes, speeds, control = zip(*cars)
    (own,) = [i for i, c in zip(ids, control) if c == "sumo"]
    sim.start(0)
    sim.reload(0, vtypes=traffic.car_vtypes([own], p, np.array([draw]), MAX_BRAKE, TEMPLATE))
    sim.add_vehicles(
        list(ids),
        [traffic.type_id_of(i) if c == "sumo" else t for i, t, c in zip(ids, types, control)],
        np.array(lanes),
        np.array(speeds),
        control=list(control),
        lane_change_modes=[traffic.KEEP_LANE if c == "sumo" else 0 for c in control],
    )


def place_car(sim: SumoBridge, index: int, x: float, y: float, speed: float | None, lane: int) -> None:
    """Car ``index`` at (x, y), heading along the road, at ``speed`` (None: its own) on ``lane``."""
    speeds = None if speed is None else np.array([speed])
    sim.set_poses_of(np.array([index]), np.array([x]), np.array([y]), np.zeros(1), speeds, np.array([lane]))


def place_ghost(sim: SumoBridge, active: bool, lane: int, x_rear, x_front, y_low, y_high, speed) -> None:
    """The one ghost's box for the next step (:meth:`SumoBridge.place_ghosts`)."""
    sim.place_ghosts(*(np.array([v]) for v in (active, lane, x_rear, x_front, y_low, y_high, speed)))


def idm(v, gap, v_leader, p: IdmArrays) -> float:
    a, b = p.a_max[0], p.d_cmf[0]
    s_star = p.s_min[0] + max(0.0, v * p.time_headway[0] + v * (v - v_leader) / (2 * np.sqrt(a * b)))
    return a * (1 - (v / p.v_des[0]) ** p.delta[0] - (s_star / gap) ** 2)


def test_a_sumo_follower_accelerates_by_the_idm_of_its_own_draw():
    """Every Table I parameter reaches SUMO per car (delta, and 2 sqrt(a b), which SUMO's setAccel
    would leave at the type's values): the follower's acceleration is the textbook IDM of its own
    draw with one Euler step, clipped as SUMO clips (no reversing, emergencyDecel = max_brake)."""
    p = idm_row(v_des=4.3, time_headway=3.7, s_min=1.2, a_max=2.6, d_cmf=1.7, delta=3.6)
    with sumo_bridge() as sim:
        start_with_cars(sim, p, 0.5, [("lead", "car", 1, 3.0, "external"), ("fol", None, 1, 1.0, "sumo")])
        x_lead, v_lead = 118.0, 3.0
        place_car(sim, 1, 100.0, 4.5, None, 1)
        place_car(sim, 0, x_lead, 4.5, v_lead, 1)
        sim.step()
        before = sim.read_state()
        errors, braking = [], 0
        for k in range(250):
            v_lead = 3.0 if k < 30 else 0.0 if k < 150 else 2.0
            x_lead += v_lead * DT
            place_car(sim, 0, x_lead, 4.5, v_lead, 1)
            sim.step()
            after = sim.read_state()
            v = before["speed"][1]
            gap = before["x"][0] - before["x"][1] - L
            expected = max(idm(v, gap, before["speed"][0], p), -v / DT, -MAX_BRAKE)
            errors.append(abs((after["speed"][1] - v) / DT - expected))
            braking += expected < -0.3
            before = after
    assert braking >= 5  # the leader's slow-down made the interaction term count
    assert max(errors) < IDM_TOLERANCE, max(errors)


@pytest.mark.parametrize("depth", [0.3, 0.6, 0.9])
def test_a_sumo_car_brakes_for_an_external_car_reaching_partly_into_its_lane(depth):
    """0.3-0.9 m of the external car's width over the line, its centre still in its own lane:
    SUMO alone drives past (it never registers the car on the follower's lane), the ghost makes
    the follower brake and stay behind."""
    config = load_config(EnvConfig, None, {"traffic": "sumo"})
    assert follower_stays_behind(config, depth, ghost=True)
    assert not follower_stays_behind(config, depth, ghost=False)


def test_a_sumo_car_brakes_for_an_external_car_placed_in_front_of_it():
    p = idm_row(v_des=5.0, time_headway=1.5, s_min=1.5, a_max=3.0, d_cmf=2.0, delta=4.0)

    def follower_speeds(cut_in: bool) -> np.ndarray:
        with sumo_bridge() as sim:
            start_with_cars(sim, p, 1.0, [("ego", "ego", 0, 2.0, "external"), ("fol", None, 1, 4.0, "sumo")])
            place_car(sim, 1, 100.0, 4.5, None, 1)
            speeds, x = [], 118.0
            for k in range(40):
                x += 2.0 * DT
                y = (
                    4.5 if cut_in and k >= 5 else 1.5
                )  # from the bottom lane into the follower's, 14 m ahead of it
                place_car(sim, 0, x, y, 2.0, 1 if y > 3 else 0)
                sim.step()
                speeds.append(sim.read_state()["speed"][1])
        return np.array(speeds)

    free, braked = follower_speeds(False), follower_speeds(True)
    assert braked[-1] < free[-1] - 1.0 and np.min(np.diff(braked)) < -0.1


def test_collisions_are_reported_by_index_and_ghosts_are_left_out(tmp_path):
    p = idm_row(v_des=5.0, time_headway=1.5, s_min=1.5, a_max=3.0, d_cmf=2.0, delta=4.0)
    with sumo_bridge() as sim:
        start_with_cars(
            sim,
            p,
            1.0,
            [("a", "car", 0, 0.0, "external"), ("s", None, 0, 3.0, "sumo"), ("b", "blocked", 1, 0.0, "held")],
        )
        sim.add_ghosts([0])
        assert sim.ids == ("a", "s", "b") and sim.ghost_ids == ("a.ghost",)
        # the external car a stands on top of SUMO's car s: physical contact
        sim.set_poses_of(
            np.array([0, 1, 2]),
            np.array([100.0, 101.0, 200.0]),
            np.array([1.5, 1.5, 4.5]),
            np.zeros(3),
            None,
            np.array([0, 0, 1]),
        )
        place_ghost(sim, True, 1, 98.0, 102.0, 3.0, 3.3, 0.0)
        sim.step()  # the insertion step: cars placed at its end, after SUMO's collision check
        sim.hold([2])
        place_car(sim, 0, 100.0, 1.5, 0.0, 0)
        place_ghost(sim, True, 1, 98.0, 102.0, 3.0, 3.3, 0.0)
        sim.step()
        pairs = sim.collisions()
        assert {tuple(sorted(p)) for p in pairs.tolist()} == {(0, 1)}
        assert sim.read_state()["x"].shape == (3,)  # ghosts are not read back
        # a saved state brings back every car's control and the ghosts
        state = sim.save_state(tmp_path / "s.xml")
        sim.reload(1)
        sim.load_state(state)
        assert (
            sim.ids == ("a", "s", "b") and sim.ghost_ids == ("a.ghost",) and sim.ghost_owners.tolist() == [0]
        )
        for _ in range(20):
            place_car(sim, 0, 100.0, 1.5, 0.0, 0)
            place_ghost(sim, False, 0, 98.0, 102.0, 0.0, 0.1, 0.0)
            sim.step()
        state = sim.read_state()
        assert state["speed"][2] == 0.0 and state["x"][2] == pytest.approx(200.0)  # held
        assert state["speed"][1] > 0.0  # SUMO drives s again after the load
