"""The ego's fail-safe shield in the env (``safety.mode: shield``; docs/model.md section 12).

Before a decision the shield verifies each of the ego's 6 actions (:func:`levelk_sumo.sim.shield.verified_actions`)
and reports them as the ego's action mask.  The requested action is executed if it passes; else the
first that passes in :func:`replacement_order`; else the ego follows its last verified fail-safe
manoeuvre (the plan) for the decision.  Every 0.1 s step of an executed action is checked again on
the state the kernel actually reached (the other cars' bounds from the step's start): if its fail-safe
manoeuvre passes it becomes the plan, else the ego takes the plan's next control instead and keeps to
the plan for the rest of the decision.  The ego is thus always on a verified fail-safe manoeuvre,
from its first verified step on.
"""

from __future__ import annotations

import numpy as np

from levelk_sumo.sim.dynamics import pd_lateral_accel, step_car
from levelk_sumo.sim.shield import (
    BREACHES,
    SAFE,
    bounds_arrays,
    breached_assumption,
    check_scene,
    failsafe_brakes,
    shield_params,
    verify_scene,
)
from levelk_sumo.sim.spawn import EGO

__all__ = ["FAILSAFE", "EgoShield", "replacement_order"]

FAILSAFE = -1  # the executed "action" of a decision on the fail-safe plan
N_ACTIONS = 6


def replacement_order(action: int) -> list[int]:
    """The actions tried, in turn, when ``action`` is refused: the same lateral choice first, then the
    nearest desired speed, the slower one first where two are as near (``a = 3 * change + speed index``)."""
    change, speed = divmod(int(action), 3)
    others = [a for a in range(N_ACTIONS) if a != action]
    return sorted(others, key=lambda a: (a // 3 != change, abs(a % 3 - speed), a % 3 > speed))


class EgoShield:
    """The shield's state over an episode: the verified actions of the next decision, the plan (the
    fail-safe controls of the last verified step) and what it did in the last decision."""

    def __init__(self, env):
        self.env = env
        self.params = shield_params(env.config, env.road)
        self.max_steps = int(self.params[0]["max_steps"])
        self.brakes = failsafe_brakes(env.config)  # m/s^2, the fail-safe manoeuvres' braking levels
        self.centres = np.asarray(env.road.lane_centres_y, dtype=np.float64)
        self.top_speed = float(np.max(env._speeds))

    # ------------------------------------------------------------------ episode state

    def reset(self) -> None:
        """A new episode (or a restored moment): the plan is the fail-safe manoeuvre from here, checked."""
        n = len(self.env.state.x)
        self._bounds = bounds_arrays(n, self.params)  # lo, hi, done: the other cars' bounds of the last check
        self._buffer = np.zeros((self.max_steps, 3))
        cars = self._cars()
        code = self._check(cars, np.empty((0, 6)))
        self.start_verified = code == SAFE  # from the spawn there may be no verified manoeuvre yet
        self.verified = self.start_verified  # the ego is on a manoeuvre that passed
        self._keep_plan(cars[EGO])
        self.mask: np.ndarray | None = None
        self.requested = self.executed = FAILSAFE
        self.on_plan = False
        self.intervened = False
        self.plan_steps = 0  # steps of the last decision taken on the plan

    def _keep_plan(self, start: np.ndarray) -> None:
        cars, per_car, self._plan_prefix = (
            self._checked
        )  # the scene the plan's check took, its prefix's steps
        self._plan_scene = (cars.copy(), *(np.array(a) for a in per_car))
        self.plan = self._buffer.copy()
        self.plan_rows = self._rows
        self.plan_brake = float(self.brakes[self._level])  # m/s^2, the braking of the plan's manoeuvre
        self.plan_next = 0
        self.plan_target = float(self.centres[self.env.road.lane_of(start[1])])

    # ------------------------------------------------------------------ checks

    def _cars(self) -> np.ndarray:
        s = self.env.state
        return np.stack([s.x, s.y, s.vx, s.vy, s.heading, s.steering], axis=1)

    def _per_car(self, cars: np.ndarray):
        env = self.env
        speed = np.hypot(cars[:, 2], cars[:, 3])
        v_cap = np.maximum(np.maximum(speed, env.idm.v_des), self.top_speed)
        return self.centres[env.target_lanes], env.movable, env.idm.a_max, v_cap

    def _check(self, cars: np.ndarray, prefix: np.ndarray) -> int:
        """:func:`~levelk_sumo.sim.shield.check_scene` of the ego from ``cars`` (n, 6) along ``prefix`` (k, 6)."""
        per_car = self._per_car(cars)
        code, self._rows, self.culprit, self._level = check_scene(
            EGO, cars, prefix, *per_car, self.centres, self.params, self.brakes, self._buffer, self._bounds
        )
        self._checked = (cars, per_car, len(prefix))
        return code

    def verify(self) -> np.ndarray:
        """The actions that pass now (bool (6,)), for the next decision."""
        env = self.env
        cars = self._cars()
        idm = np.array(
            [getattr(env.idm, f)[EGO] for f in ("time_headway", "s_min", "a_max", "d_cmf", "delta")]
        )
        self.mask, self.results = verify_scene(
            EGO, cars, *self._per_car(cars), idm, env._speeds, self.centres, self.params, self.brakes,
            self._bounds,
        )  # fmt: skip
        return self.mask

    def action_mask(self) -> np.ndarray:
        """The verified actions, or where none is, action 0 alone ("stay" at 0 m/s, the fail-safe's
        stand-in: the ego follows its plan whatever it requests)."""
        mask = self.verify() if self.mask is None else self.mask
        return mask.copy() if mask.any() else np.arange(N_ACTIONS) == 0

    # ------------------------------------------------------------------ a decision and its steps

    def choose(self, action: int) -> int:
        """The action executed for a requested one: itself if verified, else the first verified one of
        :func:`replacement_order`, else :data:`FAILSAFE`."""
        mask = self.verify() if self.mask is None else self.mask
        executed = FAILSAFE
        for candidate in [int(action), *replacement_order(action)]:
            if mask[candidate]:
                executed = candidate
                break
        self.requested, self.executed = int(action), executed
        self.on_plan = executed == FAILSAFE
        self.intervened = executed != action
        self.plan_steps = 0
        self.mask = None
        return executed

    def command_plan(self) -> None:
        """The ego's command while on the plan ("stay" in the plan's lane at 0 m/s), as others see it."""
        env = self.env
        env.idm.v_des[EGO] = 0.0
        env.target_lanes[EGO] = int(env.road.lane_of(self.plan_target))

    def after_kernel_step(self, before: np.ndarray) -> None:
        """After the kernel moved every car from ``before`` (n, 6): keep the ego's step if its fail-safe
        manoeuvre passes (it becomes the plan), else put the ego on the plan's next control instead."""
        if not self.on_plan:
            reached = self._cars()[EGO]
            if self._check(before, reached[None, :]) == SAFE:
                self._keep_plan(reached)
                self.verified = True
                return
            self.on_plan = self.intervened = True
            self.command_plan()
        self._follow_plan(before[EGO])
        self.plan_steps += 1

    def _follow_plan(self, start: np.ndarray) -> None:
        """The ego's step from ``start`` (6,) by the plan's next control (past its end: the same law,
        braking at the plan's level to a stand on the plan's lane centre)."""
        env, s = self.env, self.env.state
        if self.plan_next < self.plan_rows:
            a_lon, a_lat, error = self.plan[self.plan_next]
        else:
            p = self.params[0]
            a_lon = -self.plan_brake
            a_lat = pd_lateral_accel(start[1], start[3], self.plan_target, p["kp"], p["kd"])
            error = self.plan_target - start[1]
        self.plan_next += 1
        new = step_car(*start, a_lon, a_lat, error, self.params[0])
        s.x[EGO], s.y[EGO], s.vx[EGO], s.vy[EGO], s.heading[EGO], s.steering[EGO] = new
        env.lanes[EGO] = int(env.road.lane_of(new[1]))

    def breach(self, touched) -> str:
        """What a collision the ego caused with the cars ``touched`` breaks (the first of
        :data:`~levelk_sumo.sim.shield.BREACHES` among the cars; docs/model.md section 12): checked
        against the plan's check, from its start to now."""
        if not self.verified:
            return BREACHES[0]
        if len(touched) == 0:
            return "no_footprint_contact"
        env, cars = self.env, self._cars()
        found = [
            breached_assumption(
                int(j),
                cars[j],
                float(self.centres[env.target_lanes[j]]),
                self._plan_scene,
                self._plan_prefix + self.plan_next,  # steps since the plan's check began
                self.params,
            )  # fmt: skip
            for j in touched
        ]
        return min(found, key=BREACHES.index)

    def info(self) -> dict:
        """The last decision's entries of the env's ``info``."""
        return {
            "shield_requested": self.requested,
            "shield_action": self.executed,  # FAILSAFE: the ego followed its plan
            "shield_intervened": bool(self.intervened),
            "shield_plan_steps": self.plan_steps,
            "shield_start_verified": bool(self.start_verified),  # the fail-safe from the spawn passed
        }
