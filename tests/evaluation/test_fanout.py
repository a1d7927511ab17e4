"""The fan-out's tasks: every seed of a spec once, in order, in chunks; cells reused by key (no SUMO)."""

import dataclasses
import json
import shutil

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.config import EnvConfig, from_dict
from levelk_sumo.evaluation.episodes import EpisodeResult, run_episode
from levelk_sumo.evaluation.fanout import (
    EpisodeBatchSpec,
    EpisodeWorker,
    batch_record,
    cells_by_key,
    chunk_size,
    read_batch,
    reuse_by_key,
    seed_chunks,
    spec_file,
)
from levelk_sumo.evaluation.matrix import make_spec
from levelk_sumo.resources import experiment_dir, scenario_root
from levelk_sumo.schema import write_record
from levelk_sumo.sumo.scenarios import other_scenario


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


def results_of(the_spec: EpisodeBatchSpec, fault: str | None) -> list[EpisodeResult]:
    outcome = "success" if fault is None else "collision"
    return [
        EpisodeResult(seed, outcome, 3, 0.3, 1.0, 0.0, 0, False, collision_fault=fault)
        for seed in the_spec.seeds
    ]


def test_a_cell_of_the_same_key_is_reused_under_the_spec_s_own_name_but_not_one_without_fault_classes(
    tmp_path,
):
    mine = spec(100, 3)
    same = dataclasses.replace(mine, label="another_command_s_cell")  # the same episodes: the same key
    other = dataclasses.replace(mine, label="p1_e0", first_seed=200)  # other episodes: another key
    assert same.key == mine.key != other.key
    source = tmp_path / "elsewhere" / "results" / "x"
    write_record(spec_file(source, same), batch_record(same, results_of(same, "struck"), 1.5))
    write_record(spec_file(source, other), batch_record(other, results_of(other, None), 1.0))
    index = cells_by_key([tmp_path / "elsewhere"])
    assert set(index) == {mine.key, other.key}
    out = tmp_path / "table"
    assert reuse_by_key([mine], index, out) == ["p0_e0"]
    copied = read_batch(spec_file(out, mine))
    assert copied["label"] == "p0_e0" and copied["key"] == mine.key and copied["worker_time_s"] == 1.5
    assert [r["seed"] for r in copied["results"]] == [100, 101, 102]
    assert reuse_by_key([mine], index, out) == []  # already there
    old = tmp_path / "old"  # a record made before the fault classes were recorded is not taken
    write_record(spec_file(old / "results", same), batch_record(same, results_of(same, "not_recorded"), 1.0))
    assert reuse_by_key([mine], cells_by_key([old]), tmp_path / "again") == []


def test_another_road_is_part_of_the_key_and_travels_to_the_worker(tmp_path, monkeypatch):
    """Cells of the shipped road are never read back for another road (LEVELK_SUMO_SCENARIOS): its files'
    digest joins the key, and the spec carries the files to the worker, which uses no other road."""
    monkeypatch.delenv("LEVELK_SUMO_SCENARIOS", raising=False)
    assert other_scenario("merge") is None  # the shipped road: no scenario in the spec, keys as before
    roads = tmp_path / "roads"
    road = shutil.copytree(scenario_root() / "merge", roads / "merge")
    monkeypatch.setenv("LEVELK_SUMO_SCENARIOS", str(roads))
    assert other_scenario("merge") is None  # a byte-identical copy is the shipped road
    edges = road / "merge.edg.xml"
    edges.write_text(edges.read_text().replace('width="3.0"', 'width="3.5"'))
    wider = other_scenario("merge")
    assert wider is not None and dict(wider[1])["merge.edg.xml"] == edges.read_bytes()
    shipped = spec(100, 3)
    on_wider = dataclasses.replace(shipped, scenario=wider)
    assert on_wider.key != shipped.key
    edges.write_text(edges.read_text().replace('width="3.5"', 'width="4.0"'))
    assert dataclasses.replace(shipped, scenario=other_scenario("merge")).key != on_wider.key
    worker = EpisodeWorker()  # the worker's env reads the spec's files, not the folder as it is now
    try:
        env, _ = worker.env_and_controller(on_wider)
        assert (env.files.root / "merge.edg.xml").read_bytes() == dict(wider[1])["merge.edg.xml"]
        env, _ = worker.env_and_controller(shipped)  # no scenario in the spec: the shipped road
        assert env.files.root == scenario_root() / "merge"
    finally:
        worker.close()


def test_an_outside_agent_is_part_of_the_key():
    shipped = spec(100, 3)
    keys = {
        dataclasses.replace(shipped, agent=agent).key
        for agent in (None, ("DQN", b"model a"), ("DQN", b"model b"), ("PPO", b"model a"))
    }
    assert len(keys) == 4


def test_the_shipped_matrix_cells_keep_their_keys(monkeypatch):
    """What joins a key for another road or an outside agent leaves the shipped cells' keys as they were:
    specs rebuilt from the committed matrix find its cell files (no episode runs)."""
    monkeypatch.delenv("LEVELK_SUMO_SCENARIOS", raising=False)
    folder = experiment_dir("curriculum") / "results" / "matrix"
    matrix = json.loads((folder / "matrix.json").read_text())
    base = from_dict(EnvConfig, matrix["config"])
    for policy, env in ((0, 0), (1, 0), (3, 4), (5, 5)):
        cell = make_spec(policy, env, base, PolicyStore(), matrix["episodes"], matrix["base_seed"])
        assert cell.scenario is None and cell.agent is None
        assert spec_file(folder, cell).is_file(), cell.name
