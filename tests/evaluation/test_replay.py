"""replay: recorded poses pushed into SUMO, continuing from saved moments, sumo-gui screenshots under Xvfb.

libsumo allows one simulation per process: the recording env is closed by its fixture and
every replay closes its bridge; sumo-gui runs over TraCI.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from levelk_sumo.cli import replay_command
from levelk_sumo.config import EnvConfig, SceneParams
from levelk_sumo.envs.merge_env import LevelKMergeEnv
from levelk_sumo.envs.recording import load_recording
from levelk_sumo.evaluation import replay
from levelk_sumo.reporting.animation import CAPTION_HEIGHT
from levelk_sumo.rules import BLOCKED_COLOUR, EGO_COLOUR, LEVEL_COLOURS

pytestmark = [pytest.mark.sumo]  # starts SUMO

TOL = 1e-4  # m: continued / replayed poses against the recorded ones (measured: 0 in the project, ~6e-14 in SUMO)
STAY_3, CHANGE_3 = 1, 4
ACTIONS = [STAY_3] * 8 + [CHANGE_3] * 80


@pytest.fixture(scope="module")
def rec(tmp_path_factory, record_episode):
    recording = record_episode(
        LevelKMergeEnv(EnvConfig(scene=SceneParams(n_cars=(30, 30)))), tmp_path_factory.mktemp("rec"), ACTIONS
    )
    assert recording.meta["n_decisions"] > 8
    return recording


def test_play_headless_pushes_the_recorded_poses(rec, capsys):
    res = replay.play(rec, gui=False)
    assert res["frames"] == rec.n_frames and res["max_pose_error"] < TOL
    assert replay_command.main([str(rec.path), "--headless", "--first-step", "10", "--last-step", "20"]) == 0
    assert "played 11 steps" in capsys.readouterr().out


@pytest.mark.parametrize("step", [0, 4, 8])
def test_continue_from_saved_moment_reproduces_the_rest(rec, step):
    res = replay.continue_from(rec, step)
    assert res["decisions"] == rec.meta["n_decisions"] - step
    assert res["outcome"] == rec.meta["outcome"]
    entry = res["moment"]
    assert (entry["sumo_state"] is None) == (step == 0)
    assert len(res["frames"]["x"]) == rec.n_frames - 1 - entry["sim_step"]
    assert res["max_pose_error"] <= TOL and res["max_sumo_error"] <= TOL
    rest = slice(entry["sim_step"] + 1, None)
    np.testing.assert_allclose(res["frames"]["heading"], rec.arrays["heading"][rest], atol=1e-9)
    np.testing.assert_array_equal(res["frames"]["lane"], rec.arrays["lane"][rest])


def test_final_moment_and_a_state_missing_a_car(rec, tmp_path, capsys):
    last = rec.meta["moments"][-1]
    res = replay.continue_from(rec, last["step"])  # the episode ended there: shown, nothing to continue
    assert res["decisions"] == 0 and res["outcome"] == rec.meta["outcome"]
    # SUMO drops cars that were off its lanes when it loads a state: the cars are re-added from the snapshot
    damaged = tmp_path / "damaged"
    shutil.copytree(rec.path, damaged)
    state = damaged / "moments" / "8.sumo.xml"
    text = state.read_text()
    start = text.index('<vehicle id="e1_5"')
    state.write_text(text[:start] + text[text.index("</vehicle>", start) + len("</vehicle>") :])
    res = replay.continue_from(load_recording(damaged), 8)
    assert res["sumo_state"] is None and "re-adding every car" in capsys.readouterr().err
    assert res["max_pose_error"] <= TOL and res["max_sumo_error"] <= TOL


def test_continue_with_another_ego_policy(rec, capsys):
    res = replay.continue_from(rec, 4, ego_policy=lambda obs: 0, max_decisions=3)
    assert res["decisions"] == 3 and "max_pose_error" not in res
    assert replay_command.main([str(rec.path), "--headless", "--from-moment", "8"]) == 0
    assert "poses within" in capsys.readouterr().out


def test_a_missing_ego_policy_is_named(rec, capsys):
    assert replay_command.main([str(rec.path), "--headless", "--from-moment", "4", "--policy", "x.zip"]) == 2
    assert "x.zip" in capsys.readouterr().err


def test_missing_or_corrupt_recording_is_a_clear_error(rec, tmp_path, capsys):
    assert replay_command.main([str(tmp_path / "gone"), "--headless"]) == 2
    assert "gone not found" in capsys.readouterr().err
    bad = tmp_path / "bad"
    shutil.copytree(rec.path, bad)
    (bad / "episode.npz").write_text("oops")
    assert replay_command.main([str(bad), "--headless"]) == 2
    assert "episode.npz is corrupt" in capsys.readouterr().err
    assert replay_command.main([str(rec.path), "--headless", "--from-moment", "3"]) == 2
    assert "no moment at decision step 3" in capsys.readouterr().err
    assert replay_command.main([str(rec.path), "--headless", "--screenshot", str(tmp_path / "s.png")]) == 2


def test_gif_of_a_recorded_episode(rec, tmp_path, monkeypatch, capsys):
    """--gif draws the recorded frames with numpy (tests/reporting/test_animation.py has the details)."""
    monkeypatch.delenv("DISPLAY", raising=False)
    out = tmp_path / "ep.gif"
    assert (
        replay_command.main(
            [str(rec.path), "--gif", str(out), "--first-step", "5", "--last-step", "25", "--every", "5"]
        )
        == 0
    )
    assert "5 frames (steps 5..25 every 5) of 640x98 px" in capsys.readouterr().out
    with Image.open(out) as im:
        assert (im.n_frames, im.size) == (5, (640, 98))
        pixels = np.asarray(im.convert("RGB")).astype(int)[CAPTION_HEIGHT:]  # the scene below the caption
    ego = colour_mask(pixels, EGO_COLOUR, tol=0)
    assert ego.sum() > 200 and abs(np.nonzero(ego)[1].mean() - 320) < 20, (
        "the ego is not drawn in the window's centre"
    )
    assert colour_mask(pixels, LEVEL_COLOURS[0], tol=0).sum() > 500, "no level-0 cars"


# --------------------------------------------------------------------------- sumo-gui under Xvfb
# the `xvfb` fixture (a virtual display for sumo-gui) lives in tests/conftest.py


def colour_mask(pixels: np.ndarray, rgba: np.ndarray, tol: int = 10) -> np.ndarray:
    return np.all(np.abs(pixels - rgba[:3].astype(int)) <= tol, axis=2)


def screenshot_pixels(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB")).astype(int)


def continue_in_sumo_gui(rec, shot: Path) -> np.ndarray:
    """sumo-gui (``replay --from-moment 4 --zoom 1000``) continues ``rec`` from decision 4 and saves the
    screenshot ``shot``; its pixels."""
    assert (
        replay_command.main(
            [str(rec.path), "--from-moment", "4", "--delay", "0", "--screenshot", str(shot), "--zoom", "1000"]
        )
        == 0
    )
    return screenshot_pixels(shot)


def _check_shows_the_cars(pixels: np.ndarray) -> None:
    """The ego (followed: near the centre), level-0 cars and the road are drawn; the image is not uniform."""
    h, w, _ = pixels.shape
    assert pixels.reshape(-1, 3).std(axis=0).max() > 20
    ego = colour_mask(pixels, EGO_COLOUR)
    assert ego.sum() >= 50, "no ego-coloured pixels"
    ys, xs = np.nonzero(ego)
    assert abs(xs.mean() - w / 2) < 0.15 * w and abs(ys.mean() - h / 2) < 0.15 * h, (
        "the ego is not in the view's centre"
    )
    assert colour_mask(pixels, LEVEL_COLOURS[0]).sum() >= 500, "no level-0 cars"
    assert (
        colour_mask(pixels, BLOCKED_COLOUR, tol=3).sum()
        + colour_mask(pixels, np.zeros(4, np.uint8), tol=3).sum()
        > 0.02 * h * w
    )  # the road


@pytest.mark.timeout(120)
def test_gui_replay_screenshot_shows_the_cars(rec, xvfb, tmp_path):
    shot = tmp_path / "play.png"
    res = replay.play(rec, gui=True, screenshot=shot, screenshot_at=30)
    assert (
        res["frames"] == rec.n_frames and res["max_pose_error"] < TOL and res["screenshot"] == shot.resolve()
    )
    _check_shows_the_cars(screenshot_pixels(shot))


@pytest.mark.timeout(120)
def test_gui_continue_from_moment_with_screenshot(rec, xvfb, tmp_path):
    _check_shows_the_cars(continue_in_sumo_gui(rec, tmp_path / "cont.png"))
    res = replay.continue_from(rec, 8, gui=True)  # TraCI (sumo-gui) reproduces the rest too
    assert res["max_pose_error"] <= TOL and res["max_sumo_error"] <= TOL
