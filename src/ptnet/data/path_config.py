"""What goal-path generation (:mod:`ptnet.data.goal_paths`) is configured with and returns: its
settings, one actor's goal path, and the counts it adds to the preprocessing summary."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PathConfig:
    """How goal paths are generated (metres, radians, seconds, m/s^2).

    Attributes:
        search_radius: metres; the lanes whose area (:mod:`ptnet.data.lane_areas`) holds the
            actor or lies within this of it start paths: a vehicle anywhere in a wide lane is
            in it, and one straddling two lanes is in both. 0.25 m past a 3.5 m lane's edge is
            2 m from its centreline, the paper's r, so narrow lanes keep the paper's search.
        max_heading_difference: a start lane's direction at the actor's projection must agree
            with the actor's heading within this angle.
        behind: every path starts this far behind the actor.
        length: every path reaches this far ahead of the actor (straight extension past the map).
        spacing: distance between consecutive path points.
        max_paths: the most paths per actor, the map-free path included.
        reach_accel: the actor's reach over the horizon is ``v0 T + reach_accel T^2 / 2``;
            paths branch at every junction within reach (+ ``reach_margin``), and follow the
            straightest successor beyond it.
        reach_margin: extra length past the reach; at least the pure-pursuit lookahead.
        min_reach: branching covers at least this distance ahead.
        lane_changes: add the lane-change paths into same-direction neighbour lanes.
        lane_change_duration: seconds of travel (at the current speed) of the lateral
            transition of a lane-change path, within ``lane_change_length``.
        lane_change_length: ``(shortest, longest)`` transition length, metres.
        exit_lane_changes: add the junction-exit lane changes (module docstring; off by
            default).
        map_free_max_curvature: cap on the map-free arc's curvature, 1/m.
        map_free_max_turn: the map-free arc turns at most this much, radians, then runs
            straight.
        entry_reach: metres; an actor without a start lane (leaving a driveway or a parking
            area, cutting across a ring, between lanes) gets entry paths into the lanes its
            line ahead (the map-free path's) reaches within this distance; 0 disables them.
        entry_max_heading: radians; an entry lane's direction where the line reaches it must
            agree with the actor's heading within this angle (a little over a right angle: a
            car leaving a driveway at right angles to the road turns into either direction).
        decoder_max_accel: the decoder's largest commanded acceleration, m/s^2 (8, the bound
            ``max_accel`` of ``conf/model/ptnet.yaml``); a map path whose lane graph ends
            within ``v0 T + decoder_max_accel T^2 / 2`` is counted in
            :attr:`PathCounts.map_edge_paths`. Changes no path.
    """

    search_radius: float = 0.25
    max_heading_difference: float = 0.8
    behind: float = 5.0
    length: float = 160.0
    spacing: float = 1.0
    max_paths: int = 10
    reach_accel: float = 2.0
    reach_margin: float = 10.0
    min_reach: float = 30.0
    lane_changes: bool = True
    lane_change_duration: float = 4.0
    lane_change_length: tuple[float, float] = (20.0, 60.0)
    exit_lane_changes: bool = False
    map_free_max_curvature: float = 0.1
    map_free_max_turn: float = np.pi / 2
    entry_reach: float = 30.0
    entry_max_heading: float = 1.9
    decoder_max_accel: float = 8.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "lane_change_length", tuple(self.lane_change_length))
        positive = ("search_radius", "behind", "length", "spacing", "reach_margin")
        for name in (*positive, "lane_change_duration", "map_free_max_turn"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.max_paths < 1:
            raise ValueError(f"max_paths must be >= 1, got {self.max_paths}")
        shortest, longest = self.lane_change_length
        if not 0 < shortest <= longest:
            raise ValueError(
                "lane_change_length must be (shortest, longest) with "
                f"0 < shortest <= longest, got {self.lane_change_length}"
            )
        if not 0 < self.entry_max_heading <= np.pi:
            raise ValueError(f"entry_max_heading must be in (0, pi], got {self.entry_max_heading}")
        for name in ("map_free_max_curvature", "decoder_max_accel", "entry_reach"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @property
    def num_points(self) -> int:
        return len(self.stations)

    @property
    def stations(self) -> np.ndarray:
        """Arc lengths ``[P]`` of the path points relative to the actor's projection (metres)."""
        count = int(round((self.behind + self.length) / self.spacing)) + 1
        return -self.behind + self.spacing * np.arange(count)


@dataclass(frozen=True)
class GoalPath:
    """One goal path of an actor, in world coordinates.

    Attributes:
        points: ``[P, 2]`` resampled path, metres.
        lane_ids: the lane sequence (empty for the map-free path; for a lane-change path the
            sequence it changes into).
        is_map_free: True for the map-free path.
        is_lane_change: True for a lane-change path.
        start_along: arc length (metres) of the actor's projection onto the first lane of
            ``lane_ids`` (0 for the map-free path; for an entry path, onto the lane's tangent
            where the actor's line ahead reaches it).
        is_entry: True for an entry path (from the actor's line ahead into a lane it reaches).
        is_exit_change: True for a junction-exit lane change (also ``is_lane_change``).
    """

    points: np.ndarray
    lane_ids: tuple[str, ...]
    is_map_free: bool
    is_lane_change: bool = False
    start_along: float = 0.0
    is_entry: bool = False
    is_exit_change: bool = False


@dataclass
class PathCounts:
    """What path generation did for one or more actors (added into the preprocessing summary).

    ``entry_paths`` counts the kept entry paths (of actors without a start lane, into the lanes
    their line ahead reaches); ``exit_change_paths`` the kept lane changes at junction exits
    (among ``lane_change_paths``); ``actors_without_lane`` the actors left with the map-free path
    alone. ``map_edge_paths`` counts the kept map paths (lane, lane-change, entry) whose lane graph
    ends (last lane without a successor) within the actor's reach at the decoder's largest
    acceleration, ``v0 T + decoder_max_accel T^2 / 2``: a fast actor can drive past the map's
    edge there, onto the path's straight extension (to ``length``, then the decoder's ray).
    """

    map_paths: int = 0
    lane_change_paths: int = 0
    entry_paths: int = 0
    exit_change_paths: int = 0
    capped_paths: int = 0
    degenerate_paths: int = 0
    actors_without_lane: int = 0
    map_edge_paths: int = 0

    def add(self, other: PathCounts) -> None:
        for name in vars(self):
            setattr(self, name, getattr(self, name) + getattr(other, name))
