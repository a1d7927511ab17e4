"""The safety layer's masks on random dense scenes are exactly those recorded from the kernel before it was
split into small functions (levelk_sumo/sim/safety.py): every contact step, every allowed action, for each
variant of the prediction (continuation stay/any, neighbour front constant/idm, the rear-axle reference
point) and both fallbacks.

The reference, tests/sim/data/safety_masks_reference.npz, holds the scenes and the kernel's answers; it was
recorded from main at 526da7a (the single 183-line kernel) by running this module as a script::

    PYTHONPATH=<a checkout of that commit> python tests/sim/test_safety_reference.py
"""

import dataclasses
import pathlib
import sys

import numpy as np

from levelk_sumo.config import EnvConfig
from levelk_sumo.sim.drivers import IdmTuple
from levelk_sumo.sim.physics import CarArrays, lane_table
from levelk_sumo.sim.road import RoadGeometry
from levelk_sumo.sim.safety import action_masks, safety_params

REFERENCE = pathlib.Path(__file__).parent / "data" / "safety_masks_reference.npz"
ROAD = RoadGeometry("road", 0.0, 1000.0, 3.0, (1.5, 4.5, 7.5))
SPEEDS = np.array([0.0, 3.0, 5.0])
N_SCENES = 10
#: The prediction's variants: (env.safety fields, env.physics fields).
VARIANTS = (
    ({}, {}),
    ({"continuation": "any"}, {}),
    ({"neighbour_front": "idm", "neighbour_accel": 1.0}, {}),
    (
        {"continuation": "any", "neighbour_front": "idm", "follower_reaction": 0.3, "margin_lat": 0.3},
        {"reference_point": "rear_axle"},
    ),
)
SCENE_FIELDS = (
    "observers",
    "x",
    "y",
    "vx",
    "vy",
    "heading",
    "steering",
    "lanes",
    "target_lanes",
    "movable",
    "idm",
    "eta_percept",
    "plans",
)


def variant_config(index: int) -> EnvConfig:
    safety, physics = VARIANTS[index]
    config = EnvConfig()
    return dataclasses.replace(
        config,
        safety=dataclasses.replace(config.safety, **safety),
        physics=dataclasses.replace(config.physics, **physics),
    )


def lanes_table():
    centres = np.asarray(ROAD.lane_centres_y)
    return lane_table(centres - 1.5, centres + 1.5, centres)


def random_scene(rng: np.random.Generator, length: float) -> dict[str, np.ndarray]:
    """A dense scene on the 3 lanes: cars a car length plus 0.3..8 m apart in each lane over ~100 m, some off
    their lane's centre or changing lane, one car blocked, 6 observers."""
    xs, ys, lanes = [], [], []
    for lane, centre in enumerate(ROAD.lane_centres_y):
        x = rng.uniform(0.0, 10.0)
        while x < 100.0:
            xs.append(x)
            ys.append(centre + rng.normal(0.0, 0.4))
            lanes.append(lane)
            x += length + rng.uniform(0.3, 8.0)
    n = len(xs)
    x, y, lanes = np.array(xs), np.array(ys), np.array(lanes, dtype=np.int64)
    heading, steering = rng.normal(0.0, 0.06, n), rng.normal(0.0, 0.03, n)
    speed = rng.uniform(0.0, 6.0, n)
    change = rng.random(n) < 0.2
    target_lanes = np.clip(lanes + np.where(change, rng.choice([-1, 1], n), 0), 0, ROAD.n_lanes - 1)
    movable = np.ones(n, dtype=bool)
    movable[rng.integers(n)] = False
    observers = rng.choice(np.flatnonzero(movable), 6, replace=False).astype(np.int64)
    idm = np.stack(
        [
            rng.uniform(2.0, 6.0, n),
            rng.uniform(1.0, 2.0, n),
            rng.uniform(1.0, 2.0, n),
            rng.uniform(1.0, 3.0, n),
            rng.uniform(1.5, 3.0, n),
            np.full(n, 4.0),
        ]
    )
    return {
        "observers": observers,
        "x": x,
        "y": y,
        "vx": speed * np.cos(heading),
        "vy": speed * np.sin(heading),
        "heading": heading,
        "steering": steering,
        "lanes": lanes,
        "target_lanes": target_lanes,
        "movable": movable,
        "idm": idm,
        "eta_percept": rng.uniform(0.0, 1.5, n),
        "plans": rng.integers(-1, 6, observers.shape[0]),
    }


def masks(scene: dict[str, np.ndarray], params: np.ndarray, keep_plan: bool):
    """(allowed, contacts) of the scene's observers."""
    return action_masks(
        scene["observers"],
        CarArrays(*(scene[field] for field in CarArrays._fields)),
        scene["movable"],
        IdmTuple(*scene["idm"]),
        scene["eta_percept"],
        lanes_table(),
        SPEEDS,
        params,
        scene["plans"] if keep_plan else None,
    )


def stored_scene(reference, s: int) -> dict[str, np.ndarray]:
    return {field: reference[f"scene{s}_{field}"] for field in SCENE_FIELDS}


def record(path: pathlib.Path) -> None:
    """Write the scenes, each variant's parameter record (by field) and the masks to ``path``."""
    rng = np.random.default_rng(20261220)
    length = EnvConfig().vehicle.length
    arrays = {}
    scenes = [random_scene(rng, length) for _ in range(N_SCENES)]
    for s, scene in enumerate(scenes):
        arrays.update({f"scene{s}_{field}": value for field, value in scene.items()})
    for v in range(len(VARIANTS)):
        params = safety_params(variant_config(v), ROAD)
        arrays.update({f"params{v}_{name}": params[0][name] for name in params.dtype.names})
        for s, scene in enumerate(scenes):
            for keep_plan in (False, True):
                allowed, contacts = masks(scene, params, keep_plan)
                arrays[f"allowed{v}_{s}_{int(keep_plan)}"] = allowed
                arrays[f"contacts{v}_{s}_{int(keep_plan)}"] = contacts
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


def test_the_parameter_records_hold_the_recorded_values():
    reference = np.load(REFERENCE)
    for v in range(len(VARIANTS)):
        params = safety_params(variant_config(v), ROAD)
        recorded = {key.split("_", 1)[1] for key in reference.files if key.startswith(f"params{v}_")}
        assert recorded == set(params.dtype.names)
        for name in recorded:
            assert params[0][name] == reference[f"params{v}_{name}"], (v, name)


def test_the_masks_are_those_recorded_before_the_kernel_was_split():
    reference = np.load(REFERENCE)
    unsafe = allowed_some = 0
    for v in range(len(VARIANTS)):
        params = safety_params(variant_config(v), ROAD)
        for s in range(N_SCENES):
            scene = stored_scene(reference, s)
            for keep_plan in (0, 1):
                allowed, contacts = masks(scene, params, bool(keep_plan))
                np.testing.assert_array_equal(contacts, reference[f"contacts{v}_{s}_{keep_plan}"])
                np.testing.assert_array_equal(allowed, reference[f"allowed{v}_{s}_{keep_plan}"])
                unsafe += int((contacts[..., 0] <= params[0]["n_steps"]).sum())
                allowed_some += int(allowed.sum())
    # the scenes are dense enough to mask many actions and loose enough to allow many
    assert unsafe > 100 and allowed_some > 100


if __name__ == "__main__":
    record(pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else REFERENCE)
