"""Typed configuration: dataclasses filled from YAML files and ``--key=value`` CLI overrides.

Every number of the model (docs/model.md) lives here, with its unit; where the paper is silent
the field's comment names the assumption.  Unknown keys are rejected with a message
that names the key and lists the valid ones.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from levelk_sumo import schema
from levelk_sumo.errors import ConfigError

Range = tuple[float, float]


@dataclass(frozen=True)
class DriverParams:
    """Per-car distributions of the level-0 cooperative IDM (paper Table I), as (low, high)."""

    eta_percept: Range = (-0.15, 0.15)  # m, lateral margin of the yield area
    cooperation: Range = (0.0, 1.0)  # c, probability of yielding to an intruder
    delta: Range = (3.5, 4.5)  # IDM acceleration exponent
    time_headway: Range = (3.5, 4.5)  # T, s (paper's printed value)
    s_min: Range = (1.0, 2.0)  # m, jam distance
    a_max: Range = (2.5, 3.5)  # m/s^2
    d_cmf: Range = (1.5, 2.5)  # m/s^2, comfortable deceleration
    v_des: Range = (2.0, 5.0)  # m/s


#: Named alternatives to Table I. ``lineage_headway`` is the time headway the authors'
#: AutomotiveDrivingModels lineage used (U(1, 2) s) instead of the paper's printed U(3.5, 4.5) s.
DRIVER_PARAM_SETS: dict[str, DriverParams] = {
    "paper": DriverParams(),
    "lineage_headway": DriverParams(time_headway=(1.0, 2.0)),
}


@dataclass(frozen=True)
class MobilParams:
    """MOBIL lane-change model (AutomotiveDrivingModels defaults; assumption)."""

    politeness: float = 0.35
    safe_braking: float = 2.0  # m/s^2, b_safe
    advantage_threshold: float = 0.1  # m/s^2, Delta a_th
    # Algorithm 1 gives the lanes roles: bottom-lane cars are merging agents, top-lane cars
    # keep-lane agents.  With this set, level-0 cars of the top lane keep their lane and
    # bottom-lane ones only consider the lane towards the top; MOBIL alone, being myopic, sends
    # top-lane cars into the blocked lane whenever the gap behind the blocked car looks larger.
    lanes_keep_roles: bool = True


@dataclass(frozen=True)
class EgoIdmParams:
    """Fixed IDM parameters turning an agent's desired speed into an acceleration (assumption:
    the centre of Table I's ranges, with the lineage's 1.5 s headway so a learner can close gaps)."""

    delta: float = 4.0
    time_headway: float = 1.5  # s
    s_min: float = 1.5  # m
    a_max: float = 3.0  # m/s^2
    d_cmf: float = 2.0  # m/s^2
    # The low-level controller under an agent's speed command brakes for any car whose body
    # reaches into its lane by more than this margin (m): a level-0 yield area with c = 1.
    intrusion_margin: float = 0.0


@dataclass(frozen=True)
class VehicleParams:
    """Geometry and actuation limits shared by every car (docs/model.md section 2)."""

    length: float = 4.0  # m
    width: float = 1.8  # m
    wheelbase: float = 2.5  # m, kinematic bicycle relating yaw rate to steering (assumption)
    max_steering: float = 0.5  # rad
    max_steering_rate: float = 0.4  # rad/s
    max_lane_change_heading: float = 0.4  # rad, steepest heading a lane change may ask for (assumption)
    # Near the target lane centre the wanted heading is capped at sqrt(2 f tan(max_steering) |offset| / L),
    # the heading a bicycle can turn back from within the remaining offset using a fraction f of its
    # full-lock yaw rate (the rest covers the steering-rate lag), so slow cars settle without weaving
    # across the lane line.  0 switches the cap off (assumption).
    settle_factor: float = 0.3
    kp_lat: float = 3.0  # 1/s^2, PD lateral gain
    kd_lat: float = 3.0  # 1/s, PD lateral damping
    max_brake: float = 8.0  # m/s^2, physical braking limit on the IDM output (assumption)


@dataclass(frozen=True)
class SceneParams:
    """Initial scene (paper Table II and text; docs/model.md section 1)."""

    n_cars: tuple[int, int] = (10, 50)  # background cars, drawn U{low..high} per episode
    gap: Range = (1.0, 6.0)  # m, bumper-to-bumper gap between consecutive cars of a lane
    v0: Range = (1.0, 2.0)  # m/s
    lateral_offset: Range = (-0.75, 0.75)  # m, t0
    heading: Range = (-0.1, 0.1)  # rad, phi0
    ego_gap_to_blocked: Range = (5.0, 40.0)  # m, bumper gap between ego and the blocked car
    blocked_x: float = 350.0  # m, centre of the broken-down car in the bottom lane
    top_lane_ahead: float = 20.0  # m, how far the top-lane jam reaches past the blocked car
    merging_lane: int = 0  # the blocked (bottom) lane
    target_lane: int = 1  # the free (top) lane


@dataclass(frozen=True)
class TaskParams:
    """Outcomes and reward (paper section IV-C, V-A)."""

    task: str = "merge"  # "merge" (odd levels) or "keep_lane" (even levels)
    success_hold_time: float = 5.0  # s in the top lane without collision
    timeout: float = 40.0  # s: a merging ego still in its initial lane then times out (keep-lane: any ego)
    collision_reward: float = -1.0
    speed_deviation_weight: float = 0.001  # per (m/s) of |v - v_desired|, per decision
    desired_speed: float = 5.0  # m/s, the reward's v_desired (assumption: the fastest action)
    top_lane_reward_merge: float = 0.01  # per decision step in the top lane, merging agent
    top_lane_reward_keep: float = 0.0  # keep-lane agent
    passing_reward: float = 1.0  # once, when the ego's centre passes the blocked car's front
    keep_lane_start_offset: Range = (-30.0, 0.0)  # m, keep-lane ego's x relative to the blocked car
    # The paper ends an evaluation episode at success; it is silent on training episodes.  A
    # merging ego usually holds the top lane 5 s before it reaches the blocked car, so ending
    # there would make the +1 passing reward unreachable: training runs set this False and a
    # merging episode then ends when the ego passes the blocked car (or collides / times out).
    end_at_success: bool = True


@dataclass(frozen=True)
class ObservationParams:
    """Observation encoder (paper section III-B)."""

    n_slots: int = 8
    radius: float = 30.0  # m, field of view
    lane_reach: int = 1  # own lane and this many neighbouring lanes
    position_scale: float = 30.0  # m
    lateral_scale: float = 3.0  # m
    speed_scale: float = 5.0  # m/s
    blocked_distance_scale: float = 50.0  # m


@dataclass(frozen=True)
class PopulationParams:
    """Which driver controls each background car: levels drawn uniformly per lane.

    Level 0 is the rule-based driver; level k >= 1 a frozen learned policy handed to the env.
    Bottom-lane cars are merging agents (level 0 and odd levels), top-lane cars keep lane
    (level 0 and even levels) in the paper's curriculum; any mix can be configured.
    """

    bottom_levels: tuple[int, ...] = (0,)
    top_levels: tuple[int, ...] = (0,)


LEARNED_AFTER_PASSING = ("policy", "cruise")
#: Who drives the level-0 background cars: the project's own kernels, the paper's model
#: (``paper``), or SUMO's car-following and lane-change models (``sumo``; docs/traffic.md).
TRAFFICS = ("paper", "sumo")
#: What happens to two background cars whose footprints touch: nothing (``pass``, the paper's
#: model) or both halt where they touch, as wrecks (``stop``).
BACKGROUND_COLLISIONS = ("pass", "stop")
#: How SUMO's cars learn of an externally placed car that reaches partly into their lane:
#: ``ghost`` (an invisible SUMO car covering the part inside the lane, moved with it every step)
#: or ``none`` (SUMO alone, which does not register such a car on the neighbouring lane).
PARTIAL_INTRUSIONS = ("ghost", "none")


@dataclass(frozen=True)
class SumoTrafficParams:
    """SUMO's side of ``traffic: sumo`` (docs/traffic.md); unused under ``traffic: paper``."""

    # m, SUMO's --lateral-resolution (sublane width of SL2015), chosen by measurement
    # (python -m levelk_sumo.performance.lateral_resolution): a SUMO car reacts to a car of the
    # next lane once it covers a sublane the SUMO car covers, so the sublane width sets the
    # yield margin as well as the cost of a step
    lateral_resolution: float = 0.75
    partial_intrusions: str = "ghost"  # see PARTIAL_INTRUSIONS


#: Where a car the project drives turns (docs/model.md section 13): about its body centre (the
#: reproduction, v0) or about its rear axle, half a wheelbase behind the centre (a kinematic bicycle).
REFERENCE_POINTS = ("centre", "rear_axle")
#: What counts as a collision under SUMO traffic: the rotated footprints, with SUMO's own reports added
#: (``footprint_or_sumo``, v0), or the footprints alone, SUMO's reports a cross-check counted apart (``footprint``).
COLLISION_GEOMETRIES = ("footprint_or_sumo", "footprint")


@dataclass(frozen=True)
class PhysicsParams:
    """Physical traffic (beyond the paper; docs/model.md section 13).  Every default is the
    reproduction's model (``Merge-v0``); ``Merge-v1`` sets them all (:data:`ENV_VERSIONS`)."""

    reference_point: str = "centre"  # see REFERENCE_POINTS; the position (x, y) is the body centre in both
    # m: None draws the scene as v0 (only overlapping rotated footprints redrawn); a number redraws every car
    # closer than this to another one, in the rotated footprint and, under SUMO traffic, in SUMO's lane box
    spawn_clearance: float | None = None
    # learned background cars take a step's lateral command only if after it their fail-safe manoeuvre (hold
    # the lateral position and brake) keeps them off every car beside them for lateral_guard_horizon, the
    # others predicted at constant velocities; else they take the fail-safe manoeuvre
    lateral_guard: bool = False
    lateral_guard_horizon: float = 1.5  # s
    # every car the project drives (in paper traffic the level-0 cars too) brakes, whatever its c, for a car
    # whose body already covers its own width; SUMO's own cars follow SUMO's model
    brake_for_bodies: bool = False
    collision_geometry: str = "footprint_or_sumo"  # see COLLISION_GEOMETRIES


#: How an agent acts on the safety layer (``agent.safety``): not at all, or on its masks.
SAFETY_MODES = ("none", "mask")
#: What the env's safety layer does (``safety.mode``): nothing, the action mask, or the fail-safe shield
#: (docs/model.md section 12), which replaces an action whose fail-safe manoeuvre is not verified.
ENV_SAFETY_MODES = (*SAFETY_MODES, "shield")
NEIGHBOUR_FRONTS = ("constant", "idm")
#: What the safety layer allows when it predicts contact for every action (docs/model.md section 12).
FALLBACKS = ("latest_contact", "keep_plan")
#: What the prediction assumes the observer does after the action (docs/model.md section 12).
CONTINUATIONS = ("stay", "any")


@dataclass(frozen=True)
class SafetyParams:
    """The safety layer (beyond the paper; docs/model.md section 12): before each decision every
    action's consequence over ``horizon`` is predicted with the project's own kinematics, against
    neighbours predicted conservatively, and actions whose predicted footprint touches another
    car's are masked."""

    # "none": the env computes no masks by itself (the shipped levels; action_masks() still answers);
    # "mask": the env computes the ego's mask before every decision and reports it in info["action_mask"];
    # "shield": the fail-safe shield (the shield_* fields) verifies the ego's action and replaces it if refused
    mode: str = "none"
    horizon: float = 2.0  # s, predicted: the action for one decision period, then the continuation until here
    margin_long: float = 0.25  # m, added to the front and the rear of the observer's predicted footprint
    margin_lat: float = 0.15  # m, added to each side of it
    neighbour_brake: float = (
        8.0  # m/s^2, a neighbour may brake this hard (the physical limit): rear bound of its travel
    )
    neighbour_accel: float = (
        0.0  # m/s^2, a neighbour may speed up this much: front bound of its travel (0: constant speed)
    )
    follower_brake: float = (
        2.0  # m/s^2, a car following the observer in its lane brakes at least this hard ...
    )
    follower_reaction: float = 0.1  # s, ... this long after the observer becomes its lane leader
    end_intrusion: float = (
        0.3  # m, at the horizon's end a (nearly) standing observer's body may reach this far out of its lane
    )
    # how far a neighbour may get ahead (its front bound): "constant", speeding up at neighbour_accel;
    # "idm", as its own IDM would behind its lane leader's front bound (docs/model.md section 12)
    neighbour_front: str = "constant"
    # when every action is predicted to touch: "latest_contact", the action(s) whose contact comes
    # last; "keep_plan", the continuation of the plan the last decision chose (its speed, "stay")
    fallback: str = "latest_contact"
    # after the action, until the horizon's end: "stay", in the lane its centre is in at the next decision, at the
    # same desired speed; "any", an action is safe if one of the observer's 6 actions, taken at the next decision
    # and then held, keeps it free of contact (a search one decision deeper)
    continuation: str = "stay"
    # The fail-safe shield (mode: shield; docs/model.md section 12) and the collision fault classes (every mode).
    shield_lead_brake: float = 8.0  # m/s^2, a car may brake at most this hard (cars ahead: the rear bound)
    # m/s^2, the braking levels of the ego's fail-safe manoeuvres, tried hardest first (each <= vehicle.max_brake):
    # a gentler one leaves a close follower room to stop
    shield_failsafe_brakes: tuple[float, ...] = (8.0, 4.0, 2.0, 1.0)
    shield_follower_reaction: float = 0.2  # s, a car following the ego in its lane reacts this long after ...
    shield_follower_brake: float = 4.0  # m/s^2, ... and then brakes at least this hard, to a standstill
    shield_horizon: float = (
        5.0  # s, a fail-safe manoeuvre not settled (ego and followers standing) by then is refused
    )
    shield_penalty: float = 0.05  # reward taken off each decision in which the shield replaced the action


@dataclass(frozen=True)
class EnvConfig:
    """Everything an episode depends on."""

    scene: SceneParams = field(default_factory=SceneParams)
    task: TaskParams = field(default_factory=TaskParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    driver_set: str = "paper"  # key of DRIVER_PARAM_SETS, or "custom" to use `driver`
    driver: DriverParams = field(default_factory=DriverParams)
    mobil: MobilParams = field(default_factory=MobilParams)
    ego_idm: EgoIdmParams = field(default_factory=EgoIdmParams)
    observation: ObservationParams = field(default_factory=ObservationParams)
    population: PopulationParams = field(default_factory=PopulationParams)
    ego_driver: str = "agent"  # "agent": the action drives the ego; "level0": the rule-based driver does
    action_speeds: tuple[float, ...] = (0.0, 3.0, 5.0)  # m/s, desired speeds of the 6 actions
    sim_step: float = 0.1  # s
    decision_period: int = 5  # sim steps per decision (0.5 s)
    scenario: str = "merge"  # folder in sumo_scenarios/
    # level-0 yield decisions, Bernoulli(c): true redraws them every sim_step (authors' lineage); false draws
    # once per intruder (the yield-area car a car would yield to) and keeps it while that car stays its intruder
    yield_redraw_each_step: bool = True
    # what drives a learned background car once it is wholly past the blocked car, where no
    # training episode ever takes it: "cruise" (it keeps its lane at task.desired_speed, the
    # agents' IDM braking for whatever is ahead; shipped levels 3-5 trained so) or "policy" (its
    # own network goes on driving it, in states it never learned; shipped level 2 trained so)
    learned_after_passing: str = "cruise"
    # who drives the level-0 background cars: "paper" (the project's kernels, the reproduction of
    # the paper) or "sumo" (SUMO's IDM and SL2015 with each car's Table I draw; docs/traffic.md)
    traffic: str = "paper"
    # two background cars touching: "pass" (nothing happens, the paper's model) or "stop" (both halt)
    background_collisions: str = "pass"
    sumo: SumoTrafficParams = field(default_factory=SumoTrafficParams)
    safety: SafetyParams = field(
        default_factory=SafetyParams
    )  # the safety layer; default: none (the shipped levels)
    physics: PhysicsParams = field(
        default_factory=PhysicsParams
    )  # physical traffic; default: the reproduction's

    def driver_params(self) -> DriverParams:
        if self.driver_set == "custom":
            return self.driver
        return DRIVER_PARAM_SETS[self.driver_set]

    def validate(self) -> EnvConfig:
        """Raise ConfigError on values no episode can be built from."""
        lo, hi = self.scene.n_cars
        if not (isinstance(lo, int) and isinstance(hi, int)) or lo < 0 or hi < lo:
            raise ConfigError(f"scene.n_cars must be integers 0 <= low <= high, got {self.scene.n_cars}")
        if self.driver_set not in DRIVER_PARAM_SETS and self.driver_set != "custom":
            raise ConfigError(
                f"unknown driver_set {self.driver_set!r}; choose one of {sorted(DRIVER_PARAM_SETS)} or 'custom'"
            )
        if self.task.task not in ("merge", "keep_lane"):
            raise ConfigError(f"task.task must be 'merge' or 'keep_lane', got {self.task.task!r}")
        if self.ego_driver not in ("agent", "level0"):
            raise ConfigError(f"ego_driver must be 'agent' or 'level0', got {self.ego_driver!r}")
        if self.learned_after_passing not in LEARNED_AFTER_PASSING:
            raise ConfigError(
                f"learned_after_passing must be one of {list(LEARNED_AFTER_PASSING)}, "
                f"got {self.learned_after_passing!r}"
            )
        for name, allowed in (
            ("traffic", TRAFFICS),
            ("background_collisions", BACKGROUND_COLLISIONS),
            ("sumo.partial_intrusions", PARTIAL_INTRUSIONS),
        ):
            value = (
                getattr(self.sumo, name.split(".")[1]) if name.startswith("sumo.") else getattr(self, name)
            )
            if value not in allowed:
                raise ConfigError(
                    f"{name} must be one of {', '.join(repr(a) for a in allowed)}, got {value!r}"
                )
        if not self.sumo.lateral_resolution > 0:
            raise ConfigError(f"sumo.lateral_resolution must be > 0 m, got {self.sumo.lateral_resolution}")
        for lane_name in ("bottom_levels", "top_levels"):
            levels = getattr(self.population, lane_name)
            if not levels or any(level < 0 for level in levels):
                raise ConfigError(f"population.{lane_name} must list levels >= 0, got {levels}")
        s = self.safety
        if s.mode not in ENV_SAFETY_MODES:
            raise ConfigError(f"safety.mode must be one of {list(ENV_SAFETY_MODES)}, got {s.mode!r}")
        if min(s.shield_lead_brake, s.shield_follower_brake) <= 0 or s.shield_follower_reaction < 0:
            raise ConfigError(
                "safety.shield_lead_brake and shield_follower_brake must be > 0 and shield_follower_reaction >= 0"
            )
        brakes = s.shield_failsafe_brakes
        if (
            not brakes
            or any(not 0 < b <= self.vehicle.max_brake for b in brakes)
            or list(brakes) != sorted(brakes, reverse=True)
        ):
            raise ConfigError(
                "safety.shield_failsafe_brakes must list braking levels in (0, vehicle.max_brake = "
                f"{self.vehicle.max_brake}] m/s^2, hardest first, got {list(brakes)}"
            )
        if not s.shield_horizon >= self.sim_step * self.decision_period or s.shield_penalty < 0:
            raise ConfigError(
                f"safety.shield_horizon must be >= one decision period ({self.sim_step * self.decision_period} s) "
                f"and safety.shield_penalty >= 0, got {s.shield_horizon}, {s.shield_penalty}"
            )
        if not s.horizon >= self.sim_step or min(s.neighbour_brake, s.follower_brake) <= 0:
            raise ConfigError(
                f"safety.horizon must be >= sim_step ({self.sim_step} s) and safety.neighbour_brake, "
                f"safety.follower_brake > 0, got {s.horizon}, {s.neighbour_brake}, {s.follower_brake}"
            )
        if s.neighbour_front not in NEIGHBOUR_FRONTS:
            raise ConfigError(
                f"safety.neighbour_front must be one of {list(NEIGHBOUR_FRONTS)}, got {s.neighbour_front!r}"
            )
        if s.fallback not in FALLBACKS:
            raise ConfigError(f"safety.fallback must be one of {list(FALLBACKS)}, got {s.fallback!r}")
        if s.continuation not in CONTINUATIONS:
            raise ConfigError(
                f"safety.continuation must be one of {list(CONTINUATIONS)}, got {s.continuation!r}"
            )
        if min(s.margin_long, s.margin_lat, s.neighbour_accel, s.follower_reaction) < 0:
            raise ConfigError(
                "safety.margin_long, margin_lat, neighbour_accel and follower_reaction must be >= 0"
            )
        ph = self.physics
        if ph.reference_point not in REFERENCE_POINTS:
            raise ConfigError(
                f"physics.reference_point must be one of {list(REFERENCE_POINTS)}, got {ph.reference_point!r}"
            )
        if ph.collision_geometry not in COLLISION_GEOMETRIES:
            raise ConfigError(
                f"physics.collision_geometry must be one of {list(COLLISION_GEOMETRIES)}, "
                f"got {ph.collision_geometry!r}"
            )
        if ph.spawn_clearance is not None and not 0 <= ph.spawn_clearance < self.scene.gap[0]:
            raise ConfigError(
                f"physics.spawn_clearance must be None or in [0, scene.gap low = {self.scene.gap[0]}) m, "
                f"got {ph.spawn_clearance}"
            )
        if not ph.lateral_guard_horizon > 0:
            raise ConfigError(f"physics.lateral_guard_horizon must be > 0 s, got {ph.lateral_guard_horizon}")
        if len(self.action_speeds) != 3:
            raise ConfigError(
                f"action_speeds must hold 3 desired speeds (6 actions), got {self.action_speeds}"
            )
        if self.decision_period < 1 or self.sim_step <= 0:
            raise ConfigError("decision_period must be >= 1 and sim_step > 0")
        if abs(self.sim_step * 1000 - round(self.sim_step * 1000)) > 1e-9:
            raise ConfigError(
                f"sim_step must be a whole number of milliseconds (SUMO's resolution), got {self.sim_step} s"
            )
        if self.vehicle.settle_factor < 0 or self.vehicle.max_lane_change_heading <= 0:
            raise ConfigError("vehicle.settle_factor must be >= 0 and vehicle.max_lane_change_heading > 0")
        if self.observation.n_slots < 1 or self.observation.radius <= 0:
            raise ConfigError("observation.n_slots must be >= 1 and observation.radius > 0")
        for name, rng in dataclasses.asdict(self.scene).items():
            if isinstance(rng, tuple) and len(rng) == 2 and rng[0] > rng[1]:
                raise ConfigError(f"scene.{name}: low {rng[0]} is above high {rng[1]}")
        return self


def rear_offset(config: EnvConfig) -> float:
    """How far behind a car's centre the point it turns about lies (m): 0, or half a wheelbase (rear axle)."""
    return 0.5 * config.vehicle.wheelbase if config.physics.reference_point == "rear_axle" else 0.0


#: The env versions (``levelk_sumo/Merge-vN``, ``KeepLane-vN``): the fields each sets on top of EnvConfig's
#: defaults, before the user's config.  v0: the paper's reproduction; v1: physical traffic in SUMO's traffic.
ENV_VERSIONS: dict[int, dict[str, Any]] = {
    0: {},
    1: {
        "traffic": "sumo",
        "physics": {
            "reference_point": "rear_axle",
            "spawn_clearance": 0.3,
            "lateral_guard": True,
            "brake_for_bodies": True,
            "collision_geometry": "footprint",
        },
    },
}


def versioned_config(version: int, config: EnvConfig | Mapping[str, Any] | None = None) -> EnvConfig:
    """The EnvConfig of env version ``version`` with ``config`` (a mapping of fields) on top; an
    EnvConfig passes as it is (it is already resolved)."""
    if version not in ENV_VERSIONS:
        raise ConfigError(f"unknown env version {version}; versions: {sorted(ENV_VERSIONS)}")
    if isinstance(config, EnvConfig):
        have, wanted = _dotted(to_dict(config)), _dotted(to_dict(from_dict(EnvConfig, ENV_VERSIONS[version])))
        differ = [key for key in _dotted(ENV_VERSIONS[version]) if have[key] != wanted[key]]
        if differ:
            raise ConfigError(
                f"env version {version} sets {', '.join(differ)}, which this EnvConfig has otherwise: pass a "
                f"mapping of fields (laid over version {version}), or versioned_config({version}, ...)"
            )
        return config.validate()
    if config is not None and not isinstance(config, Mapping):
        raise ConfigError(f"config must be an EnvConfig or a mapping, got {type(config).__name__}")
    return from_dict(EnvConfig, _merge(ENV_VERSIONS[version], config or {})).validate()


def _dotted(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested mapping's leaves by dotted key."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            out.update(_dotted(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


# ----------------------------------------------------------------------------- loading


def _type_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _coerce(value: Any, hint: Any, where: str) -> Any:
    """Turn YAML/CLI values into the annotated type (tuples, nested dataclasses, scalars)."""
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        if dataclasses.is_dataclass(value) and isinstance(value, hint):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping of {hint.__name__} fields, got {value!r}")
        return from_dict(hint, value, prefix=where + ".")
    if origin is tuple:
        if isinstance(value, str):
            try:
                value = yaml.safe_load(value if value.strip().startswith("[") else f"[{value}]")
            except yaml.YAMLError as exc:
                raise ConfigError(
                    f"{where}: {value!r} is not a list ({' '.join(str(exc).split())})"
                ) from None
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], where) for v in value)
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {list(value)}")
        return tuple(_coerce(v, a, where) for v, a in zip(value, args))
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in typing.get_args(hint):
            return None
        for arg in typing.get_args(hint):
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: {value!r} does not fit {hint}")
    if hint is bool:
        if isinstance(value, str):
            low = value.lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected true/false, got {value!r}")
    if hint is int:
        if isinstance(value, bool):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        try:
            as_float = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: expected an integer, got {value!r}") from None
        if not as_float.is_integer():
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return int(as_float)
    if hint is float:
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: expected a number, got {value!r}") from None
    if hint is str:
        if not isinstance(value, (str, int, float)):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return str(value)
    return value


def from_dict(cls: type, data: Mapping[str, Any], prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a mapping, rejecting unknown keys by name."""
    hints = _type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    for key, value in data.items():
        if key not in names:
            close = difflib.get_close_matches(str(key), names, n=1)
            hint = f" (did you mean '{prefix}{close[0]}'?)" if close else ""
            raise ConfigError(f"unknown config key '{prefix}{key}'{hint}; valid keys: {', '.join(names)}")
        kwargs[key] = _coerce(value, hints[key], prefix + key)
    return cls(**kwargs)


def to_dict(config: Any) -> dict[str, Any]:
    """Plain, YAML/JSON-serialisable dict (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def identity_dict(config: EnvConfig | Mapping[str, Any]) -> dict[str, Any]:
    """What an env config's episodes depend on, as a plain dict for hashing (result keys, folder names) and
    for comparing snapshots: the settings its schema's identity covers and those it declares
    (:func:`levelk_sumo.schema.identity`).  A mapping is read as an EnvConfig first."""
    if isinstance(config, Mapping):
        config = from_dict(EnvConfig, config)
    return schema.identity(to_dict(config), to_dict(EnvConfig()))


def _set_dotted(tree: dict[str, Any], dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node = tree
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {dotted!r}: {part!r} is not a section")
    node[parts[-1]] = value


def read_yaml(path: str | Path) -> dict[str, Any]:
    """The mapping in a YAML config file; a missing, invalid or non-mapping file is a ConfigError naming it."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        loaded = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {path} is not valid YAML: {exc}") from None
    if loaded is None:
        loaded = {}
    if not isinstance(loaded, dict):
        raise ConfigError(f"config file {path} must hold a mapping at top level")
    return loaded


def read_config_file(path: str | Path, cls: type) -> dict[str, Any]:
    """The settings a YAML file gives ``cls``: a config the project saved (it carries its schema version) is
    brought to the current schema (:func:`levelk_sumo.schema.migrate`); a file without one is taken as it is,
    settings on top of the defaults."""
    tree = read_yaml(path)
    if schema.VERSION_KEY not in tree:
        return tree
    return schema.migrate(tree, schema.CONFIG_KINDS.get(cls.__name__, cls.__name__), source=path)


def _merge(base: dict[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """``top`` over ``base``, nested mappings merged key by key."""
    out = dict(base)
    for key, value in top.items():
        out[key] = (
            _merge(out[key], value)
            if isinstance(value, Mapping) and isinstance(out.get(key), dict)
            else value
        )
    return out


def load_config(
    cls: type,
    path: str | Path | Sequence[str | Path] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Any:
    """Read ``cls`` from optional YAML files (later files override earlier ones, key by key),
    then apply dotted ``overrides`` (``scene.n_cars=[50,50]``)."""
    paths = [] if path is None else [path] if isinstance(path, (str, Path)) else list(path)
    tree: dict[str, Any] = {}
    for one in paths:
        tree = _merge(tree, read_config_file(one, cls))
    for dotted, value in (overrides or {}).items():
        if isinstance(value, str):
            try:
                value = yaml.safe_load(value)
            except yaml.YAMLError:
                pass
        _set_dotted(tree, dotted, value)
    config = from_dict(cls, tree)
    if hasattr(config, "validate"):
        config.validate()
    return config


def parse_overrides(items: list[str]) -> dict[str, str]:
    """``["a.b=1", "c=x"]`` -> ``{"a.b": "1", "c": "x"}``; a malformed item names itself."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"override {item!r} must look like key=value (e.g. scene.n_cars=[50,50])")
        out[key.lstrip("-")] = value
    return out


def save_config(config: Any, path: str | Path) -> None:
    """Write the resolved config beside a run, with its schema version (a record: :func:`read_config_file`)."""
    Path(path).write_text(yaml.safe_dump(schema.stamped(to_dict(config)), sort_keys=False))
