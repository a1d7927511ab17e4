"""The SUMO co-simulated Gymnasium env of the merging and keep-lane tasks.

:class:`LevelKMergeEnv` is the co-simulation, shaped as HighwayEnv's ``AbstractEnv``: it owns the
scene (every car's state and driver, the project's kernel step, the decisions of the background,
collisions, the safety layer's masks, saved moments) and the SUMO bridge, and leaves to hooks what
differs:

* the task, a small subclass: :class:`MergeEnv` (odd levels) and :class:`KeepLaneEnv` (even levels)
  give the success, the time-out and the top-lane reward (``_succeeded``, ``_may_time_out``,
  ``_top_lane_reward``) under the shared ``_outcome``, ``_rewards``, ``_is_terminated``,
  ``_is_truncated`` and ``_info``.  ``LevelKMergeEnv(config)`` builds the subclass of
  ``config.task.task`` (as ``pathlib.Path`` builds a ``PosixPath``);
* the traffic, a strategy (``env.traffic``, :mod:`levelk_sumo.envs.traffic`):

  ``traffic: paper`` (the default, the paper's model): every 0.1 s step the project computes all
  cars' motion; SUMO holds the network, the scene for sumo-gui and saved states, and moves no car.
  So SUMO follows the scene only once something reads it (``sumo_sync="on_demand"``, the default):
  a window (``render_mode="human"``), a recording, a saved SUMO state, or any use of :attr:`bridge`
  brings SUMO up to date at that moment and keeps it in step from then on.  Until then the env runs
  the project's kernels alone, with the same results to the bit.  ``sumo_sync="always"`` pushes every
  pose into SUMO every step (benchmarks).

  ``traffic: sumo`` (docs/traffic.md): the level-0 background cars are SUMO's own; the project moves
  only the ego and the learned cars and places them with moveToXY; after each SUMO step every car's
  pose, speed and lane are read back and everything the env computes comes from them.

The replays of decisions without SUMO (the unavoidable-at-spawn check, the play-outs of the collision
causes) are in :mod:`levelk_sumo.envs.play_out`.  The agent decides every ``decision_period`` steps
(0.5 s).  Car index 0 is the ego (the observer of the returned observation), 1 the blocked car, 2..
the background.  In both traffics collisions between background cars are detected each step and
counted in ``info["background_collisions"]`` (``background_collisions: stop`` halts both cars).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from levelk_sumo.config import EnvConfig, from_dict, identity_dict, to_dict
from levelk_sumo.envs import play_out as replays
from levelk_sumo.envs.play_out import SPAWN_WINDOW, SpawnCheck
from levelk_sumo.envs.population import (
    AGENT,
    RULE_BASED,
    STATIC,
    BackgroundPolicy,
    PolicyBank,
    check_policies,
    draw_levels,
)
from levelk_sumo.envs.shield import FAILSAFE, EgoShield
from levelk_sumo.envs.traffic import make_traffic
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.rules import car_colours as colours_by_driver
from levelk_sumo.sim.collision import collisions_with, touching_pairs
from levelk_sumo.sim.contacts import contact_cause, count_causes
from levelk_sumo.sim.drivers import IdmArrays, mobil_lane_choice, sample_idm_arrays
from levelk_sumo.sim.dynamics import VehicleArrays
from levelk_sumo.sim.fault import episode_fault, update_relations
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
from levelk_sumo.sumo.scenarios import load_road_geometry

__all__ = [  # besides the env, the names other modules import from here
    "AGENT",
    "N_ACTIONS",
    "SPAWN_WINDOW",
    "STATIC",
    "SUMO_SYNC_MODES",
    "TASK_ENVS",
    "KeepLaneEnv",
    "LevelKMergeEnv",
    "MergeEnv",
    "as_env_config",
    "decode_actions",
]

N_ACTIONS = 6
#: When SUMO follows a paper-traffic scene: from the first moment something reads it, or every step.
SUMO_SYNC_MODES = ("on_demand", "always")


def decode_actions(actions: np.ndarray, speeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Action ``a`` in 0..5 -> (desired speed m/s, change-lane flag): ``a = 3 * change + speed_index``."""
    actions = np.asarray(actions, dtype=np.int64)
    return speeds[actions % 3], actions >= 3


def as_env_config(config: EnvConfig | Mapping[str, Any] | None) -> EnvConfig:
    """An :class:`EnvConfig` from an EnvConfig, a mapping of its fields or None (the defaults)."""
    if config is None:
        return EnvConfig()
    if isinstance(config, Mapping):
        return from_dict(EnvConfig, config)
    if not isinstance(config, EnvConfig):
        raise ConfigError(f"config must be an EnvConfig or a mapping, got {type(config).__name__}")
    return config


class LevelKMergeEnv(gym.Env):
    """Merging (odd levels) or keep-lane (even levels) in a dense jam, co-simulated with SUMO: the
    base of :class:`MergeEnv` and :class:`KeepLaneEnv`, and their factory (``LevelKMergeEnv(config)``
    is the env of ``config.task.task``).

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
    #: The task of the subclass (``config.task.task``).
    task: str | None = None

    def __new__(cls, config: EnvConfig | Mapping[str, Any] | None = None, *args, **kwargs):
        if cls is LevelKMergeEnv:  # the factory: the env of the config's task
            cls = TASK_ENVS[as_env_config(config).validate().task.task]
        return super().__new__(cls)

    def __init__(
        self,
        config: EnvConfig | Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        background_policies: Mapping[int, BackgroundPolicy] | None = None,
        scenario_dir: str | Path | None = None,
        bridge_wrapper: Callable[[Any], Any] | None = None,
        sumo_sync: str = "on_demand",
    ):
        self.config = as_env_config(config).validate()
        if self.config.task.task != self.task:
            raise ConfigError(
                f"{type(self).__name__} is the {self.task!r} task, the config's is {self.config.task.task!r} "
                "(LevelKMergeEnv builds the env of the config's task)"
            )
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
        check_policies(
            self.config.population, self.background_policies, observation_size(self.config.observation)
        )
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
        # who moves the background traffic; SUMO follows the scene always in SUMO traffic and with a
        # window, in paper traffic from the first read on (see the module docstring)
        self.traffic = make_traffic(self, follow_from_start=render_mode == "human" or sumo_sync == "always")
        self._safety_params = safety_params(self.config, self.road)
        self._ego_mask: np.ndarray | None = None  # the mask of the ego's next decision, once computed
        # the fail-safe shield of the ego (safety.mode: shield), and the timing of the collision fault classes
        self._shield = EgoShield(self) if self.config.safety.mode == "shield" else None
        safety = self.config.safety
        self._fault_timing = np.array(
            [
                self.config.sim_step,
                safety.shield_follower_reaction,
                safety.shield_follower_brake,
                self.config.vehicle.max_brake,
                safety.shield_lead_brake,
            ]
        )
        self._spawn_check = SpawnCheck(self)
        self.unavoidable_at_spawn = False
        self._bridge = None
        self._sumo_seed = 0  # the episode's SUMO seed (drawn at every reset, SUMO running or not)
        self._bridge_wrapper = bridge_wrapper  # e.g. a recorder of the SUMO calls (benchmarks, replay)
        self._episode = 0
        self.state: VehicleArrays | None = None
        #: Callables ``f()`` run at the end of every 0.1 s step (after SUMO stepped), e.g. a recorder.
        self.sim_step_listeners: list[Callable[[], None]] = []

    # ------------------------------------------------------------------ the task's hooks

    def _succeeded(self, in_top: bool) -> bool:
        """Has the ego succeeded at this 0.1 s step (``in_top``: it is in the top lane)?"""
        raise NotImplementedError

    def _may_time_out(self, in_top: bool) -> bool:
        """May the episode time out at this step, once its time is up?"""
        raise NotImplementedError

    def _top_lane_reward(self) -> float:
        """The reward of a decision that ends in the top lane."""
        raise NotImplementedError

    # ------------------------------------------------------------------ set-up

    @property
    def sumo_traffic(self) -> bool:
        """Does SUMO drive the level-0 background cars (``traffic: sumo``)?"""
        return self.config.traffic == "sumo"

    def _ensure_bridge(self, sumo_seed: int, reseed: bool) -> None:
        from levelk_sumo.sumo.bridge import SumoBridge  # the one module that talks to SUMO

        if self._bridge is None:
            bridge = SumoBridge(
                self.files.sumocfg,
                gui=self.render_mode == "human",
                view_settings=self.files.view_settings,
                step_length=self.config.sim_step,
                **self.traffic.bridge_options(),
            )
            bridge.start(sumo_seed)
            self._bridge = self._bridge_wrapper(bridge) if self._bridge_wrapper else bridge
        else:
            self.traffic.reuse_sumo(sumo_seed, reseed)

    @property
    def bridge(self):
        """The SUMO simulation holding this moment's scene (None before the first reset).  In paper
        traffic, reading it is what starts SUMO following the scene (:meth:`sync_sumo`)."""
        if not self.traffic.follows and self.state is not None:
            self.sync_sumo()
        return self._bridge

    @property
    def sumo_follows(self) -> bool:
        """Does SUMO follow the scene step by step (SUMO traffic, a window, ``sumo_sync="always"``, or
        since something read it)?"""
        return self.traffic.follows

    def sync_sumo(self):
        """Bring SUMO up to date with this moment's scene and keep it in step from now on; returns
        the bridge.  Paper traffic: starts SUMO if need be and inserts every car at its pose, as
        SUMO would hold them had it followed every step (idempotent)."""
        if self.state is None:
            raise RuntimeError("call reset() before sync_sumo()")
        self.traffic.sync()
        return self._bridge

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        # where this episode's random stream starts, and the ego's actions: enough to play it again
        self._episode_start_rng = rng.bit_generator.state
        self._episode_options = dict(options) if options else None
        self.ego_actions: list[int] = []
        cfg = self.config
        sumo_seed = self._sumo_seed = int(rng.integers(0, 2**31 - 1))
        if self.traffic.follows:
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
            lane_box=self.traffic.spawn_in_lane_box,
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
        self._start_fault_record()
        self._episode += 1
        self.ids = [f"e{self._episode}_{i}" for i in range(n)]
        self.traffic.insert_cars()
        if self.render_mode == "human":
            self._bridge.set_colors(self.ids, self.car_colours())
            self._bridge.track(self.ids[EGO])
        if self._shield is not None:
            self._shield.reset()
        self._update_ego_mask()
        return self._observe(), self._info({})

    def _start_fault_record(self) -> None:
        """No collision yet; every car's relation to the ego from the scene as it is (levelk_sumo.sim.fault)."""
        n = len(self.state.x)
        self.collision_fault: str | None = None
        self.shield_breach: str | None = None  # what an ego-at-fault collision under the shield breaks
        self._relation = np.zeros(n, dtype=np.int64)
        self._relation_origin = np.zeros(n, dtype=np.int64)
        self._relation_lanes = self.lanes.copy()
        self._update_relations(first=True)

    def _update_relations(self, first: bool = False) -> None:
        s = self.state
        update_relations(
            EGO,
            s.x,
            s.y,
            s.vx,
            s.heading,
            self.lanes,
            self._relation_lanes,
            first,
            self._relation,
            self._relation_origin,
            self.config.vehicle.length,
            self.config.vehicle.width,
            self._fault_timing,
        )
        self._relation_lanes[:] = self.lanes

    def _derive_driver_masks(self) -> None:
        self.movable = (self.driver != STATIC) & ~self.wrecked
        self.rule_based = self.driver == RULE_BASED
        # the lateral guard holds learned background cars' lateral moves into a car beside them
        self.guarded = (self.driver > RULE_BASED) & self.config.physics.lateral_guard
        # the cars SUMO drives (traffic: sumo: the level-0 background cars), the cars the project moves
        # and places in SUMO, and those the kernel steps
        background = np.arange(len(self.driver)) >= FIRST_BACKGROUND
        self.sumo_driven = self.traffic.sumo_drives(self.rule_based & background)
        self.external = (self.driver != STATIC) & ~self.sumo_driven
        self._kernel_moves = self.movable & ~self.sumo_driven
        self.learned_levels = [int(lv) for lv in np.unique(self.driver[self.driver > RULE_BASED])]
        missing = [lv for lv in self.learned_levels if lv not in self.background_policies]
        if missing:
            raise PolicyError(f"cars of level(s) {missing} have no policy; pass background_policies")

    # ------------------------------------------------------------------ dynamics

    def car_arrays(self) -> CarArrays:
        """Every car's state as the kernels take it (views of the env's arrays)."""
        s = self.state
        return CarArrays(s.x, s.y, s.vx, s.vy, s.heading, s.steering, self.lanes, self.target_lanes)

    def _observe_cars(self, observers: np.ndarray) -> np.ndarray:
        return encode_observations(
            observers,
            self.car_arrays(),
            lane_centres=self._lane_centres,
            lane_width=self.road.lane_width,
            blocked_x=float(self.state.x[BLOCKED]),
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

    # ------------------------------------------------------------------ collisions between other cars

    def _note_background_collisions(self, reported: np.ndarray, before: tuple[np.ndarray, ...]) -> None:
        """Pairs of non-ego cars touching now (footprints on the current poses, and under the
        ``footprint_or_sumo`` geometry any SUMO reports): counted once per episode, each with its cause
        (:mod:`levelk_sumo.sim.contacts`, from the poses ``before`` the step); with
        ``background_collisions: stop`` both cars halt as wrecks (SUMO holds its own)."""
        veh = self.config.vehicle
        s = self.state
        pairs = touching_pairs(s.x, s.y, s.heading, veh.length, veh.width, EGO)
        touching = {tuple(p) for p in pairs.tolist()}
        self.footprint_pairs |= touching
        if len(reported) and self.config.physics.collision_geometry == "footprint_or_sumo":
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
                self.traffic.hold_wrecks(cars)

    def _advance(self, shielded: bool = False) -> bool:
        """One 0.1 s step of every car's motion (the project's own state only); True if the ego collided.
        ``shielded``: the shield checks the ego's step (the env's own steps; replays drive the ego unshielded)."""
        cfg = self.config
        veh = cfg.vehicle
        s = self.state
        shield = self._shield if shielded and self.driver[EGO] == AGENT else None
        if shield is not None:
            before = np.stack([s.x, s.y, s.vx, s.vy, s.heading, s.steering], axis=1)
        # one Bernoulli(c) draw per car and step in either mode (the same stream); with
        # yield_redraw_each_step False the kernel uses a car's draw only when its intruder changes
        yields = self.np_random.random(len(s.x)) < self.cooperation
        # traffic: sumo: the kernel moves the external cars only; SUMO's come from its step
        advance_scene(
            self.car_arrays(),
            self.idm.as_tuple(),
            DriverArrays(
                self.eta_percept,
                self._kernel_moves,
                yields,
                self.yield_intruder,
                self.yield_kept,
                self.guarded,
            ),
            self._lane_table,
            self._step_params,
        )
        if shield is not None:
            shield.after_kernel_step(before)
        self.time += cfg.sim_step
        return collisions_with(EGO, s.x, s.y, s.heading, veh.length, veh.width).size > 0

    def _sim_step(self) -> bool:
        """One 0.1 s step of every car (the project's kernels, then the traffic's SUMO step: under
        ``traffic: sumo`` SUMO moves its own cars and every pose is read back); True if the ego collided."""
        s = self.state
        before = (s.x.copy(), s.y.copy(), s.heading.copy())
        self._update_relations()
        collided, reported = self.traffic.after_kernel_step(self._advance(shielded=True))
        if collided and self.collision_fault is None:
            self._classify_collision(before)
        self._note_background_collisions(reported, before)
        for listener in self.sim_step_listeners:
            listener()
        return collided

    def _classify_collision(self, before: tuple[np.ndarray, ...]) -> None:
        """The fault class of the ego's collision in the step that began at the poses ``before``
        (levelk_sumo.sim.fault; a collision only SUMO reports counts as the ego's)."""
        s, veh = self.state, self.config.vehicle
        touched = collisions_with(EGO, s.x, s.y, s.heading, veh.length, veh.width)
        self.collision_fault = episode_fault(
            EGO,
            touched,
            before,
            (s.x, s.y, s.heading),
            self._relation,
            self._relation_origin,
            veh.length,
            veh.width,
        )
        if self._shield is not None and self.driver[EGO] == AGENT and self.collision_fault == "ego_at_fault":
            self.shield_breach = self._shield.breach(touched)

    # ------------------------------------------------------------------ the safety layer

    def compute_masks(self, cars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(allowed, contacts) of the 6 actions of each of ``cars`` (M,): bool (M, 6), and the step of
        each action's first predicted contact (M, 6; horizon steps + 1 where none), from the
        current state (:mod:`levelk_sumo.sim.safety`, docs/model.md section 12)."""
        cars = np.asarray(cars)
        plans = None
        if (
            self.config.safety.fallback == "keep_plan"
        ):  # every observer has decided once the first decision is past
            plans = (
                plan_actions(self.idm.v_des[cars], self._speeds) if self.time > 0 else np.full(len(cars), -1)
            )
        return predict_action_masks(
            cars,
            self.car_arrays(),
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

    @property
    def shield(self) -> EgoShield | None:
        """The ego's fail-safe shield (``safety.mode: shield``; its plan, whether it is verified), else None."""
        return self._shield

    def action_masks(self) -> np.ndarray:
        """Which of the 6 actions the safety layer allows the ego now (bool (6,), the sb3-contrib
        convention): those with no predicted contact, or, if none, the least unsafe ones."""
        if self.state is None:
            raise RuntimeError("call reset() before action_masks()")
        if self._ego_mask is None:
            if self._shield is not None:  # the actions the shield verifies (none: action 0 stands in)
                self._ego_mask = self._shield.action_mask()
            else:
                self._ego_mask = self.compute_masks(np.array([EGO]))[0][0]
        return self._ego_mask.copy()

    def _update_ego_mask(self) -> None:
        """Before a decision: forget the last mask, and with ``safety.mode`` mask or shield compute the new one."""
        self._ego_mask = None
        if self.config.safety.mode != "none":
            self.action_masks()

    def step(self, action):
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if self.done:
            raise RuntimeError(f"the episode ended ({self.outcome}); call reset()")
        cfg = self.config
        try:
            valid = int(action) == action and 0 <= int(action) < N_ACTIONS
        except (TypeError, ValueError):
            valid = False
        if not valid:
            raise ValueError(f"action must be an integer in 0..{N_ACTIONS - 1}, got {action!r}")
        self.ego_actions.append(int(action))
        self._spawn_check.before_decision()
        if self.driver[EGO] == AGENT:
            executed = int(action) if self._shield is None else self._shield.choose(int(action))
            if executed == FAILSAFE:
                self._shield.command_plan()
            else:
                self._apply_actions(np.array([EGO]), np.array([executed]))
        self._decide_background()
        top = cfg.scene.target_lane
        blocked_front = self.state.x[BLOCKED] + cfg.vehicle.length / 2
        collided = passed_now = terminated = truncated = False
        for _ in range(cfg.decision_period):
            collided = self._sim_step()
            in_top = self.lanes[EGO] == top
            self.top_lane_time = self.top_lane_time + cfg.sim_step if in_top else 0.0
            if not self.passed and self.state.x[EGO] > blocked_front:
                self.passed = passed_now = True
            if self.outcome is None:  # the first event is the outcome; it is what evaluations count
                self.outcome = self._outcome(collided, in_top)
            terminated = self._is_terminated(collided)
            truncated = self._is_truncated(terminated)
            if terminated or truncated:
                break
        self.done = terminated or truncated
        self.decisions += 1
        self._spawn_check.after_decision(collided)
        components = self._rewards(collided, passed_now)
        reward = float(sum(components.values()))
        self._update_ego_mask()
        return self._observe(), reward, terminated, truncated, self._info(components)

    def _outcome(self, collided: bool, in_top: bool) -> str | None:
        """The event of this 0.1 s step, if any: a collision, the task's success, or a time-out."""
        if collided:
            return "collision"
        if self._succeeded(in_top):
            return "success"
        if self.time >= self.config.task.timeout - 1e-9 and self._may_time_out(in_top):
            return "timeout"
        return None

    def _is_terminated(self, collided: bool) -> bool:
        """A collision, or the success (at once with ``task.end_at_success``, else once past the blocked car)."""
        return collided or (self.outcome == "success" and (self.config.task.end_at_success or self.passed))

    def _is_truncated(self, terminated: bool) -> bool:
        """Out of time with an outcome (an ego still merging at the time-out goes on until its outcome)."""
        return not terminated and self.outcome is not None and self.time >= self.config.task.timeout - 1e-9

    def _rewards(self, collided: bool, passed_now: bool) -> dict[str, float]:
        """The reward terms of the decision that just ended (``info["reward_components"]``)."""
        task = self.config.task
        in_top = bool(self.lanes[EGO] == self.config.scene.target_lane)
        components = {
            "collision": task.collision_reward if collided else 0.0,
            "speed_deviation": -task.speed_deviation_weight
            * abs(float(self.state.speed[EGO]) - task.desired_speed),
            "top_lane": self._top_lane_reward() if in_top else 0.0,
            "passing": task.passing_reward if passed_now else 0.0,
        }
        if self._shield is not None:  # each decision the shield stepped in costs its penalty
            components["shield_intervention"] = (
                -self.config.safety.shield_penalty if self._shield.intervened else 0.0
            )
        return components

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
        self.traffic.add_info(info)  # SUMO traffic: SUMO's own collision reports, a cross-check
        if self._ego_mask is not None and self.config.safety.mode != "none":
            info["action_mask"] = (
                self._ego_mask.copy()
            )  # of the next decision (of the final state at the end)
        if self._shield is not None:
            info.update(self._shield.info())
        if self.done:
            info["is_success"] = self.outcome == "success"
            info["unavoidable_at_spawn"] = self.unavoidable_at_spawn
            # who is at fault in the ego's collision (docs/model.md section 12); None without one
            info["collision_fault"] = (
                "unavoidable_at_spawn"
                if self.unavoidable_at_spawn and self.outcome == "collision"
                else self.collision_fault
            )
            if self._shield is not None:  # the assumption an ego-at-fault collision breaks (else None)
                info["shield_breach"] = (
                    self.shield_breach if info["collision_fault"] == "ego_at_fault" else None
                )
        return info

    # ------------------------------------------------------------------ replays without SUMO

    def decision_state(self) -> dict[str, Any]:
        """What the next decision and its steps start from, for :meth:`play_out`
        (:func:`levelk_sumo.envs.play_out.decision_state`; paper traffic only)."""
        return replays.decision_state(self)

    def play_out(self, start: dict[str, Any], actions, steps: int) -> tuple[int | None, list[int]]:
        """The ego's first contact (step 1.., cars touched) playing ``actions`` from ``start`` for up to
        ``steps`` 0.1 s steps without SUMO, the env put back afterwards (:func:`levelk_sumo.envs.play_out.play_out`)."""
        return replays.play_out(self, start, actions, steps)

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
        if self.traffic.restores_by_replay(snap):
            return self.traffic.play_again_to(snap)
        if self.state is None or (self.traffic.follows and self._bridge is None):
            self.reset(
                seed=0
            )  # sets up the episode's attributes (and SUMO, if it follows); overwritten below
        self._load_snapshot(snap)
        self._spawn_check.forget()
        self._ego_mask = None
        self._start_fault_record()  # the relations from the restored scene (a snapshot keeps none)
        self.traffic.restore_sumo(sumo_state)
        if self._shield is not None:
            self._shield.reset()
        self._update_ego_mask()
        return self._observe()

    def _load_snapshot(self, snap: dict[str, Any]) -> None:
        """The project's state of a :meth:`snapshot` (older snapshots lack some entries: their defaults)."""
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
        self.traffic.close()  # paper traffic: a later episode starts SUMO again only if something reads it


class MergeEnv(LevelKMergeEnv):
    """The merging task (odd levels, ``levelk_sumo/Merge-v*``): from the blocked bottom lane into the top
    lane; success once the ego has held the top lane ``task.success_hold_time``."""

    task = "merge"

    def _succeeded(self, in_top: bool) -> bool:
        return self.top_lane_time >= self.config.task.success_hold_time - 1e-9

    def _may_time_out(self, in_top: bool) -> bool:
        # docs/model.md section 6: a merging ego times out if still in its initial lane at 40 s; one
        # already in the top lane goes on until it has held it (<= hold time more)
        return not in_top

    def _top_lane_reward(self) -> float:
        return self.config.task.top_lane_reward_merge


class KeepLaneEnv(LevelKMergeEnv):
    """The keep-lane task (even levels, ``levelk_sumo/KeepLane-v*``): success once the ego, in the top
    lane, has passed the blocked car."""

    task = "keep_lane"

    def _succeeded(self, in_top: bool) -> bool:
        return self.passed and in_top

    def _may_time_out(self, in_top: bool) -> bool:
        return True

    def _top_lane_reward(self) -> float:
        return self.config.task.top_lane_reward_keep


#: The env of each task (``config.task.task``).
TASK_ENVS: dict[str, type[LevelKMergeEnv]] = {MergeEnv.task: MergeEnv, KeepLaneEnv.task: KeepLaneEnv}
