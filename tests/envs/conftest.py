"""The env tests' shared fixture."""

import pytest

from levelk_sumo.envs.merge_env import LevelKMergeEnv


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
