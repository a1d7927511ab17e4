"""The env tests' shared fixtures."""

import pytest

from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.sim.spawn import EGO


@pytest.fixture
def make_env(request):
    """A maker of envs (default: the test module's own ``config()``), all closed after the test."""
    envs = []

    def make(cfg=None, **kw):
        env = LevelKMergeEnv(cfg or request.module.config(), **kw)
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()


@pytest.fixture(scope="session")
def turn_car_into_ego():
    """A function putting background car ``other`` of a reset env beside the ego, standing, rotated into it:
    their bodies overlap by its heading alone, whatever the ego does."""

    def turn(env, other=2):
        s = env.state
        s.x[other], s.y[other], s.heading[other], s.vx[other], s.vy[other] = (
            s.x[EGO],
            s.y[EGO] + 2.0,
            -0.6,
            0.0,
            0.0,
        )

    return turn


@pytest.fixture
def replay_from_moment(tmp_path):
    """A function playing ``actions`` from ``env.reset(seed)``: after ``moment`` of them it saves the moment
    (with SUMO's state if ``with_sumo_state``) and plays on to the episode's end; then it resets elsewhere
    (seed 99), restores the moment and plays the same actions again.  Returns the steps after the moment,
    (observation, reward, outcome, the cars' x) each, as first played and as played again."""

    def replay(env, seed, actions, with_sumo_state, moment=5):
        env.reset(seed=seed)
        for a in actions[:moment]:
            env.step(a)
        snap = env.snapshot()
        sumo_state = env.bridge.save_state(tmp_path / "moment.xml") if with_sumo_state else None
        first = []
        for a in actions[moment:]:
            obs, r, term, trunc, info = env.step(a)
            first.append((obs, r, info["outcome"], env.state.x.copy()))
            if term or trunc:
                break
        env.reset(seed=99)  # somewhere else entirely
        env.restore(snap, sumo_state)
        again = []
        for a in actions[moment : moment + len(first)]:
            obs, r, _, _, info = env.step(a)
            again.append((obs, r, info["outcome"], env.state.x.copy()))
        return first, again

    return replay
