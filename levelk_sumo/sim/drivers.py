"""The level-0 driver over all cars of a scene: cooperative IDM with a yield area, and MOBIL.

Paper section IV-B and docs/model.md section 3.  The kernels are compiled with numba: the
neighbour searches are O(N^2) loops over the <= 52 cars of a scene, which compiled cost a
few microseconds, where numpy would need dozens of temporary N x N arrays per step.  Each
formula exists once, as a scalar function, used by every caller.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from levelk_sumo.sim.kernels import njit  # numba's, with the first-run compilation notice

NO_CAR = -1
MIN_GAP = 0.01  # m, gaps are floored here so that overlapping cars brake hard instead of dividing by zero
MIN_DESIRED_SPEED = 0.1  # m/s, floor on v_des in the free-road term; v_des = 0 brakes to a stop and holds it


class IdmTuple(NamedTuple):
    """Per-car IDM parameters as a namedtuple the compiled kernels take (SI units, float64 arrays)."""

    v_des: np.ndarray  # m/s
    time_headway: np.ndarray  # s
    s_min: np.ndarray  # m
    a_max: np.ndarray  # m/s^2
    d_cmf: np.ndarray  # m/s^2
    delta: np.ndarray  # exponent


class IdmArrays(IdmTuple):
    """Per-car IDM parameters (SI units): an :class:`IdmTuple` with the env's helpers."""

    __slots__ = ()
    FIELDS = IdmTuple._fields

    def take(self, idx: np.ndarray) -> IdmArrays:
        return IdmArrays(*(a[idx] for a in self))

    def as_tuple(self) -> IdmTuple:
        """The same arrays (not copies) as a plain :class:`IdmTuple`, the type the kernels are compiled for."""
        return IdmTuple(*self)


@njit(cache=True)
def idm_scalar(v, v_des, time_headway, s_min, a_max, d_cmf, delta, gap, v_leader, has_leader):
    """Intelligent Driver Model acceleration (m/s^2, Treiber et al. 2000).

    ``a = a_max [1 - (v / v_des)^delta - (s* / s)^2]`` with
    ``s* = s_min + max(0, v T + v (v - v_leader) / (2 sqrt(a_max d_cmf)))``; the interaction
    term only with a leader; ``gap`` (m) is bumper to bumper.
    """
    free = 1.0 - (max(v, 0.0) / max(v_des, MIN_DESIRED_SPEED)) ** delta
    if v_des <= 0.0:
        free = min(free, 0.0)  # "stop": brake, never creep forward
    if not has_leader:
        return a_max * free
    s_star = s_min + max(0.0, v * time_headway + v * (v - v_leader) / (2.0 * np.sqrt(a_max * d_cmf)))
    return a_max * (free - (s_star / max(gap, MIN_GAP)) ** 2)


@njit(cache=True)
def _idm_many(v, v_des, time_headway, s_min, a_max, d_cmf, delta, gap, v_leader, has_leader):
    out = np.empty(v.shape[0])
    for i in range(v.shape[0]):
        out[i] = idm_scalar(
            v[i],
            v_des[i],
            time_headway[i],
            s_min[i],
            a_max[i],
            d_cmf[i],
            delta[i],
            gap[i],
            v_leader[i],
            has_leader[i],
        )
    return out


def idm_accel(
    v: np.ndarray, params: IdmArrays, gap: np.ndarray, v_leader: np.ndarray, has_leader: np.ndarray
) -> np.ndarray:
    """IDM acceleration of every car (m/s^2); see :func:`idm_scalar`."""
    n = len(v)
    arr = lambda a: np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=np.float64), n))  # noqa: E731
    return _idm_many(
        arr(v),
        *(arr(p) for p in params.as_tuple()),
        arr(gap),
        arr(v_leader),
        np.ascontiguousarray(np.broadcast_to(np.asarray(has_leader, dtype=np.bool_), n)),
    )


@njit(cache=True)
def lateral_half_extent(heading, length, width):
    """Half of a rotated car's extent across the road (m)."""
    return 0.5 * (length * abs(np.sin(heading)) + width * abs(np.cos(heading)))


@njit(cache=True)
def lane_neighbours(x, lanes, i, lane, skip):
    """(leader, follower) of position ``x[i]`` among the cars of ``lane``, ignoring car ``skip``.

    Leader: the nearest car with a larger x; follower: the nearest with a smaller x (NO_CAR if none).
    """
    leader, follower = NO_CAR, NO_CAR
    best_ahead, best_behind = np.inf, np.inf
    for j in range(x.shape[0]):
        if j == skip or lanes[j] != lane:
            continue
        dx = x[j] - x[i]
        if dx > 0.0 and dx < best_ahead:
            best_ahead, leader = dx, j
        elif dx < 0.0 and -dx < best_behind:
            best_behind, follower = -dx, j
    return leader, follower


@njit(cache=True, inline="always")
def find_leaders(
    x_i, y_i, half_i, lane, target, eta, candidates, skip, x, y, lanes, half, lane_low, lane_high, bodies
):
    """(lane leader, intruder) of one car among other cars (indices, NO_CAR if none): the one leader search
    of the level-0 driver (:func:`leader_candidates`) and of the safety layer's predictions.

    The car is at ``x_i``, ``y_i`` (m), its half extent across the road ``half_i`` (m), its centre in
    ``lane``, changing to ``target`` (= ``lane`` when it keeps its lane).  The other cars are those of
    ``candidates`` but ``skip``, at ``x[j]``, ``y[j]`` (m), their centres in ``lanes[j]``, their half
    extents ``half[j]`` (m).  Lane leader: the nearest car ahead (larger x) in ``lane`` or ``target``.
    Intruder: the nearest car ahead in the car's *yield area* (a car of a neighbouring lane whose body
    reaches into ``lane`` by more than ``eta``, m; ``np.inf``: no yield area), if no farther than the lane
    leader.  ``lane_low``, ``lane_high``: each lane's borders (m).  Equal distances: the earlier candidate.
    ``bodies``: a car of a neighbouring lane whose body covers part of the car's own width (their lateral
    extents overlap) counts as a lane leader.
    """
    best, best_intruder = np.inf, np.inf
    leader, intruder = NO_CAR, NO_CAR
    for c in range(candidates.shape[0]):
        j = candidates[c]
        dx = x[j] - x_i
        if j == skip or dx <= 0.0 or dx >= best:
            continue
        lj = lanes[j]
        if lj == lane or lj == target or (bodies and abs(y[j] - y_i) < half_i + half[j]):
            best, leader = dx, j
        elif dx < best_intruder:
            if lj == lane - 1:
                intrusion = y[j] + half[j] - lane_low[lane]
            elif lj == lane + 1:
                intrusion = lane_high[lane] - (y[j] - half[j])
            else:
                continue
            if intrusion > eta:
                best_intruder, intruder = dx, j
    if best_intruder > best:  # a nearer lane leader came later in the scan (ties: the intruder came first)
        intruder = NO_CAR
    return leader, intruder


@njit(cache=True)
def leader_candidates(
    x, y, heading, lanes, target_lanes, lane_low, lane_high, eta_percept, length, width, bodies=False
):
    """(lane leader, intruder) of each car (NO_CAR if none), by :func:`find_leaders` among all cars.

    Lane leader: the nearest car ahead (larger x) in the same lane (by centre) or in the lane
    the car is changing to (``target_lanes[i] != lanes[i]``: a car moving over brakes for both
    lanes' leaders).  Intruder: the car that becomes car i's leader if it yields, the nearest
    car ahead in its *yield area* (a car of a neighbouring lane whose body reaches into car i's
    lane by more than ``eta_percept[i]``, m; negative margins perceive cars before they cross
    the line) if nearer than the lane leader.  ``lane_low`` and ``lane_high``: each lane's
    borders (m), indexed by lane; ``length``, ``width`` in m.  Equal distances: the lower index.
    ``bodies`` (``physics.brake_for_bodies``): a car of a neighbouring lane whose body already covers
    part of car i's own width (their lateral extents overlap) counts as a lane leader, whoever yields.
    """
    n = x.shape[0]
    half = np.empty(n)
    for j in range(n):
        half[j] = lateral_half_extent(heading[j], length, width)
    everyone = np.arange(n)
    leader = np.empty(n, dtype=np.int64)
    intruder = np.empty(n, dtype=np.int64)
    for i in range(n):
        leader[i], intruder[i] = find_leaders(
            x[i],
            y[i],
            half[i],
            lanes[i],
            target_lanes[i],
            eta_percept[i],
            everyone,
            i,
            x,
            y,
            lanes,
            half,
            lane_low,
            lane_high,
            bodies,
        )
    return leader, intruder


@njit(cache=True)
def choose_leader(lane_leader, intruder, yields):
    """The leader of a car: its intruder if it yields and has one, else its lane leader."""
    return intruder if yields and intruder != NO_CAR else lane_leader


@njit(cache=True)
def pick_leaders(lane_leader, intruder, yields):
    """Leader of each car (:func:`choose_leader`) from its lane leader, its intruder and ``yields[i]``."""
    leader = np.empty_like(lane_leader)
    for i in range(leader.shape[0]):
        leader[i] = choose_leader(lane_leader[i], intruder[i], yields[i])
    return leader


@njit(cache=True)
def cooperative_leaders(
    x, y, heading, lanes, target_lanes, lane_low, lane_high, eta_percept, yields, length, width
):
    """Leader of each car under the cooperative IDM (NO_CAR if none).

    The nearest car ahead that is a lane leader or, if ``yields[i]`` (car i's yield decision
    of this step), car i's intruder; see :func:`leader_candidates` for both.
    """
    lane_leader, intruder = leader_candidates(
        x, y, heading, lanes, target_lanes, lane_low, lane_high, eta_percept, length, width
    )
    return pick_leaders(lane_leader, intruder, yields)


@dataclass(frozen=True)
class MobilDecision:
    """Per-car outcome of one MOBIL evaluation."""

    target_lane: np.ndarray  # lane index each car should track
    changed: np.ndarray  # bool, a lane change was started


@njit(cache=True)
def idm_behind(k, lead, x, v, idm, length):
    """IDM acceleration (m/s^2) of car ``k`` behind car ``lead`` (NO_CAR: a free road), from the cars'
    positions ``x`` (m) and speeds ``v`` (m/s) and their :class:`IdmTuple` ``idm``; ``length``: car length (m)."""
    has_leader = lead != NO_CAR
    gap, v_leader = (x[lead] - x[k] - length, v[lead]) if has_leader else (np.inf, 0.0)
    return idm_scalar(
        v[k],
        idm.v_des[k],
        idm.time_headway[k],
        idm.s_min[k],
        idm.a_max[k],
        idm.d_cmf[k],
        idm.delta[k],
        gap,
        v_leader,
        has_leader,
    )


@njit(cache=True)
def _mobil(
    x, vx, lanes, n_lanes, v_des, th, s0, am, dc, de, length, politeness, safe_braking, threshold, deciders
):
    n = x.shape[0]
    target = lanes.copy()
    idm = IdmTuple(v_des, th, s0, am, dc, de)
    for i in range(n):
        if not deciders[i]:
            continue
        lane = lanes[i]
        ol, of = lane_neighbours(x, lanes, i, lane, i)
        a_self_old = idm_behind(i, ol, x, vx, idm, length)
        of_gain = 0.0
        if of != NO_CAR:  # old follower: behind me now, behind my old leader after I leave
            a_of_old = idm_behind(of, i, x, vx, idm, length)
            a_of_new = idm_behind(of, ol, x, vx, idm, length)
            of_gain = a_of_new - a_of_old
        best = -np.inf
        for cand in (lane - 1, lane + 1):
            if cand < 0 or cand >= n_lanes:
                continue
            nl, nf = lane_neighbours(x, lanes, i, cand, i)
            if nl != NO_CAR and x[nl] - x[i] - length <= 0.0:
                continue  # no room beside the new leader
            a_self_new = idm_behind(i, nl, x, vx, idm, length)
            nf_gain = 0.0
            if nf != NO_CAR:
                if x[i] - x[nf] - length <= 0.0:
                    continue
                a_nf_new = idm_behind(nf, i, x, vx, idm, length)
                if a_nf_new < -safe_braking:
                    continue  # safety criterion
                a_nf_old = idm_behind(nf, nl, x, vx, idm, length)
                nf_gain = a_nf_new - a_nf_old
            incentive = a_self_new - a_self_old + politeness * (nf_gain + of_gain)
            if incentive > threshold and incentive > best:
                best, target[i] = incentive, cand
    return target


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
    """MOBIL (Kesting et al. 2007) for the cars in ``deciders`` (bool mask).

    For each neighbouring lane: the car's own gain ``a_new - a_old`` plus ``politeness``
    times the gains of the new follower and of the old follower must exceed
    ``advantage_threshold`` (m/s^2), and the new follower must not have to brake harder
    than ``safe_braking`` (m/s^2); the best admissible lane wins.  Accelerations are plain
    IDM on lane leaders.
    """
    lanes = np.asarray(lanes, dtype=np.int64)
    target = _mobil(
        np.asarray(x, dtype=np.float64),
        np.asarray(vx, dtype=np.float64),
        lanes,
        int(n_lanes),
        *(np.asarray(p, dtype=np.float64) for p in params.as_tuple()),
        float(length),
        float(politeness),
        float(safe_braking),
        float(advantage_threshold),
        np.asarray(deciders, dtype=np.bool_),
    )
    return MobilDecision(target_lane=target, changed=target != lanes)


def sample_idm_arrays(rng: np.random.Generator, n: int, ranges: dict[str, tuple[float, float]]) -> IdmArrays:
    """Draw per-car IDM parameters from uniform ranges (Table I)."""
    return IdmArrays(*(rng.uniform(*ranges[f], size=n) for f in IdmArrays.FIELDS))
