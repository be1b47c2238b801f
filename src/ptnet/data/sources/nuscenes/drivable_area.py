"""The off-road check of the nuScenes prediction challenge on the maps' drivable area."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ptnet.data.sources.nuscenes.devkit import import_devkit, open_dataset


@functools.lru_cache(maxsize=4)
def _drivable_area_mask(root: str, location: str) -> np.ndarray:
    """The drivable area of ``root/maps/expansion/<location>.json`` as the challenge's
    ``OffRoadRate`` rasterises it: the whole map at 10 pixels per metre, row = y, column = x
    (``[H, W]``; 0.3 to 1.2 GB for each of the four real maps, all kept once loaded)."""
    devkit = import_devkit()
    nmap = devkit.NuScenesMap(dataroot=root, map_name=location)
    return nmap.get_map_mask(None, 0, ["drivable_area"], None)[0]


class NuScenesDrivableArea:
    """Which predicted trajectories leave the drivable area, by the nuScenes prediction
    challenge's ``OffRoadRate``: a mode is fitted with the devkit's cubic spline
    (``OffRoadRate.interpolate_path``, 200 points), and it is off road when a point falls
    outside the map or on a pixel of :func:`_drivable_area_mask` that is not drivable.

    Args:
        root: dataset root.
        version: table folder (the scene of a sample names its map's location).
    """

    pixels_per_metre = 10
    spline_points = 200

    def __init__(self, root: str | Path, version: str):
        self.root = str(root)
        self.version = version

    def location(self, scene_id: str) -> str:
        """The map location of a scenario id ``"<scene name>-<sample token>"``."""
        _, helper = open_dataset(self.root, self.version)
        sample = scene_id.rsplit("-", 1)[-1]
        try:
            return helper.get_map_name_from_sample_token(sample)
        except KeyError as error:
            raise ValueError(
                f"scenario {scene_id!r}: sample {sample!r} is not in the tables at "
                f"{Path(self.root, self.version)}"
            ) from error

    def off_road(
        self, scene_ids: Sequence[str], trajectories: np.ndarray, evaluated: np.ndarray
    ) -> np.ndarray:
        """``[B, M]`` bool, True for evaluated modes not entirely on the drivable area.

        Args:
            scene_ids: ``B`` scenario ids, one per actor.
            trajectories: ``[B, M, T, 2]`` metres, predicted positions in the map frame.
            evaluated: ``[B, M]`` bool, the modes to check (the others are False).
        """
        from nuscenes.eval.prediction.metrics import OffRoadRate

        if trajectories.ndim != 4 or trajectories.shape[:2] != evaluated.shape:
            raise ValueError(
                f"trajectories [B, M, T, 2] and evaluated [B, M] disagree: "
                f"{trajectories.shape} and {evaluated.shape}"
            )
        result = np.zeros(evaluated.shape, dtype=bool)
        for actor, scene_id in enumerate(scene_ids):
            mask = _drivable_area_mask(self.root, self.location(scene_id))
            rows, cols = mask.shape
            for mode in np.flatnonzero(evaluated[actor]):
                x, y = OffRoadRate.interpolate_path(trajectories[actor, mode], self.spline_points)
                row = (y * self.pixels_per_metre).astype("int")
                col = (x * self.pixels_per_metre).astype("int")
                outside = (row < 0) | (row >= rows) | (col < 0) | (col >= cols)
                result[actor, mode] = bool(outside.any()) or not bool(mask[row, col].all())
        return result
