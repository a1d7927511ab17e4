"""The level-0 driver, vectorised over cars: cooperative IDM with a yield area, and MOBIL.

Paper section IV-B and DESIGN.md section 4.  Every function takes numpy arrays over all
cars of a scene; neighbour relations come from pairwise (N x N) masks, which for the
paper's <= 52 cars is cheaper than any per-car loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NO_CAR = -1


@dataclass
class IdmArrays:
    """Per-car IDM parameters (SI units)."""

    v_des: np.ndarray  # m/s
    time_headway: np.ndarray  # s
    s_min: np.ndarray  # m
    a_max: np.ndarray  # m/s^2
    d_cmf: np.ndarray  # m/s^2
    delta: np.ndarray  # exponent

    def take(self, idx: np.ndarray) -> "IdmArrays":
        return IdmArrays(*(getattr(self, f)[idx] for f in ("v_des", "time_headway", "s_min", "a_max", "d_cmf", "delta")))


MIN_GAP = 0.01  # m, gaps are floored here so that overlapping cars brake hard instead of dividing by zero
MIN_DESIRED_SPEED = 0.1  # m/s, floor on v_des so that "stop" (v_des = 0) brakes hard but finitely and holds still


def idm_accel(
    v: np.ndarray, params: IdmArrays, gap: np.ndarray, v_leader: np.ndarray, has_leader: np.ndarray
) -> np.ndarray:
    """Intelligent Driver Model acceleration (m/s^2, Treiber et al. 2000).

    ``a = a_max [1 - (v / v_des)^delta - (s* / s)^2]`` with
    ``s* = s_min + v T + v (v - v_leader) / (2 sqrt(a_max d_cmf))``, the interaction term only
    where ``has_leader``.  ``gap`` is bumper to bumper (m).
    """
    v_des = np.maximum(params.v_des, MIN_DESIRED_SPEED)
    free = 1.0 - (np.maximum(v, 0.0) / v_des) ** params.delta
    free = np.where(params.v_des > 0.0, free, np.minimum(free, 0.0))  # "stop" never creeps forward
    s_star = params.s_min + np.maximum(
        0.0, v * params.time_headway + v * (v - v_leader) / (2.0 * np.sqrt(params.a_max * params.d_cmf))
    )
    interaction = np.where(has_leader, (s_star / np.maximum(gap, MIN_GAP)) ** 2, 0.0)
    return params.a_max * (free - interaction)


def lateral_half_extent(heading: np.ndarray, length: float, width: float) -> np.ndarray:
    """Half of a rotated car's extent across the road (m)."""
    return 0.5 * (length * np.abs(np.sin(heading)) + width * np.abs(np.cos(heading)))


def nearest_ahead(dx: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """Index of the closest car ahead (``dx[i, j] = x_j - x_i > 0``) among ``candidates[i, j]``; NO_CAR if none."""
    masked = np.where(candidates & (dx > 0), dx, np.inf)
    idx = np.argmin(masked, axis=1)
    return np.where(np.isfinite(masked[np.arange(len(idx)), idx]), idx, NO_CAR)


def nearest_behind(dx: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """Index of the closest car behind (``dx[i, j] < 0``) among ``candidates[i, j]``; NO_CAR if none."""
    masked = np.where(candidates & (dx < 0), -dx, np.inf)
    idx = np.argmin(masked, axis=1)
    return np.where(np.isfinite(masked[np.arange(len(idx)), idx]), idx, NO_CAR)


def yield_area_intruders(
    y: np.ndarray,
    heading: np.ndarray,
    lanes: np.ndarray,
    lane_low: np.ndarray,
    lane_high: np.ndarray,
    eta_percept: np.ndarray,
    length: float,
    width: float,
) -> np.ndarray:
    """``mask[i, j]``: car j, in a neighbouring lane, reaches into car i's lane by more than ``eta_percept[i]`` (m).

    ``lane_low``/``lane_high`` are the lower/upper boundary (m) of each car's lane.  A negative
    margin makes the driver perceive cars that have not crossed the line yet.
    """
    half = lateral_half_extent(heading, length, width)
    top_edge = y + half  # of car j
    bottom_edge = y - half
    from_below = top_edge[None, :] - lane_low[:, None]  # j below i's lane reaching up into it
    from_above = lane_high[:, None] - bottom_edge[None, :]
    lane_diff = lanes[None, :] - lanes[:, None]
    intrusion = np.where(lane_diff == -1, from_below, np.where(lane_diff == 1, from_above, -np.inf))
    return intrusion > eta_percept[:, None]


def select_leaders(
    dx: np.ndarray, same_lane: np.ndarray, intruders: np.ndarray, yields: np.ndarray
) -> np.ndarray:
    """Leader of each car: nearest car ahead in its lane, or in its yield area where ``yields[i]``."""
    candidates = same_lane | (intruders & yields[:, None])
    np.fill_diagonal(candidates, False)
    return nearest_ahead(dx, candidates)


def lane_leaders(x: np.ndarray, lanes: np.ndarray) -> np.ndarray:
    """Nearest car ahead in the same lane (by centre), from one sort: O(N log N)."""
    order = np.lexsort((x, lanes))
    ahead, behind = order[1:], order[:-1]
    same = lanes[ahead] == lanes[behind]
    leader = np.full(len(x), NO_CAR)
    leader[behind[same]] = ahead[same]
    return leader


def cooperative_leaders(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    lanes: np.ndarray,
    lane_low: np.ndarray,
    lane_high: np.ndarray,
    eta_percept: np.ndarray,
    yields: np.ndarray,
    length: float,
    width: float,
) -> np.ndarray:
    """Leaders under the cooperative IDM, the same as :func:`select_leaders` but without N x N work.

    Own-lane leaders come from one sort; yield-area leaders are searched only between the
    cars that drew "yield" this step and the cars that reach across a lane line at all.
    ``lane_low``/``lane_high`` are per-lane boundaries (m), indexed by lane.
    """
    leader = lane_leaders(x, lanes)
    deciders = np.flatnonzero(yields)
    if deciders.size == 0:
        return leader
    half = lateral_half_extent(heading, length, width)
    reach_up = y + half - lane_high[lanes]  # how far each car reaches into the lane above (m)
    reach_down = lane_low[lanes] - (y - half)
    candidates = np.flatnonzero(np.maximum(reach_up, reach_down) > eta_percept[deciders].min())
    if candidates.size == 0:
        return leader
    lane_diff = lanes[candidates][None, :] - lanes[deciders][:, None]
    intrusion = np.where(lane_diff == -1, reach_up[candidates], np.where(lane_diff == 1, reach_down[candidates], -np.inf))
    dx = x[candidates][None, :] - x[deciders][:, None]
    dist = np.where((intrusion > eta_percept[deciders][:, None]) & (dx > 0), dx, np.inf)
    best = np.argmin(dist, axis=1)
    best_dist = dist[np.arange(deciders.size), best]
    own = leader[deciders]
    own_dist = np.where(own != NO_CAR, x[np.where(own != NO_CAR, own, 0)] - x[deciders], np.inf)
    closer = best_dist < own_dist
    leader[deciders[closer]] = candidates[best[closer]]
    return leader


def gap_and_speed(
    x: np.ndarray, vx: np.ndarray, leader: np.ndarray, length: float, query_x: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bumper gap (m) to ``leader`` and its speed; ``has`` is False where there is no leader."""
    qx = x if query_x is None else query_x
    has = leader != NO_CAR
    safe = np.where(has, leader, 0)
    gap = np.where(has, x[safe] - qx - length, np.inf)
    return gap, np.where(has, vx[safe], 0.0), has


@dataclass(frozen=True)
class MobilDecision:
    """Per-car outcome of one MOBIL evaluation."""

    target_lane: np.ndarray  # lane index each car should track
    changed: np.ndarray  # bool, a lane change was started


def mobil_lane_choice(
    x: np.ndarray,
    vx: np.ndarray,
    lanes: np.ndarray,
    n_lanes: int,
    params: IdmArrays,
    length: float,
    politeness: float,
    safe_braking: float,
    advantage_threshold: float,
    deciders: np.ndarray,
) -> MobilDecision:
    """MOBIL (Kesting et al. 2007) for the cars in ``deciders`` (bool mask), all lanes at once.

    For each candidate lane ``l +- 1``: the car's own gain ``a_new - a_old`` plus
    ``politeness`` times the gains of the new follower and the old follower must exceed
    ``advantage_threshold``, and the new follower must not brake harder than ``safe_braking``.
    The best admissible candidate wins.  Accelerations use plain IDM on lane leaders.
    """
    n = len(x)
    dx = x[None, :] - x[:, None]
    not_self = ~np.eye(n, dtype=bool)
    same = (lanes[None, :] == lanes[:, None]) & not_self
    own_leader = nearest_ahead(dx, same)
    own_follower = nearest_behind(dx, same)
    gap, v_lead, has = gap_and_speed(x, vx, own_leader, length)
    a_self_old = idm_accel(vx, params, gap, v_lead, has)

    # old follower: now behind me, after my change behind my old leader
    of = own_follower
    of_has = of != NO_CAR
    of_safe = np.where(of_has, of, 0)
    p_of = params.take(of_safe)
    of_gap_old = np.where(of_has, x - x[of_safe] - length, np.inf)
    a_of_old = idm_accel(vx[of_safe], p_of, of_gap_old, vx, of_has)
    of_gap_new = np.where(has, gap + x - x[of_safe], np.inf)  # to my old leader
    a_of_new = idm_accel(vx[of_safe], p_of, of_gap_new, v_lead, has)
    of_gain = np.where(of_has, a_of_new - a_of_old, 0.0)

    best_gain = np.full(n, -np.inf)
    target = lanes.copy()
    for direction in (-1, 1):  # two candidate lanes, each vectorised over all cars
        cand = lanes + direction
        valid = deciders & (cand >= 0) & (cand < n_lanes)
        in_cand = (lanes[None, :] == cand[:, None]) & not_self
        new_leader = nearest_ahead(dx, in_cand)
        new_follower = nearest_behind(dx, in_cand)
        nl_gap, nl_v, nl_has = gap_and_speed(x, vx, new_leader, length)
        a_self_new = idm_accel(vx, params, nl_gap, nl_v, nl_has)
        nf_has = new_follower != NO_CAR
        nf = np.where(nf_has, new_follower, 0)
        p_nf = params.take(nf)
        nf_gap_new = np.where(nf_has, x - x[nf] - length, np.inf)
        a_nf_new = idm_accel(vx[nf], p_nf, nf_gap_new, vx, nf_has)
        nf_gap_old = np.where(nl_has & nf_has, x[np.where(nl_has, new_leader, 0)] - x[nf] - length, np.inf)
        a_nf_old = idm_accel(vx[nf], p_nf, nf_gap_old, nl_v, nl_has & nf_has)
        nf_gain = np.where(nf_has, a_nf_new - a_nf_old, 0.0)
        safe = (~nf_has | (a_nf_new >= -safe_braking)) & (nl_gap > 0) & (~nf_has | (nf_gap_new > 0))
        incentive = a_self_new - a_self_old + politeness * (nf_gain + of_gain)
        ok = valid & safe & (incentive > advantage_threshold) & (incentive > best_gain)
        best_gain = np.where(ok, incentive, best_gain)
        target = np.where(ok, cand, target)
    return MobilDecision(target_lane=target, changed=target != lanes)


def sample_idm_arrays(rng: np.random.Generator, n: int, ranges: dict[str, tuple[float, float]]) -> IdmArrays:
    """Draw per-car IDM parameters from uniform ranges (Table I)."""
    u = lambda key: rng.uniform(*ranges[key], size=n)  # noqa: E731
    return IdmArrays(
        v_des=u("v_des"), time_headway=u("time_headway"), s_min=u("s_min"), a_max=u("a_max"), d_cmf=u("d_cmf"), delta=u("delta")
    )
