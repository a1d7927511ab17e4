"""The SUMO co-simulated Gymnasium env of the merging (and keep-lane) task.

``traffic: paper`` (the default, the paper's model): every 0.1 s step the project computes all
cars' motion (vectorised numpy); SUMO, through :mod:`levelk_sumo.sumo.bridge`, holds the
network, the scene for sumo-gui, and saved states, and moves no car.  So SUMO follows the scene
only once something reads it (``sumo_sync="on_demand"``, the default): a window
(``render_mode="human"``), a recording, a saved SUMO state, or any use of :attr:`bridge`
brings SUMO up to date at that moment and keeps it in step from then on.  Until then the env
runs the project's kernels alone, with the same results to the bit (SUMO changes nothing in
this traffic).  ``sumo_sync="always"`` pushes every pose into SUMO every step (benchmarks).

``traffic: sumo`` (docs/traffic.md): the level-0 background cars are SUMO's own (IDM and SL2015
with each car's Table I draw, the blocked car a SUMO car held standing); the project moves only
the ego and the learned cars and places them with moveToXY, standing an invisible SUMO car in
for any part of them reaching into a neighbouring lane; after each SUMO step every car's pose,
speed and lane are read back in one bulk call and everything the env computes comes from them.

The agent decides every ``decision_period`` steps (0.5 s).  Car index 0 is the ego (the observer
of the returned observation), 1 the blocked car, 2.. the background.  In both traffics
collisions between background cars are detected each step and counted in
``info["background_collisions"]`` (``background_collisions: stop`` halts both cars).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from levelk_sumo.config import EnvConfig, from_dict, identity_dict, to_dict
from levelk_sumo.envs.population import RULE_BASED, BackgroundPolicy, PolicyBank, check_policies, draw_levels
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.rules import car_colours as colours_by_driver
from levelk_sumo.sim.collision import collisions_with, touching_pairs
from levelk_sumo.sim.contacts import contact_cause, count_causes
from levelk_sumo.sim.drivers import IdmArrays, mobil_lane_choice, sample_idm_arrays
from levelk_sumo.sim.dynamics import VehicleArrays
from levelk_sumo.sim.intrusion import ghost_boxes
from levelk_sumo.sim.observation import OBS_BOUND, encode_observations, observation_size
from levelk_sumo.sim.physics import (
    CarArrays,
    DriverArrays,
    advance_scene,
    lane_table,
    new_yield_state,
    step_params,
)
from levelk_sumo.sim.safety import action_masks as predict_action_masks
from levelk_sumo.sim.safety import plan_actions, safety_params
from levelk_sumo.sim.spawn import BLOCKED, EGO, FIRST_BACKGROUND, check_capacity, spawn_scene
from levelk_sumo.sim.vehicle import vehicle_values
from levelk_sumo.sumo import scenarios
from levelk_sumo.sumo import traffic as sumo_traffic
from levelk_sumo.sumo.scenarios import load_road_geometry

N_ACTIONS = 6
NO_PAIRS = np.empty((0, 2), dtype=np.int64)
AGENT = -1  # driver code of the car the env's action drives
STATIC = -2  # driver code of the blocked car
#: Digits of SUMO's saved states under traffic: sumo (SUMO's cars continue from them; paper: 6).
SUMO_STATE_PRECISION = 12
SPAWN_WINDOW = (
    2.0  # s: a collision this early is checked for being unavoidable at spawn (docs/model.md section 12)
)
SPAWN_SEARCH_BUDGET = 2000  # decisions replayed at most by that check
#: When SUMO follows a paper-traffic scene: from the first moment something reads it, or every step.
SUMO_SYNC_MODES = ("on_demand", "always")


def decode_actions(actions: np.ndarray, speeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Action ``a`` in 0..5 -> (desired speed m/s, change-lane flag): ``a = 3 * change + speed_index``."""
    actions = np.asarray(actions, dtype=np.int64)
    return speeds[actions % 3], actions >= 3


class LevelKMergeEnv(gym.Env):
    """Merging (odd levels) or keep-lane (even levels) in a dense jam, co-simulated with SUMO.

    Actions: 6 = {0, 3, 5} m/s desired speed x {stay, change lane}; "stay" tracks the lane
    the ego's centre is in, "change" the lane to its left (towards the top lane; in the top
    lane it stays, as a left lane change in AutomotiveDrivingModels).  Observation: see
    :mod:`levelk_sumo.sim.observation`.  ``info["reward_components"]`` names every reward term;
    ``info["outcome"]`` is the first of "success", "collision" or "timeout" (what evaluations
    count).  With ``task.end_at_success`` (default) a merging episode ends at its success;
    without it (training) it goes on until the ego passes the blocked car, collides or runs
    out of time, so that the passing reward is reachable.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        config: EnvConfig | Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        background_policies: Mapping[int, BackgroundPolicy] | None = None,
        scenario_dir: str | Path | None = None,
        bridge_wrapper: Callable[[Any], Any] | None = None,
        sumo_sync: str = "on_demand",
    ):
        if config is None:
            config = EnvConfig()
        elif isinstance(config, Mapping):
            config = from_dict(EnvConfig, config)
        elif not isinstance(config, EnvConfig):
            raise ConfigError(f"config must be an EnvConfig or a mapping, got {type(config).__name__}")
        self.config = config.validate()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        if sumo_sync not in SUMO_SYNC_MODES:
            raise ConfigError(f"sumo_sync must be one of {list(SUMO_SYNC_MODES)}, got {sumo_sync!r}")
        self.sumo_sync = sumo_sync
        self.files = scenarios.scenario_files(self.config.scenario, scenario_dir)
        self.road = load_road_geometry(self.files.net)
        check_capacity(self.config.scene, self.config.vehicle, self.road)
        self.background_policies: dict[int, BackgroundPolicy] = dict(background_policies or {})
        check_policies(self.config.population, self.background_policies)
        self._policy_bank = PolicyBank(self.background_policies)
        # learned levels trained with the safety layer: their cars act on its mask too
        self.masked_levels = frozenset(
            lv for lv, pol in self.background_policies.items() if getattr(pol, "masked", False)
        )

        self.action_space = gym.spaces.Discrete(N_ACTIONS)
        dim = observation_size(self.config.observation)
        self.observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(dim,), dtype=np.float32)
        self._speeds = np.asarray(self.config.action_speeds, dtype=np.float64)
        self._lane_centres = np.asarray(self.road.lane_centres_y, dtype=np.float64)
        self._lane_low = self._lane_centres - self.road.lane_width / 2
        self._lane_high = self._lane_centres + self.road.lane_width / 2
        physics = self.config.physics
        self._lane_table = lane_table(self._lane_low, self._lane_high, self._lane_centres)
        self._step_params = step_params(
            **vehicle_values(self.config, self.road),
            redraw_each_step=self.config.yield_redraw_each_step,
            guard_steps=int(round(physics.lateral_guard_horizon / self.config.sim_step))
            if physics.lateral_guard
            else 0,
            brake_for_bodies=physics.brake_for_bodies,
        )
        self.sumo_traffic = self.config.traffic == "sumo"
        if self.sumo_traffic:
            self._sumo_template = sumo_traffic.template_attributes(
                self.files.root / f"{self.config.scenario}.rou.xml"
            )
        self._safety_params = safety_params(self.config, self.road)
        self._ego_mask: np.ndarray | None = None  # the mask of the ego's next decision, once computed
        self._spawn: dict[str, Any] | None = (
            None  # the scene before the first decision (unavoidable-at-spawn check)
        )
        self._spawn_decisions = int(
            np.ceil(SPAWN_WINDOW / (self.config.sim_step * self.config.decision_period) - 1e-9)
        )
        self.unavoidable_at_spawn = False
        self._bridge = None
        # SUMO follows the scene: always in SUMO traffic and with a window; in paper traffic from the
        # first read on (see the module docstring)
        self._mirroring = self._always_mirrored = (
            self.sumo_traffic or render_mode == "human" or sumo_sync == "always"
        )
        self._sumo_seed = 0  # the episode's SUMO seed (drawn at every reset, SUMO running or not)
        self._sumo_inserting = (
            True  # paper traffic: SUMO inserts the cars at its next step (none taken since)
        )
        self._bridge_wrapper = bridge_wrapper  # e.g. a recorder of the SUMO calls (benchmarks, replay)
        self._episode = 0
        self.state: VehicleArrays | None = None
        #: Callables ``f()`` run at the end of every 0.1 s step (after SUMO stepped), e.g. a recorder.
        self.sim_step_listeners: list[Callable[[], None]] = []

    # ------------------------------------------------------------------ set-up

    def _ensure_bridge(self, sumo_seed: int, reseed: bool) -> None:
        from levelk_sumo.sumo.bridge import SumoBridge  # the one module that talks to SUMO

        if self._bridge is None:
            options = {}
            if (
                self.sumo_traffic
            ):  # the sublane model, SUMO's collision detection, states precise enough to continue from
                options = {
                    "lateral_resolution": self.config.sumo.lateral_resolution,
                    "collisions": True,
                    "state_precision": SUMO_STATE_PRECISION,
                    "lane_box": True,
                }
            bridge = SumoBridge(
                self.files.sumocfg,
                gui=self.render_mode == "human",
                view_settings=self.files.view_settings,
                **options,
            )
            bridge.start(sumo_seed)
            self._bridge = self._bridge_wrapper(bridge) if self._bridge_wrapper else bridge
        elif self.sumo_traffic:
            pass  # SUMO restarts with the episode's vehicle types in _insert_sumo_traffic
        elif reseed:
            self._bridge.reload(sumo_seed)
        else:
            self._bridge.clear()

    @property
    def bridge(self):
        """The SUMO simulation holding this moment's scene (None before the first reset).  In paper
        traffic, reading it is what starts SUMO following the scene (:meth:`sync_sumo`)."""
        if not self._mirroring and self.state is not None:
            self.sync_sumo()
        return self._bridge

    @property
    def sumo_follows(self) -> bool:
        """Does SUMO follow the scene step by step (SUMO traffic, a window, ``sumo_sync="always"``, or
        since something read it)?"""
        return self._mirroring

    def sync_sumo(self):
        """Bring SUMO up to date with this moment's scene and keep it in step from now on; returns
        the bridge.  Paper traffic: starts SUMO if need be and inserts every car at its pose, as
        SUMO would hold them had it followed every step (idempotent)."""
        if self.state is None:
            raise RuntimeError("call reset() before sync_sumo()")
        if not self._mirroring or self._bridge is None:
            try:
                if self._bridge is None:
                    self._ensure_bridge(self._sumo_seed, reseed=False)
                else:
                    self._bridge.clear()
                self._add_paper_cars()
                if not self._sumo_inserting:  # SUMO would have taken a step since the cars went in
                    self._bridge.step()
            except BaseException:  # SUMO could not start: the env goes on without it, as before
                if self._bridge is not None:
                    self._bridge.close()
                    self._bridge = None
                raise
            self._mirroring = True
        return self._bridge

    def _add_paper_cars(self) -> None:
        """Paper traffic: every car added to SUMO at its pose (SUMO inserts them at its next step)."""
        types = ["ego", "blocked"] + ["car"] * (len(self.ids) - FIRST_BACKGROUND)
        self._bridge.add_vehicles(self.ids, types, self.lanes)
        self._push_poses()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        # where this episode's random stream starts, and the ego's actions: enough to play it again
        self._episode_start_rng = rng.bit_generator.state
        self._episode_options = dict(options) if options else None
        self.ego_actions: list[int] = []
        cfg = self.config
        sumo_seed = self._sumo_seed = int(rng.integers(0, 2**31 - 1))
        if self._mirroring:
            self._ensure_bridge(sumo_seed, reseed=seed is not None)
        options = options or {}
        lo, hi = cfg.scene.n_cars
        n_bg = int(options.get("n_cars", rng.integers(lo, hi + 1)))
        scene = spawn_scene(
            rng,
            n_bg,
            cfg.scene,
            cfg.task,
            cfg.vehicle,
            self.road,
            clearance=cfg.physics.spawn_clearance,
            lane_box=self.sumo_traffic,
        )
        n = len(scene.x)
        self.state = VehicleArrays(
            x=scene.x.copy(),
            y=scene.y.copy(),
            vx=scene.speed * np.cos(scene.heading),
            vy=scene.speed * np.sin(scene.heading),
            heading=scene.heading.copy(),
            steering=np.zeros(n),
        )
        self.lanes = self.road.lane_of(self.state.y)
        self.target_lanes = scene.lanes.copy()
        # drivers: per-car Table I parameters for everyone (used by level-0 cars)
        dp = cfg.driver_params()
        self.idm = sample_idm_arrays(rng, n, {name: getattr(dp, name) for name in IdmArrays.FIELDS})
        self.eta_percept = rng.uniform(*dp.eta_percept, size=n)
        self.cooperation = rng.uniform(*dp.cooperation, size=n)
        self.driver = np.zeros(n, dtype=np.int64)
        self.driver[FIRST_BACKGROUND:] = draw_levels(
            rng, scene.lanes[FIRST_BACKGROUND:], cfg.scene.merging_lane, cfg.population
        )
        self.driver[BLOCKED] = STATIC
        self.driver[EGO] = AGENT if cfg.ego_driver == "agent" else RULE_BASED
        learned = self.driver > RULE_BASED
        agent_like = learned | (self.driver == AGENT)
        ego_idm = cfg.ego_idm
        for name in ("time_headway", "s_min", "a_max", "d_cmf", "delta"):
            getattr(self.idm, name)[agent_like] = getattr(ego_idm, name)
        # agents decide their speed themselves; the IDM under it always brakes for cars cutting in
        self.cooperation[agent_like] = 1.0
        self.eta_percept[agent_like] = ego_idm.intrusion_margin
        # yield state carried between steps: each car's intruder (NO_CAR) and the decision kept for it
        self.yield_intruder, self.yield_kept = new_yield_state(n)
        # lane roles (Algorithm 1): who may start a MOBIL lane change, and towards which lane
        self.merging_role = scene.lanes == cfg.scene.merging_lane
        self.idm.v_des[BLOCKED] = 0.0
        self.wrecked = np.zeros(n, dtype=np.bool_)
        self.background_pairs = np.empty(
            (0, 2), dtype=np.int64
        )  # pairs of non-ego cars that touched this episode
        self.background_contacts: list[
            tuple[int, int, float, str]
        ] = []  # (i, j, time s, cause) of each new pair
        self.contact_causes = count_causes(())
        # SUMO traffic's cross-check: every pair SUMO reported in contact, every pair whose footprints touched
        self.sumo_reported_pairs: set[tuple[int, int]] = set()
        self.footprint_pairs: set[tuple[int, int]] = set()
        self.sumo_reported_ego = False
        self._derive_driver_masks()
        self.keeps_lane = np.zeros(
            n, dtype=np.bool_
        )  # SUMO-driven cars switched to KEEP_LANE (traffic: sumo)

        self.time = 0.0
        self.top_lane_time = 0.0
        self.passed = False
        self.outcome: str | None = None
        self.done = False
        self.decisions = 0
        self.unavoidable_at_spawn = False
        self._ego_mask = None
        self._episode += 1
        self.ids = [f"e{self._episode}_{i}" for i in range(n)]
        self._sumo_inserting = True
        if self.sumo_traffic:
            self._insert_sumo_traffic(sumo_seed, self.state.vx)
        elif self._mirroring:
            self._add_paper_cars()
        if self.render_mode == "human":
            self._bridge.set_colors(self.ids, self.car_colours())
            self._bridge.track(self.ids[EGO])
        self._update_ego_mask()
        return self._observe(), self._info({})

    def _derive_driver_masks(self) -> None:
        self.movable = (self.driver != STATIC) & ~self.wrecked
        self.rule_based = self.driver == RULE_BASED
        # the lateral guard holds learned background cars' lateral moves into a car beside them
        self.guarded = (self.driver > RULE_BASED) & self.config.physics.lateral_guard
        # traffic: sumo: SUMO drives the level-0 background cars and holds the blocked car; the project
        # moves the others (the ego, learned cars) and places them in SUMO
        background = np.arange(len(self.driver)) >= FIRST_BACKGROUND
        self.sumo_driven = (
            (self.rule_based & background)
            if self.sumo_traffic
            else np.zeros(len(self.driver), dtype=np.bool_)
        )
        self.external = (
            ~self.sumo_driven & (self.driver != STATIC) if self.sumo_traffic else self.driver != STATIC
        )
        self.learned_levels = [int(lv) for lv in np.unique(self.driver[self.driver > RULE_BASED])]
        missing = [lv for lv in self.learned_levels if lv not in self.background_policies]
        if missing:
            raise PolicyError(f"cars of level(s) {missing} have no policy; pass background_policies")

    # ------------------------------------------------------------------ dynamics

    def _observe_cars(self, observers: np.ndarray) -> np.ndarray:
        s = self.state
        return encode_observations(
            observers,
            s.x,
            s.y,
            s.vx,
            s.vy,
            s.heading,
            s.steering,
            self.lanes,
            self.target_lanes,
            lane_centres=self._lane_centres,
            lane_width=self.road.lane_width,
            blocked_x=float(s.x[BLOCKED]),
            top_lane=self.config.scene.target_lane,
            max_steering=self.config.vehicle.max_steering,
            params=self.config.observation,
        )

    def _observe(self) -> np.ndarray:
        return self._observe_cars(np.array([EGO]))[0]

    def observe_cars(self, observers: np.ndarray) -> np.ndarray:
        """Observations (M, obs_dim) of any cars, as the ego sees the world."""
        return self._observe_cars(np.asarray(observers))

    def _left_lane(self, lanes: np.ndarray) -> np.ndarray:
        """The lane a "change lane" action targets: one to the left (up), if the road has it."""
        return np.minimum(lanes + 1, self.road.n_lanes - 1)

    def _apply_actions(self, cars: np.ndarray, actions: np.ndarray) -> None:
        v_des, change = decode_actions(actions, self._speeds)
        self.idm.v_des[cars] = v_des
        lanes = self.lanes[cars]
        self.target_lanes[cars] = np.where(change, self._left_lane(lanes), lanes)

    def _decide_background(self) -> None:
        """Level-0 lane choices (MOBIL); all learned cars: one observation batch, one forward pass."""
        cfg = self.config
        s = self.state
        settled = self.rule_based & ~self.sumo_driven & self.movable & (self.target_lanes == self.lanes)
        if cfg.mobil.lanes_keep_roles:  # merging cars still in the blocked lane; keep-lane cars never
            settled &= self.merging_role & (self.lanes == cfg.scene.merging_lane)
        if settled.any():
            m = cfg.mobil
            choice = mobil_lane_choice(
                s.x,
                s.vx,
                self.lanes,
                self.road.n_lanes,
                self.idm,
                cfg.vehicle.length,
                m.politeness,
                m.safe_braking,
                m.advantage_threshold,
                settled,
            )
            self.target_lanes = np.where(settled, choice.target_lane, self.target_lanes)
        if self.learned_levels:
            learned = (self.driver > RULE_BASED) & ~self.wrecked
            if cfg.learned_after_passing == "cruise":
                past = self._past_blocked()
                cruising = np.flatnonzero(learned & past)
                self.idm.v_des[cruising] = cfg.task.desired_speed
                self.target_lanes[cruising] = self.lanes[cruising]
                learned &= ~past
            cars = np.flatnonzero(learned)
            if len(cars):
                masks = None
                if self.masked_levels:
                    masked = np.isin(self.driver[cars], list(self.masked_levels))
                    if masked.any():
                        masks = np.ones((len(cars), N_ACTIONS), dtype=bool)
                        masks[masked] = self.compute_masks(cars[masked])[0]
                self._apply_actions(
                    cars, self._policy_bank.act(self.driver[cars], self._observe_cars(cars), masks)
                )

    def _past_blocked(self) -> np.ndarray:
        """Cars whose rear bumper is ahead of the blocked car's front bumper (bool per car)."""
        length = self.config.vehicle.length
        return self.state.x - length / 2 > self.state.x[BLOCKED] + length / 2

    def _push_poses(self) -> None:
        s = self.state
        self._bridge.set_poses(s.x, s.y, s.heading, s.speed, self.lanes)

    # ------------------------------------------------------------------ traffic: sumo

    def _episode_vtypes(self) -> list[tuple[str, dict[str, str]]]:
        """Each SUMO-driven car's own vehicle type: the template with its Table I draw."""
        cars = np.flatnonzero(self.sumo_driven)
        return sumo_traffic.car_vtypes(
            [self.ids[k] for k in cars],
            self.idm.take(cars),
            self.cooperation[cars],
            self.config.vehicle.max_brake,
            self._sumo_template,
        )

    def _insert_sumo_traffic(self, sumo_seed: int, speeds: np.ndarray) -> None:
        """A fresh SUMO run with this episode's vehicle types; every car inserted at its pose (one
        SUMO step, the project's clock standing), the blocked car and wrecks held, the state read back."""
        cfg = self.config
        bridge = self._bridge
        bridge.reload(sumo_seed, vtypes=self._episode_vtypes())
        control = np.where(self.sumo_driven, "sumo", "external").astype(object)
        control[self.driver == STATIC] = "held"
        types = ["ego", "blocked"] + [
            sumo_traffic.type_id_of(vid) if d else "car"
            for vid, d in zip(self.ids[FIRST_BACKGROUND:], self.sumo_driven[FIRST_BACKGROUND:])
        ]
        modes = sumo_traffic.lane_change_modes(
            self.merging_role & ~self.keeps_lane,
            self.lanes,
            cfg.scene.merging_lane,
            cfg.mobil.lanes_keep_roles,
        )
        bridge.add_vehicles(
            self.ids, types, self.lanes, speeds, control=list(control), lane_change_modes=modes
        )
        self._external_index = np.flatnonzero(self.external)
        self._ghost_owners = (
            np.flatnonzero(self.external)
            if cfg.sumo.partial_intrusions == "ghost"
            else np.empty(0, dtype=np.int64)
        )
        bridge.add_ghosts(self._ghost_owners)
        s = self.state
        placed_by_sumo = ~self.external
        bridge.set_poses_of(
            np.flatnonzero(self.external),
            s.x[self.external],
            s.y[self.external],
            s.heading[self.external],
            s.speed[self.external],
            self.lanes[self.external],
        )
        bridge.set_poses_of(
            np.flatnonzero(placed_by_sumo),
            s.x[placed_by_sumo],
            s.y[placed_by_sumo],
            s.heading[placed_by_sumo],
            None,
            self.lanes[placed_by_sumo],
        )
        self._place_ghosts()
        bridge.step()
        bridge.hold(np.flatnonzero((self.driver == STATIC) | (self.wrecked & self.sumo_driven)))
        self._read_back()

    def _place_ghosts(self) -> None:
        """Each external car's ghost covers the part of its body inside a neighbouring lane (parked if none)."""
        owners = self._ghost_owners
        if not len(owners):
            return
        s, veh = self.state, self.config.vehicle
        active, into, x_rear, x_front, y_low, y_high = ghost_boxes(
            s.x[owners],
            s.y[owners],
            s.heading[owners],
            self.lanes[owners],
            veh.length,
            veh.width,
            self._lane_low,
            self._lane_high,
        )
        self._bridge.place_ghosts(active, into, x_rear, x_front, y_low, y_high, s.vx[owners])

    def _read_back(self) -> None:
        """Every car's pose, speed and lane as SUMO has them after its step (traffic: sumo)."""
        st = self._bridge.read_state()
        s = self.state
        lanes = st["lane"]
        sumo = self.sumo_driven | (self.driver == STATIC)
        if (lanes >= 0).all():  # every car on the road (the usual case)
            s.x[:], s.y[:], s.heading[:] = st["x"], st["y"], st["heading"]
            self.lanes = lanes
        else:  # a car off SUMO's road keeps the project's pose
            seen = lanes >= 0
            s.x[seen], s.y[seen], s.heading[seen] = st["x"][seen], st["y"][seen], st["heading"][seen]
            self.lanes = np.where(seen, lanes, self.lanes)
            sumo &= seen
        # SUMO's speed is along the lane, its angle the direction of motion: the lateral speed is
        # speed x tan(angle); in SUMO's model the body stays a box along the lane (heading 0)
        speed = st["speed"][sumo]
        s.vx[sumo] = speed
        s.vy[sumo] = speed * np.tan(s.heading[sumo])
        s.heading[sumo] = 0.0
        s.steering[sumo] = 0.0
        self.target_lanes[sumo] = self.lanes[sumo]

    def _sumo_sim_step(self) -> tuple[bool, np.ndarray]:
        """traffic: sumo: move the external cars, SUMO moves its own, read everything back.
        Returns whether the ego collided and the pairs of other cars SUMO reports in contact."""
        s = self.state
        ext = self._external_index
        self._bridge.set_poses_of(
            ext, s.x[ext], s.y[ext], s.heading[ext], np.hypot(s.vx[ext], s.vy[ext]), self.lanes[ext]
        )
        self._place_ghosts()
        self._bridge.step()
        self._read_back()
        reported = self._bridge.collisions()
        if not len(reported):
            ego_hit, others = False, reported
        else:
            ego_hit = bool((reported == EGO).any())
            others = reported[(reported != EGO).all(axis=1)]
        if self.config.mobil.lanes_keep_roles:  # merging cars that reached the top lane keep it from now on
            watch = np.flatnonzero(self.sumo_driven & self.merging_role & ~self.keeps_lane)
            arrived = watch[self.lanes[watch] != self.config.scene.merging_lane]
            if len(arrived):
                self._bridge.set_lane_change_mode(arrived, sumo_traffic.KEEP_LANE)
                self.keeps_lane[arrived] = True
        return ego_hit, np.sort(others, axis=1)

    # ------------------------------------------------------------------ collisions between other cars

    def _note_background_collisions(self, reported: np.ndarray, before: tuple[np.ndarray, ...]) -> None:
        """Pairs of non-ego cars touching now (footprints on the current poses, and under the
        ``footprint_or_sumo`` geometry any SUMO reports): counted once per episode, each with its cause
        (:mod:`levelk_sumo.sim.contacts`, from the poses ``before`` the step); with
        ``background_collisions: stop`` both cars halt as wrecks.  SUMO's reports are kept apart too."""
        veh = self.config.vehicle
        s = self.state
        pairs = touching_pairs(s.x, s.y, s.heading, veh.length, veh.width, EGO)
        touching = {tuple(p) for p in pairs.tolist()}
        self.footprint_pairs |= touching
        if len(reported):
            self.sumo_reported_pairs |= {tuple(p) for p in reported.tolist()}
            if self.config.physics.collision_geometry == "footprint_or_sumo":
                pairs = np.concatenate([pairs, reported])
        if not len(pairs):
            return
        known = {tuple(p) for p in self.background_pairs.tolist()}
        new = [p for p in {tuple(p) for p in pairs.tolist()} if p not in known]
        if not new:
            return
        new.sort()
        self.background_pairs = np.concatenate([self.background_pairs, np.array(new, dtype=np.int64)])
        after = (s.x, s.y, s.heading)
        first_step = self.time <= self.config.sim_step + 1e-9
        for i, j in new:
            cause = contact_cause(i, j, before, after, veh.length, veh.width, first_step, (i, j) in touching)
            self.background_contacts.append((i, j, round(self.time, 6), cause))
            self.contact_causes[cause] += 1
        if self.config.background_collisions == "stop":
            cars = np.unique(np.array(new, dtype=np.int64))
            cars = cars[~self.wrecked[cars] & (self.driver[cars] != STATIC)]
            if len(cars):
                self.wrecked[cars] = True
                s.vx[cars] = s.vy[cars] = s.steering[cars] = 0.0
                self.target_lanes[cars] = self.lanes[cars]
                self._derive_driver_masks()
                held = cars[self.sumo_driven[cars]]
                if len(held):
                    self._bridge.hold(held)

    def _advance(self) -> bool:
        """One 0.1 s step of every car's motion (the project's own state only); True if the ego collided."""
        cfg = self.config
        veh = cfg.vehicle
        s = self.state
        # one Bernoulli(c) draw per car and step in either mode (the same stream); with
        # yield_redraw_each_step False the kernel uses a car's draw only when its intruder changes
        yields = self.np_random.random(len(s.x)) < self.cooperation
        # traffic: sumo: the kernel moves the external cars only; SUMO's come from its step
        movable = self.movable & ~self.sumo_driven if self.sumo_traffic else self.movable
        advance_scene(
            CarArrays(s.x, s.y, s.vx, s.vy, s.heading, s.steering, self.lanes, self.target_lanes),
            self.idm.as_tuple(),
            DriverArrays(
                self.eta_percept, movable, yields, self.yield_intruder, self.yield_kept, self.guarded
            ),
            self._lane_table,
            self._step_params,
        )
        self.time += cfg.sim_step
        return collisions_with(EGO, s.x, s.y, s.heading, veh.length, veh.width).size > 0

    def _sim_step(self) -> bool:
        """One 0.1 s step of every car (the project's kernels, then SUMO: under ``traffic: sumo`` SUMO
        moves its own cars and every pose is read back); returns True if the ego collided."""
        s = self.state
        before = (s.x.copy(), s.y.copy(), s.heading.copy())
        collided = self._advance()
        if self.sumo_traffic:
            sumo_hit, reported = self._sumo_sim_step()
            veh = self.config.vehicle
            self.sumo_reported_ego |= sumo_hit
            collided = collisions_with(EGO, s.x, s.y, s.heading, veh.length, veh.width).size > 0
            if self.config.physics.collision_geometry == "footprint_or_sumo":
                collided = collided or sumo_hit
        else:
            if self._mirroring:
                self._push_poses()
                self._bridge.step()
            self._sumo_inserting = False
            reported = NO_PAIRS
        self._note_background_collisions(reported, before)
        for listener in self.sim_step_listeners:
            listener()
        return collided

    # ------------------------------------------------------------------ the safety layer

    def compute_masks(self, cars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(allowed, contacts) of the 6 actions of each of ``cars`` (M,): bool (M, 6), and the step of
        each action's first predicted contact (M, 6; horizon steps + 1 where none), from the
        current state (:mod:`levelk_sumo.sim.safety`, docs/model.md section 12)."""
        s, cars = self.state, np.asarray(cars)
        plans = None
        if (
            self.config.safety.fallback == "keep_plan"
        ):  # every observer has decided once the first decision is past
            plans = (
                plan_actions(self.idm.v_des[cars], self._speeds) if self.time > 0 else np.full(len(cars), -1)
            )
        return predict_action_masks(
            cars,
            s.x,
            s.y,
            s.vx,
            s.vy,
            s.heading,
            s.steering,
            self.lanes,
            self.target_lanes,
            self.movable,
            self.idm.as_tuple(),
            self.eta_percept,
            self._lane_table,
            self._speeds,
            self._safety_params,
            plans,
        )

    @property
    def safety_horizon_steps(self) -> int:
        """0.1 s steps the safety layer predicts over (``safety.horizon``)."""
        return int(self._safety_params[0]["n_steps"])

    def action_masks(self) -> np.ndarray:
        """Which of the 6 actions the safety layer allows the ego now (bool (6,), the sb3-contrib
        convention): those with no predicted contact, or, if none, the least unsafe ones."""
        if self.state is None:
            raise RuntimeError("call reset() before action_masks()")
        if self._ego_mask is None:
            self._ego_mask = self.compute_masks(np.array([EGO]))[0][0]
        return self._ego_mask.copy()

    def _update_ego_mask(self) -> None:
        """Before a decision: forget the last mask, and with ``safety.mode`` mask compute the new one."""
        self._ego_mask = None
        if self.config.safety.mode == "mask":
            self.action_masks()

    # ------------------------------------------------------------------ unavoidable at spawn

    _SPAWN_ARRAYS = ("lanes", "target_lanes", "yield_intruder", "yield_kept")

    def _moving_state(self) -> dict[str, Any]:
        """Copies of everything a decision and its steps change (no SUMO), for replaying them."""
        saved = {name: getattr(self, name).copy() for name in self._SPAWN_ARRAYS}
        saved.update(
            state=self.state.copy(),
            v_des=self.idm.v_des.copy(),
            time=self.time,
            rng=self.np_random.bit_generator.state,
        )
        return saved

    def _set_moving_state(self, saved: dict[str, Any]) -> None:
        for name in self._SPAWN_ARRAYS:
            setattr(self, name, saved[name].copy())
        for name in ("x", "y", "vx", "vy", "heading", "steering"):
            getattr(self.state, name)[:] = getattr(saved["state"], name)
        self.idm.v_des[:] = saved["v_des"]
        self.time = saved["time"]
        self.np_random.bit_generator.state = saved["rng"]

    def _state_key(self) -> bytes:
        """What the next decisions depend on, minus the ego's command (the next action sets it anew)."""
        s = self.state
        others = np.arange(len(s.x)) != EGO
        parts = [
            s.x,
            s.y,
            s.vx,
            s.vy,
            s.heading,
            s.steering,
            self.lanes,
            self.target_lanes[others],
            self.idm.v_des[others],
            self.yield_intruder,
            self.yield_kept,
        ]
        return b"".join(np.ascontiguousarray(part).tobytes() for part in parts)

    def _decide_and_advance(self, action: int, steps: int) -> bool:
        """From a decision point: the ego takes ``action`` (a rule-based ego too), the background decides,
        and up to ``steps`` 0.1 s steps follow (no SUMO); True if the ego collided."""
        self._decide_all(action)
        return any(self._advance() for _ in range(steps))

    def _decide_all(self, action: int) -> None:
        """A decision point without SUMO: the ego takes ``action`` (a rule-based ego too), the background decides."""
        ego = np.array([EGO])
        self._apply_actions(ego, np.array([action]))
        self._decide_background()
        self._apply_actions(ego, np.array([action]))  # a rule-based ego's lane choice is the action's too

    def _some_actions_escape(
        self, start: dict[str, Any], decisions: int, budget: list[int], seen: set
    ) -> bool | None:
        """Does some sequence of ``decisions`` actions from the decision point ``start`` get through them
        without a collision?  None when the search ran out of ``budget`` (decisions replayed)."""
        for action in range(N_ACTIONS):
            if budget[0] <= 0:
                return None
            budget[0] -= 1
            self._set_moving_state(start)
            if self._decide_and_advance(action, self.config.decision_period):
                continue
            if decisions == 1:
                return True
            key = self._state_key()
            if key in seen:  # another action led to the very same scene: searched already
                continue
            seen.add(key)
            found = self._some_actions_escape(self._moving_state(), decisions - 1, budget, seen)
            if found is None or found:
                return found
        return False

    def decision_state(self) -> dict[str, Any]:
        """What the next decision and its steps start from (a copy; no SUMO state): for
        :meth:`play_out`.  Paper traffic only, since SUMO's own cars cannot be replayed without SUMO."""
        if self.state is None:
            raise RuntimeError("call reset() before decision_state()")
        if self.sumo_traffic:
            raise ConfigError(
                "decision_state/play_out replay the project's own kinematics: traffic: sumo cannot be replayed"
            )
        if self.config.background_collisions != "pass":
            raise ConfigError(
                "decision_state/play_out replay no wrecks: they take background_collisions: pass only"
            )
        return self._moving_state()

    def play_out(self, start: dict[str, Any], actions, steps: int) -> tuple[int | None, list[int]]:
        """From ``start`` (:meth:`decision_state`): the ego takes ``actions`` one per decision (the last
        one held), the background deciding as it would, for up to ``steps`` 0.1 s steps (no SUMO).
        Returns the step (1..) of the ego's first contact, or None, and the cars it touches then.
        The env's state is put back afterwards."""
        actions = [int(a) for a in actions] or [0]
        final = self._moving_state()
        veh = self.config.vehicle
        try:
            self._set_moving_state(start)
            for k in range(steps):
                if k % self.config.decision_period == 0:
                    self._decide_all(actions[min(k // self.config.decision_period, len(actions) - 1)])
                if self._advance():
                    s = self.state
                    return k + 1, collisions_with(EGO, s.x, s.y, s.heading, veh.length, veh.width).tolist()
            return None, []
        finally:
            self._set_moving_state(final)

    def _check_unavoidable(self) -> bool:
        """Docs/model.md section 12: a collision in the first ``SPAWN_WINDOW`` s is unavoidable at spawn if
        every sequence of the ego's actions over the decisions of that window collides within it too.  The
        search replays the decisions from the spawn (the same yield draws, the background deciding on each
        replayed scene, no SUMO), only for such an episode, and puts the env's state back afterwards; a
        search over its budget shows nothing (False)."""
        final = self._moving_state()
        try:
            found = self._some_actions_escape(
                self._spawn, self._spawn_decisions, [SPAWN_SEARCH_BUDGET], set()
            )
            return found is False
        finally:
            self._set_moving_state(final)

    def step(self, action):
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if self.done:
            raise RuntimeError(f"the episode ended ({self.outcome}); call reset()")
        cfg = self.config
        task = cfg.task
        try:
            valid = int(action) == action and 0 <= int(action) < N_ACTIONS
        except (TypeError, ValueError):
            valid = False
        if not valid:
            raise ValueError(f"action must be an integer in 0..{N_ACTIONS - 1}, got {action!r}")
        self.ego_actions.append(int(action))
        if self.decisions == 0 and not self.sumo_traffic:  # SUMO's own cars cannot be replayed without SUMO
            self._spawn = self._moving_state()
        if self.driver[EGO] == AGENT:
            self._apply_actions(np.array([EGO]), np.array([int(action)]))
        self._decide_background()
        top = cfg.scene.target_lane
        blocked_front = self.state.x[BLOCKED] + cfg.vehicle.length / 2
        merging = task.task == "merge"
        collided = passed_now = terminated = truncated = False
        for _ in range(cfg.decision_period):
            collided = self._sim_step()
            in_top = self.lanes[EGO] == top
            self.top_lane_time = self.top_lane_time + cfg.sim_step if in_top else 0.0
            if not self.passed and self.state.x[EGO] > blocked_front:
                self.passed = passed_now = True
            # the outcome is the first of these events; it is what evaluations count
            if self.outcome is None:
                if collided:
                    self.outcome = "collision"
                elif merging and self.top_lane_time >= task.success_hold_time - 1e-9:
                    self.outcome = "success"
                elif not merging and self.passed and in_top:
                    self.outcome = "success"
                elif self.time >= task.timeout - 1e-9 and not (merging and in_top):
                    # docs/model.md section 6: a merging ego times out if still in its initial lane at 40 s;
                    # one already in the top lane goes on until it has held it (<= hold time more)
                    self.outcome = "timeout"
            terminated = collided or (self.outcome == "success" and (task.end_at_success or self.passed))
            truncated = not terminated and self.outcome is not None and self.time >= task.timeout - 1e-9
            if terminated or truncated:
                break
        self.done = terminated or truncated
        self.decisions += 1
        if self._spawn is not None:
            if collided and self.time <= SPAWN_WINDOW + 1e-9:
                self.unavoidable_at_spawn = self._check_unavoidable()
            if self.done or self.decisions >= self._spawn_decisions:
                self._spawn = None
        in_top = bool(self.lanes[EGO] == top)
        top_reward = task.top_lane_reward_merge if merging else task.top_lane_reward_keep
        components = {
            "collision": task.collision_reward if collided else 0.0,
            "speed_deviation": -task.speed_deviation_weight
            * abs(float(self.state.speed[EGO]) - task.desired_speed),
            "top_lane": top_reward if in_top else 0.0,
            "passing": task.passing_reward if passed_now else 0.0,
        }
        reward = float(sum(components.values()))
        self._update_ego_mask()
        return self._observe(), reward, terminated, truncated, self._info(components)

    def sumo_cross_check(self) -> dict[str, Any]:
        """SUMO's collision reports of this episode beside the footprint check: the pairs of other cars
        SUMO reported, those whose footprints never touched (``sumo_only``), those whose footprints
        touched but SUMO never reported (``footprint_only``), and whether SUMO reported the ego."""
        sumo, foot = self.sumo_reported_pairs, self.footprint_pairs
        return {
            "pairs": len(sumo),
            "sumo_only": sorted(sumo - foot),
            "footprint_only": sorted(foot - sumo),
            "ego_reported": bool(self.sumo_reported_ego),
        }

    def _info(self, components: dict[str, float]) -> dict[str, Any]:
        info: dict[str, Any] = {
            "reward_components": components,
            "time": self.time,
            "n_cars": len(self.state.x) - FIRST_BACKGROUND,
            "ego_lane": int(self.lanes[EGO]),
            "ego_speed": float(self.state.speed[EGO]),  # m/s
            "outcome": self.outcome,
            "background_collisions": len(self.background_pairs),  # pairs of other cars that touched so far
            "background_contact_causes": dict(self.contact_causes),  # those pairs by cause (sim.contacts)
        }
        if self.sumo_traffic:  # SUMO's own collision reports, a cross-check of the footprints
            info["sumo_cross_check"] = self.sumo_cross_check()
        if self._ego_mask is not None and self.config.safety.mode == "mask":
            info["action_mask"] = (
                self._ego_mask.copy()
            )  # of the next decision (of the final state at the end)
        if self.done:
            info["is_success"] = self.outcome == "success"
            info["unavoidable_at_spawn"] = self.unavoidable_at_spawn
        return info

    # ------------------------------------------------------------------ saved moments

    #: Per-episode arrays of the project's own state (everything SUMO does not hold).
    _SNAPSHOT_ARRAYS = ("lanes", "target_lanes", "eta_percept", "cooperation", "driver", "merging_role")
    _SNAPSHOT_SCALARS = ("time", "top_lane_time", "passed", "outcome", "done", "_episode")
    #: The yield state (see :class:`~levelk_sumo.sim.physics.DriverArrays`); absent from older snapshots.
    _SNAPSHOT_YIELD = ("yield_intruder", "yield_kept")
    #: Wrecks, the background pairs that touched, SUMO-driven cars keeping their lane; absent from older snapshots.
    _SNAPSHOT_TRAFFIC = ("wrecked", "background_pairs", "keeps_lane")

    def snapshot(self) -> dict[str, Any]:
        """The project's state at this moment: car states, driver parameters, who drives which
        car, episode clocks and the RNG state (a plain dict of numpy arrays and scalars).

        Together with SUMO's own saved state it lets an episode continue exactly from here.
        """
        if self.state is None:
            raise RuntimeError("call reset() before snapshot()")
        snap: dict[str, Any] = {
            name: getattr(self, name).copy()
            for name in self._SNAPSHOT_ARRAYS + self._SNAPSHOT_YIELD + self._SNAPSHOT_TRAFFIC
        }
        snap.update({name: getattr(self, name) for name in self._SNAPSHOT_SCALARS})
        for name in ("x", "y", "vx", "vy", "heading", "steering"):
            snap[f"state_{name}"] = getattr(self.state, name).copy()
        for name in IdmArrays.FIELDS:
            snap[f"idm_{name}"] = getattr(self.idm, name).copy()
        snap["ids"] = list(self.ids)
        snap["rng_state"] = self.np_random.bit_generator.state
        snap["episode_start_rng"] = self._episode_start_rng
        snap["episode_options"] = self._episode_options
        snap["ego_actions"] = np.array(self.ego_actions, dtype=np.int64)
        snap["config"] = to_dict(self.config)
        snap["background_contacts"] = [list(c) for c in self.background_contacts]
        snap["sumo_reported_pairs"] = sorted(self.sumo_reported_pairs)
        snap["footprint_pairs"] = sorted(self.footprint_pairs)
        snap["sumo_reported_ego"] = bool(self.sumo_reported_ego)
        return snap

    def restore(self, snap: dict[str, Any], sumo_state: str | Path | None = None) -> np.ndarray:
        """Continue from a :meth:`snapshot` (and, if given, a SUMO state file saved at the same moment).

        Paper traffic: without ``sumo_state`` the cars are re-added to SUMO at the snapshot's poses.
        Traffic: sumo: the episode is played again from its start with the snapshot's random stream
        and ego actions up to the moment, which SUMO's state files cannot replace (they do not hold
        all of SUMO's lane-change state, so SUMO's cars would go on slightly otherwise); a snapshot
        without them (none is) falls back to ``sumo_state``, or to re-inserting the cars.  Returns
        the ego's observation.  The env's config must be the one the snapshot was taken with.
        """
        if identity_dict(snap.get("config") or {}) != identity_dict(self.config):
            raise ConfigError(
                "the snapshot was taken with another env config; build the env from the recording's config"
            )
        if self.sumo_traffic and snap.get("episode_start_rng") is not None:
            return self._play_again_to(snap)
        if self.state is None or (self._mirroring and self._bridge is None):
            self.reset(
                seed=0
            )  # sets up the episode's attributes (and SUMO, if it follows); overwritten below
        self._episode_start_rng = snap.get("episode_start_rng")
        self._episode_options = snap.get("episode_options")
        self.ego_actions = [int(a) for a in snap.get("ego_actions", [])]
        for name in self._SNAPSHOT_ARRAYS:
            setattr(self, name, np.array(snap[name]))
        for name in self._SNAPSHOT_SCALARS:
            setattr(self, name, snap[name])
        intruder, kept = new_yield_state(len(snap["lanes"]))  # older snapshots: no intruder seen yet
        self.yield_intruder = np.array(snap.get("yield_intruder", intruder), dtype=np.int64)
        self.yield_kept = np.array(snap.get("yield_kept", kept), dtype=np.bool_)
        n = len(snap["lanes"])
        self.wrecked = np.array(snap.get("wrecked", np.zeros(n)), dtype=np.bool_)
        self.background_pairs = np.array(
            snap.get("background_pairs", np.empty((0, 2))), dtype=np.int64
        ).reshape(-1, 2)
        self.keeps_lane = np.array(snap.get("keeps_lane", np.zeros(n)), dtype=np.bool_)
        # the contact record (absent from older snapshots: their pairs' causes unknown)
        self.background_contacts = [
            (int(i), int(j), float(t), str(c)) for i, j, t, c in snap.get("background_contacts", [])
        ]
        self.contact_causes = count_causes(c for *_, c in self.background_contacts)
        self.sumo_reported_pairs = {(int(i), int(j)) for i, j in snap.get("sumo_reported_pairs", [])}
        self.footprint_pairs = {(int(i), int(j)) for i, j in snap.get("footprint_pairs", [])}
        self.sumo_reported_ego = bool(snap.get("sumo_reported_ego", False))
        self.state = VehicleArrays(
            *(
                np.array(snap[f"state_{n}"], dtype=np.float64)
                for n in ("x", "y", "vx", "vy", "heading", "steering")
            )
        )
        self.idm = IdmArrays(*(np.array(snap[f"idm_{n}"], dtype=np.float64) for n in IdmArrays.FIELDS))
        self.ids = list(snap["ids"])
        self.np_random.bit_generator.state = snap["rng_state"]
        self._derive_driver_masks()
        self.decisions = int(round(self.time / (self.config.sim_step * self.config.decision_period)))
        self._spawn, self._ego_mask = None, None
        if self.sumo_traffic:
            seed = self._bridge.seed or 0
            if sumo_state is not None:
                self._bridge.reload(seed, vtypes=self._episode_vtypes())
                self._bridge.load_state(sumo_state)
                if list(self._bridge.ids) != self.ids:
                    raise ConfigError(f"SUMO state {sumo_state} holds other cars than the snapshot")
                self._ghost_owners = self._bridge.ghost_owners
                self._external_index = np.flatnonzero(self.external)
            else:  # SUMO's cars start again from the snapshot's poses and speeds
                self._insert_sumo_traffic(seed, self.state.vx)
        elif sumo_state is not None:  # someone reads SUMO: it follows the scene from here on
            if self._bridge is None:
                self._ensure_bridge(self._sumo_seed, reseed=False)
            self._mirroring = True
            self._bridge.load_state(sumo_state)
            if list(self._bridge.ids) != self.ids:
                raise ConfigError(f"SUMO state {sumo_state} holds other cars than the snapshot")
            self._sumo_inserting = False
        else:
            self._sumo_inserting = True
            if self._mirroring:
                self._bridge.clear()
                self._add_paper_cars()
        self._update_ego_mask()
        return self._observe()

    def _play_again_to(self, snap: dict[str, Any]) -> np.ndarray:
        """The snapshot's episode played again from its start, to the snapshot's moment (traffic: sumo)."""
        listeners, self.sim_step_listeners = self.sim_step_listeners, []
        try:
            self.np_random.bit_generator.state = snap["episode_start_rng"]
            self._episode = int(snap["_episode"]) - 1
            obs, _ = self.reset(options=snap.get("episode_options") or None)
            for action in np.asarray(snap.get("ego_actions", []), dtype=np.int64).tolist():
                obs = self.step(action)[0]
        finally:
            self.sim_step_listeners = listeners
        same = (
            self.ids == list(snap["ids"])
            and abs(self.time - float(snap["time"])) < 1e-9
            and all(
                np.allclose(getattr(self.state, name), snap[f"state_{name}"], atol=1e-6)
                for name in ("x", "y", "vx")
            )
        )
        if not same:
            raise ConfigError(
                "the episode played again from its start does not reach the snapshot's moment "
                "(other background policies than when it was recorded?)"
            )
        return obs

    # ------------------------------------------------------------------ rendering & lifecycle

    def car_colours(self) -> np.ndarray:
        """RGBA (n, 4) of each car: ego blue, blocked car black, background by level."""
        return colours_by_driver(self.driver, EGO, BLOCKED)

    def render(self):
        if self.render_mode == "rgb_array":
            from levelk_sumo.sim.render import draw_scene

            s = self.state
            return draw_scene(
                s.x,
                s.y,
                s.heading,
                self.car_colours(),
                self.road,
                self.config.vehicle,
                centre_x=float(s.x[EGO]),
            )
        return None

    def close(self):
        if self._bridge is not None:
            self._bridge.close()
            self._bridge = None
        self._mirroring = (
            self._always_mirrored
        )  # a later episode starts SUMO again only if something reads it
