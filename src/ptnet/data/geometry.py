"""Polyline geometry in numpy: arc length, resampling, projection, frame changes.

All lengths are metres, angles radians. Functions are vectorised over leading dimensions.
"""

from __future__ import annotations

import numpy as np

EPS = 1e-9


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap angles (radians) to [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def arc_length(polyline: np.ndarray) -> np.ndarray:
    """Cumulative arc length ``[P]`` of a polyline ``[P, 2]``, starting at 0."""
    steps = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def resample_polyline(polyline: np.ndarray, stations: np.ndarray) -> np.ndarray:
    """Points ``[S, 2]`` at arc lengths ``stations`` ``[S]`` along ``polyline`` ``[P, 2]``.

    Stations before 0 or past the end are extrapolated straight along the first or last
    segment, so a path can always be extended to a fixed length.
    """
    keep = np.concatenate([[True], np.linalg.norm(np.diff(polyline, axis=0), axis=1) > 1e-6])
    polyline = polyline[keep]
    s = arc_length(polyline)
    x = np.interp(stations, s, polyline[:, 0])
    y = np.interp(stations, s, polyline[:, 1])
    points = np.stack([x, y], axis=-1)
    start_dir = (polyline[1] - polyline[0]) / max(s[1], EPS)
    end_dir = (polyline[-1] - polyline[-2]) / max(s[-1] - s[-2], EPS)
    before = stations < 0
    after = stations > s[-1]
    points[before] = polyline[0] + stations[before, None] * start_dir
    points[after] = polyline[-1] + (stations[after, None] - s[-1]) * end_dir
    return points


def project_onto_polylines(
    points: np.ndarray, polylines: np.ndarray, num_points: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project points onto polylines, nearest segment wins.

    Args:
        points: ``[..., Q, 2]``.
        polylines: ``[..., P, 2]`` (same leading dims), P >= 2; zero-length segments are allowed.
        num_points: ``[...]`` integers in [2, P] (broadcast against the leading dims): each
            polyline is its first ``num_points`` points, the rest ignored, with the same result
            as for ``polylines[..., :num_points, :]``; None: all P.

    Returns:
        along ``[..., Q]`` (arc length of the projection, metres; the first and last segments
        are extended as rays, so it can be negative or exceed the length), cross ``[..., Q]``
        (signed distance, positive to the left of the direction of travel) and the tangent
        heading ``[..., Q]`` of the segment hit (radians).
    """
    a = polylines[..., :-1, :]
    d = polylines[..., 1:, :] - a
    seg_len2 = d[..., 0] ** 2 + d[..., 1] ** 2
    dx, dy = d[..., None, :, 0], d[..., None, :, 1]  # [..., 1, S]
    rx = points[..., :, None, 0] - a[..., None, :, 0]  # [..., Q, S]
    ry = points[..., :, None, 1] - a[..., None, :, 1]
    t = (rx * dx + ry * dy) / np.maximum(seg_len2, EPS)[..., None, :]
    segment = np.arange(d.shape[-2])
    last = segment[-1] if num_points is None else (np.asarray(num_points) - 2)[..., None, None]
    lower = np.where(segment == 0, -np.inf, 0.0)
    upper = np.where(segment == last, np.inf, 1.0)
    np.clip(t, lower, upper, out=t)
    rx -= t * dx
    ry -= t * dy
    distance = rx**2 + ry**2
    if num_points is not None:
        distance[np.broadcast_to(segment > last, distance.shape)] = np.inf
    best = np.argmin(distance, axis=-1)  # [..., Q]
    offset = np.stack(
        [np.take_along_axis(r, best[..., None], axis=-1)[..., 0] for r in (rx, ry)], axis=-1
    )
    seg_len = np.sqrt(seg_len2)
    start_s = np.cumsum(seg_len, axis=-1) - seg_len
    d_best = np.take_along_axis(d, best[..., None], axis=-2)  # [..., Q, 2]
    t_best = np.take_along_axis(t, best[..., None], axis=-1)[..., 0]
    len_best = np.take_along_axis(seg_len, best, axis=-1)
    along = np.take_along_axis(start_s, best, axis=-1) + t_best * len_best
    side = np.sign(d_best[..., 0] * offset[..., 1] - d_best[..., 1] * offset[..., 0])
    cross = side * np.linalg.norm(offset, axis=-1)
    heading = np.arctan2(d_best[..., 1], d_best[..., 0])
    return along, cross, heading


def to_frame(points: np.ndarray, origin: np.ndarray, yaw: float | np.ndarray) -> np.ndarray:
    """Express world points ``[..., 2]`` in the frame at ``origin`` ``[2]`` rotated by ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    rel = points - origin
    return np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], -1)


def from_frame(points: np.ndarray, origin: np.ndarray, yaw: float | np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_frame`: frame points ``[..., 2]`` back to world coordinates."""
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = points[..., 0], points[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], -1) + origin


def polyline_curvature(polyline: np.ndarray) -> np.ndarray:
    """Signed curvature ``[..., P]`` (1/m) at each vertex of ``[..., P, 2]`` polylines,
    from the heading change between neighbouring segments over their mean length."""
    d = np.diff(polyline, axis=-2)
    heading = np.arctan2(d[..., 1], d[..., 0])
    length = np.linalg.norm(d, axis=-1)
    turn = wrap_angle(np.diff(heading, axis=-1))
    kappa = turn / np.maximum(0.5 * (length[..., 1:] + length[..., :-1]), EPS)
    edge = np.zeros_like(kappa[..., :1])
    return np.concatenate([edge, kappa, edge], axis=-1)


def tangent_turn(
    start: np.ndarray, heading: float, point: np.ndarray, direction: float, spacing: float
) -> tuple[np.ndarray, float] | None:
    """A turn from the line through ``start`` ``[2]`` along ``heading`` onto the line through
    ``point`` ``[2]`` along ``direction`` (metres, radians): straight from ``start``, then the
    circular arc tangent to both lines whose tangent points lie halfway between ``start`` and
    the lines' crossing. Returns the points ``[K, 2]`` about ``spacing`` apart, from ``start``
    to the arc's end, and the arc's end as a distance from ``point`` along ``direction``; None
    where the lines are within 0.15 rad of parallel or cross behind ``start``."""
    turn = float(wrap_angle(direction - heading))
    if abs(np.sin(turn)) < np.sin(0.15):
        return None
    u = np.array([np.cos(heading), np.sin(heading)])
    v = np.array([np.cos(direction), np.sin(direction)])
    ahead, along = np.linalg.solve(np.stack([u, -v], axis=1), point - start)
    if ahead <= 0:
        return None
    tangent = 0.5 * ahead
    radius = tangent / np.tan(0.5 * abs(turn))
    begin = start + (ahead - tangent) * u
    side = np.sign(turn)
    centre = begin + side * radius * np.array([-u[1], u[0]])
    first = np.arctan2(*(begin - centre)[::-1])
    angles = first + side * np.linspace(
        0, abs(turn), max(2, int(np.ceil(radius * abs(turn) / spacing)) + 1)
    )
    arc = centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    count = max(2, int(np.ceil((ahead - tangent) / spacing)) + 1)
    line = start + np.linspace(0.0, ahead - tangent, count)[:, None] * u
    return np.concatenate([line, arc[1:]]), float(along + tangent)
