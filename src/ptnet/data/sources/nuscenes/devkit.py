"""The nuscenes-devkit, imported lazily, and the dataset it opens: the table and map files, the
tables and prediction helper opened once per process, and the errors of reading them."""

from __future__ import annotations

import functools
import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from ptnet.data.sources.base import RecordError, install_hint

TABLES = (
    "category",
    "attribute",
    "visibility",
    "instance",
    "sensor",
    "calibrated_sensor",
    "ego_pose",
    "log",
    "scene",
    "sample",
    "sample_data",
    "sample_annotation",
    "map",
)
"""The tables :class:`nuscenes.nuscenes.NuScenes` loads from ``<root>/<version>/``."""

PREDICTION_SCENES = Path("maps", "prediction", "prediction_scenes.json")
MAP_FOLDER = Path("maps", "expansion")


def import_devkit() -> SimpleNamespace:
    """The nuscenes-devkit parts the converter uses (imported on first call).

    Raises:
        ImportError: the devkit (or one of its dependencies) is not installed; the message says
            how to install it.
    """
    try:
        from nuscenes.eval.prediction.splits import get_prediction_challenge_split
        from nuscenes.map_expansion.arcline_path_utils import discretize_lane
        from nuscenes.map_expansion.map_api import NuScenesMap
        from nuscenes.nuscenes import NuScenes
        from nuscenes.prediction import PredictHelper
        from shapely.geometry import LineString
    except ImportError as error:
        raise ImportError(
            f"the nuScenes converter needs nuscenes-devkit ({error}); {install_hint('nuscenes')}"
        ) from error
    return SimpleNamespace(
        NuScenes=NuScenes,
        PredictHelper=PredictHelper,
        NuScenesMap=NuScenesMap,
        discretize_lane=discretize_lane,
        get_prediction_challenge_split=get_prediction_challenge_split,
        LineString=LineString,
    )


@contextmanager
def reading(table: str) -> Iterator[None]:
    """Turn a missing or malformed field met while reading ``table`` into a :class:`RecordError`
    naming the table."""
    try:
        yield
    except KeyError as error:
        raise RecordError(f"{table}: missing field or unknown token {error}") from error
    except (TypeError, ValueError, IndexError) as error:
        raise RecordError(f"{table}: malformed record ({type(error).__name__}: {error})") from error


@functools.lru_cache(maxsize=1)
def open_dataset(root: str, version: str) -> tuple[Any, Any]:
    """``(NuScenes, PredictHelper)`` of the tables in ``root/version``.

    Raises:
        RecordError: the devkit cannot load the tables; the message names the first table
            file that is no valid JSON, where one is.
    """
    devkit = import_devkit()
    try:
        nusc = devkit.NuScenes(version=version, dataroot=root, verbose=False)
    except Exception as error:  # the devkit's errors do not say which table is broken
        raise RecordError(_table_problem(Path(root, version), error)) from error
    return nusc, devkit.PredictHelper(nusc)


def _table_problem(tables: Path, error: Exception) -> str:
    """Why the devkit could not load the tables in ``tables``: the first table file that is no
    valid JSON, else the devkit's own ``error``."""
    for table in TABLES:
        path = tables / f"{table}.json"
        try:
            json.loads(path.read_text())
        except (OSError, ValueError) as problem:
            return f"{path}: unreadable ({type(problem).__name__}: {problem})"
    return f"{tables}: the devkit cannot load the tables ({type(error).__name__}: {error})"
