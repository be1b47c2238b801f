"""What every dataset converter shares: the :class:`ScenarioSource` protocol the cache reads,
the one error a record that cannot be converted raises, and the install hint of the optional
dataset packages."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Protocol

from ptnet.data.scenario import Scenario

CONVERTER_VERSION = 4
"""Version of the real-data conversions (AV2, nuScenes), part of their cache keys: bump it when
a conversion changes, so caches built by an older converter are rebuilt."""


class RecordError(Exception):
    """One record (a file, a log, a scene, a table) cannot be converted; the message names the
    file or table and the field. Sources catch it per record, count it and go on."""


def install_hint(extra: str) -> str:
    """How to install the optional packages of the dataset extra ``extra`` (``av2``,
    ``nuscenes``)."""
    return f'install the extra: pip install -e ".[{extra}]"'


class ScenarioSource(Protocol):
    """A dataset converter.

    Sources are pickled to the preprocessing workers, so they hold options only and open heavy
    things (dataset tables, maps) lazily, once per process.
    """

    name: str

    def cache_key(self) -> str:
        """A string that changes whenever the options that shape the yielded scenarios change
        (cheap: no file is read; the files are checked through :meth:`files`)."""
        ...

    def files(self) -> list[Path]:
        """The dataset files the records read: the sample cache stores their sizes and
        modification times when it is built and rebuilds when they change (``[]`` for
        generated data)."""
        ...

    def records(self) -> list[str]:
        """Sorted names of the units that load independently (a file, a log, a scene)."""
        ...

    def load(self, record: str) -> Iterator[Scenario | tuple[str, str]]:
        """The scenarios of one record; ``(name, reason)`` for a part that cannot be read."""
        ...

    def splits(self) -> dict[str, list[str]] | None:
        """Log ids of the dataset's own ``train``/``val``/``test`` splits, or None to split the
        logs at random."""
        ...
