"""The merge of a cache folder's shards into its store: one ``.npy`` file per field, each read
back against the checksum of the bytes written, before the index marks the cache complete."""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import shutil
import time
import uuid
from pathlib import Path

import numpy as np

from ptnet.data.cache.checks import read_meta, this_boot
from ptnet.data.cache.claims import POLL_SECONDS, Claims
from ptnet.data.cache.layout import (
    CACHE_FORMAT,
    LANE_FILES,
    CacheDamaged,
    file_checksum,
    is_complete,
    npy_header,
    shard_name,
    write_json,
)
from ptnet.data.samples.summary import PreprocessSummary

log = logging.getLogger(__name__)


def merge_shards(directory: Path, plan: dict, claims: Claims) -> bool:
    """Merge the shards into ``samples/`` if this process holds the merge claim; wait while
    another builder merges. False if a shard was found damaged (it is deleted, to be built
    again)."""
    index_path = directory / "index.json"
    while not claims.take("merge"):
        time.sleep(POLL_SECONDS)
        if is_complete(directory):
            return True
    try:
        if is_complete(directory):
            return True
        metas = []
        for i in range(len(plan["shards"])):
            folder = directory / "shards" / shard_name(i)
            try:
                metas.append(read_meta(folder, checksums=True))
            except CacheDamaged as error:
                log.warning("%s: building shard %d again", error, i)
                shutil.rmtree(folder, ignore_errors=True)
                return False
        _write_store(directory, metas)
        plan["complete"] = True
        plan["checked"] = this_boot()
        write_json(index_path, plan)
        shutil.rmtree(directory / "shards", ignore_errors=True)
    finally:
        claims.release("merge")
    return True


def _write_store(directory: Path, metas: list[dict]) -> None:
    """Concatenate the shards (in plan order) into ``<directory>/samples/``, field by field,
    each file checked by reading it back (:func:`_write_concatenated`)."""
    shards = directory / "shards"
    summary = PreprocessSummary()
    for meta in metas:
        summary.merge(PreprocessSummary.from_json(meta["summary"]))
    kept = [(i, meta) for i, meta in enumerate(metas) if meta["samples"]]
    partial = directory / f"samples.partial-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    partial.mkdir()
    names = [*kept[0][1]["fields"], *LANE_FILES] if kept else []
    scene_counts = [len(meta["scene_ids"]) for _, meta in kept]
    files = {
        name: _write_concatenated(
            [shards / shard_name(i) / f"{name}.npy" for i, _ in kept],
            scene_counts if name == "scene" else None,
            partial / f"{name}.npy",
        )
        for name in names
    }
    meta = {
        "format": CACHE_FORMAT,
        "samples": sum(meta["samples"] for _, meta in kept),
        "fields": kept[0][1]["fields"] if kept else [],
        "scene_ids": [i for _, meta in kept for i in meta["scene_ids"]],
        "log_ids": [i for _, meta in kept for i in meta["log_ids"]],
        "track_ids": [i for _, meta in kept for i in meta["track_ids"]],
        "summary": summary.to_json(),
        "files": files,
    }
    (partial / "meta.json").write_text(json.dumps(meta))
    shutil.rmtree(directory / "samples", ignore_errors=True)
    partial.rename(directory / "samples")
    (directory / "summary.txt").write_text("\n".join(summary.lines()) + "\n")


def _write_concatenated(parts: list[Path], scene_counts: list[int] | None, path: Path) -> dict:
    """Write the ``.npy`` files ``parts`` (one shard's in memory at a time) as one file
    ``path``, their scene indices offset by the ``scene_counts`` of the shards before where
    given; then read it back against the checksum of the bytes handed to it.

    Returns:
        its record ``{"bytes", "blake2b"}``.

    Raises:
        CacheDamaged: the file reads back other bytes than were written.
    """
    shapes = []
    for part_path in parts:
        with part_path.open("rb") as file:
            part_shape, dtype = npy_header(file)
        shapes.append(part_shape)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header,
        {
            "descr": np.lib.format.dtype_to_descr(dtype),
            "fortran_order": False,
            "shape": (sum(shape[0] for shape in shapes), *shapes[0][1:]),
        },
    )
    digest = hashlib.blake2b(header.getvalue(), digest_size=16)
    scene_offsets = np.cumsum([0, *scene_counts]) if scene_counts is not None else None
    with path.open("wb") as out:
        out.write(header.getvalue())
        for i, part_path in enumerate(parts):
            part = np.load(part_path, allow_pickle=False)
            if scene_offsets is not None:
                part = part + int(scene_offsets[i])
            data = np.ascontiguousarray(part, dtype=dtype).reshape(-1).view(np.uint8)
            out.write(data)
            digest.update(data)
    if file_checksum(path) != digest.hexdigest():
        raise CacheDamaged(f"{path}: reads back other bytes than were written (disk failing?)")
    return {"bytes": path.stat().st_size, "blake2b": digest.hexdigest()}
