"""The schema of the project's records: one version number, one migration at load, and a config's identity.

Records are what the project writes and reads back: the config saved beside a run or a policy
(``config.yaml``, ``*.config.yaml``), a policy's ``metadata.json``, evaluation summaries (``evaluation.json``,
``evaluate-level``'s and ``baseline``'s results), a batch of episodes (``cells/*.json``), matrices
(``matrix.json``, ``matrix_seeds.json``), across-seed evaluations (``results/seeds/level<k>.json``), the
safety, headroom, traffic-table, env-table and lateral-resolution results, a recorded episode's
``meta.json``, and a training run's checkpoint (``progress.json``, ``candidates.json``).  Every record written carries
``schema_version`` (:func:`stamped`, :func:`write_record`); a record without one is version 0.  Every loader
hands what it read to :func:`migrate` (:func:`read_record` reads and migrates), which applies the steps from
the record's version up to :data:`SCHEMA_VERSION` one after the other, so that readers only ever see records
of the current schema: what a field that did not exist yet stood for is said once, in the step that brought
it in.  A record of a later version than this code's is refused by name.

The rule that keeps most changes out of here: a new config field's default is the behaviour from before it,
so a record without the field reads as that default, and the field enters a config's identity only once a
config sets it otherwise (:func:`identity`).  A changed default needs a step that pins the old value in the
records made under it; a new measurement makes the records without it stale (:class:`StaleRecordError`).

Version 1: every record carries its version; a config without ``learned_after_passing`` was made when the
learned cars' own networks drove them past the blocked car (``"policy"``, the default then); a training run's
kept models are ``{"candidates": [rows]}``; every summary counts the collisions unavoidable at spawn and the
background collisions (records without them are stale), and every episode says whether the causes of its
background contacts and SUMO's cross-check were recorded (None: not recorded).
"""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from levelk_sumo.errors import ConfigError

SCHEMA_VERSION = 1
VERSION_KEY = "schema_version"

KINDS = (
    "train_config",  # a TrainConfig tree: config.yaml beside a run or a policy, metadata's "config"
    "env_config",  # an EnvConfig tree: a baseline's *.config.yaml, metadata's "env_config", a matrix's "config"
    "policy_metadata",  # policies/seed<s>/level<k>/metadata.json
    "summary",  # evaluation.json, evaluate-level's and baseline's results: summarise() and the command's settings
    "batch",  # cells/*.json: a batch's summary and its episodes
    "matrix",  # matrix.json
    "matrix_seeds",  # matrix_seeds.json
    "across_seeds",  # results/seeds/level<k>.json
    "traffic_table",  # traffic_table.json
    "env_table",  # env_table.json: a curriculum x environment table
    "safety_comparison",  # results/safety/comparison*.json
    "own_population",  # own_population.json
    "safety_causes",  # results/safety/safety_causes*.json
    "headroom",  # results/headroom_level<k>.json
    "lateral_resolution",  # results/lateral_resolution.json
    "recording",  # a recorded episode's meta.json
    "checkpoint_progress",  # runs/level<k>/checkpoint/progress.json
    "candidates",  # runs/level<k>/checkpoint/candidates.json (the kept models)
)
#: The kinds whose every summary counts the unavoidable collisions at spawn and the background collisions.
COUNTED = ("unavoidable_at_spawn", "background_collisions")
#: The kind of record a config class is saved as.
CONFIG_KINDS = {"EnvConfig": "env_config", "TrainConfig": "train_config"}


class SchemaError(ConfigError):
    """A record this code cannot read as its schema: of a later version, or of no known kind (the message
    names the file and the version)."""


class StaleRecordError(SchemaError):
    """A record of an older schema that lacks what the current one measures: it must be computed again (the
    message names the file and what it lacks)."""


# ----------------------------------------------------------------------------- writing


def stamped(record: Mapping[str, Any]) -> dict[str, Any]:
    """``record`` with the current schema version first, as every record is written."""
    return {VERSION_KEY: SCHEMA_VERSION, **{k: v for k, v in record.items() if k != VERSION_KEY}}


def write_record(path: str | Path, record: Mapping[str, Any], indent: int | None = 1) -> None:
    """Write ``record`` as JSON with its schema version, to a temporary name renamed into place (a killed
    run leaves no half file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(stamped(record), indent=indent))
    os.replace(tmp, path)


# ----------------------------------------------------------------------------- reading


def read_record(path: str | Path, kind: str) -> dict[str, Any]:
    """The JSON record at ``path``, migrated to the current schema (:func:`migrate`); an unreadable file is a
    SchemaError naming it."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SchemaError(f"{path} is not a readable JSON record ({exc})") from None
    return migrate(data, kind, source=path)


def record_version(record: Any, source: str | Path | None = None) -> int:
    """The schema version a record was written with (0 without one)."""
    version = record.get(VERSION_KEY, 0) if isinstance(record, Mapping) else 0
    if isinstance(version, bool) or not isinstance(version, int) or version < 0:
        raise SchemaError(f"{_name(source)} has schema version {version!r}, which is no version")
    return version


def migrate(record: Any, kind: str, source: str | Path | None = None) -> Any:
    """``record`` (of kind ``kind``, read from ``source``) brought to :data:`SCHEMA_VERSION`, step by step,
    without its version key; the record itself is left as it was.  A record of a later version is refused."""
    if kind not in KINDS:
        raise SchemaError(f"unknown kind of record {kind!r}; kinds: {', '.join(KINDS)}")
    version = record_version(record, source)
    if version > SCHEMA_VERSION:
        raise SchemaError(
            f"{_name(source)} is a {kind} record of schema version {version}, newer than this code's "
            f"{SCHEMA_VERSION}: update levelk_sumo to read it"
        )
    tree = copy.deepcopy(record)
    if isinstance(tree, dict):
        tree.pop(VERSION_KEY, None)
    for step in STEPS[version:]:
        tree = step(tree, kind, _name(source))
    return tree


def _name(source: str | Path | None) -> str:
    return str(source) if source is not None else "a record"


# ----------------------------------------------------------------------------- version 0 -> 1


def _pin_learned_after_passing(env: Any) -> None:
    """An env config without ``learned_after_passing`` was made when a learned car's own network drove it on
    past the blocked car: ``"policy"``, not today's default."""
    if isinstance(env, dict):
        env.setdefault("learned_after_passing", "policy")


def _require_counts(summary: Mapping[str, Any], what: str, source: str) -> None:
    missing = [name for name in COUNTED if name not in summary]
    if missing:
        raise StaleRecordError(
            f"{source}: {what} was computed before {' and '.join(m.replace('_', ' ') for m in missing)} "
            "were counted; compute it again"
        )


def _episodes_from_0(episodes: list[dict[str, Any]], source: str) -> None:
    for episode in episodes:
        _require_counts(episode, f"episode {episode.get('seed')}", source)
        episode.setdefault("background_contact_causes", None)
        episode.setdefault("sumo_cross_check", None)


def _from_0(tree: Any, kind: str, source: str) -> Any:
    """Version 0 (no version) -> 1."""
    if kind == "train_config":
        _pin_learned_after_passing(tree.get("env"))
    elif kind == "env_config":
        _pin_learned_after_passing(tree)
    elif kind == "recording":
        _pin_learned_after_passing(tree.get("config"))
    elif kind == "policy_metadata":
        _pin_learned_after_passing((tree.get("config") or {}).get("env"))
        _pin_learned_after_passing(tree.get("env_config"))
    elif kind == "candidates":  # a list of rows; a run's one best model before it kept several
        tree = {"candidates": tree if isinstance(tree, list) else [tree]}
    elif kind in ("summary", "batch", "across_seeds"):
        _pin_learned_after_passing(tree.get("config"))
        _require_counts(tree, "the summary", source)
        if kind == "batch":
            _episodes_from_0(tree["results"], source)
    elif kind in ("matrix", "matrix_seeds", "traffic_table", "env_table"):
        if kind not in ("traffic_table", "env_table"):  # the tables record identities, not a whole config
            _pin_learned_after_passing(tree.get("config"))
        for cell in tree["cells"]:
            _require_counts(
                cell, f"cell {cell.get('label') or (cell.get('policy'), cell.get('env'))}", source
            )
    elif kind == "safety_comparison":
        for level, rows in tree["by_level"].items():
            _require_counts(rows["pooled"]["masked"], f"level {level}", source)
    return tree


#: ``STEPS[v]`` brings a record of version v to version v + 1.
STEPS: tuple[Callable[[Any, str, str], Any], ...] = (_from_0,)
assert len(STEPS) == SCHEMA_VERSION


# ----------------------------------------------------------------------------- identity

#: What a config's identity covers at any value (schema v1, frozen): the env config's settings when its
#: results were first keyed.  A setting that is not here (one added since, anywhere) is covered once a
#: config declares it, i.e. sets it away from its default; adding a field at its default renames nothing.
IDENTITY_COVERS: dict[str, tuple[str, ...] | None] = {
    "scene": (
        "n_cars",
        "gap",
        "v0",
        "lateral_offset",
        "heading",
        "ego_gap_to_blocked",
        "blocked_x",
        "top_lane_ahead",
        "merging_lane",
        "target_lane",
    ),
    "task": (
        "task",
        "success_hold_time",
        "timeout",
        "collision_reward",
        "speed_deviation_weight",
        "desired_speed",
        "top_lane_reward_merge",
        "top_lane_reward_keep",
        "passing_reward",
        "keep_lane_start_offset",
        "end_at_success",
    ),
    "vehicle": (
        "length",
        "width",
        "wheelbase",
        "max_steering",
        "max_steering_rate",
        "max_lane_change_heading",
        "settle_factor",
        "kp_lat",
        "kd_lat",
        "max_brake",
    ),
    "driver_set": None,
    "driver": ("eta_percept", "cooperation", "delta", "time_headway", "s_min", "a_max", "d_cmf", "v_des"),
    "mobil": ("politeness", "safe_braking", "advantage_threshold", "lanes_keep_roles"),
    "ego_idm": ("delta", "time_headway", "s_min", "a_max", "d_cmf", "intrusion_margin"),
    "observation": (
        "n_slots",
        "radius",
        "lane_reach",
        "position_scale",
        "lateral_scale",
        "speed_scale",
        "blocked_distance_scale",
    ),
    "population": ("bottom_levels", "top_levels"),
    "ego_driver": None,
    "action_speeds": None,
    "sim_step": None,
    "decision_period": None,
    "scenario": None,
    "yield_redraw_each_step": None,
    "learned_after_passing": None,
}
#: Sections a config may leave unused, and what their identity covers at any value once it uses them (frozen
#: as above): once it declares one of their settings, or for ``sumo`` once SUMO drives its traffic.
IDENTITY_SECTIONS: dict[str, tuple[str, ...]] = {
    "safety": (
        "mode",
        "horizon",
        "margin_long",
        "margin_lat",
        "neighbour_brake",
        "neighbour_accel",
        "follower_brake",
        "follower_reaction",
        "end_intrusion",
    ),
    "physics": (
        "reference_point",
        "spawn_clearance",
        "lateral_guard",
        "lateral_guard_horizon",
        "brake_for_bodies",
        "collision_geometry",
    ),
    "sumo": ("lateral_resolution", "partial_intrusions"),
}
#: Sections used by one value of another setting only, whatever they hold otherwise: SUMO's settings matter
#: under SUMO traffic alone.
USED_WHEN = {"sumo": ("traffic", "sumo")}


def identity(tree: Mapping[str, Any], defaults: Mapping[str, Any]) -> dict[str, Any]:
    """What an env config's episodes depend on, as a plain tree for hashing (result keys, folder names) and for
    comparing snapshots: the settings of ``tree`` (an env config as :func:`~levelk_sumo.config.to_dict` gives
    it) that :data:`IDENTITY_COVERS` covers, whatever their value, and every other one it declares (holds
    otherwise than ``defaults``); a section of :data:`IDENTITY_SECTIONS` counts whole (the settings listed there
    and those declared) once the config uses it, and not at all otherwise."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        default = defaults.get(key)
        if not isinstance(value, Mapping):
            if key in IDENTITY_COVERS or value != default:
                out[key] = value
            continue
        if key in IDENTITY_COVERS:
            covered = IDENTITY_COVERS[key] or ()
        elif _used(key, tree, value, default):
            covered = IDENTITY_SECTIONS.get(key, ())
        else:
            continue
        out[key] = {k: v for k, v in value.items() if k in covered or v != (default or {}).get(k)}
    return out


def _used(section: str, tree: Mapping[str, Any], value: Mapping[str, Any], default: Any) -> bool:
    """Does the config use ``section``: declare one of its settings, or (:data:`USED_WHEN`) switch it on?"""
    if section in USED_WHEN:
        setting, on = USED_WHEN[section]
        return tree.get(setting) == on
    return value != default
