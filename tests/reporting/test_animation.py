"""replay --gif: a recorded episode as an animated GIF, drawn with numpy (no SUMO, no display).

The recording here is written by hand (no SUMO run): an ego changing lanes behind the blocked
car, a level-0 and a level-1 car on the top lane.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from levelk_sumo.cli import replay_command
from levelk_sumo.config import EnvConfig, to_dict
from levelk_sumo.envs.recording import FORMAT, load_recording
from levelk_sumo.reporting import animation
from levelk_sumo.rules import BLOCKED_COLOUR, EGO_COLOUR, LEVEL_COLOURS
from levelk_sumo.sim.render import ROAD

T = 40  # frames 0..T-1 (0.1 s apart)


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("rec") / "seed_7"
    folder.mkdir()
    t = np.arange(T) * 0.1
    n = 4  # ego, blocked car, a level-0 and a level-1 car
    x = np.stack([100 + 3 * t, np.full(T, 130.0), 90 + 4 * t, 115 + 4 * t], axis=1)
    ego_y = 1.5 + 3.0 * np.clip((t - 1.0) / 2.0, 0, 1)
    y = np.stack([ego_y, np.full(T, 1.5), np.full(T, 4.5), np.full(T, 4.5)], axis=1)
    heading = np.zeros((T, n))
    heading[:, 0] = np.where((t > 1.0) & (t < 3.0), 0.3, 0.0)
    lane = (y > 3.0).astype(np.int64)
    arrays = {
        "time": t,
        "x": x,
        "y": y,
        "heading": heading,
        "speed": np.full((T, n), 3.0),
        "lane": lane,
        "target_lane": np.ones((T, n), dtype=np.int64),
        "driver": np.array([-1, -2, 0, 1]),
        "ids": np.array(["ego", "blocked", "c0", "c1"]),
        "ego_action": np.zeros(7, dtype=np.int64),
        "v_des": np.zeros((7, n)),
        "decision_target_lane": np.zeros((7, n), dtype=np.int64),
        "decision_frame": np.arange(7) * 5,
        "reward": np.zeros(7),
    }
    np.savez_compressed(folder / "episode.npz", **arrays)
    meta = {
        "format": FORMAT,
        "seed": 7,
        "scenario": "merge",
        "config": to_dict(EnvConfig()),
        "outcome": "success",
        "n_cars": n,
        "n_decisions": 7,
        "moments": [],
    }
    (folder / "meta.json").write_text(json.dumps(meta))
    return folder


def _frames(path: Path) -> list[np.ndarray]:
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB")).astype(int))
        return out


def _mask(pixels: np.ndarray, rgba: np.ndarray) -> np.ndarray:
    return np.all(pixels == rgba[:3].astype(int), axis=2)


def test_frames_size_and_colours(recording, tmp_path):
    rec = load_recording(recording)
    res = animation.write_gif(rec, tmp_path / "a.gif", first=3, last=20, every=4, fps=5)
    assert list(res.steps) == [3, 7, 11, 15, 19] and res.frames == 5
    # documented: 640 px across 80 m; the 2 lanes of 3 m plus 2 m of verge either side, and the caption strip
    assert res.size == (640, animation.CAPTION_HEIGHT + int((6.0 + 2 * 2.0) * 8)) == (640, 98)
    with Image.open(res.path) as im:
        assert (im.n_frames, im.size, im.info["duration"], im.info["loop"]) == (5, res.size, 200, 0)
    assert res.bytes == res.path.stat().st_size
    frames = _frames(res.path)
    first = frames[0][animation.CAPTION_HEIGHT :]  # the scene below the caption
    ego = _mask(first, EGO_COLOUR)
    assert ego.sum() > 200, "no ego-coloured pixels in the first frame"
    assert abs(np.nonzero(ego)[1].mean() - 320) < 3, "the window does not follow the ego"
    assert _mask(first, BLOCKED_COLOUR).sum() > 200 and _mask(first, LEVEL_COLOURS[1]).sum() > 200
    assert _mask(first, ROAD).sum() > 0.3 * first.shape[0] * first.shape[1]
    assert not np.array_equal(frames[0], frames[-1])
    small = animation.write_gif(rec, tmp_path / "b.gif", width=320, caption=False)
    assert small.frames == T and small.size == (320, 40) == Image.open(small.path).size


def test_cli_writes_the_gif_without_display(recording, tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    out = tmp_path / "ep.gif"
    assert replay_command.main([str(recording), "--gif", str(out), "--first-step", "10", "--every", "3"]) == 0
    assert f"wrote {out}: 10 frames (steps 10..37 every 3) of 640x98 px at 10 fps" in capsys.readouterr().out
    assert len(_frames(out)) == 10


def test_the_writer_needs_no_sumo(recording, tmp_path):
    code = (
        "import sys; from levelk_sumo.envs.recording import load_recording; "
        "from levelk_sumo.reporting.animation import write_gif; "
        f"write_gif(load_recording({str(recording)!r}), {str(tmp_path / 'c.gif')!r}, every=10); "
        "print(sorted(m for m in ('libsumo', 'traci', 'torch') if m in sys.modules))"
    )
    env = {k: v for k, v in __import__("os").environ.items() if k != "DISPLAY"}
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]" and Image.open(tmp_path / "c.gif").n_frames == 4


@pytest.mark.parametrize(
    "args, message",
    [
        (["--gif", "{tmp}/missing/ep.gif"], "missing/ep.gif: folder {tmp}/missing not found"),
        (["--gif", "{tmp}/ep.png"], "ep.png: the file name must end in .gif"),
        (["--gif", "{tmp}/dir.gif"], "dir.gif is a folder"),
        (
            ["--gif", "{tmp}/ep.gif", "--first-step", "30", "--last-step", "20"],
            "--first-step 30 .. --last-step 20 is an empty range: the recording has steps 0..39",
        ),
        (
            ["--gif", "{tmp}/ep.gif", "--first-step", "40"],
            "--first-step 40 .. --last-step 39 is an empty range",
        ),
        (["--gif", "{tmp}/ep.gif", "--every", "0"], "--every must be a whole number of steps >= 1, got 0"),
        (["--gif", "{tmp}/ep.gif", "--fps", "0"], "--fps must be in (0, 50]"),
        (["--gif", "{tmp}/ep.gif", "--from-moment", "0"], "drop --from-moment"),
        (["--headless", "--every", "2"], "--fps and --every set the frames of --gif FILE"),
    ],
)
def test_bad_options_are_named(recording, tmp_path, capsys, args, message):
    (tmp_path / "dir.gif").mkdir()
    args = [a.format(tmp=tmp_path) for a in args]
    assert replay_command.main([str(recording), *args]) == 2
    assert message.format(tmp=tmp_path) in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.gif"]  # nothing written
