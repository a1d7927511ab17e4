"""The headroom search: which failures of a policy a perturbed copy of it turns into successes."""

import numpy as np
import pytest

from levelk_sumo.config import EnvConfig, SceneParams
from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.evaluation.headroom import headroom, judge_seed, play

pytestmark = [pytest.mark.sumo, pytest.mark.slow]  # starts SUMO (and takes a while)

STAND_STILL = lambda _obs: 0  # noqa: E731 - desired speed 0, stay: never merges, always times out
MERGE_NOW = lambda _obs: 4  # noqa: E731 - 3 m/s and change lane at once


def test_a_policy_that_never_moves_fails_avoidably_and_a_merging_one_is_left_alone():
    env = LevelKMergeEnv(EnvConfig(scene=SceneParams(n_cars=(6, 6))))
    try:
        rng = np.random.default_rng(0)
        assert play(env, STAND_STILL, 5, 0.0, rng) == "timeout"
        verdict = judge_seed(env, STAND_STILL, 5, rollouts=40, rng=rng)
        assert verdict.outcome == "timeout" and verdict.avoidable and 1 <= verdict.rollouts <= 40
        # the same seed is the same episode: the policy's own outcome does not depend on the search
        assert play(env, STAND_STILL, 5, 0.0, np.random.default_rng(1)) == "timeout"
        seed = next(s for s in range(30) if play(env, MERGE_NOW, s, 0.0, rng) == "success")
        assert judge_seed(env, MERGE_NOW, seed, rollouts=40, rng=rng).avoidable is None
        result = headroom(env, STAND_STILL, [5, 6], rollouts=40, say=lambda _msg: None)
        assert result["episodes"] == 2 and result["success"] == 0.0
        unavoidable = sum(1 for v in result["verdicts"] if v["avoidable"] is False)
        assert (
            result["unavoidable_rate"] == unavoidable / 2
            and result["reachable_success_bound"] == 1 - unavoidable / 2
        )
    finally:
        env.close()
