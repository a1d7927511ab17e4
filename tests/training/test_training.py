"""Training a level: curriculum population, resumable checkpoints, the policy store, bad input."""

import json
import re

import numpy as np
import pytest

from levelk_sumo.agents.provenance import file_sha256
from levelk_sumo.agents.store import PolicyStore, load_policy
from levelk_sumo.config import load_config, to_dict
from levelk_sumo.errors import ConfigError, PolicyError
from levelk_sumo.rules import task_of_level
from levelk_sumo.training.trainer import (
    Checkpoint,
    TrainConfig,
    curriculum_population,
    finished_run_in_store,
    read_evaluations,
    train_level,
)
from levelk_sumo.training_config import recorded_train_config

pytestmark = [pytest.mark.sumo, pytest.mark.slow]  # starts SUMO (and takes a while)

#: The tiny run; tests/training/data/tiny_run_reference.json (test_callbacks.py) was recorded with it.
TINY = {
    "total_timesteps": "400",
    "n_envs": "1",
    "eval_every": "200",
    "eval_episodes": "2",
    "eval_n_cars": "10",
    "checkpoint_every": "200",
    "progress_bar": "false",
    "agent.learning_starts": "100",
    "agent.buffer_size": "5000",
    "env.scene.n_cars": "[6,10]",
    "select_episodes": "2",
}


def tiny(**extra):
    return load_config(TrainConfig, None, {**TINY, **extra})


def test_curriculum_population_follows_algorithm_1():
    assert curriculum_population(1).bottom_levels == (0,) and curriculum_population(1).top_levels == (0,)
    assert curriculum_population(2).bottom_levels == (0, 1) and curriculum_population(2).top_levels == (0,)
    assert curriculum_population(3).top_levels == (0, 2)
    assert curriculum_population(5).bottom_levels == (0, 1, 3) and curriculum_population(5).top_levels == (
        0,
        2,
        4,
    )
    assert [task_of_level(k) for k in range(1, 6)] == ["merge", "keep_lane", "merge", "keep_lane", "merge"]


def test_train_resume_and_store(tmp_path):
    runs, store_root = tmp_path / "runs", tmp_path / "store"
    out = train_level(tiny(), run_root=runs, store_root=store_root)
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["level"] == 1 and meta["task"] == "merge" and meta["timesteps"] == 400
    assert meta["wall_time_s"] > 0 and meta["git_revision"] and meta["config"]["total_timesteps"] == 400
    # what it was built on: no learned level (level 1 trains against level 0), no warm start, one session
    assert meta["lower_level_hashes"] == {} and meta["warm_start_source"] is None
    assert meta["provenance_recorded"] == "at training"
    (start,) = meta["sessions"]
    assert start["event"] == "start" and re.fullmatch(r"[0-9a-f]{40}", start["git_commit"])
    assert isinstance(start["dirty"], bool) and start["utc"].endswith(
        "+00:00"
    )  # (the tree may change meanwhile)
    assert [row["timesteps"] for row in read_evaluations(runs / "level1")] == [200, 400]
    # both evaluated models are kept; the one with the best validation episodes ships
    selection = meta["selection"]
    assert sorted(r["timesteps"] for r in selection) == [200, 400] and all(r["validation"] for r in selection)
    chosen = max(selection, key=lambda r: (r["validation"]["success"], -r["validation"]["collision"]))
    assert (
        meta["shipped"]["timesteps"] == chosen["timesteps"]
        and "2 validation episodes" in meta["shipped"]["from"]
    )
    assert (out / "model.zip").read_bytes() == (
        Checkpoint(runs / "level1").dir / chosen["model"]
    ).read_bytes()

    # resuming under other settings would mix two experiments: refused, naming the field, nothing overwritten
    saved_config = (runs / "level1" / "config.yaml").read_text()
    with pytest.raises(ConfigError, match=r"agent.gamma: 0.95 in the run, 0.9 now.*--runs another folder"):
        train_level(
            tiny(total_timesteps="600", **{"agent.gamma": "0.9"}), run_root=runs, store_root=store_root
        )
    assert (runs / "level1" / "config.yaml").read_text() == saved_config

    # a run killed mid-write leaves temporary files behind: they must not matter
    ckpt = Checkpoint(runs / "level1")
    (ckpt.dir / "model.999.zip").write_bytes(b"partial")
    (ckpt.dir / "progress.json.tmp").write_text("{ partial")
    # ... and one killed after an evaluation past its last checkpoint evaluated a model that resuming discards
    with (runs / "level1" / "evaluations.csv").open("a") as fh:
        fh.write("500,9.9,2,1.0,0.0,0.0,0.5\n")
    progress_csv = runs / "level1" / "logs" / "progress.csv"
    rows_before = progress_csv.read_text().splitlines()
    out = train_level(tiny(total_timesteps="600"), run_root=runs, store_root=store_root)
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["timesteps"] == 600 and meta["resumes"] == 1  # continued, not restarted
    assert meta["sessions"][0] == start and [s["event"] for s in meta["sessions"]] == ["start", "resume"]
    assert meta["sessions"][1]["utc"] >= start["utc"]
    rows_after = progress_csv.read_text().splitlines()  # SB3's log goes on where it stopped
    assert len(rows_before) >= 2 and len(rows_after) > len(rows_before)
    assert [row.split(",")[: len(rows_before[0].split(","))] for row in rows_after[1 : len(rows_before)]] == [
        row.split(",") for row in rows_before[1:]
    ]
    assert [row["timesteps"] for row in read_evaluations(runs / "level1")] == [200, 400, 600]
    assert [row["timesteps"] for row in meta["evaluations"]] == [
        200,
        400,
        600,
    ]  # the curve of the model's own history
    assert read_evaluations(runs / "level1", "evaluations.discarded.csv") == [
        {
            "timesteps": 500,
            "wall_time_s": 9.9,
            "episodes": 2,
            "success": 1.0,
            "collision": 0.0,
            "timeout": 0.0,
            "mean_reward": 0.5,
        }
    ]
    # a finished run started again, its policy in the store: nothing to do, the store's record untouched
    shipped_bytes = {
        name: (out / name).read_bytes() for name in ("metadata.json", "model.zip", "config.yaml")
    }
    assert finished_run_in_store(tiny(total_timesteps="600"), runs, store_root) == out
    assert train_level(tiny(total_timesteps="600"), run_root=runs, store_root=store_root) == out
    assert {name: (out / name).read_bytes() for name in shipped_bytes} == shipped_bytes
    # ... but if the store lost it (or the save was cut off), it trains nothing more and only chooses and ships again
    (out / "model.zip").unlink()
    assert finished_run_in_store(tiny(total_timesteps="600"), runs, store_root) is None
    again = json.loads(
        (
            train_level(tiny(total_timesteps="600"), run_root=runs, store_root=store_root) / "metadata.json"
        ).read_text()
    )
    assert again["timesteps"] == 600 and again["resumes"] == 2 and again["wall_time_s"] > meta["wall_time_s"]
    assert again["sessions"][:2] == meta["sessions"] and again["sessions"][2]["event"] == "resume"
    assert [row["timesteps"] for row in read_evaluations(runs / "level1")] == [200, 400, 600]
    assert (
        finished_run_in_store(tiny(total_timesteps="800"), runs, store_root) is None
    )  # a raised budget trains on

    policy = PolicyStore(store_root).load(1, expect_task="merge")
    obs = np.zeros((7, policy.obs_dim), dtype=np.float32)
    actions = policy.act(obs)
    assert actions.shape == (7,) and set(actions) <= set(range(6))
    with pytest.raises(PolicyError, match="'merge' policy, expected 'keep_lane'"):
        PolicyStore(store_root).load(1, expect_task="keep_lane")

    # a corrupt checkpoint is named, and so is a corrupt model file
    ckpt.progress_file.write_text("not json")
    with pytest.raises(PolicyError, match="checkpoint .* is corrupt"):
        train_level(tiny(total_timesteps="800"), run_root=runs, store_root=store_root)
    (out / "model.zip").write_bytes(b"garbage")
    with pytest.raises(PolicyError, match="corrupt"):
        load_policy(out / "model.zip")


def test_missing_lower_levels_and_wrong_task_are_named(tmp_path):
    with pytest.raises(PolicyError, match=r"missing trained level\(s\) \[1, 2\]"):
        train_level(tiny(level="3"), run_root=tmp_path / "runs", store_root=tmp_path / "empty")
    # level 3 warm-starts from level 1: a level-1 folder holding keep-lane weights is refused
    store = tmp_path / "store"
    train_level(tiny(), run_root=tmp_path / "runs", store_root=store)
    (store / "level2").mkdir()
    (store / "level2" / "model.zip").write_bytes((store / "level1" / "model.zip").read_bytes())
    meta = json.loads((store / "level1" / "metadata.json").read_text())
    (store / "level2" / "metadata.json").write_text(json.dumps(dict(meta, level=2, task="keep_lane")))
    meta_path = store / "level1" / "metadata.json"
    meta_path.write_text(json.dumps(dict(meta, task="keep_lane")))
    with pytest.raises(PolicyError, match="level 1 .* is a 'keep_lane' policy"):
        train_level(tiny(level="3"), run_root=tmp_path / "runs", store_root=store)


def test_a_resume_against_other_lower_level_files_is_refused(tmp_path):
    """The run's first session records the hashes of its lower levels; a resume finds the store's files."""
    from levelk_sumo.schema import write_record
    from levelk_sumo.training.trainer import run_provenance

    store = PolicyStore(tmp_path / "store")
    store.level_dir(1).mkdir(parents=True)
    (store.level_dir(1) / "model.zip").write_bytes(b"level 1 weights")
    checkpoint = Checkpoint(tmp_path / "runs" / "level2")
    config = tiny(level="2")
    first = run_provenance(config, checkpoint, store)
    assert first["lower_level_hashes"] == {"1": file_sha256(store.level_dir(1) / "model.zip")}
    assert [s["event"] for s in first["sessions"]] == ["start"] and first["warm_start_source"] is None
    checkpoint.dir.mkdir(parents=True)
    write_record(checkpoint.progress_file, {"timesteps": 200, "resumes": 0, **first})
    resumed = run_provenance(config, checkpoint, store)
    assert resumed["sessions"][0] == first["sessions"][0] and resumed["sessions"][1]["event"] == "resume"
    assert resumed["lower_level_hashes"] == first["lower_level_hashes"]
    (store.level_dir(1) / "model.zip").write_bytes(b"other weights")
    with pytest.raises(
        PolicyError, match=r"trained against lower level 1 with sha256 [0-9a-f]{64}, but .*level1"
    ):
        run_provenance(config, checkpoint, store)
    # a checkpoint of a run started before the records: its sessions so far are backfilled, then recorded
    write_record(checkpoint.progress_file, {"timesteps": 200, "resumes": 1, "git_revision": "abc123"})
    old = run_provenance(config, checkpoint, store)
    assert [(s["event"], s["git_commit"]) for s in old["sessions"][:2]] == [
        ("start", None),
        ("resume", "abc123"),
    ]
    assert old["sessions"][2]["event"] == "resume" and old["provenance_recorded"].startswith(
        "from resume 2 on"
    )


def test_bad_input_is_named():
    with pytest.raises(PolicyError, match="unknown level 7"):
        tiny(level="7")
    with pytest.raises(ConfigError, match="unknown config key 'agent.learning_rat'"):
        tiny(**{"agent.learning_rat": "1e-4"})
    with pytest.raises(PolicyError, match="policy file not found"):
        load_policy("/nonexistent/model.zip")


def test_curriculum_skips_trained_levels(tmp_path, capsys):
    from levelk_sumo.cli.app import main

    root, runs = tmp_path / "store", tmp_path / "runs"
    store = root / "seed0"  # training seed 0 of the store root
    train_level(tiny(), run_root=runs / "seed0", store_root=store)
    before = (store / "level1" / "model.zip").stat().st_mtime_ns
    args = ["curriculum", "--max-level", "2", "--store", str(root), "--runs", str(runs)]
    for key, value in TINY.items():
        args += ["--set", f"{key}={value}"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "seed 0, level 1: already trained" in out and "seed 0, level 2: training (fresh)" in out
    # a progress line after each periodic evaluation (at 200 and 400 of the 400 interactions), printed by the command
    progress = [line for line in out.splitlines() if line.startswith("level 2 seed 0: ")]
    assert len(progress) == 2, out
    for line, t in zip(progress, (200, 400)):
        assert re.fullmatch(
            rf"level 2 seed 0: {t}/400 timesteps \(\d+ %\), (\d+|-) env steps/s, [\d.]+ min; "
            rf"evaluation at {t}: success [\d.]+ %, collision [\d.]+ %",
            line,
        ), line
    assert (store / "level1" / "model.zip").stat().st_mtime_ns == before
    meta = json.loads((store / "level2" / "metadata.json").read_text())
    assert meta["task"] == "keep_lane" and meta["env_config"]["population"]["bottom_levels"] == [0, 1]
    # the level-1 file it trained against (its candidates were chosen in workers that checked it too)
    assert meta["lower_level_hashes"] == {"1": file_sha256(store / "level1" / "model.zip")}
    assert meta["warm_start_source"] is None and [s["event"] for s in meta["sessions"]] == ["start"]


def test_best_model_keeps_the_most_successful_evaluation(tmp_path):
    class FakeModel:
        def save(self, path):
            path.write_text("weights")

    ckpt = Checkpoint(tmp_path)
    row = lambda t, s, c: {"timesteps": t, "success": s, "collision": c, "timeout": 1 - s - c}  # noqa: E731
    assert ckpt.offer_best(FakeModel(), row(100, 0.5, 0.2))
    assert not ckpt.offer_best(FakeModel(), row(200, 0.4, 0.0))  # fewer successes
    assert ckpt.offer_best(FakeModel(), row(300, 0.5, 0.1))  # as many, fewer collisions
    assert ckpt.best()["timesteps"] == 300
    assert sorted(p.name for p in ckpt.dir.glob("best_model.*")) == ["best_model.300.zip"]
    # the top k: a model enters if it beats the worst kept one, which is then deleted
    assert ckpt.offer(FakeModel(), row(400, 0.45, 0.0), keep=2)
    assert ckpt.offer(FakeModel(), row(500, 0.48, 0.0), keep=2)
    assert not ckpt.offer(FakeModel(), row(600, 0.40, 0.0), keep=2)
    assert [r["timesteps"] for r in ckpt.candidates()] == [300, 500]
    assert sorted(p.name for p in ckpt.dir.glob("best_model.*")) == [
        "best_model.300.zip",
        "best_model.500.zip",
    ]


def test_learning_rate_decays_linearly_to_its_final_value():
    from levelk_sumo.training.trainer import AgentParams, learning_rate_schedule

    assert (
        learning_rate_schedule(AgentParams(learning_rate=3e-4)) == 3e-4
    )  # constant unless a final rate is set
    schedule = learning_rate_schedule(AgentParams(learning_rate=3e-4, learning_rate_final=1e-4))
    # SB3 passes progress_remaining: 1 at the start of the run, 0 at its end
    assert schedule(1.0) == pytest.approx(3e-4)
    assert schedule(0.5) == pytest.approx(2e-4)
    assert schedule(0.0) == pytest.approx(1e-4)
    with pytest.raises(ConfigError, match="learning_rate_final"):
        tiny(**{"agent.learning_rate_final": "1e-3"})  # above the starting rate
    with pytest.raises(ConfigError, match="gamma"):
        tiny(**{"agent.gamma": "1.5"})
    with pytest.raises(ConfigError, match="exploration_initial_eps"):
        tiny(**{"agent.exploration_initial_eps": "0.005"})  # below the final epsilon


@pytest.mark.parametrize("level", [1, 2, 3, 4, 5])
def test_make_train_level_reproduces_the_shipped_run(level):
    """The shipped policy's TrainConfig is what `make train-level LEVEL=k` trains now (defaults,
    then configs/train/level<k>.yaml): a changed default or YAML value without a retrained policy fails."""
    from levelk_sumo.cli.app import train_config_files

    store = PolicyStore()
    if not store.has(level):
        pytest.skip(f"level {level} is not shipped yet")
    shipped = to_dict(recorded_train_config(store.metadata(level)["config"]))  # fields added since: defaults
    now = json.loads(
        json.dumps(to_dict(load_config(TrainConfig, train_config_files(level, None), {"level": str(level)})))
    )
    differ = {
        key: (shipped.get(key), now[key])
        for key in now
        if key != "progress_bar" and shipped.get(key) != now[key]
    }
    assert not differ, f"level {level}: shipped config differs from make train-level's in {differ}"


def test_overlapped_updates_train_and_resume(tmp_path):
    """agent.overlap_updates runs through the real pipeline (env processes, checkpoint, resume)."""
    runs, store_root = tmp_path / "runs", tmp_path / "store"
    overlap = {"agent.overlap_updates": "true", "total_timesteps": "200", "eval_every": "200"}
    train_level(tiny(**overlap), run_root=runs, store_root=store_root)
    out = train_level(tiny(**dict(overlap, total_timesteps="400")), run_root=runs, store_root=store_root)
    meta = json.loads((out / "metadata.json").read_text())
    assert (
        meta["timesteps"] == 400
        and meta["resumes"] == 1
        and meta["config"]["agent"]["overlap_updates"] is True
    )
    with pytest.raises(ConfigError, match="agent.overlap_updates: True in the run, False now"):
        train_level(tiny(total_timesteps="600"), run_root=runs, store_root=store_root)


def test_a_run_recorded_before_a_changed_default_resumes_only_under_the_old_behaviour(tmp_path):
    """learned_after_passing came in with "policy" (the old behaviour) as default and then became
    "cruise": a run's config of schema version 0 without it was made under "policy" (the migration
    says so, tests/test_schema.py), and resuming such a run in cruise traffic is refused, naming the field."""
    from levelk_sumo.config import save_config
    from levelk_sumo.training.trainer import check_resumable

    run_dir = tmp_path / "level1"
    run_dir.mkdir()
    save_config(tiny(), run_dir / "config.yaml")
    text = (run_dir / "config.yaml").read_text()
    check_resumable(run_dir, tiny())  # a current record, as it was run
    old = text.replace("schema_version: 1\n", "").replace("  learned_after_passing: cruise\n", "")
    (run_dir / "config.yaml").write_text(old)
    with pytest.raises(ConfigError, match=r"env.learned_after_passing: 'policy' in the run, 'cruise' now"):
        check_resumable(run_dir, tiny())
    check_resumable(run_dir, tiny(**{"env.learned_after_passing": "policy"}))  # as it was run: resumable


@pytest.mark.slow
@pytest.mark.sumo
def test_envs_in_this_process_learn_the_same_network_as_env_processes(tmp_path):
    """Paper-traffic envs on demand train in the learner's process (no SUMO is started there): the
    same transitions in the same order as one process per env, so the same weights to the bit."""
    import dataclasses

    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from levelk_sumo.training.trainer import (
        AgentParams,
        TrainConfig,
        build_model,
        level_env_config,
        make_vec_env,
    )

    config = TrainConfig(
        total_timesteps=600,
        n_envs=2,
        seed=3,
        progress_bar=False,
        agent=dataclasses.replace(AgentParams(), learning_starts=200, buffer_size=5_000),
    )
    env_config = dataclasses.replace(
        level_env_config(config), scene=dataclasses.replace(level_env_config(config).scene, n_cars=(10, 20))
    )
    weights = {}
    for in_process in (True, False):
        vec = make_vec_env(env_config, 2, seed=11, in_process=in_process)
        assert isinstance(vec, DummyVecEnv if in_process else SubprocVecEnv)
        try:
            model = build_model(config, vec, PolicyStore(), tmp_path / str(in_process))
            model.learn(total_timesteps=600)
            weights[in_process] = [p.detach().clone() for p in model.policy.parameters()]
        finally:
            vec.close()
    assert all(torch.equal(a, b) for a, b in zip(weights[True], weights[False]))
    default = make_vec_env(env_config, 1, seed=0)
    default.close()
    assert isinstance(default, DummyVecEnv)  # the default for paper traffic on demand
