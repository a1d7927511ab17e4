"""What a scene does under other ego actions: decisions replayed with the project's kinematics alone.

From a saved decision point (:func:`moving_state`) the ego takes given actions, the background
decides as it would on each replayed scene, and the 0.1 s steps follow without SUMO (paper
traffic only: SUMO's own cars cannot be replayed without it); the env's state is put back
afterwards.  Two uses:

* the env's unavoidable-at-spawn check (docs/model.md section 12, ``info["unavoidable_at_spawn"]``):
  :class:`SpawnCheck` keeps the scene before the first decision and, for a collision within
  :data:`SPAWN_WINDOW`, searches every sequence of the ego's actions over that window
  (:func:`unavoidable_at_spawn`);
* the play-outs of :mod:`levelk_sumo.evaluation.collision_causes` (:func:`decision_state`,
  :func:`play_out`, also the env's methods of those names).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from levelk_sumo.errors import ConfigError
from levelk_sumo.sim.collision import collisions_with
from levelk_sumo.sim.spawn import EGO

SPAWN_WINDOW = (
    2.0  # s: a collision this early is checked for being unavoidable at spawn (docs/model.md section 12)
)
SPAWN_SEARCH_BUDGET = 2000  # decisions replayed at most by that check
#: The env's per-car arrays a decision and its steps change, besides the car states and desired speeds.
MOVING_ARRAYS = ("lanes", "target_lanes", "yield_intruder", "yield_kept")


def moving_state(env) -> dict[str, Any]:
    """Copies of everything a decision and its steps change (no SUMO), for replaying them."""
    saved = {name: getattr(env, name).copy() for name in MOVING_ARRAYS}
    saved.update(
        state=env.state.copy(),
        v_des=env.idm.v_des.copy(),
        time=env.time,
        rng=env.np_random.bit_generator.state,
    )
    return saved


def set_moving_state(env, saved: dict[str, Any]) -> None:
    """Put the env back at a :func:`moving_state`."""
    for name in MOVING_ARRAYS:
        setattr(env, name, saved[name].copy())
    for name in ("x", "y", "vx", "vy", "heading", "steering"):
        getattr(env.state, name)[:] = getattr(saved["state"], name)
    env.idm.v_des[:] = saved["v_des"]
    env.time = saved["time"]
    env.np_random.bit_generator.state = saved["rng"]


def decide_all(env, action: int) -> None:
    """A decision point without SUMO: the ego takes ``action`` (a rule-based ego too), the background decides."""
    ego = np.array([EGO])
    env._apply_actions(ego, np.array([action]))
    env._decide_background()
    env._apply_actions(ego, np.array([action]))  # a rule-based ego's lane choice is the action's too


# ------------------------------------------------------------------ play-outs (collision causes)


def decision_state(env) -> dict[str, Any]:
    """What the next decision and its steps start from (a copy; no SUMO state): for :func:`play_out`.
    Paper traffic only, since SUMO's own cars cannot be replayed without SUMO."""
    if env.state is None:
        raise RuntimeError("call reset() before decision_state()")
    if not env.traffic.replayable:
        raise ConfigError(
            "decision_state/play_out replay the project's own kinematics: traffic: sumo cannot be replayed"
        )
    if env.config.background_collisions != "pass":
        raise ConfigError(
            "decision_state/play_out replay no wrecks: they take background_collisions: pass only"
        )
    return moving_state(env)


def play_out(env, start: dict[str, Any], actions, steps: int) -> tuple[int | None, list[int]]:
    """From ``start`` (:func:`decision_state`): the ego takes ``actions`` one per decision (the last
    one held), the background deciding as it would, for up to ``steps`` 0.1 s steps (no SUMO).
    Returns the step (1..) of the ego's first contact, or None, and the cars it touches then.
    The env's state is put back afterwards."""
    actions = [int(a) for a in actions] or [0]
    final = moving_state(env)
    period = env.config.decision_period
    veh = env.config.vehicle
    try:
        set_moving_state(env, start)
        for k in range(steps):
            if k % period == 0:
                decide_all(env, actions[min(k // period, len(actions) - 1)])
            if env._advance():
                s = env.state
                return k + 1, collisions_with(EGO, s.x, s.y, s.heading, veh.length, veh.width).tolist()
        return None, []
    finally:
        set_moving_state(env, final)


# ------------------------------------------------------------------ unavoidable at spawn


def _state_key(env) -> bytes:
    """What the next decisions depend on, minus the ego's command (the next action sets it anew)."""
    s = env.state
    others = np.arange(len(s.x)) != EGO
    parts = [
        s.x,
        s.y,
        s.vx,
        s.vy,
        s.heading,
        s.steering,
        env.lanes,
        env.target_lanes[others],
        env.idm.v_des[others],
        env.yield_intruder,
        env.yield_kept,
    ]
    return b"".join(np.ascontiguousarray(part).tobytes() for part in parts)


def _some_actions_escape(
    env, start: dict[str, Any], decisions: int, budget: list[int], seen: set
) -> bool | None:
    """Does some sequence of ``decisions`` actions from the decision point ``start`` get through them
    without a collision?  None when the search ran out of ``budget`` (decisions replayed)."""
    period = env.config.decision_period
    for action in range(env.action_space.n):
        if budget[0] <= 0:
            return None
        budget[0] -= 1
        set_moving_state(env, start)
        decide_all(env, action)
        if any(env._advance() for _ in range(period)):
            continue
        if decisions == 1:
            return True
        key = _state_key(env)
        if key in seen:  # another action led to the very same scene: searched already
            continue
        seen.add(key)
        found = _some_actions_escape(env, moving_state(env), decisions - 1, budget, seen)
        if found is None or found:
            return found
    return False


def unavoidable_at_spawn(env, spawn: dict[str, Any], decisions: int) -> bool:
    """Docs/model.md section 12: a collision in the first ``decisions`` decisions is unavoidable at spawn
    if every sequence of the ego's actions over them collides within them too.  The search replays the
    decisions from ``spawn`` (:func:`moving_state` before the first; the same yield draws, the background
    deciding on each replayed scene, no SUMO) and puts the env's state back afterwards; a search over
    its budget shows nothing (False)."""
    final = moving_state(env)
    try:
        return _some_actions_escape(env, spawn, decisions, [SPAWN_SEARCH_BUDGET], set()) is False
    finally:
        set_moving_state(env, final)


class SpawnCheck:
    """The env's unavoidable-at-spawn check: the scene before the first decision, kept (paper traffic
    only) through the decisions of :data:`SPAWN_WINDOW`; every other episode pays that one copy."""

    def __init__(self, env):
        self.env = env
        self.decisions = int(
            np.ceil(SPAWN_WINDOW / (env.config.sim_step * env.config.decision_period) - 1e-9)
        )
        self.spawn: dict[str, Any] | None = None

    def forget(self) -> None:
        """A new episode or a restored moment: no spawn kept."""
        self.spawn = None

    def before_decision(self) -> None:
        """At the first decision of a replayable episode: keep the scene."""
        if self.env.decisions == 0 and self.env.traffic.replayable:
            self.spawn = moving_state(self.env)

    def after_decision(self, collided: bool) -> None:
        """After a decision's steps: a collision within the window sets ``env.unavoidable_at_spawn``
        by the search; the scene is forgotten past the window or at the episode's end."""
        env = self.env
        if self.spawn is None:
            return
        if collided and env.time <= SPAWN_WINDOW + 1e-9:
            env.unavoidable_at_spawn = unavoidable_at_spawn(env, self.spawn, self.decisions)
        if env.done or env.decisions >= self.decisions:
            self.spawn = None
