"""What the two Argoverse 2 sources share: the lazy ``av2`` import, reading a record's files,
checking the constructor arguments and listing the split folders.

Both sources follow the scenario-source protocol of the preprocessing pipeline: ``records()``
names independently loadable units, ``load(record)`` runs in a spawned worker process and yields
:class:`~ptnet.data.scenario.Scenario` objects, or ``(name, reason)`` pairs for what it cannot
read (the reason names the file and the field), ``splits()`` gives the log ids of the dataset's
own train/val/test folders and ``cache_key()`` changes whenever the yielded scenarios would.

``av2`` is an optional dependency, imported lazily through :func:`import_av2`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import TypeVar

from ptnet.data.sources.base import CONVERTER_VERSION, RecordError, install_hint

SPLIT_NAMES = ("train", "val", "test")
DEFAULT_SPLITS = {"train": "train", "val": "val", "test": "test"}
DEFAULT_LANE_TYPES = ("VEHICLE", "BUS")
AV2_DT = 0.1
"""Seconds between steps of both AV2 datasets (10 Hz)."""

T = TypeVar("T")


def import_av2(module: str) -> ModuleType:
    """Import ``av2.<module>``, raising an ImportError with the install hint if it fails.

    Every use of ``av2`` in ptnet goes through here, so ptnet imports without it.
    """
    try:
        return importlib.import_module(f"av2.{module}")
    except ImportError as error:
        raise ImportError(
            f"the Argoverse 2 sources need the av2 package (importing av2.{module} failed: "
            f"{error}); {install_hint('av2')}"
        ) from error


def read_file(path: Path, reader: Callable[[Path], T]) -> T:
    """``reader(path)``, turning a missing or unreadable file into a :class:`RecordError`."""
    if not path.is_file():
        raise RecordError(f"{path}: file is missing")
    try:
        return reader(path)
    except Exception as error:  # any parser failure of one file must not stop the pipeline
        raise RecordError(f"{path}: unreadable ({type(error).__name__}: {error})") from error


def check_root(root: str | Path) -> Path:
    """``root`` resolved, checked to be an existing folder."""
    resolved = Path(root).expanduser().resolve()
    if not resolved.is_dir():
        raise FileNotFoundError(f"root: {resolved} is not an existing folder")
    return resolved


def check_splits(root: Path, splits: Mapping[str, str]) -> dict[str, str]:
    """``splits`` as a plain dict, every split folder checked to exist under ``root``."""
    checked = {str(k): str(v) for k, v in dict(splits).items()}
    if set(checked) != set(SPLIT_NAMES):
        raise ValueError(
            f"splits must name a folder for each of {list(SPLIT_NAMES)} (two may "
            f"name the same folder), got keys {sorted(checked)}"
        )
    for split, folder in checked.items():
        if not (root / folder).is_dir():
            existing = sorted(p.name for p in root.iterdir() if p.is_dir())
            raise FileNotFoundError(
                f"splits.{split}: folder {folder!r} does not exist under root "
                f"{root}; folders there: {existing}"
            )
    return checked


def check_lane_types(lane_types: Sequence[str]) -> tuple[str, ...]:
    """``lane_types`` as a tuple, checked to be a non-empty subset of av2's ``LaneType`` values."""
    known = [t.value for t in import_av2("map.lane_segment").LaneType]
    checked = tuple(str(t) for t in lane_types)
    unknown = [t for t in checked if t not in known]
    if not checked or unknown:
        raise ValueError(f"lane_types must be a non-empty subset of {known}, got {list(checked)}")
    return checked


def sub_folders(root: Path, folders: Sequence[str]) -> list[str]:
    """Sorted ``"<folder>/<name>"`` of every sub-folder of the distinct ``folders``."""
    return sorted(
        f"{folder}/{entry.name}"
        for folder in sorted(set(folders))
        for entry in (root / folder).iterdir()
        if entry.is_dir()
    )


def split_log_ids(root: Path, splits: dict[str, str]) -> dict[str, list[str]]:
    """Log ids per split: the record folder names of each split folder."""
    return {
        split: sorted(e.name for e in (root / folder).iterdir() if e.is_dir())
        for split, folder in splits.items()
    }


class SplitFolderSource:
    """What both AV2 sources share: a dataset ``root`` with one folder per split, one record per
    sub-folder of those (``"<split folder>/<id>"``: a scenario's or a log's), and the lane types
    that become lanes. A source adds its ``name``, the files of a record (``_files``) and its
    own settings to :meth:`folder_key`.

    Raises:
        ValueError: a missing ``root`` or split folder, or an unknown lane type (by name).
    """

    name: str

    def __init__(self, root: str | Path, splits: Mapping[str, str], lane_types: Sequence[str]):
        self.root = check_root(root)
        self.split_folders = check_splits(self.root, splits)
        self.lane_types = check_lane_types(lane_types)

    def _files(self, record: str) -> Sequence[Path]:
        raise NotImplementedError

    def folder_key(self) -> str:
        """The cache key of the folders and lane types (a source appends its own settings)."""
        return (
            f"{self.name}|converter={CONVERTER_VERSION}|root={self.root}"
            f"|splits={sorted(self.split_folders.items())}|lane_types={list(self.lane_types)}"
        )

    def records(self) -> list[str]:
        """Sorted ``"<split folder>/<id>"`` of every record folder."""
        return sub_folders(self.root, list(self.split_folders.values()))

    def files(self) -> list[Path]:
        return [path for record in self.records() for path in self._files(record)]

    def splits(self) -> dict[str, list[str]]:
        """Record ids (= log ids) per split, from the split folders."""
        return split_log_ids(self.root, self.split_folders)
