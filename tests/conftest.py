"""Shared fixtures: a virtual X display for sumo-gui tests, and recording an episode."""

import shutil
import subprocess
import time
from pathlib import Path

import pytest


def _free_display() -> int:
    for num in range(97, 160):
        if not Path(f"/tmp/.X{num}-lock").exists() and not Path(f"/tmp/.X11-unix/X{num}").exists():
            return num
    pytest.skip("no free X display number")


@pytest.fixture
def xvfb(monkeypatch: pytest.MonkeyPatch):
    """Start Xvfb on a free display and point DISPLAY at it (skipped where Xvfb is not installed;
    CI installs it with `make system-deps`)."""
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb not on PATH (make system-deps installs it)")
    num = _free_display()
    proc = subprocess.Popen(
        [exe, f":{num}", "-screen", "0", "1280x720x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 10
    while not Path(f"/tmp/.X11-unix/X{num}").exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail("Xvfb did not start")
        time.sleep(0.05)
    monkeypatch.setenv("DISPLAY", f":{num}")
    yield f":{num}"
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()


def pytest_collection_modifyitems(items):
    """Tests on sumo-gui (the ``xvfb`` fixture) are ``gui`` and ``sumo`` tests."""
    for item in items:
        if "xvfb" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.gui)
            item.add_marker(pytest.mark.sumo)


@pytest.fixture(scope="session")
def record_episode():
    """A function playing ``actions`` in ``env`` under a recorder into ``out`` (moments at the start,
    every 4 decisions and at the end) until the episode ends; it closes the env and returns the
    loaded recording of seed ``seed``."""
    from levelk_sumo.envs.recording import RecordEpisode, load_recording

    def record(env, out, actions, seed=0):
        rec_env = RecordEpisode(env, out, save_every=4, save_on=("start", "end"))
        try:
            rec_env.reset(seed=seed)
            for action in actions:
                _, _, terminated, truncated, _ = rec_env.step(action)
                if terminated or truncated:
                    break
        finally:
            rec_env.close()
        return load_recording(Path(out) / f"seed_{seed}")

    return record
