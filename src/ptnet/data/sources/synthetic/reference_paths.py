"""The synthetic vehicles' reference paths as arrays for the vectorised simulation.

:func:`resample_paths` resamples every route each :data:`PATH_SPACING` metres into one
flattened array per quantity (:class:`Paths`): position, heading, curvature, the preview speed
profile (speed limit times the driver's factor, capped at ``sqrt(a_lat_comfort / curvature)``
and lowered ahead of slow stretches so that they are reached at a comfortable deceleration) and
the driver's corner-cutting offset towards the inside of turns (the driver's amount times the
path curvature averaged over :data:`CORNER_SMOOTHING` metres, full at
``corner_cut_curvature``). :class:`PathSampler` interpolates them at per-vehicle arc lengths
and projects points onto the paths.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.drivers import Drivers
from ptnet.data.sources.synthetic.routes import Route

PATH_SPACING = 1.0
"""Reference paths are resampled every metre, so arc length in metres is a fractional index."""

CORNER_SMOOTHING = 15.0
"""Metres of path (Hann window) over which the curvature behind the corner-cutting offset is
averaged, so the offset builds up before a turn and fades after it."""

PROFILE_DECELERATION = 0.8
"""Slow stretches ahead are planned for at this fraction of the comfortable deceleration."""


@dataclass(frozen=True)
class Paths:
    """Reference paths of ``M`` vehicles resampled every :data:`PATH_SPACING`, flattened to
    ``[M * K]`` (row m at ``m * K``) for gathers.

    Attributes:
        x, y: metres. heading: radians (unwrapped along each path). curvature: 1/m.
        speed: preview speed profile, m/s.
        cut: corner-cutting offset of the driver (+ left, towards the inside of left turns),
            metres. cut_slope: its derivative along the path.
        width: K. end: ``[M]`` usable arc length, metres.
    """

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    speed: np.ndarray
    cut: np.ndarray
    cut_slope: np.ndarray
    width: int
    end: np.ndarray


def resample_paths(
    routes: list[Route], drivers: Drivers, corner_cut: np.ndarray, config: SyntheticTownConfig
) -> Paths:
    """Uniformly resample ``routes`` and compute headings, curvature, the speed profile and
    the corner-cutting offset (``corner_cut`` ``[M, 2]`` metres per driver, left and right)."""
    lengths = np.array([route.length for route in routes])
    width = int(np.ceil(lengths.max() / PATH_SPACING)) + 8
    arcs = np.arange(width) * PATH_SPACING
    xs, ys, limits = (np.empty((len(routes), width)) for _ in range(3))
    for m, route in enumerate(routes):
        cumulative = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(route.points, axis=0), axis=1))]
        )
        tangent = route.points[-1] - route.points[-2]
        tangent /= np.linalg.norm(tangent)
        beyond = np.maximum(arcs - cumulative[-1], 0.0)
        xs[m] = np.interp(arcs, cumulative, route.points[:, 0]) + beyond * tangent[0]
        ys[m] = np.interp(arcs, cumulative, route.points[:, 1]) + beyond * tangent[1]
        limits[m] = np.interp(arcs, cumulative, route.speed_limit)
    heading = np.unwrap(np.arctan2(np.gradient(ys, axis=1), np.gradient(xs, axis=1)), axis=1)
    curvature = np.gradient(heading, PATH_SPACING, axis=1)
    padded = np.pad(curvature, ((0, 0), (1, 1)), mode="edge")
    curvature = (padded[:, :-2] + padded[:, 1:-1] + padded[:, 2:]) / 3.0
    window = np.lib.stride_tricks.sliding_window_view(
        np.pad(np.abs(curvature), ((0, 0), (3, 3)), mode="edge"), 7, axis=1
    )
    curve_speed = np.sqrt(
        drivers.lateral_acceleration_comfort[:, None] / np.maximum(window.max(axis=2), 1e-6)
    )
    target = np.minimum(drivers.desired_speed_factor[:, None] * limits, curve_speed)
    decel = PROFILE_DECELERATION * drivers.comfortable_deceleration[:, None]
    reach = np.minimum.accumulate((target**2 + 2.0 * decel * arcs)[:, ::-1], axis=1)[:, ::-1]
    speed = np.sqrt(np.maximum(reach - 2.0 * decel * arcs, 0.0))
    cut = _corner_cut(curvature, corner_cut, config)
    return Paths(
        x=xs.ravel(),
        y=ys.ravel(),
        heading=heading.ravel(),
        curvature=curvature.ravel(),
        speed=speed.ravel(),
        cut=cut.ravel(),
        cut_slope=np.gradient(cut, PATH_SPACING, axis=1).ravel(),
        width=width,
        end=lengths,
    )


def _corner_cut(
    curvature: np.ndarray, corner_cut: np.ndarray, config: SyntheticTownConfig
) -> np.ndarray:
    """``[M, K]`` lateral offset (metres, + left) towards the inside of the turns of paths with
    ``curvature`` ``[M, K]`` (1/m): each driver's cut ``corner_cut`` ``[M, 2]`` (metres, left
    and right turns) times the curvature averaged over :data:`CORNER_SMOOTHING` metres,
    relative to ``config.corner_cut_curvature`` (full cut at and above it)."""
    taps = np.hanning(int(CORNER_SMOOTHING / PATH_SPACING) + 2)[1:-1]
    taps /= taps.sum()
    half = len(taps) // 2
    padded = np.pad(curvature, ((0, 0), (half, len(taps) - 1 - half)), mode="edge")
    window = np.lib.stride_tricks.sliding_window_view(padded, len(taps), axis=1)
    smooth = window @ taps
    share = np.clip(smooth / config.corner_cut_curvature, -1.0, 1.0)
    return np.where(share > 0.0, corner_cut[:, :1], corner_cut[:, 1:]) * share


class PathSampler:
    """Linear interpolation of flattened path arrays at per-vehicle arc lengths."""

    def __init__(self, paths: Paths) -> None:
        self.paths = paths
        self.base = np.arange(len(paths.end)) * paths.width
        self.top = (paths.width - 1) * PATH_SPACING - 1e-6

    def locate(
        self, arc: np.ndarray, rows: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Flat index and fraction of ``arc`` (metres) on path ``rows`` (all when None)."""
        position = np.clip(arc, 0.0, self.top) / PATH_SPACING
        whole = np.floor(position)
        base = self.base if rows is None else self.base[rows]
        return base + whole.astype(np.int64), position - whole

    @staticmethod
    def at(values: np.ndarray, where: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """``values`` (flattened ``[M * K]``) interpolated at ``where`` from :meth:`locate`."""
        index, fraction = where
        return values[index] + fraction * (values[index + 1] - values[index])

    def project(
        self,
        px: np.ndarray,
        py: np.ndarray,
        arc: np.ndarray,
        rows: np.ndarray | None = None,
        iterations: int = 2,
    ) -> np.ndarray:
        """Arc length of the foot of points ``(px, py)`` near ``arc`` on path ``rows``."""
        for _ in range(iterations):
            where = self.locate(arc, rows)
            heading = self.at(self.paths.heading, where)
            dx = px - self.at(self.paths.x, where)
            dy = py - self.at(self.paths.y, where)
            arc = np.clip(arc + dx * np.cos(heading) + dy * np.sin(heading), 0.0, self.top)
        return arc
