"""Replay a recorded episode in sumo-gui, or continue the co-simulation from a saved moment.

``python -m levelk_sumo.cli replay RECORDING`` (or ``make replay RECORDING=...``):

* default: push the recorded poses into sumo-gui step by step (``--delay`` s per 0.1 s
  step, ``--step-by-step`` waits for Enter; sumo-gui's stop/run buttons pause it, TraCI waits),
  the view following the ego, cars coloured by level as in the env;
* ``--from-moment K``: load the moment saved after K decisions (SUMO state + the project's
  snapshot) into a live env and continue the episode with the recorded ego actions, or with
  ``--policy PATH`` (``levelk_sumo.agents.store.load_policy``); prints how far the continued
  poses are from the recorded ones;
* ``--headless``: the same with plain SUMO (libsumo), for scripts and tests;
* ``--screenshot PATH``: save sumo-gui's view at sim step ``--screenshot-at`` (default: the
  last step shown);
* ``--gif FILE``: write steps ``--first-step..--last-step`` as an animated GIF instead, one
  frame every ``--every`` (default 1) 0.1 s steps at ``--fps`` (default 10) frames per second,
  a top-down view 80 m long following the ego, 640 px wide (``levelk_sumo.reporting.animation``;
  drawn with numpy: no SUMO, no display).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from levelk_sumo.agents.store import load_background_policies, load_policy
from levelk_sumo.envs.recording import Recording
from levelk_sumo.errors import ConfigError
from levelk_sumo.rules import car_colours, learned_levels

TYPES = ("ego", "blocked", "car")
EgoPolicy = Callable[[np.ndarray], int]


def _ask(prompt: str) -> str:
    try:
        return input(prompt).strip().lower()
    except EOFError:  # no terminal (e.g. docker run without -it): stop waiting
        return "q"


class _Viewer:
    """Per-0.1 s-step pacing (delay / Enter), the screenshot and the final wait of a replay."""

    def __init__(
        self,
        bridge,
        delay: float = 0.0,
        step_by_step: bool = False,
        screenshot: str | Path | None = None,
        screenshot_at: int | None = None,
        keep_open: bool = False,
    ):
        self.bridge, self.delay, self.step_by_step, self.keep_open = bridge, delay, step_by_step, keep_open
        self.screenshot = Path(screenshot).resolve() if screenshot else None
        self.screenshot_at = screenshot_at
        self.requested = self.pending = False
        self.quit = False

    def _request(self) -> None:
        self.bridge.screenshot(self.screenshot)  # canvas size; sumo-gui writes it during the next step
        self.requested = self.pending = True

    def frame(self, k: int) -> None:
        """Call after SUMO stepped to frame ``k`` (sim step index of the recording)."""
        self.pending = False  # a screenshot requested before this step is written now
        if self.screenshot is not None and k == self.screenshot_at:
            self._request()
        if self.step_by_step:
            if _ask(f"step {k}: Enter for the next, q to quit ") == "q":
                self.quit = True
        elif self.delay > 0:
            time.sleep(self.delay)

    def finish(self, poses: tuple) -> Path | None:
        """Take the screenshot if not done yet (the last frame), wait for it on disk, then for Enter if asked."""
        shot = None
        if self.screenshot is not None:
            if not self.requested:
                self._request()
            if self.pending:  # one more step with the same poses
                self.bridge.set_poses(*poses)
                self.bridge.step()
            deadline = time.monotonic() + 10
            while (
                not (self.screenshot.exists() and self.screenshot.stat().st_size > 0)
                and time.monotonic() < deadline
            ):
                time.sleep(0.05)
            if not self.screenshot.exists():
                raise RuntimeError(f"sumo-gui did not write the screenshot {self.screenshot}")
            shot = self.screenshot
        if self.keep_open and self.bridge.gui:
            _ask("Enter to close sumo-gui ")
        return shot


def _follow(bridge, ego_id: str, x: float, zoom: float | None) -> None:
    """sumo-gui follows the ego; ``zoom`` [%] (None: the scenario's view settings)."""
    if zoom is not None:
        bridge.set_view(x, 3.0, zoom)
    bridge.track(ego_id)


def _check_display(gui: bool, screenshot) -> None:
    if gui and not os.environ.get("DISPLAY") and os.name != "nt":
        raise ConfigError(
            "sumo-gui needs an X display: set DISPLAY (e.g. run under xvfb-run) or use --headless"
        )
    if screenshot and not gui:
        raise ConfigError(
            "--screenshot needs sumo-gui; drop --headless (run under Xvfb if there is no display)"
        )


def play(
    rec: Recording,
    gui: bool = True,
    delay: float = 0.0,
    step_by_step: bool = False,
    first: int = 0,
    last: int | None = None,
    screenshot: str | Path | None = None,
    screenshot_at: int | None = None,
    keep_open: bool = False,
    zoom: float | None = None,
) -> dict[str, Any]:
    """Show frames ``first..last`` of a recording in sumo-gui (or headless SUMO).

    Returns ``frames`` shown and ``max_pose_error`` [m]: the largest distance between the
    pose SUMO reports and the recorded one (x, y).
    """
    from levelk_sumo.sumo.bridge import SumoBridge
    from levelk_sumo.sumo.scenarios import scenario_files

    _check_display(gui, screenshot)
    a = rec.arrays
    last = rec.n_frames - 1 if last is None else min(int(last), rec.n_frames - 1)
    if not 0 <= first <= last:
        raise ConfigError(f"--first-step must be in 0..{last}, got {first}")
    files = scenario_files(rec.meta.get("scenario", "merge"))
    ids = [str(i) for i in a["ids"]]
    types = [TYPES[min(k, 2)] for k in range(len(ids))]
    error = 0.0
    step = rec.env_config().sim_step  # s: SUMO shows the frames at the episode's own step
    with SumoBridge(files.sumocfg, gui=gui, view_settings=files.view_settings, step_length=step) as bridge:
        bridge.start(int(rec.meta.get("sumo_seed") or 0))
        bridge.add_vehicles(ids, types, a["lane"][first], a["speed"][first])
        bridge.set_colors(ids, car_colours(a["driver"]))
        if gui:
            _follow(bridge, ids[0], float(a["x"][first][0]), zoom)
        viewer = _Viewer(bridge, delay, step_by_step, screenshot, screenshot_at, keep_open)
        k = first
        for k in range(first, last + 1):
            poses = (a["x"][k], a["y"][k], a["heading"][k], a["speed"][k], a["lane"][k])
            bridge.set_poses(*poses)
            bridge.step()
            st = bridge.read_state()
            error = max(error, float(np.max(np.hypot(st["x"] - a["x"][k], st["y"] - a["y"][k]))))
            viewer.frame(k)
            if viewer.quit:
                break
        shot = viewer.finish(poses)
    return {"frames": k - first + 1, "max_pose_error": error, "screenshot": shot}


def load_ego_policy(path: str | Path) -> EgoPolicy:
    """The ego's policy of ``--policy``: a model.zip (or its folder) as obs -> action."""
    policy = load_policy(path)
    return (
        policy
        if not hasattr(policy, "act")
        else (lambda obs: int(np.asarray(policy.act(obs[None])).reshape(-1)[0]))
    )


def _background_policies(config, store: str | Path | None) -> dict[int, Any]:
    return load_background_policies(config, store) if learned_levels(config.population) else {}


def continue_from(
    rec: Recording,
    step: int,
    gui: bool = False,
    ego_policy: EgoPolicy | None = None,
    store: str | Path | None = None,
    delay: float = 0.0,
    step_by_step: bool = False,
    screenshot: str | Path | None = None,
    screenshot_at: int | None = None,
    keep_open: bool = False,
    zoom: float | None = None,
    max_decisions: int | None = None,
) -> dict[str, Any]:
    """Restore the moment saved after ``step`` decisions into a live env and continue the episode.

    The ego follows the recorded actions after that moment unless ``ego_policy`` (obs -> action)
    is given; background cars run their own drivers (learned levels from the policy store
    ``store``).  Returns the continued ``frames`` (dict of (T, n) arrays x, y, heading, speed,
    lane), the ``outcome`` beside ``recorded_outcome``, and, while the ego actions are the
    recorded ones, ``max_pose_error`` [m] (project state) and ``max_sumo_error`` [m] (poses
    SUMO reports) against the recorded frames.
    """
    from levelk_sumo.envs.merge_env import EGO, LevelKMergeEnv

    _check_display(gui, screenshot)
    config = rec.env_config()
    entry, snap, sumo_state = rec.moment(step)
    recorded_actions = rec.arrays["ego_action"][step:]
    env = LevelKMergeEnv(
        config, render_mode="human" if gui else None, background_policies=_background_policies(config, store)
    )
    frames: dict[str, list] = {n: [] for n in ("x", "y", "heading", "speed", "lane", "sumo_x", "sumo_y")}
    try:
        try:
            obs = env.restore(snap, sumo_state)
        except ConfigError as exc:  # SUMO drops cars that were off its lanes from a saved state
            print(f"note: {exc}; re-adding every car at the snapshot's poses instead", file=sys.stderr)
            env.bridge.reload(env.bridge.seed or 0)  # a fresh SUMO (the dropped car may still be queued)
            obs, sumo_state = env.restore(snap, None), None
        bridge = env.bridge
        if gui:
            bridge.set_colors(env.ids, env.car_colours())
            _follow(bridge, env.ids[EGO], float(env.state.x[EGO]), zoom)
        viewer = _Viewer(bridge, delay, step_by_step, screenshot, screenshot_at, keep_open)
        k0 = int(entry["sim_step"])

        def on_step() -> None:
            s = env.state
            for name, v in (
                ("x", s.x),
                ("y", s.y),
                ("heading", s.heading),
                ("speed", s.speed),
                ("lane", env.lanes),
            ):
                frames[name].append(np.array(v))
            st = bridge.read_state()
            frames["sumo_x"].append(st["x"])
            frames["sumo_y"].append(st["y"])
            viewer.frame(k0 + len(frames["x"]))

        env.sim_step_listeners.append(on_step)
        outcome, decisions, reward = env.outcome, 0, 0.0
        while outcome is None and not viewer.quit and (max_decisions is None or decisions < max_decisions):
            if ego_policy is not None:  # a level trained with the safety layer acts on its masks
                action = int(
                    ego_policy(obs, env.action_masks())
                    if getattr(ego_policy, "masked", False)
                    else ego_policy(obs)
                )
            elif decisions < len(recorded_actions):
                action = int(recorded_actions[decisions])
            else:
                break  # the recording ends here (it was cut short)
            obs, r, _, _, info = env.step(action)
            reward += r
            decisions += 1
            outcome = info["outcome"]
        s = env.state
        shot = viewer.finish((s.x, s.y, s.heading, s.speed, env.lanes))
    finally:
        env.close()
    out = {n: np.array(v) for n, v in frames.items()}
    result: dict[str, Any] = {
        "moment": entry,
        "sumo_state": sumo_state,
        "frames": out,
        "decisions": decisions,
        "outcome": outcome,
        "recorded_outcome": rec.meta["outcome"],
        "reward": reward,
        "screenshot": shot,
    }
    if ego_policy is None and len(out["x"]):
        a, t = rec.arrays, len(out["x"])
        ref = slice(k0 + 1, k0 + 1 + t)
        if a["x"][ref].shape == out["x"].shape:
            result["max_pose_error"] = float(np.max(np.hypot(out["x"] - a["x"][ref], out["y"] - a["y"][ref])))
            result["max_sumo_error"] = float(
                np.max(np.hypot(out["sumo_x"] - a["x"][ref], out["sumo_y"] - a["y"][ref]))
            )
    return result
