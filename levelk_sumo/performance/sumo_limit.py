"""The "SUMO limit": how fast SUMO alone can run the merge scene under external control.

The env's throughput is benchmarked against this number. A jam of ``n_cars`` cars plus
the ego and the blocked car is driven by constant-speed straight motion whose poses are
all precomputed, so the timed loop contains nothing but SUMO work:
``SumoBridge.set_poses`` (moveToXY + setSpeed per car) and ``SumoBridge.step``.

Usage::

    python -m levelk_sumo.performance.sumo_limit [--n-cars 50] [--n-steps 2000] [--seed 0] [--no-speed]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from levelk_sumo.sumo.bridge import SumoBridge
from levelk_sumo.sumo.netbuild import MERGE_DIR

DEFAULT_SUMOCFG = MERGE_DIR / "merge.sumocfg"
#: Simulation steps per agent decision (docs/model.md section 5: 0.5 s / 0.1 s).
STEPS_PER_DECISION = 5


def jam_scene(
    n_cars: int, seed: int = 0, spacing: float = 7.0, speed: float = 1.5, x0: float = 100.0
) -> dict[str, np.ndarray | list[str]]:
    """A dense two-lane jam: ``n_cars`` cars + ego + blocked car (total n_cars + 2).

    Cars alternate between lanes 0 (y = 1.5 m) and 1 (y = 4.5 m), ``spacing`` [m] apart
    (centre to centre) in each lane from ``x0`` [m], speeds ``speed`` +- 0.5 m/s, small
    random lateral offsets and headings. The blocked car stands still in lane 0 ahead of
    the ego, which starts behind it. Returns ids, types, lanes, x, y, heading, speed.
    """
    rng = np.random.default_rng(seed)
    lanes = np.arange(n_cars) % 2
    x = x0 + spacing * (np.arange(n_cars) // 2).astype(float)
    y = np.where(lanes == 0, 1.5, 4.5) + rng.uniform(-0.3, 0.3, n_cars)
    heading = rng.uniform(-0.02, 0.02, n_cars)
    v = speed + rng.uniform(-0.5, 0.5, n_cars)
    x_end = x0 + spacing * ((n_cars + 1) // 2)
    ids = ["ego", "blocked"] + [f"car{k:03d}" for k in range(n_cars)]
    types = ["ego", "blocked"] + ["car"] * n_cars
    return {
        "ids": ids,
        "types": types,
        "lanes": np.concatenate([[0, 0], lanes]).astype(np.int64),
        "x": np.concatenate([[x0 - 20.0, x_end + 20.0], x]),
        "y": np.concatenate([[1.5, 1.5], y]),
        "heading": np.concatenate([[0.0, 0.0], heading]),
        "speed": np.concatenate([[speed, 0.0], v]),
    }


def measure_sumo_limit(
    sumocfg: str | Path = DEFAULT_SUMOCFG,
    n_cars: int = 50,
    n_steps: int = 2000,
    seed: int = 0,
    set_speed: bool = True,
) -> dict:
    """Time ``set_poses`` + ``step`` per step for ``n_cars`` + 2 cars over ``n_steps`` steps.

    Returns a dict: ``steps_per_s``, ``decisions_per_s`` (a decision = 5 steps),
    ``us_per_step``, ``us_set_poses`` / ``us_step`` (mean split [us]), ``n_vehicles``,
    ``n_steps``, ``set_speed``.
    """
    scene = jam_scene(n_cars, seed)
    n = len(scene["ids"])
    dt = 0.1
    # Precompute every pose (constant-speed straight motion): nothing but SUMO is timed.
    t = dt * np.arange(n_steps + 1)[:, None]
    xs = scene["x"] + scene["speed"] * np.cos(scene["heading"]) * t
    ys = scene["y"] + scene["speed"] * np.sin(scene["heading"]) * t
    hs = np.broadcast_to(scene["heading"], xs.shape).copy()
    vs = np.broadcast_to(scene["speed"], xs.shape).copy()
    ln = scene["lanes"]
    speed_rows = [vs[k] if set_speed else None for k in range(n_steps + 1)]

    with SumoBridge(sumocfg, step_length=dt) as sim:
        sim.start(seed)
        sim.add_vehicles(scene["ids"], scene["types"], ln, scene["speed"])
        sim.set_poses(xs[0], ys[0], hs[0], vs[0], ln)
        sim.step()  # insertion step, not timed
        set_poses, step = sim.set_poses, sim.step
        clock = time.perf_counter
        t_pose = t_step = 0.0
        for k in range(1, n_steps + 1):
            t0 = clock()
            set_poses(xs[k], ys[k], hs[k], speed_rows[k], ln)
            t1 = clock()
            step()
            t2 = clock()
            t_pose += t1 - t0
            t_step += t2 - t1
        assert sim.n_vehicles == n
    total = t_pose + t_step
    return {
        "steps_per_s": n_steps / total,
        "decisions_per_s": n_steps / total / STEPS_PER_DECISION,
        "us_per_step": 1e6 * total / n_steps,
        "us_set_poses": 1e6 * t_pose / n_steps,
        "us_step": 1e6 * t_step / n_steps,
        "n_vehicles": n,
        "n_steps": n_steps,
        "set_speed": set_speed,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Measure the SUMO limit (steps/s under external control).")
    parser.add_argument("--sumocfg", default=str(DEFAULT_SUMOCFG))
    parser.add_argument("--n-cars", type=int, default=50)
    parser.add_argument("--n-steps", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-speed", action="store_true", help="skip setSpeed (pose only)")
    ns = parser.parse_args(argv)
    res = measure_sumo_limit(ns.sumocfg, ns.n_cars, ns.n_steps, ns.seed, set_speed=not ns.no_speed)
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


class BridgeRecorder:
    """Wraps a :class:`SumoBridge` and records every call that gives SUMO work.

    The benchmark installs it on the env, runs the env, then :func:`replay_sumo_work`
    feeds exactly the same calls (the same cars, the same poses; under ``traffic: sumo`` the same
    vehicle types, SUMO-driven cars, ghosts and held cars, so SUMO drives the very same traffic)
    to a fresh bridge with nothing else computed: the SUMO limit of that very workload.  Reads
    (states, collisions) are not recorded: the env's use of them is its own work.
    """

    RECORDED = (
        "clear",
        "reload",
        "add_vehicles",
        "set_poses",
        "set_poses_of",
        "add_ghosts",
        "place_ghosts",
        "hold",
        "set_lane_change_mode",
        "step",
    )

    def __init__(self, bridge: SumoBridge):
        self._bridge = bridge
        self.calls: list[tuple[str, tuple, dict]] = []

    @property
    def bridge_options(self) -> dict:
        """The options a fresh bridge needs to replay the calls (the step, the sublane model, collision detection)."""
        b = self._bridge
        return {
            "step_length": b.step_length,
            "lateral_resolution": b.lateral_resolution,
            "collisions": b.detect_collisions,
            "state_precision": b.state_precision,
            "lane_box": b.lane_box,
        }

    def __getattr__(self, name):
        attr = getattr(self._bridge, name)
        if name not in self.RECORDED:
            return attr

        if name == "set_poses":  # the hot one: one stacked copy of the pose arrays, one of the lanes

            def record_poses(x, y, heading, speed, lanes):
                self.calls.append((name, (np.stack((x, y, heading, speed)), lanes.copy()), {}))
                return attr(x, y, heading, speed, lanes)

            return record_poses

        def copy(a):
            return np.array(a, copy=True) if isinstance(a, np.ndarray) else a

        def record(*args, **kwargs):
            self.calls.append((name, tuple(copy(a) for a in args), {k: copy(v) for k, v in kwargs.items()}))
            return attr(*args, **kwargs)

        return record


def replay_sumo_work(
    sumocfg: str | Path,
    calls: list[tuple[str, tuple, dict]],
    seed: int = 0,
    bridge_options: dict | None = None,
) -> dict:
    """Time a fresh bridge (with ``bridge_options``) running the recorded ``calls``; returns steps/s and decisions/s.

    The calls before the first pose (the first episode's cars, added by the env's untimed first
    reset) are replayed untimed too.
    """
    steps = sum(name == "step" for name, _, _ in calls)
    first = next(
        (k for k, (name, _, _) in enumerate(calls) if name in ("set_poses", "set_poses_of")), len(calls)
    )
    with SumoBridge(sumocfg, **(bridge_options or {})) as sim:
        sim.start(seed)
        methods = {name: getattr(sim, name) for name in BridgeRecorder.RECORDED}
        for name, args, kwargs in calls[:first]:
            methods[name](*args, **kwargs)
        clock = time.perf_counter
        t0, c0 = clock(), time.process_time()
        poses = methods["set_poses"]
        for name, args, kwargs in calls[first:]:
            if name == "set_poses":
                pose, lanes = args
                poses(pose[0], pose[1], pose[2], pose[3], lanes)
            else:
                methods[name](*args, **kwargs)
        wall, cpu = clock() - t0, time.process_time() - c0
    return {
        "steps_per_s": steps / wall,
        "decisions_per_s": steps / wall / STEPS_PER_DECISION,
        "n_steps": steps,
        "wall_s": wall,
        "cpu_s": cpu,
    }
