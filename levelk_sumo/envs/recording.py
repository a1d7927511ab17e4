"""Record episodes (every 0.1 s step of every car) and saved moments to replay in sumo-gui.

One folder per episode (``seed_<seed>`` or ``episode_<n>``)::

    episode.npz      per SUMO step (T+1 frames, frame 0 = after reset), arrays (T+1, n):
                     x, y [m, car centre], heading [rad CCW from +x], speed [m/s], lane,
                     target_lane; time (T+1,) [s]; per car: driver (-1 agent ego, -2 blocked
                     car, 0 rule-based, k learned level), ids; per decision (D rows):
                     ego_action, v_des (D, n) [m/s], decision_target_lane (D, n),
                     decision_frame (frame index at which the decision was taken), reward,
                     reward_<component>; with the safety layer on (``safety.mode`` mask)
                     ego_action_mask (D, 6), the actions it allowed at each decision
    meta.json        format, seed, resolved config, outcome, total reward, moments
    moments/<k>.snapshot.npz   env.snapshot() after k decisions (no pickle: arrays + one JSON entry)
    moments/<k>.sumo.xml       SUMO's saved state at the same moment (none at k = 0: SUMO
                               inserts the cars at the first step; restore re-adds them instead)

:class:`RecordEpisode` writes them; :func:`load_recording` reads them back, raising
:class:`~levelk_sumo.errors.RecordingError` naming the missing or corrupt file.
"""

from __future__ import annotations

import json
import shutil
import zipfile
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from levelk_sumo.config import to_dict
from levelk_sumo.errors import RecordingError
from levelk_sumo.schema import migrate, stamped
from levelk_sumo.sumo.scenarios import xml_root

FORMAT = "levelk_sumo.recording/1"  # the file format's name (from its first module's name): recordings stay readable
FRAME_FIELDS = ("x", "y", "heading", "speed", "lane", "target_lane")
SAVE_REASONS = ("start", "collision", "end")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot store {type(value).__name__} in JSON")


def save_snapshot(snap: dict[str, Any], path: str | Path) -> Path:
    """Write an ``env.snapshot()`` as npz: numpy arrays as entries, everything else in ``__json__``."""
    path = Path(path)
    arrays = {k: v for k, v in snap.items() if isinstance(v, np.ndarray)}
    rest = {k: v for k, v in snap.items() if not isinstance(v, np.ndarray)}
    with open(path, "wb") as fh:
        np.savez(fh, __json__=np.array(json.dumps(rest, default=_json_default)), **arrays)
    return path


def load_snapshot(path: str | Path) -> dict[str, Any]:
    """Read a :func:`save_snapshot` file (RecordingError naming it if missing or corrupt)."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"snapshot file {path} not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            snap = {k: data[k] for k in data.files if k != "__json__"}
            snap.update(json.loads(str(data["__json__"])))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise RecordingError(f"snapshot file {path} is corrupt ({type(exc).__name__}: {exc})") from None
    return snap


class RecordEpisode(gym.Wrapper):
    """Record every episode of ``env`` into ``out_dir/<episode>/`` (see the module docstring).

    Args:
        save_every: also save a moment every this many decisions (None: never).
        save_on: moments to save: "start" (after reset), "collision", "end" (any outcome).
        outcomes: keep only episodes ending so (e.g. ("collision",)); None keeps all.
            An episode reset before it ended is written with outcome None.
    """

    def __init__(
        self,
        env: gym.Env,
        out_dir: str | Path,
        save_every: int | None = None,
        save_on: Iterable[str] = ("start", "collision"),
        outcomes: Iterable[str] | None = None,
    ):
        super().__init__(env)
        self.save_on = tuple(save_on)
        bad = [r for r in self.save_on if r not in SAVE_REASONS]
        if bad or (save_every is not None and save_every < 1):
            raise ValueError(f"save_on must be among {SAVE_REASONS} (got {bad}) and save_every >= 1 or None")
        self.out_dir = Path(out_dir)
        self.save_every = save_every
        self.outcomes = None if outcomes is None else tuple(outcomes)
        self.base = env.unwrapped
        self.base.sim_step_listeners.append(self._on_sim_step)
        self.episodes_written: list[Path] = []
        self._count = 0
        self._ep: dict[str, Any] | None = None

    # ---------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._finish()
        obs, info = self.env.reset(seed=seed, options=options)
        b = self.base
        b.sync_sumo()  # saved moments hold SUMO's state: SUMO follows the scene from here on
        self._count += 1
        name = f"seed_{seed}" if seed is not None else f"episode_{self._count:04d}"
        folder = self.out_dir / name
        if folder.exists():
            if not (folder / "meta.json").exists() and not (folder / "moments").exists():
                raise RecordingError(f"{folder} exists and is not a recording; choose another out_dir")
            shutil.rmtree(folder)
        (folder / "moments").mkdir(parents=True)
        self._ep = {
            "folder": folder,
            "seed": seed,
            "frames": [],
            "decisions": [],
            "moments": [],
            "driver": b.driver.copy(),
            "ids": list(b.ids),
            "outcome": None,
            "sumo_stepped": False,
        }
        self._on_sim_step()
        if "start" in self.save_on:
            self._save_moment("start")
        return obs, info

    def step(self, action):
        b = self.base
        mask = (
            b.action_masks() if b.config.safety.mode == "mask" and self._ep is not None else None
        )  # the one in force
        obs, reward, terminated, truncated, info = self.env.step(action)
        ep = self._ep
        if ep is not None:
            ep["decisions"].append(
                {
                    **({"action_mask": mask} if mask is not None else {}),
                    "ego_action": int(action),
                    "v_des": b.idm.v_des.copy(),
                    "target_lane": b.target_lanes.copy(),
                    "frame": ep["decision_frame"],
                    "reward": float(reward),
                    **{f"reward_{k}": float(v) for k, v in info["reward_components"].items()},
                }
            )
            ep["decision_frame"] = len(ep["frames"]) - 1
            outcome = info.get("outcome")
            k = len(ep["decisions"])
            if self.save_every and k % self.save_every == 0 and outcome is None:
                self._save_moment(f"every_{self.save_every}")
            if outcome == "collision" and "collision" in self.save_on:
                self._save_moment("collision")
            if outcome is not None and "end" in self.save_on:
                self._save_moment("end")
            if outcome is not None:
                ep["outcome"] = outcome
                self._finish()
        return obs, reward, terminated, truncated, info

    def close(self):
        self._finish()
        if self._on_sim_step in self.base.sim_step_listeners:
            self.base.sim_step_listeners.remove(self._on_sim_step)
        super().close()

    # ---------------------------------------------------------------- recording
    def _on_sim_step(self) -> None:
        ep, b = self._ep, self.base
        if ep is None:
            return
        s = b.state
        ep["frames"].append(
            (b.time, s.x.copy(), s.y.copy(), s.heading.copy(), s.speed, b.lanes.copy(), b.target_lanes.copy())
        )
        ep["sumo_stepped"] = len(ep["frames"]) > 1 or b.traffic.sumo_steps_at_reset
        ep.setdefault("decision_frame", 0)

    def _save_moment(self, reason: str) -> None:
        ep, b = self._ep, self.base
        k = len(ep["decisions"])
        if ep["moments"] and ep["moments"][-1]["step"] == k:
            ep["moments"][-1]["reasons"].append(reason)
            return
        moments = ep["folder"] / "moments"
        save_snapshot(b.snapshot(), moments / f"{k}.snapshot.npz")
        sumo_state = None
        if ep["sumo_stepped"]:  # paper traffic: before the first step SUMO holds no cars yet
            sumo_state = f"moments/{k}.sumo.xml"
            b.bridge.save_state(ep["folder"] / sumo_state)
        ep["moments"].append(
            {
                "step": k,
                "sim_step": len(ep["frames"]) - 1,
                "time": float(b.time),
                "reasons": [reason],
                "snapshot": f"moments/{k}.snapshot.npz",
                "sumo_state": sumo_state,
            }
        )

    def _finish(self) -> None:
        """Write the current episode (if any) and forget it."""
        ep, self._ep = self._ep, None
        if ep is None:
            return
        folder = ep["folder"]
        if self.outcomes is not None and ep["outcome"] not in self.outcomes:
            shutil.rmtree(folder, ignore_errors=True)
            return
        frames = list(zip(*ep["frames"]))
        arrays: dict[str, np.ndarray] = {"time": np.asarray(frames[0], dtype=np.float64)}
        for name, column in zip(FRAME_FIELDS, frames[1:]):
            arrays[name] = np.stack(column)
        arrays["driver"] = ep["driver"]
        arrays["ids"] = np.asarray(ep["ids"], dtype=str)
        dec = ep["decisions"]
        n = len(ep["ids"])
        arrays["ego_action"] = np.asarray([d["ego_action"] for d in dec], dtype=np.int64)
        arrays["v_des"] = np.asarray([d["v_des"] for d in dec], dtype=np.float64).reshape(len(dec), n)
        arrays["decision_target_lane"] = np.asarray([d["target_lane"] for d in dec], dtype=np.int64).reshape(
            len(dec), n
        )
        arrays["decision_frame"] = np.asarray([d["frame"] for d in dec], dtype=np.int64)
        if dec and all("action_mask" in d for d in dec):
            arrays["ego_action_mask"] = np.asarray([d["action_mask"] for d in dec], dtype=bool)
        for key in sorted({k for d in dec for k in d if k.startswith("reward")}):
            arrays[key] = np.asarray([d.get(key, 0.0) for d in dec], dtype=np.float64)
        np.savez_compressed(folder / "episode.npz", **arrays)
        b = self.base
        meta = {
            "format": FORMAT,
            "seed": ep["seed"],
            "sumo_seed": b.bridge.seed if b.bridge is not None else None,
            "scenario": b.config.scenario,
            "config": to_dict(b.config),
            "outcome": ep["outcome"],
            "total_reward": float(arrays["reward"].sum()) if dec else 0.0,
            "n_cars": n,
            "n_decisions": len(dec),
            "n_sim_steps": len(arrays["time"]) - 1,
            "levels": sorted({int(v) for v in ep["driver"]}),
            "moments": ep["moments"],
        }
        (folder / "meta.json").write_text(json.dumps(stamped(meta), indent=1, default=_json_default))
        self.episodes_written.append(folder)


# -------------------------------------------------------------------- loading

REQUIRED_META = ("format", "config", "outcome", "n_cars", "moments")
REQUIRED_ARRAYS = (
    "time",
    *FRAME_FIELDS,
    "driver",
    "ids",
    "ego_action",
    "v_des",
    "decision_target_lane",
    "decision_frame",
)


@dataclass
class Recording:
    """A loaded episode folder: ``meta`` (meta.json) and ``arrays`` (episode.npz)."""

    path: Path
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]

    @property
    def n_frames(self) -> int:
        return len(self.arrays["time"])

    def env_config(self):
        """The resolved :class:`~levelk_sumo.config.EnvConfig` the episode ran with."""
        from levelk_sumo.config import EnvConfig, from_dict
        from levelk_sumo.errors import ConfigError

        try:
            return from_dict(EnvConfig, self.meta["config"]).validate()
        except (ConfigError, TypeError) as exc:
            raise RecordingError(f"{self.path / 'meta.json'} holds an invalid config ({exc})") from None

    def moment(self, step: int) -> tuple[dict[str, Any], dict[str, Any], Path | None]:
        """(moment entry, snapshot, SUMO state path or None) saved after ``step`` decisions."""
        entries = {m["step"]: m for m in self.meta["moments"]}
        if step not in entries:
            raise RecordingError(
                f"{self.path / 'meta.json'} has no moment at decision step {step}; saved: {sorted(entries)}"
            )
        entry = entries[step]
        snap = load_snapshot(self.path / entry["snapshot"])
        state = None
        if entry.get("sumo_state"):
            state = self.path / entry["sumo_state"]
            _check_sumo_state(state)
        return entry, snap, state


def _check_sumo_state(path: Path) -> None:
    """A SUMO state file must exist and be a well-formed ``<snapshot>`` (SUMO may crash on less)."""
    if not path.is_file():
        raise RecordingError(f"SUMO state file {path} not found")
    xml_root(path, "snapshot", RecordingError, "SUMO state file")


def load_recording(path: str | Path) -> Recording:
    """Load an episode folder (or a file inside it); RecordingError names a missing or corrupt file."""
    path = Path(path)
    if path.is_file():
        path = path.parent
    if not path.is_dir():
        raise RecordingError(f"recording {path} not found (expected a folder with meta.json and episode.npz)")
    meta_path, npz_path = path / "meta.json", path / "episode.npz"
    if not meta_path.is_file():
        raise RecordingError(f"{meta_path} not found: {path} is not a complete recording")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as exc:
        raise RecordingError(f"{meta_path} is corrupt ({exc})") from None
    missing = [k for k in REQUIRED_META if not isinstance(meta, dict) or k not in meta]
    if missing or meta.get("format") != FORMAT:
        raise RecordingError(f"{meta_path} is not a {FORMAT} recording (missing {missing or 'format'})")
    meta = migrate(meta, "recording", meta_path)
    if not npz_path.is_file():
        raise RecordingError(f"{npz_path} not found: {path} is not a complete recording")
    try:
        with np.load(npz_path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise RecordingError(f"{npz_path} is corrupt ({type(exc).__name__}: {exc})") from None
    missing = [k for k in REQUIRED_ARRAYS if k not in arrays]
    if missing:
        raise RecordingError(f"{npz_path} lacks arrays {missing}")
    shape = (len(arrays["time"]), int(meta["n_cars"]))
    bad = [k for k in FRAME_FIELDS if arrays[k].shape != shape]
    if bad:
        raise RecordingError(f"{npz_path}: arrays {bad} are not (frames, cars) = {shape}")
    return Recording(path=path, meta=meta, arrays=arrays)
