"""SUMO follows a paper-traffic scene on demand: the same episodes to the bit with and without it,
and SUMO up to date whenever something reads it (a recording, a saved state, the bridge)."""

from __future__ import annotations

import numpy as np
import pytest

from levelk_sumo.agents.store import PolicyStore, load_background_policies
from levelk_sumo.config import EnvConfig, SceneParams
from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.evaluation import replay
from levelk_sumo.evaluation.matrix import DEFAULT_BASE_SEED, cell_seed, make_spec, standard_config

pytestmark = [pytest.mark.sumo]

STAY_3, CHANGE_3 = 1, 4


def trace(env, controller, seed: int) -> list[tuple]:
    """Everything one episode returns, step by step."""
    obs, info = env.reset(seed=seed)
    out = [(obs.copy(), info["n_cars"])]
    while True:
        obs, reward, terminated, truncated, info = env.step(controller(obs))
        out.append(
            (
                obs.copy(),
                reward,
                terminated,
                truncated,
                info["outcome"],
                info["time"],
                info["background_collisions"],
                info.get("unavoidable_at_spawn"),
            )
        )
        if terminated or truncated:
            return out


def same(a: list[tuple], b: list[tuple]) -> bool:
    return len(a) == len(b) and all(
        len(x) == len(y)
        and all(np.array_equal(u, v) if isinstance(u, np.ndarray) else u == v for u, v in zip(x, y))
        for x, y in zip(a, b)
    )


@pytest.mark.parametrize(
    "level, env_level", [(1, 0), (5, 5)]
)  # a shipped matrix cell, and the level-5 environment
def test_on_demand_and_synced_episodes_are_the_same_to_the_bit(level, env_level):
    store = PolicyStore()
    spec = make_spec(level, env_level, standard_config(), store, 3, DEFAULT_BASE_SEED)
    assert spec.first_seed == cell_seed(DEFAULT_BASE_SEED, level, env_level)
    controller = store.load(level)
    traces = {}
    for mode in ("always", "on_demand"):
        env = LevelKMergeEnv(
            spec.config, background_policies=load_background_policies(spec.config), sumo_sync=mode
        )
        try:
            traces[mode] = [trace(env, controller, seed) for seed in spec.seeds]
            assert env.sumo_follows == (mode == "always")
            assert (
                (env.bridge is not None) if mode == "always" else env._bridge is None
            )  # never started on demand
        finally:
            env.close()
    assert all(same(a, b) for a, b in zip(traces["always"], traces["on_demand"]))
    assert sum(len(t) for t in traces["always"]) > 30


def test_reading_the_bridge_mid_episode_brings_sumo_up_to_date():
    env = LevelKMergeEnv(EnvConfig(scene=SceneParams(n_cars=(20, 20))))
    try:
        env.reset(seed=5)
        for a in (CHANGE_3, STAY_3, CHANGE_3):
            env.step(a)
        assert not env.sumo_follows
        state = env.bridge.read_state()  # SUMO starts here, with every car at its pose
        assert env.sumo_follows
        np.testing.assert_allclose(state["x"], env.state.x, atol=1e-6)
        np.testing.assert_allclose(state["y"], env.state.y, atol=1e-6)
        env.step(CHANGE_3)  # and follows from then on
        np.testing.assert_allclose(env.bridge.read_state()["x"], env.state.x, atol=1e-6)
    finally:
        env.close()


def test_an_unknown_sync_mode_is_named():
    from levelk_sumo.errors import ConfigError

    with pytest.raises(ConfigError, match="sumo_sync must be one of"):
        LevelKMergeEnv(EnvConfig(), sumo_sync="sometimes")


def test_a_recording_started_mid_run_matches_a_synced_one_and_continues_exactly(tmp_path, record_episode):
    actions = [STAY_3] * 6 + [CHANGE_3] * 60
    recordings = {}
    for mode in ("always", "on_demand"):
        env = LevelKMergeEnv(EnvConfig(scene=SceneParams(n_cars=(30, 30))), sumo_sync=mode)
        for a in actions[:10]:  # an episode played on the fast path before anything reads SUMO
            if env.state is None or env.done:
                env.reset(seed=7)
            env.step(a)
        assert env.sumo_follows == (mode == "always")
        recordings[mode] = record_episode(env, tmp_path / mode, actions)
    a, b = recordings["always"].arrays, recordings["on_demand"].arrays
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    rec = recordings["on_demand"]
    assert [m["sumo_state"] is not None for m in rec.meta["moments"]][:2] == [False, True]
    for step in (0, 4):
        res = replay.continue_from(rec, step)
        assert res["outcome"] == rec.meta["outcome"]
        assert res["max_pose_error"] == 0.0 and res["max_sumo_error"] <= 1e-4


def test_sumo_failing_to_start_leaves_the_env_on_the_fast_path(monkeypatch):
    import levelk_sumo.sumo.bridge as bridge
    from levelk_sumo.errors import SumoNotFoundError

    env = LevelKMergeEnv(EnvConfig(scene=SceneParams(n_cars=(10, 10))))
    try:
        env.reset(seed=2)
        env.step(STAY_3)
        with monkeypatch.context() as patch:
            patch.setattr(
                bridge, "sumo_binary", lambda gui=False: (_ for _ in ()).throw(SumoNotFoundError("no sumo"))
            )
            with pytest.raises(SumoNotFoundError):
                env.sync_sumo()
        assert not env.sumo_follows and env._bridge is None
        env.step(CHANGE_3)  # goes on without SUMO
        assert env.bridge is not None and env.sumo_follows  # and SUMO starts once it can
        env.close()
        assert not env.sumo_follows  # closed: a later episode starts SUMO only if something reads it
        env.reset(seed=2)
        assert env._bridge is None
    finally:
        env.close()
