"""Who moves the background traffic, as a strategy of the env (``env.traffic``, docs/traffic.md).

The env (:class:`levelk_sumo.envs.merge_env.LevelKMergeEnv`) owns the scene (car states, drivers,
the project's kernel step, outcomes) and the SUMO bridge; a traffic owns what differs between
the two ways of running it: which cars SUMO drives, how SUMO is started, filled at reset and
stepped, the contacts only SUMO reports, and SUMO's side of a restored moment.

* :class:`PaperTraffic` (``traffic: paper``, the paper's model): the project moves every car.
  SUMO moves none, so it follows the scene only once something reads it (``sumo_sync="on_demand"``):
  :meth:`PaperTraffic.sync` then inserts every car at its pose; a window or ``sumo_sync="always"``
  makes it follow from the start.
* :class:`SumoTraffic` (``traffic: sumo``): SUMO drives the level-0 background cars with its own
  models (each car's Table I draw as its vehicle type); the project places the ego and the learned
  cars (and the ghosts of their partial intrusions) with moveToXY, SUMO steps, and every car's
  pose, speed and lane are read back.  SUMO restarts every episode with that episode's types.

A traffic holds a reference to its env and reads and writes the env's per-episode arrays (they
are the env's snapshot); it holds only what no snapshot needs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from levelk_sumo.envs.population import STATIC
from levelk_sumo.errors import ConfigError
from levelk_sumo.sim.collision import collisions_with
from levelk_sumo.sim.intrusion import ghost_boxes
from levelk_sumo.sim.spawn import EGO, FIRST_BACKGROUND
from levelk_sumo.sumo import traffic as sumo_vtypes

NO_PAIRS = np.empty((0, 2), dtype=np.int64)
#: Digits of SUMO's saved states under traffic: sumo (SUMO's cars continue from them; paper: 6).
SUMO_STATE_PRECISION = 12


def load_sumo_state(bridge, sumo_state: str | Path, ids: list[str]) -> None:
    """Load a SUMO state file saved with the scene of ``ids`` (ConfigError if it holds other cars)."""
    bridge.load_state(sumo_state)
    if list(bridge.ids) != ids:
        raise ConfigError(f"SUMO state {sumo_state} holds other cars than the snapshot")


class PaperTraffic:
    """``traffic: paper``: the project moves every car; SUMO follows the scene once something reads it
    (from the start with ``follow_from_start``: a window, ``sumo_sync="always"``)."""

    #: The project's kinematics alone replay an episode (the unavoidable-at-spawn check, play-outs).
    replayable = True
    #: Spawn clearance is measured in the rotated footprint only (not in SUMO's lane box).
    spawn_in_lane_box = False
    #: Does SUMO take a step at reset (so a moment saved then has a SUMO state)?
    sumo_steps_at_reset = False

    def __init__(self, env, follow_from_start: bool):
        self.env = env
        self.follow_from_start = follow_from_start
        self.follows = follow_from_start  # does SUMO follow the scene step by step (env.sumo_follows)?
        self.inserting = True  # SUMO inserts the cars at its next step (none taken since)

    def bridge_options(self) -> dict[str, Any]:
        """Options of :class:`~levelk_sumo.sumo.bridge.SumoBridge` beyond the scenario's."""
        return {}

    def reuse_sumo(self, sumo_seed: int, reseed: bool) -> None:
        """A new episode in the running SUMO: reloaded with ``sumo_seed`` if reseeded, else emptied."""
        if reseed:
            self.env._bridge.reload(sumo_seed)
        else:
            self.env._bridge.clear()

    def sumo_drives(self, level0_background: np.ndarray) -> np.ndarray:
        """Which cars SUMO drives (bool per car): none."""
        return np.zeros_like(level0_background)

    def insert_cars(self) -> None:
        """At reset: the episode's cars into SUMO, if it follows the scene."""
        self.inserting = True
        if self.follows:
            self._add_cars()

    def _add_cars(self) -> None:
        """Every car added to SUMO at its pose (SUMO inserts them at its next step)."""
        env = self.env
        types = ["ego", "blocked"] + ["car"] * (len(env.ids) - FIRST_BACKGROUND)
        env._bridge.add_vehicles(env.ids, types, env.lanes)
        self._push_poses()

    def _push_poses(self) -> None:
        s = self.env.state
        self.env._bridge.set_poses(s.x, s.y, s.heading, s.speed, self.env.lanes)

    def after_kernel_step(self, ego_collided: bool) -> tuple[bool, np.ndarray]:
        """After the project's 0.1 s step: SUMO, if it follows, gets every pose and steps.  Returns
        whether the ego collided (the kernel's footprint check) and the pairs SUMO reports: none."""
        if self.follows:
            self._push_poses()
            self.env._bridge.step()
        self.inserting = False
        return ego_collided, NO_PAIRS

    def hold_wrecks(self, cars: np.ndarray) -> None:
        """Nothing: the kernel halts the wrecks ``cars`` (the env stops moving them)."""

    def sync(self) -> None:
        """Bring SUMO up to date with this moment's scene and keep it in step from now on: start SUMO
        if need be and insert every car at its pose, as SUMO would hold them had it followed every
        step (idempotent).  If SUMO cannot start, the env goes on without it."""
        env = self.env
        if self.follows and env._bridge is not None:
            return
        try:
            if env._bridge is None:
                env._ensure_bridge(env._sumo_seed, reseed=False)
            else:
                env._bridge.clear()
            self._add_cars()
            if not self.inserting:  # SUMO would have taken a step since the cars went in
                env._bridge.step()
        except BaseException:
            if env._bridge is not None:
                env._bridge.close()
                env._bridge = None
            raise
        self.follows = True

    def add_info(self, info: dict[str, Any]) -> None:
        """Nothing of SUMO's in paper traffic's ``info``."""

    def restores_by_replay(self, snap: dict[str, Any]) -> bool:
        """A saved moment is restored from its arrays (and SUMO's state, if saved)."""
        return False

    def restore_sumo(self, sumo_state: str | Path | None) -> None:
        """SUMO's side of a restored moment: its saved state (SUMO then follows from here on), or
        else, if SUMO follows, every car re-added at the snapshot's pose."""
        env = self.env
        if sumo_state is not None:  # someone reads SUMO: it follows the scene from here on
            if env._bridge is None:
                env._ensure_bridge(env._sumo_seed, reseed=False)
            self.follows = True
            load_sumo_state(env._bridge, sumo_state, env.ids)
            self.inserting = False
        else:
            self.inserting = True
            if self.follows:
                env._bridge.clear()
                self._add_cars()

    def close(self) -> None:
        """SUMO closed: a later episode starts it again only if something reads it."""
        self.follows = self.follow_from_start


class SumoTraffic:
    """``traffic: sumo``: SUMO drives the level-0 background cars and holds the blocked car; the
    project moves the others (the ego, learned cars) and places them in SUMO."""

    replayable = False  # SUMO's own cars cannot be replayed without SUMO
    spawn_in_lane_box = True
    sumo_steps_at_reset = True  # every car is inserted by one SUMO step at reset
    follows = True

    def __init__(self, env):
        self.env = env
        self.template = sumo_vtypes.template_attributes(env.files.root / f"{env.config.scenario}.rou.xml")
        self.external_index = np.empty(0, dtype=np.int64)  # the cars the project places
        self.ghost_owners = np.empty(0, dtype=np.int64)  # the cars whose intrusions a ghost covers

    def bridge_options(self) -> dict[str, Any]:
        """The sublane model, SUMO's collision detection, states precise enough to continue from."""
        return {
            "lateral_resolution": self.env.config.sumo.lateral_resolution,
            "collisions": True,
            "state_precision": SUMO_STATE_PRECISION,
            "lane_box": True,
        }

    def reuse_sumo(self, sumo_seed: int, reseed: bool) -> None:
        """Nothing: SUMO restarts with the episode's vehicle types in :meth:`insert_cars`."""

    def sumo_drives(self, level0_background: np.ndarray) -> np.ndarray:
        """Which cars SUMO drives (bool per car): the level-0 background cars."""
        return level0_background

    def insert_cars(self) -> None:
        """At reset: a fresh SUMO run with this episode's vehicle types (:meth:`_insert`)."""
        self._insert(self.env._sumo_seed)

    def _episode_vtypes(self) -> list[tuple[str, dict[str, str]]]:
        """Each SUMO-driven car's own vehicle type: the template with its Table I draw."""
        env = self.env
        cars = np.flatnonzero(env.sumo_driven)
        return sumo_vtypes.car_vtypes(
            [env.ids[k] for k in cars],
            env.idm.take(cars),
            env.cooperation[cars],
            env.config.vehicle.max_brake,
            self.template,
        )

    def _insert(self, sumo_seed: int) -> None:
        """A fresh SUMO run with this episode's vehicle types; every car inserted at its pose (one
        SUMO step, the project's clock standing), the blocked car and wrecks held, the state read back."""
        env = self.env
        cfg = env.config
        bridge = env._bridge
        bridge.reload(sumo_seed, vtypes=self._episode_vtypes())
        control = np.where(env.sumo_driven, "sumo", "external").astype(object)
        control[env.driver == STATIC] = "held"
        types = ["ego", "blocked"] + [
            sumo_vtypes.type_id_of(vid) if d else "car"
            for vid, d in zip(env.ids[FIRST_BACKGROUND:], env.sumo_driven[FIRST_BACKGROUND:])
        ]
        modes = sumo_vtypes.lane_change_modes(
            env.merging_role & ~env.keeps_lane,
            env.lanes,
            cfg.scene.merging_lane,
            cfg.mobil.lanes_keep_roles,
        )
        bridge.add_vehicles(
            env.ids, types, env.lanes, env.state.vx, control=list(control), lane_change_modes=modes
        )
        self.external_index = np.flatnonzero(env.external)
        self.ghost_owners = (
            np.flatnonzero(env.external)
            if cfg.sumo.partial_intrusions == "ghost"
            else np.empty(0, dtype=np.int64)
        )
        bridge.add_ghosts(self.ghost_owners)
        s = env.state
        external = env.external
        placed_by_sumo = ~external
        bridge.set_poses_of(
            np.flatnonzero(external),
            s.x[external],
            s.y[external],
            s.heading[external],
            s.speed[external],
            env.lanes[external],
        )
        bridge.set_poses_of(
            np.flatnonzero(placed_by_sumo),
            s.x[placed_by_sumo],
            s.y[placed_by_sumo],
            s.heading[placed_by_sumo],
            None,
            env.lanes[placed_by_sumo],
        )
        self._place_ghosts()
        bridge.step()
        bridge.hold(np.flatnonzero((env.driver == STATIC) | (env.wrecked & env.sumo_driven)))
        self._read_back()

    def _place_ghosts(self) -> None:
        """Each external car's ghost covers the part of its body inside a neighbouring lane (parked if none)."""
        owners = self.ghost_owners
        if not len(owners):
            return
        env = self.env
        s, veh = env.state, env.config.vehicle
        active, into, x_rear, x_front, y_low, y_high = ghost_boxes(
            s.x[owners],
            s.y[owners],
            s.heading[owners],
            env.lanes[owners],
            veh.length,
            veh.width,
            env._lane_low,
            env._lane_high,
        )
        env._bridge.place_ghosts(active, into, x_rear, x_front, y_low, y_high, s.vx[owners])

    def _read_back(self) -> None:
        """Every car's pose, speed and lane as SUMO has them after its step."""
        env = self.env
        st = env._bridge.read_state()
        s = env.state
        lanes = st["lane"]
        sumo = env.sumo_driven | (env.driver == STATIC)
        if (lanes >= 0).all():  # every car on the road (the usual case)
            s.x[:], s.y[:], s.heading[:] = st["x"], st["y"], st["heading"]
            env.lanes = lanes
        else:  # a car off SUMO's road keeps the project's pose
            seen = lanes >= 0
            s.x[seen], s.y[seen], s.heading[seen] = st["x"][seen], st["y"][seen], st["heading"][seen]
            env.lanes = np.where(seen, lanes, env.lanes)
            sumo &= seen
        # SUMO's speed is along the lane, its angle the direction of motion: the lateral speed is
        # speed x tan(angle); in SUMO's model the body stays a box along the lane (heading 0)
        speed = st["speed"][sumo]
        s.vx[sumo] = speed
        s.vy[sumo] = speed * np.tan(s.heading[sumo])
        s.heading[sumo] = 0.0
        s.steering[sumo] = 0.0
        env.target_lanes[sumo] = env.lanes[sumo]

    def after_kernel_step(self, ego_collided: bool) -> tuple[bool, np.ndarray]:
        """After the project's 0.1 s step of the external cars: they are placed in SUMO, SUMO moves its
        own, and everything is read back.  Returns whether the ego collided (its footprint on the
        read-back poses, or with the ``footprint_or_sumo`` geometry SUMO's report) and the pairs of
        other cars SUMO reports in contact (kept for the cross-check too)."""
        env = self.env
        s = env.state
        ext = self.external_index
        env._bridge.set_poses_of(
            ext, s.x[ext], s.y[ext], s.heading[ext], np.hypot(s.vx[ext], s.vy[ext]), env.lanes[ext]
        )
        self._place_ghosts()
        env._bridge.step()
        self._read_back()
        reported = env._bridge.collisions()
        if not len(reported):
            ego_hit, others = False, reported
        else:
            ego_hit = bool((reported == EGO).any())
            others = reported[(reported != EGO).all(axis=1)]
        if env.config.mobil.lanes_keep_roles:  # merging cars that reached the top lane keep it from now on
            watch = np.flatnonzero(env.sumo_driven & env.merging_role & ~env.keeps_lane)
            arrived = watch[env.lanes[watch] != env.config.scene.merging_lane]
            if len(arrived):
                env._bridge.set_lane_change_mode(arrived, sumo_vtypes.KEEP_LANE)
                env.keeps_lane[arrived] = True
        reported = np.sort(others, axis=1)
        env.sumo_reported_ego |= ego_hit
        if len(reported):
            env.sumo_reported_pairs |= {tuple(p) for p in reported.tolist()}
        veh = env.config.vehicle
        collided = collisions_with(EGO, s.x, s.y, s.heading, veh.length, veh.width).size > 0
        if env.config.physics.collision_geometry == "footprint_or_sumo":
            collided = collided or ego_hit
        return collided, reported

    def hold_wrecks(self, cars: np.ndarray) -> None:
        """SUMO holds the wrecks of ``cars`` it drives standing where they are."""
        held = cars[self.env.sumo_driven[cars]]
        if len(held):
            self.env._bridge.hold(held)

    def sync(self) -> None:
        """Nothing: SUMO is in step with the scene from every reset on."""

    def add_info(self, info: dict[str, Any]) -> None:
        """SUMO's own collision reports, a cross-check of the footprints (``info["sumo_cross_check"]``)."""
        info["sumo_cross_check"] = self.env.sumo_cross_check()

    def restores_by_replay(self, snap: dict[str, Any]) -> bool:
        """A saved moment is reached by playing its episode again from the start (SUMO's state files do
        not hold all of SUMO's lane-change state); a snapshot without the episode's start (none is)
        falls back to SUMO's state or to re-inserting the cars (:meth:`restore_sumo`)."""
        return snap.get("episode_start_rng") is not None

    def play_again_to(self, snap: dict[str, Any]) -> np.ndarray:
        """The snapshot's episode played again from its start, to the snapshot's moment; the observation."""
        env = self.env
        listeners, env.sim_step_listeners = env.sim_step_listeners, []
        try:
            env.np_random.bit_generator.state = snap["episode_start_rng"]
            env._episode = int(snap["_episode"]) - 1
            obs, _ = env.reset(options=snap.get("episode_options") or None)
            for action in np.asarray(snap.get("ego_actions", []), dtype=np.int64).tolist():
                obs = env.step(action)[0]
        finally:
            env.sim_step_listeners = listeners
        same = (
            env.ids == list(snap["ids"])
            and abs(env.time - float(snap["time"])) < 1e-9
            and all(
                np.allclose(getattr(env.state, name), snap[f"state_{name}"], atol=1e-6)
                for name in ("x", "y", "vx")
            )
        )
        if not same:
            raise ConfigError(
                "the episode played again from its start does not reach the snapshot's moment "
                "(other background policies than when it was recorded?)"
            )
        return obs

    def restore_sumo(self, sumo_state: str | Path | None) -> None:
        """SUMO's side of a restored moment: a fresh run with the episode's vehicle types, from SUMO's
        saved state if given, else with every car re-inserted at the snapshot's poses and speeds."""
        env = self.env
        seed = env._bridge.seed or 0
        if sumo_state is not None:
            env._bridge.reload(seed, vtypes=self._episode_vtypes())
            load_sumo_state(env._bridge, sumo_state, env.ids)
            self.ghost_owners = env._bridge.ghost_owners
            self.external_index = np.flatnonzero(env.external)
        else:
            self._insert(seed)

    def close(self) -> None:
        """Nothing: SUMO starts again at the next reset."""


def make_traffic(env, follow_from_start: bool) -> PaperTraffic | SumoTraffic:
    """The traffic of ``env.config.traffic``; ``follow_from_start``: SUMO follows a paper-traffic
    scene from the start (a window, ``sumo_sync="always"``)."""
    if env.config.traffic == "sumo":
        return SumoTraffic(env)
    return PaperTraffic(env, follow_from_start)
