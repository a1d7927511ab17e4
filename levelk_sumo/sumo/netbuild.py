"""Rebuild the merge scenario network from its plain-XML sources.

Usage::

    python -m levelk_sumo.sumo.netbuild [--scenario-dir DIR] [--netconvert PATH]

Runs ``netconvert`` on ``merge.nod.xml``, ``merge.edg.xml`` and ``merge.typ.xml`` in
``sumo_scenarios/merge/`` and writes ``merge.net.xml`` beside them. The netconvert
binary is looked up in this order: the ``eclipse-sumo`` wheel (``sumo.SUMO_HOME``),
``$SUMO_HOME/bin``, then ``PATH``. ``make net`` calls this module.

The options keep the coordinates of the sources exactly (no offset normalisation),
and drop internal junction links and turnarounds. netconvert is run inside the
scenario directory so the configuration echoed in the net header uses relative paths.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

from levelk_sumo.errors import ScenarioError, SumoNotFoundError
from levelk_sumo.resources import scenario_root

#: Default scenario directory.
MERGE_DIR = scenario_root() / "merge"

SOURCES = ("merge.nod.xml", "merge.edg.xml", "merge.typ.xml")
NET_FILE = "merge.net.xml"

INSTALL_HINT = "install it with `pip install eclipse-sumo==1.28.0` (or `make install`)"


def _exe(name: str) -> str:
    return name + ".exe" if os.name == "nt" else name


def find_sumo_tool(name: str) -> Path:
    """Locate a SUMO executable (``netconvert``, ``sumo``, ``sumo-gui`` ...).

    Order: the eclipse-sumo wheel (``sumo.SUMO_HOME/bin``), ``$SUMO_HOME/bin``,
    ``PATH``. Raises :class:`SumoNotFoundError` naming the tool if none exists.
    """
    candidates: list[Path] = []
    try:
        import sumo  # the eclipse-sumo wheel; only exposes SUMO_HOME

        candidates.append(Path(sumo.SUMO_HOME) / "bin" / _exe(name))
    except Exception:  # noqa: BLE001 - wheel missing or broken: fall through
        pass
    env_home = os.environ.get("SUMO_HOME")
    if env_home:
        candidates.append(Path(env_home) / "bin" / _exe(name))
    for cand in candidates:
        if cand.is_file() and os.access(cand, os.X_OK):
            return cand
    on_path = shutil.which(name)
    if on_path:
        return Path(on_path)
    tried = ", ".join(str(c) for c in candidates) or "(no SUMO_HOME)"
    raise SumoNotFoundError(f"SUMO binary '{name}' not found (tried {tried} and PATH); {INSTALL_HINT}")


def netconvert_args(scenario_dir: Path) -> list[str]:
    """netconvert arguments (relative to ``scenario_dir``) for the merge network."""
    return [
        "--node-files",
        SOURCES[0],
        "--edge-files",
        SOURCES[1],
        "--type-files",
        SOURCES[2],
        "--output-file",
        NET_FILE,
        "--no-turnarounds",
        "true",
        "--no-internal-links",
        "true",
        "--offset.disable-normalization",
        "true",
        "--geometry.remove",
        "false",
    ]


def build_net(scenario_dir: str | Path = MERGE_DIR, netconvert: str | Path | None = None) -> Path:
    """Run netconvert on the sources in ``scenario_dir``; return the built net path.

    Raises :class:`SumoNotFoundError` if netconvert is missing and
    :class:`ScenarioError` if a source is missing or netconvert fails.
    """
    scenario_dir = Path(scenario_dir).resolve()
    missing = [s for s in SOURCES if not (scenario_dir / s).is_file()]
    if missing:
        raise ScenarioError(f"scenario sources missing in {scenario_dir}: {', '.join(missing)}")
    exe = Path(netconvert) if netconvert is not None else find_sumo_tool("netconvert")
    if not exe.is_file():
        raise SumoNotFoundError(f"SUMO binary 'netconvert' not found at {exe}; {INSTALL_HINT}")
    args = netconvert_args(scenario_dir)
    net_path = scenario_dir / NET_FILE
    previous = net_path.read_text() if net_path.is_file() else None
    try:
        env = dict(os.environ)
        env.setdefault("SUMO_HOME", str(exe.resolve().parent.parent))  # enables XML schema validation
        proc = subprocess.run([str(exe), *args], cwd=scenario_dir, capture_output=True, text=True, env=env)
    except OSError as exc:
        raise SumoNotFoundError(f"cannot run netconvert at {exe}: {exc}; {INSTALL_HINT}") from exc
    if proc.returncode != 0:
        raise ScenarioError(
            f"netconvert failed ({proc.returncode}) building {scenario_dir / NET_FILE}:\n"
            f"{proc.stdout}{proc.stderr}"
        )
    if previous is not None and _strip_timestamp(previous) == _strip_timestamp(net_path.read_text()):
        net_path.write_text(previous)  # unchanged network: keep the old file (no timestamp churn)
    return net_path


def _strip_timestamp(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if not line.startswith("<!-- generated on "))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario-dir", default=str(MERGE_DIR), help="directory of the plain-XML sources")
    parser.add_argument("--netconvert", default=None, help="netconvert binary (default: auto-detect)")
    ns = parser.parse_args(argv)
    try:
        net = build_net(ns.scenario_dir, ns.netconvert)
    except (SumoNotFoundError, ScenarioError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"built {net}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
