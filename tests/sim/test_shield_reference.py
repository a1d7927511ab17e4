"""The shield's kernels on recorded moments of shielded episodes give exactly the answers recorded from them
(levelk_sumo/sim/shield.py), so that a change of the kernels can be checked against them: every action's
verdict and first failing check before a decision, and every step's check (its result, the fail-safe plan
it returns, the car it names and the braking level that passed).

The reference, tests/sim/data/shield_reference.npz, holds the moments (the arrays the env hands the kernels)
and the answers.  It was recorded by running this module as a script, with the kernels that brought the
fail-safe braking levels (CHANGELOG, "the ego has fail-safe manoeuvres at several braking levels": the
shield's answers changed there on purpose); the reference before it was recorded at 836d3ef.  Running
this module as a script records a new reference with the kernels of the checkout it runs in::

    PYTHONPATH=. python tests/sim/test_shield_reference.py
"""

import pathlib
import sys

import numpy as np

from levelk_sumo.config import EnvConfig
from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.evaluation.episodes import evaluation_env_config
from levelk_sumo.performance.bench import with_shield
from levelk_sumo.sim.shield import check_scene, verify_scene

REFERENCE = pathlib.Path(__file__).parent / "data" / "shield_reference.npz"
EPISODES = 6  # of level 1's own population (level-0 cars), seeds FIRST_SEED..
FIRST_SEED = 2_000_000
DECISIONS = 12  # the first of each episode
STEP_SAMPLE = 5
MOMENT_FIELDS = ("cars", "target_y", "movable", "a_max", "v_cap", "idm")


def shielded_env() -> LevelKMergeEnv:
    return LevelKMergeEnv(evaluation_env_config(1, None, with_shield(EnvConfig())))


def moment(env: LevelKMergeEnv, cars: np.ndarray) -> dict[str, np.ndarray]:
    """What the env hands the shield's kernels for the scene ``cars`` (n, 6)."""
    speed = np.hypot(cars[:, 2], cars[:, 3])
    return {
        "cars": cars.copy(),
        "target_y": np.asarray(env.road.lane_centres_y, dtype=np.float64)[env.target_lanes],
        "movable": env.movable.copy(),
        "a_max": env.idm.a_max.copy(),
        "v_cap": np.maximum(np.maximum(speed, env.idm.v_des), float(np.max(env._speeds))),
        "idm": np.array(
            [getattr(env.idm, f)[0] for f in ("time_headway", "s_min", "a_max", "d_cmf", "delta")]
        ),
    }


def run_kernels(m: dict[str, np.ndarray], prefix: np.ndarray | None, params, centres, speeds, brakes):
    """(mask, results) of :func:`verify_scene` at the moment ``m``, or with a ``prefix`` (k, 6) its check
    (:func:`check_scene`): (result, the plan's rows, the car it names, the braking level) and the plan."""
    per_car = (m["cars"], m["target_y"], m["movable"], m["a_max"], m["v_cap"])
    if prefix is None:
        return verify_scene(0, *per_car, m["idm"], speeds, centres, params, brakes)
    plan = np.zeros((int(params[0]["max_steps"]), 3))
    code, rows, culprit, level = check_scene(
        0, per_car[0], prefix, *per_car[1:], centres, params, brakes, plan
    )
    return np.array([code, rows, culprit, level]), plan[:rows]


def record(path: pathlib.Path) -> None:
    """Play shielded episodes with random requests, keep every moment the env hands the kernels (before each
    decision, at each step and reset) with their answers."""
    env = shielded_env()
    shield = env._shield
    params, centres, speeds = shield.params, shield.centres, env._speeds
    kept: list[tuple[dict, np.ndarray | None]] = []
    verify, check = shield.verify, shield._check

    def spy_verify():
        kept.append((moment(env, shield._cars()), None))
        return verify()

    def spy_check(cars, prefix):
        kept.append((moment(env, cars), prefix.copy()))
        return check(cars, prefix)

    shield.verify, shield._check = spy_verify, spy_check
    rng = np.random.default_rng(20261221)
    for episode in range(EPISODES):
        env.reset(seed=FIRST_SEED + episode)
        for _ in range(DECISIONS):
            _, _, terminated, truncated, _ = env.step(int(rng.integers(6)))
            if terminated or truncated:
                break
    answers = [run_kernels(m, prefix, params, centres, speeds, shield.brakes) for m, prefix in kept]
    # every decision's moment, and of the steps' checks those that fail or pass on a gentler braking level,
    # and every STEP_SAMPLE-th of the others
    chosen = [
        k
        for k, (_, prefix) in enumerate(kept)
        if prefix is None or answers[k][0][0] != 0 or answers[k][0][3] > 0 or k % STEP_SAMPLE == 0
    ]
    arrays = {"count": np.array(len(chosen))}
    for k, source in enumerate(chosen):
        m, prefix = kept[source]
        arrays.update({f"m{k}_{f}": v for f, v in m.items()})
        if prefix is not None:
            arrays[f"m{k}_prefix"] = prefix
        arrays[f"m{k}_out0"], arrays[f"m{k}_out1"] = answers[source]
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


def test_the_kernels_answer_as_recorded():
    reference = np.load(REFERENCE)
    env = shielded_env()
    params, centres, speeds, brakes = env._shield.params, env._shield.centres, env._speeds, env._shield.brakes
    count, refused, gentler = int(reference["count"]), 0, 0
    for k in range(count):
        m = {f: reference[f"m{k}_{f}"] for f in MOMENT_FIELDS}
        prefix = reference[f"m{k}_prefix"] if f"m{k}_prefix" in reference.files else None
        first, second = run_kernels(m, prefix, params, centres, speeds, brakes)
        np.testing.assert_array_equal(first, reference[f"m{k}_out0"], err_msg=f"moment {k}")
        np.testing.assert_array_equal(second, reference[f"m{k}_out1"], err_msg=f"moment {k}")
        refused += prefix is None and not first.all()
        gentler += prefix is not None and first[0] == 0 and first[3] > 0
    assert count >= 2 * EPISODES and refused > 0  # the moments include refused actions
    assert gentler > 0  # and steps that passed on a gentler braking level


if __name__ == "__main__":
    record(pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else REFERENCE)
    print(f"wrote {REFERENCE}")
