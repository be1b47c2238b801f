"""The nuScenes prediction challenge's splits: which scenes each split holds and which instances
of which samples the challenge scores, read from the split file and the tables."""

from __future__ import annotations

import functools
import json
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from ptnet.data.sources.nuscenes.devkit import import_devkit

log = logging.getLogger(__name__)

CHALLENGE_SPLITS = ("mini_train", "mini_val", "train", "train_val", "val")
"""Split names :func:`nuscenes.eval.prediction.splits.get_prediction_challenge_split` accepts."""

DEFAULT_SPLITS: Mapping[str, str] = MappingProxyType(
    {"train": "train", "val": "train_val", "test": "val"}
)
"""Our split -> challenge split: the challenge is scored on the nuScenes test set, whose
annotations are not public, so its "val" split tests and "train_val" (the first 200 train
scenes, which the challenge holds out of "train") validates."""


@dataclass(frozen=True)
class ChallengeIndex:
    """The configured challenge splits, by scene.

    Attributes:
        scenes: our split -> sorted scene names.
        samples: scene name -> challenge sample token -> instance tokens to predict.
    """

    scenes: dict[str, list[str]]
    samples: dict[str, dict[str, frozenset[str]]]


def _read_column(path: Path, key: str, value: str) -> dict[str, Any]:
    """``record[key] -> record[value]`` over the records of the JSON table at ``path``."""
    try:
        return {r[key]: r[value] for r in json.loads(path.read_text())}
    except (OSError, ValueError) as error:
        raise ValueError(f"{path}: cannot read the table ({error})") from error
    except (KeyError, TypeError) as error:
        raise ValueError(f"{path}: a record lacks the field {error}") from error


@functools.lru_cache(maxsize=4)
def challenge_index(root: str, version: str, splits: tuple[tuple[str, str], ...]) -> ChallengeIndex:
    """Scenes and challenge samples of ``splits`` (our split, challenge split) from the split
    file and the ``sample`` and ``scene`` tables (read directly: no full table load)."""
    devkit = import_devkit()
    tables = Path(root, version)
    scene_names = _read_column(tables / "scene.json", "token", "name")
    sample_scene = {
        sample: scene_names.get(scene)
        for sample, scene in _read_column(tables / "sample.json", "token", "scene_token").items()
    }
    scenes: dict[str, list[str]] = {}
    samples: dict[str, dict[str, set[str]]] = {}
    owner: dict[str, str] = {}
    for ours, challenge in splits:
        unknown = 0
        found: set[str] = set()
        for token in devkit.get_prediction_challenge_split(challenge, dataroot=root):
            instance, _, sample = token.partition("_")
            scene = sample_scene.get(sample)
            if scene is None:
                unknown += 1
                continue
            if owner.setdefault(scene, ours) != ours:
                raise ValueError(f"splits: scene {scene} is in both {owner[scene]!r} and {ours!r}")
            found.add(scene)
            samples.setdefault(scene, {}).setdefault(sample, set()).add(instance)
        if unknown:
            log.warning(
                "nuScenes: %d challenge tokens of split %r name samples missing from %s",
                unknown,
                challenge,
                tables / "sample.json",
            )
        scenes[ours] = sorted(found)
    return ChallengeIndex(
        scenes,
        {s: {t: frozenset(i) for t, i in by.items()} for s, by in samples.items()},
    )
