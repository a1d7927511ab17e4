"""The ``record-hashes`` command: record once the provenance of levels trained before it was recorded.

A level trained by code older than the records (:mod:`levelk_sumo.agents.provenance`) holds no hashes of the
levels it trained against, and the store refuses it until they are recorded.  Copying such a level into a
store, e.g. ``cp -r OTHER/seed0/level2 experiments/merge_v1/policies/seed0/``, is followed by
``python -m levelk_sumo.cli record-hashes experiments/merge_v1/policies/seed0/level2 --trained-in
OTHER/seed0``: the hashes of the files it trained against, then checked against its new store's.
"""

from __future__ import annotations

import re
from pathlib import Path

from levelk_sumo.agents.provenance import backfill_level
from levelk_sumo.agents.store import PolicyStore
from levelk_sumo.errors import ConfigError
from levelk_sumo.resources import shown_path
from levelk_sumo.rules import LEARNED_LEVELS

LEVEL_FOLDER = re.compile(r"level(\d+)")


def store_and_levels(path: Path) -> tuple[Path, list[int]]:
    """A level folder (``<store>/seed<s>/level<k>``): its store and level; else a store: every level it holds."""
    match = LEVEL_FOLDER.fullmatch(path.name)
    if match and (path / "model.zip").is_file():
        return path.parent, [int(match.group(1))]
    levels = [level for level in LEARNED_LEVELS if PolicyStore(path).has(level)]
    if not levels:
        raise ConfigError(f"{path} is neither a level folder (level<k>/model.zip) nor a store holding one")
    return path, levels


def cmd_record_hashes(ns) -> int:
    store_root, levels = store_and_levels(Path(ns.path))
    if ns.copied_from is not None and len(levels) != 1:
        raise ConfigError("--copied-from names the one level folder a single level was copied from")
    for level in levels:
        recorded = backfill_level(store_root, level, trained_in=ns.trained_in, copied_from=ns.copied_from)
        state = "recorded" if recorded else "already recorded, left as it was"
        print(f"level {level} of {shown_path(store_root)}: provenance {state}")
    store = PolicyStore(store_root)
    for level in levels:
        store.check(level)  # the recorded hashes against the store's own files
    print(f"the hashes of level(s) {levels} match the files of {shown_path(store_root)}")
    return 0


def add_command(sub) -> None:
    p = sub.add_parser(
        "record-hashes",
        help="record once the lower-level hashes of levels trained before they were recorded (the store "
        "refuses those levels until then)",
        description=__doc__,
    )
    p.add_argument(
        "path", help="a level folder (<store>/seed<s>/level<k>) or a store folder (<store>/seed<s>)"
    )
    p.add_argument(
        "--trained-in",
        default=None,
        help="the seed store the level trained in, if it was copied since (default: its own store)",
    )
    p.add_argument(
        "--copied-from",
        default=None,
        help="the level folder this level is a byte copy of (e.g. a shipped level a masked store trains "
        "against): its records are taken over and it is named",
    )
    p.set_defaults(func=cmd_record_hashes)
