"""The benchmark machinery (numbers come from `make bench`, never from tests)."""

from levelk_sumo.bench import format_bench, run_bench
from levelk_sumo.config import EnvConfig, SceneParams


def test_bench_round_replays_the_envs_own_sumo_work():
    result = run_bench(EnvConfig(scene=SceneParams(n_cars=(10, 10))), n_decisions=20, rounds=1, training=False)
    r = result["rounds"][0]
    assert r["steps"] >= 20  # the replay ran the env's SUMO steps (up to 5 per decision)
    assert r["ratio"] > 0 and r["level5_ratio"] > 0
    assert result["levels_learned_in_level5"] == [1, 2, 3, 4, 5]
    assert "ratio env / SUMO limit" in format_bench(result)
