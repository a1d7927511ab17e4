"""The decorator of the simulation kernels, and the notice of their first-run compilation.

The kernels are ``@njit(cache=True)``: numba compiles each one the first time it is called with
its argument types and keeps the machine code on disk (``__pycache__`` beside the source, or a
user-wide cache dir where that is not writable, or ``NUMBA_CACHE_DIR``).  With no valid cache
(a fresh machine, another numba version, an edited source file) the first episode waits for the
whole set to compile, 40-70 s with nothing on screen.  Importing this module registers a numba
event listener that prints :data:`NOTICE` to stderr, once per process, when a cached kernel of
this package actually starts compiling: a cache hit never triggers it, so it shows only when the
wait is real.  (:func:`~levelk_sumo.sim.physics.advance_scene` is not cached on purpose and
compiles in every process; it is left out.)

The kernel modules take ``njit`` from here (it is numba's own), so every process that can run a
kernel has the listener: the env, evaluation workers, the collision analysis, the animations.
"""

from __future__ import annotations

import sys

from numba import njit
from numba.core import event
from numba.core.caching import FunctionCache

__all__ = ["NOTICE", "announce_compilation", "njit"]

#: What a process prints before its first compilation of a cached kernel.
NOTICE = "compiling simulation kernels, first run only (cached afterwards)"


class _CompilationNotice(event.Listener):
    """Prints :data:`NOTICE` at the first compilation of a disk-cached kernel of this package."""

    def __init__(self) -> None:
        self.shown = False

    def on_start(self, ev: event.Event) -> None:
        if self.shown:
            return
        dispatcher = (ev.data or {}).get("dispatcher")
        if not isinstance(getattr(dispatcher, "_cache", None), FunctionCache):
            return  # not cached (compiled in every process): no first-run promise to make
        if not getattr(getattr(dispatcher, "py_func", None), "__module__", "").startswith("levelk_sumo."):
            return
        self.shown = True
        print(NOTICE, file=sys.stderr, flush=True)

    def on_end(self, ev: event.Event) -> None:
        pass


_listener: _CompilationNotice | None = None


def announce_compilation() -> _CompilationNotice:
    """Register the listener of the first-run notice (once per process; importing this module does)."""
    global _listener
    if _listener is None:
        _listener = _CompilationNotice()
        event.register("numba:compile", _listener)
    return _listener


announce_compilation()
