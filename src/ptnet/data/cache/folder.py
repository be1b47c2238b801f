"""The index of a cache folder: the shard plan of a source's records, the listing of its
dataset files, and a folder of another format, plan or listing rebuilt (each said in a
warning); caches of another format beside it are named, never read."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

from ptnet.data.cache.layout import CACHE_FORMAT, write_json
from ptnet.data.sources.base import ScenarioSource

log = logging.getLogger(__name__)


def shard_plan(source: ScenarioSource, records_per_shard: int) -> dict:
    if records_per_shard < 1:
        raise ValueError(f"records_per_shard must be >= 1, got {records_per_shard}")
    records = source.records()
    if not records:
        raise ValueError(f"data source {source.name!r} lists no record (is data.root right?)")
    return {
        "format": CACHE_FORMAT,
        "source": source.name,
        "records_per_shard": records_per_shard,
        "shards": [
            records[start : start + records_per_shard]
            for start in range(0, len(records), records_per_shard)
        ],
        "complete": False,
    }


def file_listing(source: ScenarioSource) -> dict[str, list[int]]:
    """``{path: [size, mtime_ns]}`` of every file the source's records read (one stat each)."""
    listing = {}
    for path in source.files():
        try:
            stat = path.stat()
        except FileNotFoundError:
            listing[str(path)] = [-1, -1]
        else:
            listing[str(path)] = [stat.st_size, stat.st_mtime_ns]
    return listing


def _listing_change(stored: dict[str, list[int]], current: dict[str, list[int]]) -> str | None:
    """What changed between two listings, in words, or None."""
    added = sorted(set(current) - set(stored))
    removed = sorted(set(stored) - set(current))
    changed = sorted(p for p in set(stored) & set(current) if stored[p] != current[p])
    if not (added or removed or changed):
        return None
    parts = [
        f"{len(names)} {what} (e.g. {names[0]})"
        for names, what in ((added, "added"), (removed, "removed"), (changed, "changed"))
        if names
    ]
    return "dataset files " + ", ".join(parts)


def open_folder(source: ScenarioSource, directory: Path, plan: dict) -> dict:
    """The cache folder's index, made fresh where it is missing, of another format, of another
    shard plan, or built from files that have changed since (each said in a warning)."""
    index_path = directory / "index.json"
    if index_path.exists():
        try:
            previous = json.loads(index_path.read_text())
        except ValueError:
            previous = None
        if not isinstance(previous, dict):
            previous, problem = None, f"{index_path} is unreadable"
        elif previous.get("format") != CACHE_FORMAT:
            problem = f"it has format {previous.get('format')}, this code reads {CACHE_FORMAT}"
        elif previous.get("shards") != plan["shards"]:
            problem = "the dataset's records changed"
        else:
            try:
                stored = json.loads((directory / "listing.json").read_text())
            except (OSError, ValueError):
                stored = None
            change = (
                "listing.json is missing"
                if stored is None
                else _listing_change(stored, file_listing(source))
            )
            if change is None:
                return previous
            problem = change
        log.warning("rebuilding the sample cache in %s: %s", directory, problem)
        shutil.rmtree(directory, ignore_errors=True)
    else:
        _note_older_caches(directory)
    directory.mkdir(parents=True, exist_ok=True)
    write_json(directory / "listing.json", file_listing(source))
    write_json(index_path, plan)
    return plan


def _note_older_caches(directory: Path) -> None:
    """Say in one warning where caches of this source in another format lie beside
    ``directory``: never read (the format is part of the folder's hash), left in place."""
    others = []
    for sibling in sorted(directory.parent.glob(f"{directory.name.rsplit('-', 1)[0]}-*")):
        try:
            found = json.loads((sibling / "index.json").read_text()).get("format")
        except (OSError, ValueError, AttributeError):
            continue
        if found != CACHE_FORMAT:
            size = sum(f.stat().st_size for f in sibling.rglob("*") if f.is_file())
            others.append(f"{sibling} (format {found}, {size / 1e9:.2f} GB)")
    if others:
        log.warning(
            "%d sample cache(s) of this source in another format are not read: %s; this code "
            "writes format %d, so it builds a new cache in %s and leaves them in place "
            "(delete them with `rm -r` to free the space)",
            len(others),
            ", ".join(others),
            CACHE_FORMAT,
            directory,
        )
