"""The fan-out's tasks: every seed of a spec once, in order, in chunks (no SUMO)."""

from levelk_sumo.config import EnvConfig
from levelk_sumo.evaluation.episodes import run_episode
from levelk_sumo.evaluation.fanout import EpisodeBatchSpec, chunk_size, seed_chunks


def spec(first_seed: int, episodes: int) -> EpisodeBatchSpec:
    return EpisodeBatchSpec(
        policy=0, label="p0_e0", config=EnvConfig(), policies=(), first_seed=first_seed, episodes=episodes
    )


def test_seed_chunks_cover_every_seed_once_in_order():
    the_spec = spec(100, 23)
    tasks = seed_chunks(the_spec, 5)
    assert [len(seeds) for _, seeds in tasks] == [5, 5, 5, 5, 3]
    assert [s for _, seeds in tasks for s in seeds] == list(range(100, 123))
    assert all(task_spec is the_spec for task_spec, _ in tasks)


def test_seed_chunks_carry_the_play_function():
    tasks = seed_chunks(spec(0, 4), 3, run_episode)
    assert [(len(seeds), play) for _, seeds, play in tasks] == [(3, run_episode), (1, run_episode)]


def test_chunk_size_gives_each_worker_about_four_tasks_of_at_most_20():
    assert chunk_size(500, 2) == 20
    assert chunk_size(40, 2) == 5
    assert chunk_size(1, 8) == 1
