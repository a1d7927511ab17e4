"""Episode recordings: what is written per 0.1 s step and per decision, moments, loading errors, evaluation hook.

libsumo allows one simulation per process: every env is closed by its fixture.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.cli import app as cli
from levelk_sumo.config import EnvConfig, SceneParams
from levelk_sumo.envs.merge_env import AGENT, STATIC, LevelKMergeEnv
from levelk_sumo.envs.recording import RecordEpisode, load_recording, load_snapshot
from levelk_sumo.errors import RecordingError
from levelk_sumo.evaluation.episodes import rule_based_ego
from levelk_sumo.evaluation.fanout import LocalBackend, RecordingTarget, build_spec, record_episodes, run_spec

pytestmark = [pytest.mark.sumo]  # starts SUMO

STAY_3, CHANGE_3 = 1, 4
ACTIONS = [STAY_3] * 4 + [CHANGE_3] * 80


def config(n: int = 20) -> EnvConfig:
    return EnvConfig(scene=SceneParams(n_cars=(n, n)))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One recorded episode (seed 3) and the env's own trace of it."""
    out = tmp_path_factory.mktemp("rec")
    env = RecordEpisode(LevelKMergeEnv(config()), out, save_every=3, save_on=("start", "collision", "end"))
    try:
        env.reset(seed=3)
        base = env.unwrapped
        trace = [base.state.x.copy()]
        base.sim_step_listeners.append(lambda: trace.append(base.state.x.copy()))
        rewards = []
        for a in ACTIONS:
            _, r, term, trunc, info = env.step(a)
            rewards.append(r)
            if term or trunc:
                break
        snap_end = base.snapshot()
    finally:
        env.close()
    return {
        "path": out / "seed_3",
        "trace": np.array(trace),
        "rewards": rewards,
        "info": info,
        "snap_end": snap_end,
    }


def test_frames_decisions_and_meta(recorded):
    rec = load_recording(recorded["path"])
    a, m = rec.arrays, rec.meta
    n_dec = len(recorded["rewards"])
    assert m["outcome"] == recorded["info"]["outcome"] and m["seed"] == 3 and m["n_decisions"] == n_dec
    assert m["config"]["scene"]["n_cars"] == [20, 20] and m["n_cars"] == 22
    # every 0.1 s step of every car, frame 0 = after reset
    np.testing.assert_array_equal(a["x"], recorded["trace"])
    assert a["x"].shape == (m["n_sim_steps"] + 1, 22)
    np.testing.assert_allclose(a["time"], 0.1 * np.arange(len(a["time"])), atol=1e-9)
    assert a["time"][-1] == pytest.approx(recorded["info"]["time"])
    np.testing.assert_array_equal(a["heading"][-1], recorded["snap_end"]["state_heading"])
    np.testing.assert_array_equal(a["lane"][-1], recorded["snap_end"]["lanes"])
    np.testing.assert_array_equal(a["target_lane"][-1], recorded["snap_end"]["target_lanes"])
    # who drives which car, and the decision-step actions
    assert a["driver"][0] == AGENT and a["driver"][1] == STATIC and (a["driver"][2:] == 0).all()
    np.testing.assert_array_equal(a["ego_action"], ACTIONS[:n_dec])
    np.testing.assert_array_equal(a["decision_frame"], 5 * np.arange(n_dec))
    np.testing.assert_allclose(a["v_des"][:, 0], 3.0)  # the ego's desired speed of actions 1 and 4
    assert (a["v_des"][:, 1] == 0).all() and a["decision_target_lane"].shape == (n_dec, 22)
    np.testing.assert_allclose(a["reward"], recorded["rewards"])
    parts = sum(
        a[k] for k in ("reward_collision", "reward_speed_deviation", "reward_top_lane", "reward_passing")
    )
    np.testing.assert_allclose(parts, a["reward"])
    assert m["total_reward"] == pytest.approx(sum(recorded["rewards"]))


def test_moments_saved_with_sumo_state_and_snapshot(recorded):
    rec = load_recording(recorded["path"])
    moments = rec.meta["moments"]
    n_dec = rec.meta["n_decisions"]
    assert [e["step"] for e in moments] == sorted({*range(0, n_dec, 3), n_dec})
    assert (
        moments[0]["reasons"] == ["start"] and moments[0]["sumo_state"] is None
    )  # SUMO inserts cars at the first step
    assert "end" in moments[-1]["reasons"]
    for entry in moments[1:]:
        _, snap, state = rec.moment(entry["step"])
        assert state.is_file() and state.read_text().count("<vehicle ") == 22
        k = entry["sim_step"]
        assert k == 5 * entry["step"] or entry is moments[-1]
        np.testing.assert_array_equal(snap["state_x"], rec.arrays["x"][k])
        assert snap["time"] == pytest.approx(rec.arrays["time"][k])
    end = load_snapshot(recorded["path"] / moments[-1]["snapshot"])
    for key, value in recorded["snap_end"].items():  # the snapshot round-trips exactly (no pickle)
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(end[key], value)
        else:
            assert end[key] == value, key


def _copy(recorded, tmp_path):
    import shutil

    dst = tmp_path / "copy"
    shutil.copytree(recorded["path"], dst)
    return dst


def test_missing_recording_names_the_file(tmp_path):
    with pytest.raises(RecordingError, match="nowhere.*not found"):
        load_recording(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecordingError, match="empty/meta.json not found"):
        load_recording(tmp_path / "empty")


@pytest.mark.parametrize(
    "damage",
    [
        "meta_json",
        "meta_keys",
        "npz_missing",
        "npz_truncated",
        "npz_garbage",
        "moment",
        "snapshot",
        "sumo_state",
        "sumo_state_missing",
    ],
)
def test_corrupt_recording_names_the_file(recorded, tmp_path, damage):
    path = _copy(recorded, tmp_path)
    meta = json.loads((path / "meta.json").read_text())
    step = meta["moments"][1]["step"]
    if damage == "meta_json":
        (path / "meta.json").write_text("{ not json")
        expect = "meta.json is corrupt"
    elif damage == "meta_keys":
        (path / "meta.json").write_text(json.dumps({"format": meta["format"]}))
        expect = "meta.json is not a .*recording"
    elif damage == "npz_missing":
        (path / "episode.npz").unlink()
        expect = "episode.npz not found"
    elif damage == "npz_truncated":
        data = (path / "episode.npz").read_bytes()
        (path / "episode.npz").write_bytes(data[: len(data) // 2])
        expect = "episode.npz is corrupt"
    elif damage == "npz_garbage":
        (path / "episode.npz").write_bytes(b"\x00garbage" * 50)
        expect = "episode.npz is corrupt"
    elif damage == "moment":
        step = 1
        expect = "no moment at decision step 1; saved"
    elif damage == "snapshot":
        (path / f"moments/{step}.snapshot.npz").write_bytes(b"PK\x03\x04broken")
        expect = f"{step}.snapshot.npz is corrupt"
    elif damage == "sumo_state":
        text = (path / f"moments/{step}.sumo.xml").read_text()
        (path / f"moments/{step}.sumo.xml").write_text(text[: len(text) // 2])
        expect = f"{step}.sumo.xml is corrupt"
    else:
        (path / f"moments/{step}.sumo.xml").unlink()
        expect = f"{step}.sumo.xml not found"
    with pytest.raises(RecordingError, match=expect):
        load_recording(path).moment(step)


def test_outcome_filter_and_unfinished_episodes(tmp_path):
    env = RecordEpisode(LevelKMergeEnv(config(10)), tmp_path, outcomes=("no-such-outcome",))
    try:
        env.reset(seed=1)
        for _ in range(3):
            env.step(STAY_3)
        env.reset(seed=2)  # seed 1 ended unfinished (outcome None): dropped by the filter
        assert not (tmp_path / "seed_1").exists() and (tmp_path / "seed_2").is_dir()
        env.outcomes = None
        env.step(STAY_3)
    finally:
        env.close()  # seed 2 is written unfinished
    rec = load_recording(tmp_path / "seed_2")
    assert rec.meta["outcome"] is None and rec.meta["n_decisions"] == 1 and rec.n_frames == 6
    with pytest.raises(ValueError, match="save_on"):
        RecordEpisode(LevelKMergeEnv(config(10)), tmp_path, save_on=("sometimes",))


def test_evaluation_records_chosen_outcomes(tmp_path):
    cfg = rule_based_ego(config(10))
    spec = build_spec(0, "rule-based", cfg, PolicyStore(), 0, 2)
    results = run_spec(spec, LocalBackend(1), progress=False)
    again = record_episodes(spec, [1, 0], RecordingTarget(str(tmp_path / "all")), LocalBackend(1))
    assert [r.seed for r in again] == [1, 0] and sorted(again, key=lambda r: r.seed) == results
    for r in results:
        meta = load_recording(tmp_path / "all" / f"seed_{r.seed}").meta
        assert meta["outcome"] == r.outcome and meta["n_decisions"] == r.steps and meta["seed"] == r.seed
    # the baseline command records its collision episodes only: find a seed whose episode collides
    dense = rule_based_ego(config(30))
    outcomes = {
        r.seed: r.outcome
        for r in run_spec(
            build_spec(0, "scan", dense, PolicyStore(), 0, 150), LocalBackend(1), progress=False
        )
    }
    first = next((seed for seed, outcome in outcomes.items() if outcome == "collision"), None)
    assert first is not None, "no level-0 collision among 150 seeds: pick another scene for this test"
    code = cli.main(
        [
            "baseline",
            "--episodes",
            "2",
            "--seed",
            str(first),
            "--workers",
            "1",
            "--no-progress",
            "--set",
            "scene.n_cars=[30,30]",
            "--record-collisions",
            str(tmp_path / "col"),
        ]
    )
    assert code == 0
    expected = {f"seed_{seed}" for seed in (first, first + 1) if outcomes.get(seed) == "collision"}
    assert {p.name for p in (tmp_path / "col").iterdir()} == expected
    assert all(load_recording(tmp_path / "col" / name).meta["outcome"] == "collision" for name in expected)
