"""Recording, replay, --from-moment and sumo-gui colours under traffic: sumo."""

from __future__ import annotations

import numpy as np
import pytest

from levelk_sumo.cli import replay_command
from levelk_sumo.config import EnvConfig, load_config
from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.evaluation import replay
from levelk_sumo.rules import EGO_COLOUR, LEVEL_COLOURS
from tests.evaluation.test_replay import colour_mask, continue_in_sumo_gui

pytestmark = [pytest.mark.sumo]

TOL = 1e-4  # m
STAY_3, CHANGE_3 = 1, 4
ACTIONS = [STAY_3] * 8 + [CHANGE_3] * 80


@pytest.fixture(scope="module")
def rec(tmp_path_factory, record_episode):
    config = load_config(EnvConfig, None, {"scene.n_cars": "[30,30]", "traffic": "sumo"})
    recording = record_episode(LevelKMergeEnv(config), tmp_path_factory.mktemp("rec"), ACTIONS)
    assert recording.meta["n_decisions"] > 8 and recording.meta["config"]["traffic"] == "sumo"
    return recording


def test_the_recording_holds_sumo_s_cars_and_a_state_from_the_start(rec):
    assert rec.meta["moments"][0]["sumo_state"] is not None  # SUMO holds every car right after reset
    assert (np.diff(rec.arrays["x"][:, 2:], axis=0) >= -1e-9).all()  # SUMO's cars drove forward
    assert np.abs(np.diff(rec.arrays["x"][:, 2:], axis=0)).sum() > 10.0


def test_play_headless_pushes_the_recorded_poses(rec):
    res = replay.play(rec, gui=False)
    assert res["frames"] == rec.n_frames and res["max_pose_error"] < TOL


@pytest.mark.parametrize("step", [0, 4, 8])
def test_continue_from_saved_moment_reproduces_the_rest(rec, step):
    res = replay.continue_from(rec, step)
    assert res["decisions"] == rec.meta["n_decisions"] - step and res["outcome"] == rec.meta["outcome"]
    assert res["max_pose_error"] <= TOL and res["max_sumo_error"] <= TOL
    assert replay_command.main([str(rec.path), "--headless", "--from-moment", str(step)]) == 0


@pytest.mark.timeout(120)
def test_gui_colours_under_sumo_traffic(rec, xvfb, tmp_path):
    pixels = continue_in_sumo_gui(rec, tmp_path / "cont.png")
    for colour, least in ((EGO_COLOUR, 50), (LEVEL_COLOURS[0], 500)):
        assert colour_mask(pixels, colour).sum() >= least
