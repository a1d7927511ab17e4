"""A level's provenance: the content hashes of the policies it was built on, checked whenever the store loads it.

A level's ``metadata.json`` records

* ``lower_level_hashes``: ``{level: sha256 of its model.zip}`` of every learned level whose cars it trained
  against (``{}`` for level 1, whose background is the rule-based level 0);
* ``warm_start_source``: ``{"level", "sha256"}`` of the level whose weights it started from, or None;
* ``sessions``: the git commit, dirty flag and UTC time of its start and of every resume, in order;
* ``provenance_recorded``: how these were recorded: ``"at training"``, or backfilled later from the store's
  files (levels trained before they were recorded; :func:`backfill_level`, ``levelk-sumo record-hashes``).

:func:`check_provenance` refuses a level whose recorded hashes differ from its store's files, so a level
means the files it trained against, not a folder name.  A level copied into another store as a lower level of
that store's own levels (``copied_from``: the folder it came from) keeps its origin's records, which name the
origin's files: they are not checked against the store it was copied into.
"""

from __future__ import annotations

import datetime
import hashlib
import json
from pathlib import Path
from typing import Any

from levelk_sumo.errors import PolicyError
from levelk_sumo.resources import shown_path
from levelk_sumo.rules import curriculum_population, learned_levels

HASHED_FILE = "model.zip"  # what defines a frozen policy's actions (metadata.json only names its task)
RECORDED_AT_TRAINING = "at training"
PROVENANCE_FIELDS = ("lower_level_hashes", "warm_start_source", "sessions", "provenance_recorded")
RECORD_COMMAND = "python -m levelk_sumo.cli record-hashes"


def file_sha256(path: str | Path) -> str:
    """The sha256 (hex) of a file's bytes."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def policy_file(store_root: str | Path, level: int) -> Path:
    return Path(store_root) / f"level{int(level)}" / HASHED_FILE


def level_hashes(store_root: str | Path, levels) -> dict[str, str]:
    """``{"<level>": sha256}`` of the given levels' files in ``store_root`` (a PolicyError names a missing one)."""
    out = {}
    for level in levels:
        path = policy_file(store_root, level)
        if not path.is_file():
            raise PolicyError(f"cannot hash level {level}: {path} is missing")
        out[str(int(level))] = file_sha256(path)
    return out


def warm_start_record(store_root: str | Path, source: int | None) -> dict[str, Any] | None:
    """``{"level", "sha256"}`` of the warm-start source ``source`` in ``store_root`` (None: no warm start)."""
    if source is None:
        return None
    return {"level": int(source), "sha256": level_hashes(store_root, [source])[str(int(source))]}


def needs_hashes(level: int) -> bool:
    """Does level ``level`` train against learned levels, whose hashes its metadata must then record?"""
    return bool(learned_levels(curriculum_population(level)))


def check_provenance(store_root: str | Path, level: int, meta: dict[str, Any]) -> None:
    """Refuse level ``level`` of ``store_root`` if the hashes its metadata records of the levels it trained
    against and started from differ from the store's files (PolicyError naming the level, the file and both
    hashes), or if it records none though it trained against learned levels.  A lower level the store does
    not hold is not checked here (a worker's private copy holds only the levels its env draws; training and
    evaluation require theirs by name)."""
    folder = Path(store_root) / f"level{int(level)}"
    if meta.get("copied_from"):
        return  # its records name its origin's files
    hashes = meta.get("lower_level_hashes")
    if hashes is None:
        if needs_hashes(level):
            raise PolicyError(
                f"level {level} in {folder} records no hashes of the levels it trained against (it was trained "
                f"before they were recorded): check that the store holds the files it trained against, then "
                f"record them once with `{RECORD_COMMAND} {folder}`"
            )
        return
    expected = [(f"lower level {lv}", int(lv), sha) for lv, sha in sorted(hashes.items())]
    source = meta.get("warm_start_source")
    if source:
        expected.append(("warm-start source", int(source["level"]), source["sha256"]))
    for what, lower, recorded in expected:
        path = policy_file(store_root, lower)
        if not path.is_file():
            continue
        actual = file_sha256(path)
        if actual != recorded:
            raise PolicyError(
                f"level {level} in {folder} was built on {what} with sha256 {recorded}, but the store's "
                f"{path} has sha256 {actual}: it is not the file level {level} trained against; restore it, "
                f"or retrain level {level} against it"
            )


# ------------------------------------------------------------------------ levels trained before the records


def backfilled_sessions(meta: dict[str, Any]) -> list[dict[str, Any]]:
    """The sessions of a level trained before they were recorded: a start and ``resumes`` resumes, each of
    unknown revision and time but the last, whose revision the metadata's ``git_revision`` recorded."""
    sessions = [
        {"event": "start" if i == 0 else "resume", "git_commit": None, "dirty": None, "utc": None}
        for i in range(int(meta.get("resumes", 0)) + 1)
    ]
    revision = meta.get("git_revision")
    if revision and revision != "unknown":
        sessions[-1].update(git_commit=revision.removesuffix("+dirty"), dirty=revision.endswith("+dirty"))
    return sessions


def _recorded_population(meta: dict[str, Any], level: int) -> list[int]:
    population = (meta.get("env_config") or {}).get("population")
    if population is None:
        return learned_levels(curriculum_population(level))
    return sorted({lv for lv in population["bottom_levels"] + population["top_levels"] if lv > 0})


def backfill_level(
    store_root: str | Path,
    level: int,
    trained_in: str | Path | None = None,
    copied_from: str | Path | None = None,
    today: datetime.date | None = None,
) -> bool:
    """Record once the provenance of level ``level`` of ``store_root``, trained before it was recorded; False
    if it records it already (nothing is ever overwritten).  Only the metadata gains fields; the model and
    every other field stay as they are.

    The hashes are those of the files of ``trained_in`` (the seed store the level trained in; default its
    own store), which must be the files it trained against: the record says it was backfilled.  With
    ``copied_from`` (the level folder it is a byte copy of, e.g. a shipped level a masked store trains
    against), it takes that level's records instead and names it."""
    store_root = Path(store_root)
    meta_path = store_root / f"level{int(level)}" / "metadata.json"
    meta = json.loads(meta_path.read_text())
    if "lower_level_hashes" in meta:
        return False
    if copied_from is not None:
        fields = _copied_fields(store_root, level, Path(copied_from))
    else:
        source = Path(trained_in) if trained_in is not None else store_root
        day = (today or datetime.datetime.now(datetime.timezone.utc).date()).isoformat()
        fields = {
            "lower_level_hashes": level_hashes(source, _recorded_population(meta, level)),
            "warm_start_source": warm_start_record(source, meta.get("warm_start_from")),
            "sessions": backfilled_sessions(meta),
            "provenance_recorded": (
                f"backfilled {day} from the files of {shown_path(source)}: not recorded at training, when "
                "only the last session's git revision (git_revision) was; the hashes are of those files on "
                "that day"
            ),
        }
    meta_path.write_text(json.dumps({**meta, **fields}, indent=2))
    return True


def _copied_fields(store_root: Path, level: int, source: Path) -> dict[str, Any]:
    """The provenance fields of a byte copy of the level folder ``source``, and where it came from."""
    if file_sha256(source / HASHED_FILE) != file_sha256(policy_file(store_root, level)):
        raise PolicyError(
            f"level {level} in {store_root} is not a copy of {source}: their {HASHED_FILE} files differ"
        )
    origin = json.loads((source / "metadata.json").read_text())
    if "lower_level_hashes" not in origin:
        raise PolicyError(f"{source} records no provenance; record it first (`{RECORD_COMMAND} {source}`)")
    return {**{k: origin[k] for k in PROVENANCE_FIELDS if k in origin}, "copied_from": shown_path(source)}


def mark_copied(folder: str | Path, source: str | Path) -> None:
    """Say in the metadata of ``folder`` (just copied from the level folder ``source``) where it came from."""
    meta_path = Path(folder) / "metadata.json"
    meta = json.loads(meta_path.read_text())
    meta.setdefault("copied_from", shown_path(source))  # a copy of a copy names the first origin
    meta_path.write_text(json.dumps(meta, indent=2))
