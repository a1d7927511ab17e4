"""The one gateway between levelk_sumo and SUMO (libsumo headless, TraCI for sumo-gui).

This is the ONLY module that imports ``libsumo`` or ``traci``; both are imported lazily
inside functions, so importing this module starts nothing.

Conventions (project side, all numpy arrays over the bridge's vehicles in the order
they were added):

* ``x``, ``y``: geometric centre of the car [m], SUMO network coordinates.
* ``heading``: [rad], counter-clockwise from +x, in (-pi, pi].
* ``speed``: [m/s]; ``lane``: lane index on edge ``road`` (0 = bottom lane).

SUMO side: ``moveToXY`` takes the FRONT-bumper centre and an angle in degrees clockwise
from north. The bridge converts with ``front = centre + L/2 (cos h, sin h)`` (L = the
vType length) and ``angle = 90 - deg(h)``, and back in :meth:`SumoBridge.read_state`.
With ``lane_box=True`` (``traffic: sumo``) the point given to moveToXY is the front bumper at
the car's *lateral centre*, ``(x + L/2 cos h, y)``: SUMO models a car as a box along its lane at
one lateral position (the angle is its direction of motion, which sumo-gui draws it turned by,
about the front), so this puts SUMO's box of an external car where its centre is and gives it the
lane its centre is in.  Read back, a car SUMO drives is its box: centre ``(x_front - L/2, y)``,
and the heading reported is SUMO's angle (its direction of motion).
``keepRoute=2`` is used: it is the only mode that places the car exactly at the given
x/y (0 and 1 snap it onto the lane centre line, dropping lateral offsets); the lane
passed is only a hint, SUMO reports the lane containing the point.
``moveToXY`` alone makes SUMO report the longitudinal distance moved / step as speed,
so ``set_poses`` also calls ``setSpeed`` to make the reported speed the given one.

Vehicle order across ``save_state``/``load_state``: every vehicle carries its index in
the episode as the SUMO vehicle parameter ``levelk.order`` (written at ``add_vehicles``
and saved inside the SUMO state file), so a state file is self-contained: after
``loadState`` the id list is rebuilt from ``vehicle.getIDList()`` sorted by it.

libsumo allows one simulation per process: a second libsumo bridge started while one
runs raises ``RuntimeError``. GUI bridges (TraCI) can coexist with one libsumo bridge.

SUMO-driven cars (``traffic: sumo``, docs/traffic.md): ``add_vehicles(..., control=...)`` marks
each car ``external`` (moved by moveToXY, speedMode and laneChangeMode 0), ``sumo`` (SUMO's own
car-following and lane-change models drive it after its insertion step; its laneChangeMode is
given) or ``held`` (a SUMO car kept standing: the blocked car, wrecks; :meth:`SumoBridge.hold`).
Each car's control and laneChangeMode are vehicle parameters, so a saved state restores them.
Per-car vehicle types come from an additional file written per episode
(:meth:`SumoBridge.reload` with ``vtypes``): SUMO 1.28 cannot change a car's IDM ``delta`` at run
time, and its ``setAccel``/``setDecel`` leave the IDM's ``2 sqrt(a b)`` at the type's values.
Ghosts (:meth:`SumoBridge.add_ghosts`, :meth:`SumoBridge.place_ghosts`) are invisible SUMO cars
standing in for the part of an external car that reaches into a neighbouring lane, which SUMO
does not register there by itself; they are not in :attr:`ids`, not read back, and collisions
SUMO reports with them are left out of :meth:`SumoBridge.collisions`.
"""

from __future__ import annotations

import itertools
import os
import tempfile
import weakref
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from levelk_sumo.errors import ScenarioError, SumoNotFoundError
from levelk_sumo.sumo.netbuild import INSTALL_HINT, find_sumo_tool
from levelk_sumo.sumo.scenarios import xml_root

REBUILD_HINT = "rebuild the scenario with `make net` (python -m levelk_sumo.sumo.netbuild)"

#: Vehicle parameter holding a vehicle's index in the episode (survives save/load state).
ORDER_PARAM = "levelk.order"
#: Vehicle parameters holding who drives a car (CONTROLS), its laneChangeMode, and a ghost's owner.
CONTROL_PARAM = "levelk.control"
LANE_CHANGE_MODE_PARAM = "levelk.lcmode"
GHOST_OWNER_PARAM = "levelk.ghost_of"
CONTROLS = ("external", "sumo", "held")
GHOST_SUFFIX = ".ghost"
GHOST_TYPE = "ghost"
#: y [m] where an unused ghost is parked: far off the road, SUMO takes it off the network
#: (it is on no lane, so no car sees it).
GHOST_PARK_Y = -50.0
#: Ghost sizes are sent to SUMO only when they change by more than this [m].
GHOST_SIZE_TOLERANCE = 1e-3

# SUMO variable ids (stable across SUMO versions; see traci.constants).
_VAR_SPEED = 0x40
_VAR_POSITION = 0x42
_VAR_ANGLE = 0x43
_VAR_LANE_INDEX = 0x52
_SUB_VARS = (_VAR_POSITION, _VAR_ANGLE, _VAR_SPEED, _VAR_LANE_INDEX)
_INVALID = -1073741824.0  # libsumo/traci INVALID_DOUBLE_VALUE (vehicle not on the road)

# Weak reference to the bridge owning the process's single libsumo simulation, if any
# (weak, so a bridge dropped without close() is collected and frees the slot).
_LIBSUMO_OWNER: weakref.ref[SumoBridge] | None = None
_LABELS = itertools.count()


def sumo_binary(gui: bool) -> Path:
    """Path of ``sumo-gui`` (gui=True) or ``sumo``: eclipse-sumo wheel, ``$SUMO_HOME``, PATH.

    Raises :class:`SumoNotFoundError` naming the binary and how to install it.
    """
    return find_sumo_tool("sumo-gui" if gui else "sumo")


def _config_inputs(cfg: Path) -> list[tuple[str, Path]]:
    """(option, path) of the net and route files named by a sumocfg (relative to it)."""
    try:
        root = ET.parse(cfg).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ScenarioError(f"cannot parse SUMO configuration {cfg} ({exc}); {REBUILD_HINT}") from exc
    out: list[tuple[str, Path]] = []
    for opt in ("net-file", "route-files", "additional-files"):
        for el in root.iter(opt):
            for name in (el.get("value") or "").split(","):
                if name.strip():
                    p = Path(name.strip())
                    out.append((opt, p if p.is_absolute() else cfg.parent / p))
    if not any(opt == "net-file" for opt, _ in out):
        raise ScenarioError(f"SUMO configuration {cfg} names no net-file; {REBUILD_HINT}")
    return out


def check_net_file(net: Path) -> None:
    """Cheap structural check of a ``.net.xml`` before SUMO loads it.

    SUMO 1.28 segfaults (killing the Python process under libsumo) on some malformed
    nets, e.g. an unclosed tag or an edge without from/to junctions, so the bridge
    rejects those itself: the file must be well-formed XML with a ``<net>`` root whose
    normal edges join existing junctions. Raises :class:`ScenarioError`.
    """
    root = xml_root(net, "net", ScenarioError, "SUMO network", f"; {REBUILD_HINT}")
    junctions = {j.get("id") for j in root.iter("junction")}
    edges = [e for e in root.iter("edge") if e.get("function") != "internal"]
    if not edges:
        raise ScenarioError(f"SUMO network {net} has no edges; {REBUILD_HINT}")
    for edge in edges:
        if edge.get("from") not in junctions or edge.get("to") not in junctions:
            raise ScenarioError(
                f"edge '{edge.get('id')}' of SUMO network {net} does not join two junctions; {REBUILD_HINT}"
            )
        if not all(lane.get("shape") for lane in edge.iter("lane")) or edge.find("lane") is None:
            raise ScenarioError(
                f"edge '{edge.get('id')}' of SUMO network {net} has no lane shapes; {REBUILD_HINT}"
            )


class SumoBridge:
    """Lock-step handle on one SUMO simulation whose cars are all moved externally.

    Nothing starts until :meth:`start`. Typical use::

        with SumoBridge("sumo_scenarios/merge/merge.sumocfg") as sim:
            sim.start(seed=0)
            sim.add_vehicles(["v000", "v001"], ["ego", "car"], np.array([0, 1]))
            for _ in range(n):
                sim.set_poses(x, y, heading, speed, lanes)
                sim.step()

    Args:
        sumocfg: the scenario's ``.sumocfg``.
        gui: run sumo-gui through TraCI (needs an X display) instead of libsumo.
        extra_args: extra SUMO command-line options, appended last.
        view_settings: sumo-gui view settings file; default ``<cfg stem>.view.xml``
            beside the sumocfg if it exists. Ignored when gui=False.
        step_length: simulation step [s].
        route_id, edge_id: route the cars are added on and edge they are moved onto.
        window_size: sumo-gui window size [px] (screenshots larger than the canvas are
            padded with background).
        lateral_resolution: SUMO's ``--lateral-resolution`` [m] (the sublane model), or None.
        collisions: SUMO's collision detection for every car, physical contact only
            (``--collision.action warn --collision.mingap-factor 0``); :meth:`collisions` reads
            them. False: ``--collision.action none`` (SUMO checks nothing).
        state_precision: digits of saved states (``--save-state.precision``).
        lane_box: the pose convention of SUMO traffic (see the module docstring): external cars
            placed with their front bumper at their lateral centre, SUMO's own cars read back as
            their boxes along the lane.
        subscribe: subscribe to every car's pose, speed and lane (:meth:`read_state` needs it; False
            only to time SUMO without them, ``levelk_sumo.performance.sumo_step``).
    """

    def __init__(
        self,
        sumocfg: str | Path,
        gui: bool = False,
        extra_args: Sequence[str] = (),
        view_settings: str | Path | None = None,
        *,
        step_length: float = 0.1,
        route_id: str = "r0",
        edge_id: str = "road",
        window_size: tuple[int, int] = (1280, 720),
        lateral_resolution: float | None = None,
        collisions: bool = False,
        state_precision: int = 6,
        lane_box: bool = False,
        subscribe: bool = True,
    ) -> None:
        self.sumocfg = Path(sumocfg)
        self.gui = bool(gui)
        self.extra_args = tuple(str(a) for a in extra_args)
        if view_settings is None:
            default_view = self.sumocfg.with_name(self.sumocfg.name.split(".")[0] + ".view.xml")
            view_settings = default_view if default_view.is_file() else None
        self.view_settings = Path(view_settings) if view_settings is not None else None
        self.step_length = float(step_length)
        self.route_id = route_id
        self.edge_id = edge_id
        self.window_size = (int(window_size[0]), int(window_size[1]))
        self.lateral_resolution = None if lateral_resolution is None else float(lateral_resolution)
        self.detect_collisions = bool(collisions)
        self.state_precision = int(state_precision)
        self.lane_box = bool(lane_box)
        self.subscribe = bool(subscribe)
        self._work_dir: Path | None = None  # per-episode files (vehicle types)
        self._additional: Path | None = None

        self._api: Any = None  # the libsumo module or a traci Connection
        self._label: str | None = None
        self._seed: int | None = None
        self._err_log: Path | None = None
        self._view_id: str | None = None
        self._type_len: dict[str, float] = {}
        self._reset_episode()

    # ------------------------------------------------------------------ lifecycle
    @property
    def is_running(self) -> bool:
        """True between :meth:`start` and :meth:`close`."""
        return self._api is not None

    def _sumo_args(self, seed: int) -> list[str]:
        """SUMO options (without the binary) for a run with ``seed``."""
        args = [
            "-c",
            str(self.sumocfg.resolve()),
            "--seed",
            str(int(seed)),
            "--no-step-log",
            "true",
            "--no-warnings",
            "true",
            "--collision.action",
            "warn" if self.detect_collisions else "none",
            "--step-length",
            repr(self.step_length),
            "--save-state.precision",
            str(self.state_precision),
        ]
        if self.detect_collisions:
            args += ["--collision.mingap-factor", "0"]
        if self.lateral_resolution is not None:
            args += ["--lateral-resolution", repr(self.lateral_resolution)]
        if self._additional is not None:
            args += ["--additional-files", str(self._additional)]
        if self._err_log is not None:
            args += ["--error-log", str(self._err_log)]
        if self.gui:
            args += [
                "--start",
                "true",
                "--quit-on-end",
                "true",
                "--window-size",
                f"{self.window_size[0]},{self.window_size[1]}",
            ]
            if self.view_settings is not None:
                args += ["--gui-settings-file", str(self.view_settings.resolve())]
        return [*args, *self.extra_args]

    def _check_files(self) -> None:
        if not self.sumocfg.is_file():
            raise ScenarioError(f"SUMO configuration {self.sumocfg} not found; {REBUILD_HINT}")
        for opt, path in _config_inputs(self.sumocfg):
            if not path.is_file():
                raise ScenarioError(f"{opt} {path} named by {self.sumocfg} not found; {REBUILD_HINT}")
            if opt == "net-file":
                check_net_file(path)
        if self.gui and self.view_settings is not None and not self.view_settings.is_file():
            raise ScenarioError(f"sumo-gui view settings {self.view_settings} not found")

    def _error_text(self) -> str:
        try:
            return self._err_log.read_text().strip() if self._err_log else ""
        except OSError:
            return ""

    def start(self, seed: int) -> None:
        """Start SUMO with ``seed`` (libsumo, or sumo-gui over TraCI if gui=True).

        Raises:
            RuntimeError: already started, or another libsumo simulation runs in this process.
            SumoNotFoundError: the sumo / sumo-gui binary or the libsumo/traci package is missing.
            ScenarioError: the sumocfg or a file it names is missing, or SUMO rejects it.
        """
        if self.is_running:
            raise RuntimeError("SumoBridge already started; use reload(seed) or close() first")
        self._check_files()
        binary = sumo_binary(self.gui)
        if not binary.is_file():
            raise SumoNotFoundError(f"SUMO binary '{binary.name}' not found at {binary}; {INSTALL_HINT}")
        if self.gui and not os.environ.get("DISPLAY") and os.name != "nt":
            raise RuntimeError("sumo-gui needs an X display: set DISPLAY (e.g. run under Xvfb)")
        fd, err = tempfile.mkstemp(prefix="levelk_sumo_err_", suffix=".log")
        os.close(fd)
        self._err_log = Path(err)
        cmd = [str(binary), *self._sumo_args(seed)]
        try:
            if self.gui:
                self._start_traci(cmd)
            else:
                if _LIBSUMO_OWNER is not None and _LIBSUMO_OWNER() is not None:
                    raise RuntimeError(
                        "libsumo allows one simulation per process and another SumoBridge is running; "
                        "close() it first, use gui=True (TraCI), or run in another process"
                    )
                self._start_libsumo(cmd)
        except BaseException:
            self._drop_err_log()
            raise
        self._seed = int(seed)
        self._type_len = {}
        self._reset_episode()

    def _start_libsumo(self, cmd: list[str]) -> None:
        global _LIBSUMO_OWNER
        try:
            import libsumo
        except ImportError as exc:
            raise SumoNotFoundError(
                f"python package 'libsumo' not importable ({exc}); {INSTALL_HINT}"
            ) from exc
        if libsumo.simulation.isLoaded():
            raise RuntimeError("a libsumo simulation is already running in this process (one per process)")
        try:
            libsumo.start(cmd)
        except libsumo.TraCIException as exc:
            try:  # flushes SUMO's error log (the exception itself only says "Process Error")
                libsumo.close()
            except Exception:  # noqa: BLE001
                pass
            raise ScenarioError(
                f"SUMO failed to load {self.sumocfg}: {self._error_text() or exc}; {REBUILD_HINT}"
            ) from None
        self._api = libsumo
        _LIBSUMO_OWNER = weakref.ref(self)

    def _start_traci(self, cmd: list[str]) -> None:
        try:
            import traci
            import traci.exceptions
        except ImportError as exc:
            raise SumoNotFoundError(f"python package 'traci' not importable ({exc}); {INSTALL_HINT}") from exc
        label = f"levelk_sumo_{os.getpid()}_{next(_LABELS)}"
        try:
            traci.start(cmd, label=label, numRetries=30)
        except (traci.exceptions.TraCIException, traci.exceptions.FatalTraCIError) as exc:
            raise ScenarioError(
                f"sumo-gui failed to load {self.sumocfg}: {self._error_text() or exc}; {REBUILD_HINT}"
            ) from None
        self._label = label
        self._api = traci.getConnection(label)
        views = self._api.gui.getIDList()
        self._view_id = views[0] if views else "View #0"

    def reload(self, seed: int, vtypes: Sequence[tuple[str, dict[str, str]]] | None = None) -> None:
        """Restart the simulation in place (``simulation.load``) with a new ``seed``.

        All vehicles are gone afterwards and the time is back to the configured begin.
        ``vtypes``: (id, attributes) of vehicle types to define for this run, written to an
        additional file (they replace those of an earlier reload; None keeps them).
        """
        api = self._require()
        self._check_files()  # SUMO may segfault on a broken net: check it was not damaged
        if vtypes is not None:
            self._write_vtypes(vtypes)
        self._type_len = {}
        try:
            if self.gui:
                api.load(self._sumo_args(seed))
            else:
                api.simulation.load(self._sumo_args(seed))
        except Exception as exc:  # noqa: BLE001 - libsumo/traci exception types differ
            text = self._error_text() or str(exc)
            self.close()  # SUMO is left without a simulation: free the bridge (and libsumo)
            raise ScenarioError(f"SUMO failed to reload {self.sumocfg}: {text}; {REBUILD_HINT}") from None
        self._seed = int(seed)
        self._reset_episode()

    def _write_vtypes(self, vtypes: Sequence[tuple[str, dict[str, str]]]) -> None:
        if self._work_dir is None:
            self._work_dir = Path(tempfile.mkdtemp(prefix="levelk_sumo_types_"))
        root = ET.Element("additional")
        for type_id, attributes in vtypes:
            ET.SubElement(root, "vType", {"id": str(type_id), **{k: str(v) for k, v in attributes.items()}})
        path = self._work_dir / "episode_types.add.xml"
        ET.ElementTree(root).write(path, encoding="unicode")
        self._additional = path if len(vtypes) else None

    def close(self) -> None:
        """Stop SUMO. Idempotent; the bridge may be started again afterwards."""
        global _LIBSUMO_OWNER
        api, self._api = self._api, None
        if api is not None:
            try:
                api.close()
            except Exception:  # noqa: BLE001 - already gone (e.g. sumo-gui window closed)
                pass
            if _LIBSUMO_OWNER is not None and _LIBSUMO_OWNER() in (self, None):
                _LIBSUMO_OWNER = None
        self._drop_err_log()
        self._reset_episode()
        if self._work_dir is not None:
            import shutil

            shutil.rmtree(self._work_dir, ignore_errors=True)
            self._work_dir = self._additional = None

    def _drop_err_log(self) -> None:
        if self._err_log is not None:
            self._err_log.unlink(missing_ok=True)
            self._err_log = None

    def __enter__(self) -> SumoBridge:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __del__(self) -> None:  # best effort: free the process's libsumo slot
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass

    def _require(self) -> Any:
        if self._api is None:
            raise RuntimeError("SumoBridge is not running; call start(seed) first")
        return self._api

    # ------------------------------------------------------------------ vehicles
    def _reset_episode(self) -> None:
        """No vehicles: the per-episode bookkeeping of a fresh start."""
        self._ids: list[str] = []
        self._half_len = np.zeros(0)  # L/2 per vehicle [m]
        self._boxed = np.zeros(
            0, dtype=np.bool_
        )  # SUMO drives (or holds) it: read back as its box (lane_box)
        self._next_order = 0
        self._index: dict[str, int] = {}
        self._ghosts: list[str] = []
        self._ghost_owner = np.zeros(0, dtype=np.int64)
        self._ghost_size = np.zeros((0, 2))
        self._ghost_parked = np.zeros(
            0, dtype=np.bool_
        )  # parked (off the road) since the last step: nothing to send
        self._index_ids: tuple[bytes, list[str]] = (b"", [])

    @property
    def ids(self) -> tuple[str, ...]:
        """Ids of the bridge's vehicles, in the order of the pose arrays."""
        return tuple(self._ids)

    @property
    def n_vehicles(self) -> int:
        """Number of the bridge's vehicles."""
        return len(self._ids)

    @property
    def seed(self) -> int | None:
        """Seed of the running simulation."""
        return self._seed

    @property
    def time(self) -> float:
        """Simulation time [s]."""
        return float(self._require().simulation.getTime())

    def _length_of(self, type_id: str) -> float:
        length = self._type_len.get(type_id)
        if length is None:
            length = self._type_len[type_id] = float(self._api.vehicletype.getLength(type_id))
        return length

    def add_vehicles(
        self,
        ids: Sequence[str],
        type_ids: Sequence[str],
        lanes: np.ndarray,
        speeds: np.ndarray | None = None,
        control: Sequence[str] | None = None,
        lane_change_modes: Sequence[int] | None = None,
    ) -> None:
        """Add cars on route ``r0`` departing now.

        ``control`` (default: all ``external``) says who drives each car (:data:`CONTROLS`): an
        external car gets speedMode 0 and laneChangeMode 0, so SUMO never moves it itself; a
        ``sumo`` car keeps SUMO's speed mode and gets ``lane_change_modes[k]`` (default 1621,
        SUMO's); a ``held`` car gets both modes 0 and must be :meth:`hold`-ed after its insertion.
        A car is placed on the road by the next :meth:`set_poses` (moveToXY inserts it
        exactly at its pose, whatever SUMO's insertion checks say); call it before the next
        :meth:`step`. ``speeds`` [m/s] (default 0) is the departure speed, i.e. the speed SUMO
        reports after that first step (SUMO ignores setSpeed until a car is inserted). Appends
        to :attr:`ids`.
        """
        api = self._require()
        n = len(ids)
        control = ["external"] * n if control is None else list(control)
        modes = [1621] * n if lane_change_modes is None else [int(m) for m in lane_change_modes]
        if len(type_ids) != n or len(lanes) != n or len(control) != n or len(modes) != n:
            raise ValueError(
                f"ids, type_ids, lanes, control, lane_change_modes differ in length: {n}, "
                f"{len(type_ids)}, {len(lanes)}, {len(control)}, {len(modes)}"
            )
        bad = sorted(set(control) - set(CONTROLS))
        if bad:
            raise ValueError(f"control must be one of {CONTROLS}, got {bad}")
        known = set(self._ids)
        if len(set(ids)) != n or known.intersection(ids):
            raise ValueError("vehicle ids must be unique (within the call and the episode)")
        lanes_l = np.asarray(lanes, dtype=np.int64).tolist()
        speeds_l = [0.0] * n if speeds is None else np.asarray(speeds, dtype=float).tolist()
        veh = api.vehicle
        half = list(self._half_len)
        boxed = list(self._boxed)
        try:
            for vid, tid, lane, v, who, mode in zip(ids, type_ids, lanes_l, speeds_l, control, modes):
                length = self._length_of(tid)
                veh.add(
                    vid,
                    self.route_id,
                    typeID=tid,
                    depart="now",
                    departLane=str(lane),
                    departSpeed=repr(max(float(v), 0.0)),
                )
                self._apply_control(vid, who, mode)
                veh.setParameter(vid, ORDER_PARAM, str(self._next_order))
                if self.subscribe:
                    veh.subscribe(vid, _SUB_VARS)
                self._next_order += 1
                self._index[vid] = len(self._ids)
                self._ids.append(vid)
                half.append(0.5 * length)
                boxed.append(who != "external")
        finally:  # keep ids and lengths consistent even if SUMO rejected a car midway
            self._half_len = np.asarray(half, dtype=float)
            self._boxed = np.asarray(boxed, dtype=np.bool_)

    def _apply_control(self, vid: str, control: str, lane_change_mode: int = 0) -> None:
        """SUMO's modes of a car driven as ``control``, and the parameters that restore them from a state."""
        veh = self._api.vehicle
        if control == "sumo":
            veh.setLaneChangeMode(vid, int(lane_change_mode))
        else:
            veh.setSpeedMode(vid, 0)
            veh.setLaneChangeMode(vid, 0)
            lane_change_mode = 0
        if control != "external":  # a car without the parameter is external (as every car of paper traffic)
            veh.setParameter(vid, CONTROL_PARAM, control)
            veh.setParameter(vid, LANE_CHANGE_MODE_PARAM, str(int(lane_change_mode)))

    def hold(self, index: Sequence[int] | np.ndarray) -> None:
        """Keep the cars of ``index`` (positions in :attr:`ids`) standing where they are, by SUMO:
        speedMode and laneChangeMode 0 and speed 0 (the blocked car, wrecks). Call after their
        insertion step; a loaded state re-applies it."""
        veh = self._require().vehicle
        for k in np.asarray(index, dtype=np.int64).tolist():
            vid = self._ids[k]
            self._apply_control(vid, "held")
            veh.setSpeed(vid, 0.0)

    def set_lane_change_mode(self, index: Sequence[int] | np.ndarray, mode: int) -> None:
        """SUMO's laneChangeMode of the SUMO-driven cars of ``index`` (kept in a loaded state)."""
        veh = self._require().vehicle
        for k in np.asarray(index, dtype=np.int64).tolist():
            vid = self._ids[k]
            veh.setLaneChangeMode(vid, int(mode))
            veh.setParameter(vid, LANE_CHANGE_MODE_PARAM, str(int(mode)))

    def clear(self) -> None:
        """Remove all the bridge's vehicles and ghosts (new episode without restarting SUMO).

        Simulation time keeps running; the vehicle order counter restarts at 0.
        """
        api = self._require()
        veh = api.vehicle
        live = set(veh.getIDList())
        for vid in self._ids:
            try:
                if self.subscribe:
                    veh.unsubscribe(vid)  # a stale subscription would make the next step fail
                veh.remove(vid)
            except Exception:  # noqa: BLE001 - already gone (arrived at the road end)
                if vid in live:
                    raise
        for gid in self._ghosts:
            if gid in live:
                veh.remove(gid)
        self._reset_episode()

    def set_poses(
        self,
        x: np.ndarray,
        y: np.ndarray,
        heading: np.ndarray,
        speed: np.ndarray | None,
        lanes: np.ndarray,
    ) -> None:
        """Place every vehicle (order of :attr:`ids`) for the next :meth:`step`.

        Args:
            x, y: centre of the car [m].
            heading: [rad] CCW from +x.
            speed: [m/s] reported by SUMO after the step; None skips setSpeed (then SUMO
                reports the longitudinal distance moved / step length), ~20 % cheaper.
            lanes: lane index hint per car.
        """
        self._place(self._ids, self._half_len, x, y, heading, speed, lanes)

    def set_poses_of(self, index: np.ndarray, x, y, heading, speed, lanes) -> None:
        """:meth:`set_poses` for the cars at positions ``index`` of :attr:`ids` only (the others are left to
        SUMO); the pose arrays (as :meth:`set_poses` takes them) have one entry per index."""
        self._require()
        index = np.asarray(index, dtype=np.int64)
        key = index.tobytes()
        if key != self._index_ids[0]:  # the env moves the same cars every step
            self._index_ids = (key, [self._ids[k] for k in index.tolist()])
        self._place(self._index_ids[1], self._half_len[index], x, y, heading, speed, lanes)

    def _place(self, ids: list[str], half_len: np.ndarray, x, y, heading, speed, lanes) -> None:
        """moveToXY of the cars ``ids`` (half lengths ``half_len``, m) to the centre poses given."""
        api = self._require()
        if not (len(x) == len(y) == len(heading) == len(lanes) == len(ids)):
            raise ValueError(f"pose arrays must have {len(ids)} entries (one per vehicle placed)")
        xf = (x + half_len * np.cos(heading)).tolist()
        yf = (np.asarray(y) if self.lane_box else y + half_len * np.sin(heading)).tolist()
        ang = (90.0 - np.degrees(heading)).tolist()
        self._move(api, ids, np.asarray(lanes, dtype=np.int64).tolist(), xf, yf, ang, speed)

    def _move(self, api, ids, lanes: list, x_front: list, y_front: list, angles: list, speed) -> None:
        """moveToXY (keepRoute 2) of each car to its front-bumper point (m) and SUMO angle (deg), and
        its speed (m/s) when given."""
        move, edge = api.vehicle.moveToXY, self.edge_id
        if speed is None:
            for vid, lane, a, b, g in zip(ids, lanes, x_front, y_front, angles):
                move(vid, edge, lane, a, b, g, 2)
        else:
            set_speed = api.vehicle.setSpeed
            for vid, lane, a, b, g, v in zip(
                ids, lanes, x_front, y_front, angles, np.asarray(speed, dtype=float).tolist()
            ):
                move(vid, edge, lane, a, b, g, 2)
                set_speed(vid, v)

    # ------------------------------------------------------------------ ghosts
    @property
    def ghost_ids(self) -> tuple[str, ...]:
        """Ids of the ghosts, in the order of :meth:`add_ghosts`."""
        return tuple(self._ghosts)

    def add_ghosts(self, owners: Sequence[int] | np.ndarray) -> None:
        """One parked ghost (vehicle type ``ghost``, invisible) for each car at positions ``owners`` of :attr:`ids`.

        A ghost is moved like an external car (speedMode and laneChangeMode 0) and is neither
        subscribed nor in :attr:`ids`; it stands off the road until :meth:`place_ghosts` needs it.
        """
        veh = self._require().vehicle
        owners = np.asarray(owners, dtype=np.int64)
        for k in owners.tolist():
            gid = self._ids[k] + GHOST_SUFFIX
            veh.add(gid, self.route_id, typeID=GHOST_TYPE, depart="now", departLane="0", departSpeed="0")
            veh.setSpeedMode(gid, 0)
            veh.setLaneChangeMode(gid, 0)
            veh.setParameter(gid, CONTROL_PARAM, "ghost")
            veh.setParameter(gid, GHOST_OWNER_PARAM, self._ids[k])
            self._ghosts.append(gid)
        self._ghost_owner = np.concatenate([self._ghost_owner, owners])
        size = np.array(
            [[self._length_of(GHOST_TYPE), self._api.vehicletype.getWidth(GHOST_TYPE)]] * len(owners)
        )
        self._ghost_size = np.concatenate([self._ghost_size, size.reshape(-1, 2)])
        self._ghost_parked = np.concatenate([self._ghost_parked, np.zeros(len(owners), dtype=np.bool_)])

    @property
    def ghost_owners(self) -> np.ndarray:
        """Position in :attr:`ids` of each ghost's owner."""
        return self._ghost_owner.copy()

    def place_ghosts(
        self,
        active: np.ndarray,
        lane: np.ndarray,
        x_rear: np.ndarray,
        x_front: np.ndarray,
        y_low: np.ndarray,
        y_high: np.ndarray,
        speed: np.ndarray,
    ) -> None:
        """For the next :meth:`step`, each ghost (order of :attr:`ghost_ids`) covers the box
        ``[x_rear, x_front] x [y_low, y_high]`` [m] on ``lane`` at ``speed`` [m/s] where ``active``,
        heading along the road; the others are parked off the road at their owner's ``x_front`` (a
        parked ghost stays off the road by itself: it is sent again only when it comes back)."""
        api = self._require()
        active = np.asarray(active, dtype=bool)
        if not active.any() and self._ghost_parked.all():
            return
        veh, edge = api.vehicle, self.edge_id
        length = np.maximum(np.asarray(x_front) - np.asarray(x_rear), 0.1)
        width = np.maximum(np.asarray(y_high) - np.asarray(y_low), 0.05)
        y_mid = 0.5 * (np.asarray(y_low) + np.asarray(y_high))
        rows = zip(
            self._ghosts,
            np.asarray(active, dtype=bool).tolist(),
            np.asarray(lane, dtype=np.int64).tolist(),
            np.asarray(x_front, dtype=float).tolist(),
            y_mid.tolist(),
            length.tolist(),
            width.tolist(),
            np.asarray(speed, dtype=float).tolist(),
        )
        parked = self._ghost_parked
        for k, (gid, on, ln, xf, ym, lg, wd, v) in enumerate(rows):
            if not on and parked[k]:
                continue
            parked[k] = not on
            if on:
                if abs(self._ghost_size[k, 0] - lg) > GHOST_SIZE_TOLERANCE:
                    veh.setLength(gid, lg)
                    self._ghost_size[k, 0] = lg
                if abs(self._ghost_size[k, 1] - wd) > GHOST_SIZE_TOLERANCE:
                    veh.setWidth(gid, wd)
                    self._ghost_size[k, 1] = wd
                veh.moveToXY(gid, edge, ln, xf, ym, 90.0, 2)
                veh.setSpeed(gid, max(v, 0.0))
            else:
                veh.moveToXY(gid, edge, 0, xf, GHOST_PARK_Y, 90.0, 2)

    def collisions(self) -> np.ndarray:
        """(k, 2) positions in :attr:`ids` of the car pairs SUMO reports in collision after the
        last step (collider, victim; a continuing collision is reported again), ghosts left out.
        Needs ``collisions=True``."""
        api = self._require()
        index = self._index
        pairs = [
            (index[c.collider], index[c.victim])
            for c in api.simulation.getCollisions()
            if c.collider in index and c.victim in index
        ]
        return np.array(pairs, dtype=np.int64).reshape(-1, 2)

    def step(self) -> None:
        """Advance SUMO by one step (``step_length`` s)."""
        self._require().simulation.step()

    def read_state(self, ids: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """Bulk-read vehicles (default: all, in :attr:`ids` order) as of the last step.

        Returns arrays ``x``, ``y`` (centre, m), ``heading`` (rad CCW from +x, in (-pi, pi]),
        ``speed`` (m/s), ``lane`` (int64 index). Cars not on the road yet read NaN / lane -1.
        Poses set since the last :meth:`step` are not reflected until the next step.
        """
        api = self._require()
        ids = self._ids if ids is None else list(ids)
        res = api.vehicle.getAllSubscriptionResults()
        P, A, S, LN = _VAR_POSITION, _VAR_ANGLE, _VAR_SPEED, _VAR_LANE_INDEX
        try:
            flat = np.array([(*r[P], r[A], r[S], r[LN]) for r in map(res.__getitem__, ids)], dtype=float)
        except KeyError as exc:
            raise KeyError(
                f"no state for vehicle {exc.args[0]!r}: not added by this bridge, or it left the road"
            ) from None
        flat = flat.reshape(len(ids), 5)
        pos, angle, speed, lane = flat[:, :2], flat[:, 2], flat[:, 3].copy(), flat[:, 4].astype(np.int64)
        if ids is self._ids:
            half, boxed = self._half_len, self._boxed
        else:
            rows_of = [self._index[vid] for vid in ids]
            half, boxed = self._half_len[rows_of], self._boxed[rows_of]
        h = np.radians(90.0 - angle)
        h = np.arctan2(np.sin(h), np.cos(h))
        if self.lane_box:  # the front bumper at the lateral centre; SUMO's own cars are boxes along the lane
            x = pos[:, 0] - half * np.where(boxed, 1.0, np.cos(h))
            y = pos[:, 1].copy()
        else:
            x = pos[:, 0] - half * np.cos(h)
            y = pos[:, 1] - half * np.sin(h)
        off = pos[:, 0] <= _INVALID + 1.0
        if off.any():
            x[off] = y[off] = h[off] = speed[off] = np.nan
            lane[off] = -1
        return {"x": x, "y": y, "heading": h, "speed": speed, "lane": lane}

    # ------------------------------------------------------------------ states
    def save_state(self, path: str | Path) -> Path:
        """Save the SUMO state (``simulation.saveState``) to ``path``; returns it.

        Save after a :meth:`step` (cars added since the last step are not on the road yet).
        The vehicle order is stored in the file (vehicle parameter ``levelk.order``).
        """
        api = self._require()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        api.simulation.saveState(str(path))
        return path

    def load_state(self, path: str | Path) -> None:
        """Load a SUMO state (``simulation.loadState``) and resynchronise the vehicles.

        The id list is rebuilt from ``vehicle.getIDList()`` ordered by ``levelk.order``
        (cars without it go last, by id); each car's control (speedMode/laneChangeMode 0 for
        external and held cars, a held car's speed 0, a SUMO-driven car's laneChangeMode), the
        ghosts and the subscriptions are re-applied (SUMO does not store them). Call
        :meth:`set_poses` for the external cars before the next step, as SUMO would otherwise
        move them.
        """
        api = self._require()
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"SUMO state file {path} not found")
        try:
            api.simulation.loadState(str(path))
        except Exception as exc:  # noqa: BLE001 - libsumo/traci exception types differ
            raise ScenarioError(f"SUMO failed to load state {path}: {self._error_text() or exc}") from None
        veh = api.vehicle
        order: list[tuple[int, str, str]] = []
        ghosts: list[tuple[str, str]] = []
        for vid in veh.getIDList():
            if veh.getParameter(vid, CONTROL_PARAM) == "ghost":
                ghosts.append((veh.getParameter(vid, GHOST_OWNER_PARAM), vid))
                continue
            raw = veh.getParameter(vid, ORDER_PARAM)
            order.append((int(raw) if raw else 1 << 62, vid, veh.getTypeID(vid)))
        order.sort()
        self._reset_episode()
        half = []
        held = []
        boxed = []
        for k, (_, vid, tid) in enumerate(order):
            control = veh.getParameter(vid, CONTROL_PARAM) or "external"
            boxed.append(control != "external")
            if control == "held":
                held.append(k)
            mode = veh.getParameter(vid, LANE_CHANGE_MODE_PARAM)
            self._apply_control(vid, control, int(mode) if mode else 0)
            veh.setParameter(vid, ORDER_PARAM, str(k))
            veh.subscribe(vid, _SUB_VARS)
            self._index[vid] = k
            self._ids.append(vid)
            half.append(0.5 * self._length_of(tid))
        self._half_len = np.asarray(half, dtype=float)
        self._boxed = np.asarray(boxed, dtype=np.bool_)
        self._next_order = len(order)
        if held:
            self.hold(held)
        ghosts.sort(key=lambda g: self._index.get(g[0], 1 << 62))
        for _, gid in ghosts:
            veh.setSpeedMode(gid, 0)
            veh.setLaneChangeMode(gid, 0)
            self._ghosts.append(gid)
        self._ghost_owner = np.array([self._index.get(owner, -1) for owner, _ in ghosts], dtype=np.int64)
        self._ghost_size = np.array([[veh.getLength(gid), veh.getWidth(gid)] for _, gid in ghosts]).reshape(
            -1, 2
        )
        self._ghost_parked = np.zeros(len(ghosts), dtype=np.bool_)

    # ------------------------------------------------------------------ display
    def set_colors(self, ids: Sequence[str], rgba: np.ndarray) -> None:
        """Set vehicle colours (rows of uint8 RGBA). Works headless too (saved in states)."""
        api = self._require()
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(len(ids), 4).tolist()
        set_color = api.vehicle.setColor
        for vid, col in zip(ids, rgba):
            set_color(vid, tuple(col))

    def _require_gui(self, what: str) -> Any:
        api = self._require()
        if not self.gui:
            raise RuntimeError(f"{what} needs a gui bridge: SumoBridge(..., gui=True)")
        return api

    def screenshot(self, path: str | Path, width: int = -1, height: int = -1) -> Path:
        """Ask sumo-gui to save the view to ``path`` [px size]; gui only.

        SUMO writes the file during the next :meth:`step` (TraCI semantics).
        """
        api = self._require_gui("screenshot")
        path = Path(path).resolve()
        path.parent.mkdir(parents=True, exist_ok=True)
        api.gui.screenshot(self._view_id, str(path), int(width), int(height))
        return path

    def track(self, vehicle_id: str) -> None:
        """Make the sumo-gui view follow ``vehicle_id``; gui only."""
        self._require_gui("track").gui.trackVehicle(self._view_id, vehicle_id)

    def set_view(self, x: float, y: float, zoom: float | None = None) -> None:
        """Centre the sumo-gui view on (x, y) [m], optionally setting the zoom [%]; gui only."""
        api = self._require_gui("set_view")
        api.gui.setOffset(self._view_id, float(x), float(y))
        if zoom is not None:
            api.gui.setZoom(self._view_id, float(zoom))
