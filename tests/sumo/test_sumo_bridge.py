"""SumoBridge against the real merge scenario (libsumo headless; sumo-gui under Xvfb).

libsumo allows one simulation per process: every test closes its bridge (fixture).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import levelk_sumo.sumo.bridge as sb
from levelk_sumo.errors import ScenarioError, SumoNotFoundError
from levelk_sumo.sumo.bridge import SumoBridge

pytestmark = [pytest.mark.sumo]  # starts SUMO

REPO = Path(__file__).resolve().parents[2]
CFG = REPO / "sumo_scenarios" / "merge" / "merge.sumocfg"


@pytest.fixture
def bridge():
    sim = SumoBridge(CFG)
    sim.start(seed=0)
    yield sim
    sim.close()


def _scene(n: int, x0: float = 100.0):
    """n cars alternating lanes 7 m apart; car 0 has lateral offset +0.7 m and heading 0.1 rad."""
    ids = [f"v{k:03d}" for k in range(n)]
    types = ["ego"] + ["car"] * (n - 1)
    lanes = np.arange(n) % 2
    x = x0 + 7.0 * np.arange(n)
    y = np.where(lanes == 0, 1.5, 4.5)
    heading = np.zeros(n)
    y[0] += 0.7
    heading[0] = 0.1
    if n > 1:
        heading[1] = -0.05
    speed = 1.0 + 0.1 * np.arange(n)
    return ids, types, lanes, x, y, heading, speed


def _advance(x, y, heading, speed, dt=0.1):
    return x + speed * dt * np.cos(heading), y + speed * dt * np.sin(heading)


def _assert_state(state, x, y, heading, speed=None, tol=1e-3):
    np.testing.assert_allclose(state["x"], x, atol=tol)
    np.testing.assert_allclose(state["y"], y, atol=tol)
    np.testing.assert_allclose(state["heading"], heading, atol=tol)
    if speed is not None:
        np.testing.assert_allclose(state["speed"], speed, atol=tol)


def test_import_starts_nothing() -> None:
    code = (
        "import sys, levelk_sumo.sumo.bridge, levelk_sumo.sim.road, levelk_sumo.performance.sumo_limit, "
        "levelk_sumo.sumo.netbuild; "
        "bad = [m for m in ('libsumo', 'traci') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


def test_poses_round_trip(bridge: SumoBridge) -> None:
    ids, types, lanes, x, y, h, v = _scene(6)
    bridge.add_vehicles(ids, types, lanes, v)
    assert bridge.ids == tuple(ids)
    bridge.set_poses(x, y, h, v, lanes)
    bridge.step()
    st = bridge.read_state()
    _assert_state(st, x, y, h, v)
    assert st["lane"].tolist() == lanes.tolist()
    for _ in range(5):
        x, y = _advance(x, y, h, v)
        bridge.set_poses(x, y, h, v, lanes)
        bridge.step()
    _assert_state(bridge.read_state(), x, y, h, v)
    assert bridge.time == pytest.approx(0.6)
    # subset read, in the requested order
    sub = bridge.read_state(["v003", "v000"])
    np.testing.assert_allclose(sub["x"], x[[3, 0]], atol=1e-3)
    with pytest.raises(KeyError, match="nobody.*not added by this bridge"):
        bridge.read_state(["nobody"])


def test_lane_reported_by_position(bridge: SumoBridge) -> None:
    bridge.add_vehicles(["a", "b"], ["car", "car"], np.array([0, 1]))
    # 'a' crossed into the top lane although the hint still says 0
    bridge.set_poses(np.array([50.0, 80.0]), np.array([3.2, 2.0]), np.zeros(2), np.ones(2), np.array([0, 1]))
    bridge.step()
    st = bridge.read_state()
    assert st["lane"].tolist() == [1, 0]
    np.testing.assert_allclose(st["y"], [3.2, 2.0], atol=1e-3)


def test_unplaced_vehicle_reads_nan(bridge: SumoBridge) -> None:
    bridge.add_vehicles(["a"], ["car"], np.array([0]))
    st = bridge.read_state()
    assert np.isnan(st["x"][0]) and st["lane"][0] == -1


def test_clear_runs_episodes_without_restart(bridge: SumoBridge) -> None:
    t_prev = -1.0
    for episode, n in enumerate((8, 3, 12)):
        bridge.clear()
        assert bridge.n_vehicles == 0
        ids, types, lanes, x, y, h, v = _scene(n, x0=50.0 + 10 * episode)
        bridge.add_vehicles(ids, types, lanes, v)
        for _ in range(3):
            bridge.set_poses(x, y, h, v, lanes)
            bridge.step()
            x, y = _advance(x, y, h, v)
        assert sorted(bridge._api.vehicle.getIDList()) == sorted(ids)
        x, y = _advance(x, y, h, -v)  # the last pose pushed
        _assert_state(bridge.read_state(), x, y, h, v)
        assert bridge.time > t_prev  # same simulation, time keeps running
        t_prev = bridge.time
    with pytest.raises(ValueError, match="unique"):
        bridge.add_vehicles(["v000"], ["car"], np.array([0]))


def test_save_load_state_round_trip(bridge: SumoBridge, tmp_path: Path) -> None:
    ids = ["zeta", "alpha", "mu", "beta"]  # deliberately not sorted: order comes from the state
    _, _, lanes, x, y, h, v = _scene(len(ids))
    bridge.add_vehicles(ids, ["ego", "car", "car", "blocked"], lanes, v)
    for _ in range(3):
        bridge.set_poses(x, y, h, v, lanes)
        bridge.step()
        x, y = _advance(x, y, h, v)
    saved = bridge.read_state()
    t_saved = bridge.time
    path = bridge.save_state(tmp_path / "state.xml")
    for _ in range(4):
        bridge.set_poses(x, y + 0.3, h, v, lanes)
        bridge.step()
        x, y = _advance(x, y, h, v)
    bridge.load_state(path)
    assert bridge.ids == tuple(ids)
    assert bridge.time == pytest.approx(t_saved)
    restored = bridge.read_state()
    _assert_state(restored, saved["x"], saved["y"], saved["heading"], saved["speed"])
    # the co-simulation continues from the restored state
    x1, y1 = _advance(saved["x"], saved["y"], saved["heading"], saved["speed"])
    bridge.set_poses(x1, y1, saved["heading"], saved["speed"], lanes)
    bridge.step()
    _assert_state(bridge.read_state(), x1, y1, saved["heading"], saved["speed"])
    with pytest.raises(FileNotFoundError):
        bridge.load_state(tmp_path / "missing.xml")


def test_reload_new_seed(bridge: SumoBridge) -> None:
    bridge.add_vehicles(["a"], ["car"], np.array([0]))
    bridge.set_poses(np.array([10.0]), np.array([1.5]), np.zeros(1), np.ones(1), np.array([0]))
    bridge.step()
    bridge.reload(seed=7)
    assert bridge.seed == 7 and bridge.time == 0.0 and bridge.n_vehicles == 0
    assert bridge._api.vehicle.getIDList() == ()
    bridge.add_vehicles(["a"], ["car"], np.array([0]))
    bridge.set_poses(np.array([10.0]), np.array([1.5]), np.zeros(1), np.ones(1), np.array([0]))
    bridge.step()
    assert bridge.read_state()["x"][0] == pytest.approx(10.0)


def test_colors_headless_and_gui_only_methods(bridge: SumoBridge, tmp_path: Path) -> None:
    bridge.add_vehicles(["a", "b"], ["car", "ego"], np.array([0, 1]))
    bridge.set_colors(["a", "b"], np.array([[10, 20, 30, 255], [200, 0, 0, 255]], dtype=np.uint8))
    assert bridge._api.vehicle.getColor("a") == (10, 20, 30, 255)
    with pytest.raises(RuntimeError, match="gui"):
        bridge.screenshot(tmp_path / "x.png", 100, 100)
    with pytest.raises(RuntimeError, match="gui"):
        bridge.track("a")


def test_pose_arrays_must_match(bridge: SumoBridge) -> None:
    bridge.add_vehicles(["a", "b"], ["car", "car"], np.array([0, 1]))
    with pytest.raises(ValueError, match="2 entries"):
        bridge.set_poses(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3, int))


def test_second_libsumo_bridge_refused(bridge: SumoBridge) -> None:
    other = SumoBridge(CFG)
    with pytest.raises(RuntimeError, match="one simulation per process"):
        other.start(seed=1)
    assert not other.is_running
    with pytest.raises(RuntimeError, match="already started"):
        bridge.start(seed=1)
    bridge.step()  # the first one is unharmed
    bridge.close()
    other.start(seed=1)  # the slot is free once the first is closed
    other.close()


def test_close_idempotent_and_context_manager() -> None:
    with SumoBridge(CFG) as sim:
        sim.start(3)
        sim.step()
        assert sim.time == pytest.approx(0.1)
    assert not sim.is_running
    sim.close()
    with pytest.raises(RuntimeError, match="not running"):
        sim.step()
    sim.start(4)  # a closed bridge can be started again
    sim.close()


def test_missing_sumocfg(tmp_path: Path) -> None:
    cfg = tmp_path / "nowhere.sumocfg"
    with pytest.raises(ScenarioError, match="make net") as info:
        SumoBridge(cfg).start(0)
    assert str(cfg) in str(info.value)


def test_missing_net(tmp_path: Path) -> None:
    cfg = tmp_path / "x.sumocfg"
    cfg.write_text('<configuration><input><net-file value="gone.net.xml"/></input></configuration>')
    with pytest.raises(ScenarioError, match="gone.net.xml.*make net"):
        SumoBridge(cfg).start(0)


@pytest.mark.parametrize("net_text", ["<net><edge id='road'></net>", "<net><edge id='road'/></net>", ""])
def test_broken_net_rejected_before_sumo(tmp_path: Path, net_text: str) -> None:
    # these nets make SUMO 1.28 segfault: the bridge must refuse them itself
    for name in ("merge.sumocfg", "merge.rou.xml"):
        shutil.copy(CFG.parent / name, tmp_path / name)
    (tmp_path / "merge.net.xml").write_text(net_text)
    with pytest.raises(ScenarioError, match="merge.net.xml.*make net"):
        SumoBridge(tmp_path / "merge.sumocfg").start(0)


def test_sumo_load_error_wrapped(tmp_path: Path) -> None:
    for name in ("merge.sumocfg", "merge.net.xml"):
        shutil.copy(CFG.parent / name, tmp_path / name)
    (tmp_path / "merge.rou.xml").write_text('<routes><vType id="car" length="abc"/></routes>')
    sim = SumoBridge(tmp_path / "merge.sumocfg")
    with pytest.raises(ScenarioError, match="merge.sumocfg.*length.*make net"):
        sim.start(0)
    assert not sim.is_running
    with SumoBridge(CFG) as ok:  # libsumo is usable after the failure
        ok.start(0)
        ok.step()


def test_missing_binary(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(sb, "sumo_binary", lambda gui: tmp_path / ("sumo-gui" if gui else "sumo"))
    with pytest.raises(SumoNotFoundError, match="'sumo'.*pip install eclipse-sumo==1.28.0"):
        SumoBridge(CFG).start(0)
    with pytest.raises(SumoNotFoundError, match="'sumo-gui'"):
        SumoBridge(CFG, gui=True).start(0)


def test_binary_lookup_fails_clearly(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    assert sb.sumo_binary(gui=False).is_file()
    # no wheel, no SUMO_HOME, nothing on PATH
    monkeypatch.setitem(sys.modules, "sumo", None)
    monkeypatch.setenv("SUMO_HOME", str(tmp_path))
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(SumoNotFoundError, match="'sumo-gui'.*make install"):
        sb.sumo_binary(gui=True)
    with pytest.raises(SumoNotFoundError, match="'sumo'"):
        SumoBridge(CFG).start(0)


# --------------------------------------------------------------------------- gui
# the `xvfb` fixture (a virtual display for sumo-gui) lives in tests/conftest.py


@pytest.mark.timeout(120)
def test_gui_screenshot(xvfb: str, tmp_path: Path) -> None:
    image = pytest.importorskip("PIL.Image")
    ids, types, lanes, x, y, h, v = _scene(12, x0=270.0)
    with SumoBridge(CFG, gui=True) as sim:
        sim.start(0)
        sim.add_vehicles(ids, types, lanes, v)
        sim.set_poses(x, y, h, v, lanes)
        sim.step()
        _assert_state(sim.read_state(), x, y, h, v)
        sim.set_colors(ids[:2], np.array([[0, 0, 255, 255], [0, 255, 0, 255]]))
        sim.track(ids[0])
        shot = sim.screenshot(tmp_path / "scene.png", 640, 360)
        x, y = _advance(x, y, h, v)
        sim.set_poses(x, y, h, v, lanes)
        sim.step()  # the screenshot is written during this step
        deadline = time.monotonic() + 10
        while not (shot.exists() and shot.stat().st_size > 0) and time.monotonic() < deadline:
            time.sleep(0.05)
    assert shot.exists()
    pixels = np.asarray(image.open(shot).convert("RGB"))
    assert pixels.reshape(-1, 3).std(axis=0).max() > 5.0  # not a uniform image


def test_sumo_limit_smoke() -> None:
    from levelk_sumo.performance.sumo_limit import measure_sumo_limit

    res = measure_sumo_limit(CFG, n_cars=10, n_steps=20, seed=1)
    assert res["n_vehicles"] == 12 and res["n_steps"] == 20
    assert res["steps_per_s"] > 0
    assert res["decisions_per_s"] == pytest.approx(res["steps_per_s"] / 5)
