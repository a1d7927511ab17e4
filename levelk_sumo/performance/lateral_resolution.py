"""Choosing SUMO's ``--lateral-resolution`` for ``traffic: sumo`` by measurement (docs/traffic.md).

SL2015 splits each lane into sublanes of this width.  Two things depend on it:

* **what a SUMO car sees**: it takes a car of the next lane as its leader once that car's body
  (or its ghost, for an externally placed car) covers a sublane the SUMO car's own body covers.
  The sublane width thus sets SUMO's yield margin: a follower centred in a 3 m lane leaves 0.6 m
  free to each border, and sees an intrusion of depth d once d reaches the sublane boundary
  below that edge, ``r floor(0.6 / r)``: 0 for coarse sublanes (any intrusion), up to 0.6 m (only
  what touches its body) for fine ones.  The paper's yield area brakes for any intrusion
  beyond ``eta_percept`` in [-0.15, 0.15] m.
* **the cost of a SUMO step**, which grows with the number of sublanes.

For each resolution this measures, with the project's own code: the smallest intrusion (in
steps of :data:`DEPTH_STEP`) at which a SUMO follower centred in the top lane stays behind an
external car creeping along the bottom lane with that much of its width over the line, with the
env's ghost and with SUMO alone; and the mean SUMO step time and the env's decisions per CPU
second in the 50-car SUMO-traffic scene (an ego standing behind the blocked car, interleaved
rounds, medians).  Usage::

    python -m levelk_sumo.performance.lateral_resolution [--episodes 5] [--json OUT]
    python -m levelk_sumo.cli lateral-resolution --update-readme   # publishes the result and its docs section
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from typing import Any

import numpy as np

from levelk_sumo.config import EnvConfig, SumoTrafficParams, load_config
from levelk_sumo.schema import write_record

RESOLUTIONS = (0.1, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.75, 1.0, 1.5)  # m
DEPTH_STEP = 0.05  # m
MAX_DEPTH = 1.2  # m: beyond it the intruder's centre is close to the line


def follower_stays_behind(config: EnvConfig, depth: float, ghost: bool, seconds: float = 30.0) -> bool:
    """Does a SUMO car centred in the top lane stay behind an external car of the bottom lane
    whose body comes to reach ``depth`` m over the line?  The external car creeps at 1 m/s,
    40 m ahead of the follower (which starts at 4 m/s, desired speed 5 m/s); it is inserted on its
    lane centre and drifts sideways at 0.5 m/s from t = 1 s until it reaches the depth, as an ego
    nosing out of its lane does (SUMO registers a car on the neighbouring lane only when it is
    inserted or changes lane, so an intrusion present at insertion would be seen anyway)."""
    from levelk_sumo.sim.drivers import IdmArrays
    from levelk_sumo.sumo import traffic
    from levelk_sumo.sumo.bridge import SumoBridge
    from levelk_sumo.sumo.scenarios import scenario_files

    files = scenario_files(config.scenario)
    template = traffic.template_attributes(files.root / f"{config.scenario}.rou.xml")
    veh = config.vehicle
    idm = IdmArrays(*(np.array([v]) for v in (5.0, 1.5, 1.5, 3.0, 2.0, 4.0)))
    vtypes = traffic.car_vtypes(["fol"], idm, np.array([1.0]), veh.max_brake, template)
    dt = config.sim_step
    y_border = 3.0
    lead_y = y_border + depth - veh.width / 2
    centre = 1.5
    with SumoBridge(
        files.sumocfg,
        lateral_resolution=config.sumo.lateral_resolution,
        collisions=True,
        step_length=dt,
        lane_box=True,
    ) as sim:
        sim.start(0)
        sim.reload(0, vtypes=vtypes)
        sim.add_vehicles(
            ["lead", "fol"],
            ["car", traffic.type_id_of("fol")],
            np.array([0, 1]),
            np.array([1.0, 4.0]),
            control=["external", "sumo"],
            lane_change_modes=[0, traffic.KEEP_LANE],
        )
        if ghost:
            sim.add_ghosts([0])
        x = 100.0
        sim.set_poses_of(np.array([1]), np.array([60.0]), np.array([4.5]), np.zeros(1), None, np.array([1]))
        for k in range(int(round(seconds / dt))):
            y = min(lead_y, centre + 0.5 * max(0.0, k * dt - 1.0))
            reach = y + veh.width / 2 - y_border
            sim.set_poses_of(
                np.array([0]), np.array([x]), np.array([y]), np.zeros(1), np.array([1.0]), np.array([0])
            )
            if ghost:
                sim.place_ghosts(
                    np.array([reach > 0]),
                    np.array([1]),
                    np.array([x - veh.length / 2]),
                    np.array([x + veh.length / 2]),
                    np.array([y_border]),
                    np.array([y_border + max(reach, 0.0)]),
                    np.array([1.0]),
                )
            sim.step()
            state = sim.read_state()
            if state["x"][1] > state["x"][0]:  # the follower's centre got past the intruder's
                return False
            x += 1.0 * dt
    return True


def smallest_seen_intrusion(config: EnvConfig, ghost: bool) -> float | None:
    """The smallest depth (m, a multiple of DEPTH_STEP up to MAX_DEPTH) a follower stays behind, or None."""
    for k in range(int(round(MAX_DEPTH / DEPTH_STEP)) + 1):
        depth = round(k * DEPTH_STEP, 6)
        if follower_stays_behind(config, depth, ghost):
            return depth
    return None


class _StepClock:
    """Wraps the env's bridge and adds up the CPU time of its SUMO steps (libsumo runs in this
    process, so CPU time is SUMO's work, whatever else the machine runs)."""

    def __init__(self, bridge):
        self._bridge, self.seconds, self.steps = bridge, 0.0, 0

    def __getattr__(self, name):
        return getattr(self._bridge, name)

    def step(self):
        t0 = time.process_time()
        self._bridge.step()
        self.seconds += time.process_time() - t0
        self.steps += 1


def step_cost(config: EnvConfig, episodes: int, seed: int = 0) -> dict[str, float]:
    """Mean SUMO step [ms] (insertion steps left out) and the env's decisions per CPU second
    (resets left out) over ``episodes`` SUMO-traffic episodes (seeds ``seed + i``) whose ego stands
    still behind the blocked car (action 0), so every episode runs its full time; CPU time of this
    process, which libsumo runs in."""
    from levelk_sumo.envs.merge_env import LevelKMergeEnv

    clocks: list[_StepClock] = []

    def wrap(bridge):
        clocks.append(_StepClock(bridge))
        return clocks[-1]

    env = LevelKMergeEnv(config, bridge_wrapper=wrap)
    wall, steps, sumo, decisions = 0.0, 0, 0.0, 0
    try:
        env.reset(seed=seed)
        env.step(0)  # compiled kernels loaded before timing
        clock = clocks[0]
        for i in range(episodes):
            env.reset(seed=seed + i)
            clock.seconds, clock.steps = 0.0, 0
            t0 = time.process_time()
            done = False
            while not done:
                _, _, terminated, truncated, _ = env.step(0)
                decisions += 1
                done = terminated or truncated
            wall += time.process_time() - t0
            sumo, steps = sumo + clock.seconds, steps + clock.steps
    finally:
        env.close()
    return {
        "sumo_step_ms": 1e3 * sumo / max(steps, 1),
        "env_decisions_per_s": decisions / wall,
        "steps": steps,
    }


def measure(
    resolutions=RESOLUTIONS, episodes: int = 5, n_cars: int = 50, seed: int = 0, say=print
) -> dict[str, Any]:
    """One row per resolution: sublanes per lane, the smallest seen intrusion (ghost / SUMO alone),
    and the step cost: the median over ``episodes`` interleaved rounds (one episode of every
    resolution per round, the same seed within a round)."""
    import statistics

    base = load_config(EnvConfig, None, {"scene.n_cars": f"[{n_cars},{n_cars}]", "traffic": "sumo"})
    lane_width = 3.0
    configs = [
        dataclasses.replace(base, sumo=dataclasses.replace(base.sumo, lateral_resolution=float(r)))
        for r in resolutions
    ]
    costs = [[step_cost(config, 1, seed + k) for config in configs] for k in range(episodes)]
    rows = []
    for i, (r, config) in enumerate(zip(resolutions, configs)):
        row = {
            "lateral_resolution": float(r),
            "sublanes_per_lane": math.ceil(round(lane_width / r, 9)),
            "seen_with_ghost": smallest_seen_intrusion(config, ghost=True),
            "seen_by_sumo_alone": smallest_seen_intrusion(config, ghost=False),
            **{
                key: statistics.median(c[i][key] for c in costs)
                for key in ("sumo_step_ms", "env_decisions_per_s")
            },
            "sumo_step_ms_rounds": [c[i]["sumo_step_ms"] for c in costs],
        }
        say(format_row(row))
        rows.append(row)
    return {
        "rows": rows,
        "episodes": episodes,
        "n_cars": n_cars,
        "seed": seed,
        "depth_step": DEPTH_STEP,
        "max_depth": MAX_DEPTH,
        "chosen": SumoTrafficParams().lateral_resolution,
    }


def _depth(value: float | None) -> str:
    return "never" if value is None else f"{value:.2f} m"


def format_row(row: dict[str, Any]) -> str:
    return (
        f"| {row['lateral_resolution']:.2f} m | {row['sublanes_per_lane']} | {_depth(row['seen_with_ghost'])} | "
        f"{_depth(row['seen_by_sumo_alone'])} | {row['sumo_step_ms']:.2f} ms | {row['env_decisions_per_s']:.0f} |"
    )


def markdown(result: dict[str, Any]) -> str:
    """The docs/traffic.md section: the table, the choice, the command."""
    head = (
        "| lateral resolution | sublanes per lane | smallest intrusion a centred follower brakes for, with the ghost "
        "| the same, SUMO alone | SUMO step, "
        + f"{result['n_cars']} cars (CPU) | env decisions per CPU second |\n"
        "|---|---|---|---|---|---|"
    )
    rows = "\n".join(format_row(r) for r in result["rows"])
    chosen = next((r for r in result["rows"] if r["lateral_resolution"] == result["chosen"]), None)
    note = ""
    if chosen is not None:
        seen = chosen["seen_with_ghost"]
        brakes = (
            f"for any intrusion (from the smallest tried, {seen:.2f} m)"
            if seen is not None and seen <= result["depth_step"]
            else f"for intrusions from {_depth(seen)}"
        )
        note = (
            f"\n\nThe default, `sumo.lateral_resolution: {result['chosen']}`, costs {chosen['sumo_step_ms']:.2f} ms per "
            f"SUMO step, and with it a centred follower brakes {brakes}."
        )
    return (
        head + "\n" + rows + note + f"\n\nIntrusions tried in steps of {result['depth_step']} m up to "
        f"{result['max_depth']} m; step cost: the median of {result['episodes']} interleaved rounds, each one full "
        f"episode per resolution (seeds {result['seed']} on) of an ego standing behind the blocked car, insertion steps "
        "and resets left out; CPU time of the process libsumo runs in. "
        "`python -m levelk_sumo.cli lateral-resolution --update-readme`.\n"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Measure what SUMO's lateral resolution changes (traffic: sumo)."
    )
    add_arguments(parser)
    ns = parser.parse_args(argv)
    result = run(ns)
    if ns.json:
        write_record(ns.json, result)
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--resolutions", default=",".join(str(r) for r in RESOLUTIONS), help="m, comma-separated"
    )
    parser.add_argument(
        "--episodes",
        type=int,
        default=5,
        help="rounds of the step-cost measurement (one episode per resolution each)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="also write the result here")


def run(ns: argparse.Namespace) -> dict[str, Any]:
    """Measure the resolutions of ``ns`` and print the table."""
    resolutions = [float(r) for r in ns.resolutions.split(",") if r.strip()]
    result = measure(resolutions, ns.episodes, seed=ns.seed)
    print(markdown(result))
    return result


if __name__ == "__main__":
    raise SystemExit(main())
