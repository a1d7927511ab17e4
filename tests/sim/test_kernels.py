"""The notice of the kernels' first-run compilation: shown when a cached kernel compiles, not on a cache hit."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from numba.core import event

from levelk_sumo.sim import kernels
from levelk_sumo.sim.collision import boxes_overlap
from levelk_sumo.sim.physics import advance_scene

REPO = Path(__file__).resolve().parents[2]

# one small kernel: compiled in about a second
CALL_ONE_KERNEL = (
    "from levelk_sumo.sim.collision import boxes_overlap; "
    "print(boxes_overlap(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 4.5, 1.8))"
)


def run_with_cache(cache_dir: Path) -> subprocess.CompletedProcess:
    env = dict(
        os.environ,
        NUMBA_CACHE_DIR=str(cache_dir),
        PYTHONPATH=os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]),
    )
    return subprocess.run(
        [sys.executable, "-c", CALL_ONE_KERNEL], capture_output=True, text=True, env=env, timeout=300
    )


def test_the_notice_shows_when_a_kernel_compiles_and_not_when_its_cache_is_read(tmp_path):
    cold = run_with_cache(tmp_path)  # an empty cache: the kernel compiles
    assert cold.returncode == 0, cold.stderr
    assert cold.stdout.strip() == "True"
    assert cold.stderr.splitlines().count(kernels.NOTICE) == 1
    warm = run_with_cache(tmp_path)  # the same cache: read back, nothing compiles
    assert warm.returncode == 0, warm.stderr
    assert kernels.NOTICE not in warm.stderr


def start(dispatcher) -> event.Event:
    return event.Event("numba:compile", event.EventStatus.START, data={"dispatcher": dispatcher})


def test_once_per_process_and_only_for_cached_kernels(capsys):
    listener = kernels._CompilationNotice()
    listener.on_start(start(advance_scene))  # not cached: compiles in every process, no first-run promise
    assert capsys.readouterr().err == ""
    listener.on_start(start(boxes_overlap))
    listener.on_start(start(boxes_overlap))
    assert capsys.readouterr().err == kernels.NOTICE + "\n"


def test_the_listener_is_registered_once():
    assert kernels.announce_compilation() is kernels.announce_compilation()
    assert event._registered["numba:compile"].count(kernels.announce_compilation()) == 1
