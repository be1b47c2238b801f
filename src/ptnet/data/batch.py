"""The batch contract between the data pipeline and every net."""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
from torch import Tensor

from ptnet.contracts.goal_frame import GoalFrame
from ptnet.contracts.leader import LeaderState

SCENE_FIELDS = (
    "neighbours",
    "neighbour_valid",
    "neighbour_type",
    "lane_pieces",
    "lane_piece_valid",
)
"""The optional :class:`Batch` fields of the scene context (``data.samples.scene``)."""

GOAL_FIELDS = (
    "goal_paths",
    "goal_features",
    "goal_mask",
    "goal_match",
    "goal_is_map_free",
    "goal_lane_width",
    "goal_normals",
    "goal_stations",
    "goal_start_offset",
    "leader_gap",
    "leader_speed",
    "leader_accel",
    "leader_present",
    "edge_features",
)
"""The :class:`Batch` fields with one entry per goal slot (``[B, G, ...]``)."""


@dataclass
class Batch:
    """A batch of B actor samples in their actor frames (x forward, y left; metres, radians).

    The three ``*_features`` fields are net inputs scaled to order one (lengths in 10 m, see
    :data:`ptnet.data.features.FEATURE_SCALE`); every other field is in physical units.

    Attributes:
        history: ``[B, H+1, 2]`` past positions, the last one is the origin.
        actor_features: ``[B, F_a]`` speed, acceleration, yaw rate, past positions, past speeds.
        current_speed: ``[B]`` m/s.
        current_accel: ``[B]`` m/s^2 (finite difference of past speeds).
        future: ``[B, T, 2]`` ground-truth future positions.
        future_exact: ``[B, T, 2]`` the same in float64, which the displacement metrics score
            (as the benchmarks' official code does).
        future_heading: ``[B, T]`` ground-truth headings.
        future_speed: ``[B, T]`` ground-truth speeds.
        goal_paths: ``[B, G, P, 2]`` goal paths (zeros where padded).
        goal_features: ``[B, G, F_g]`` goal-node features.
        goal_mask: ``[B, G]`` True for real goals.
        goal_match: ``[B, G]`` True for the goals the future matches (the labels).
        goal_is_map_free: ``[B, G]`` True for the map-free path.
        goal_lane_width: ``[B, G]`` float32 metres, the mean width of each map path's lanes over
            the actor's reach (for a lane-change path, of the lanes it changes into; see
            :func:`ptnet.data.samples.goals.lane_width`);
            ``data.samples.default_lane_width`` where the map gives none, for the map-free path
            and for padding.
        goal_normals: ``[B, G, P, 2]`` unit left normals of the goal paths' points (zero where
            padded), goal_stations: ``[B, G, P]`` their arc length from the actor's projection
            (metres), goal_start_offset: ``[B, G]`` the actor's signed offset from each path
            (metres, left +): the paths' :class:`~ptnet.contracts.goal_frame.GoalFrame`.
        leader_gap / leader_speed / leader_accel / leader_present: ``[B, G]`` the nearest other
            actor ahead on each goal path at the current step
            (:func:`ptnet.data.samples.interaction.leaders_on_paths`): the gap along the path
            (float32 metres), its speed and acceleration along the path (float32 m/s, m/s^2),
            present (bool); the :class:`~ptnet.contracts.leader.LeaderState`
            :attr:`leader`. Where there is none (padding too, and every path without
            ``data.samples.interaction``): gap ``data.samples.leader_reach``, speed and
            acceleration 0, not present.
        edge_features: ``[B, G, T, 2]`` zero-jerk rollout in each path's frame (along, cross).
        origin: ``[B, 2]`` actor position in the world frame (float64).
        yaw: ``[B]`` actor heading in the world frame (float64).
        scene: ``[B]`` index of the scenario each sample comes from.
        population: ``[B]`` int8, the evaluated population the actor belongs to
            (:mod:`ptnet.data.samples.population`: 1 primary, 2 secondary only, 0 none).
        fallback: ``[B]`` int8, why the model may not serve the actor (an index into
            :data:`~ptnet.contracts.fallback.FALLBACK_REASONS`, 0: it does).
        has_future: ``[B]`` bool, the ground-truth fields hold a recorded future.
        neighbours / neighbour_valid / neighbour_type / lane_pieces / lane_piece_valid: the
            scene context (:func:`ptnet.data.samples.scene.scene_context`, in the actor's frame):
            ``[B, N, H+1, 5]`` the other actors' histories (x, y, heading, velocity x, y),
            ``[B, N, H+1]`` their usable steps, ``[B, N]`` int8 their types, ``[B, L, S, 2]`` the
            lane pieces near the actor and ``[B, L]`` which are real; None without
            ``data.samples.scene.enabled``.
    """

    history: Tensor
    actor_features: Tensor
    current_speed: Tensor
    current_accel: Tensor
    future: Tensor
    future_exact: Tensor
    future_heading: Tensor
    future_speed: Tensor
    goal_paths: Tensor
    goal_features: Tensor
    goal_mask: Tensor
    goal_match: Tensor
    goal_is_map_free: Tensor
    goal_lane_width: Tensor
    goal_normals: Tensor
    goal_stations: Tensor
    goal_start_offset: Tensor
    leader_gap: Tensor
    leader_speed: Tensor
    leader_accel: Tensor
    leader_present: Tensor
    edge_features: Tensor
    origin: Tensor
    yaw: Tensor
    scene: Tensor
    population: Tensor
    fallback: Tensor
    has_future: Tensor
    neighbours: Tensor | None = None
    neighbour_valid: Tensor | None = None
    neighbour_type: Tensor | None = None
    lane_pieces: Tensor | None = None
    lane_piece_valid: Tensor | None = None

    @classmethod
    def from_tensors(cls, tensors: dict[str, Tensor], index: Tensor | slice) -> Batch:
        """The samples ``index`` (a slice, or ``[K]`` indices or a ``[N]`` mask) of stacked
        per-sample ``tensors`` (one indexing op a field; the scene fields None where
        ``tensors`` holds none). Indices are gathered with ``index_select``, which releases the
        GIL, so a batch drawn on a background thread from memory-mapped samples
        (:mod:`ptnet.data.prefetch`) takes its page faults beside the step, not inside it."""
        if isinstance(index, Tensor) and index.dtype == torch.bool:
            index = index.nonzero().squeeze(-1)
        names = [f.name for f in fields(cls) if f.name not in SCENE_FIELDS or f.name in tensors]
        if isinstance(index, Tensor):
            return cls(**{name: tensors[name].index_select(0, index) for name in names})
        return cls(**{name: tensors[name][index] for name in names})

    def trim_goals(self) -> Batch:
        """Drop the goal slots no actor of the batch uses (real goals are packed first)."""
        used = max(int(self.goal_mask.sum(1).max()), 1)
        if used == self.goal_mask.shape[1]:
            return self
        trimmed = {name: getattr(self, name)[:, :used] for name in GOAL_FIELDS}
        return Batch(**{f.name: trimmed.get(f.name, getattr(self, f.name)) for f in fields(self)})

    def select(self, rows: Tensor) -> Batch:
        """The actors at ``rows`` (``[B]`` bool or ``[K]`` indices) of this batch."""
        return self._map(lambda value: value[rows])

    def to(self, device: torch.device | str) -> Batch:
        return self._map(lambda value: value.to(device))

    def _map(self, function) -> Batch:
        """This batch with ``function`` applied to every field that is not None."""
        return Batch(
            **{
                f.name: None if (value := getattr(self, f.name)) is None else function(value)
                for f in fields(self)
            }
        )

    def __len__(self) -> int:
        return len(self.history)

    @property
    def goal_frame(self) -> GoalFrame:
        """The goal paths' :class:`~ptnet.contracts.goal_frame.GoalFrame` (``[B, G, ...]``)."""
        return GoalFrame(self.goal_normals, self.goal_stations, self.goal_start_offset)

    @property
    def leader(self) -> LeaderState:
        """The goal paths' leaders (``[B, G]`` each; the ``leader_*`` fields)."""
        return LeaderState(
            self.leader_gap, self.leader_speed, self.leader_accel, self.leader_present
        )

    @property
    def start_position(self) -> Tensor:
        """``[B, 2]`` the actor's current position in its own frame (the origin)."""
        return torch.zeros_like(self.history[:, -1])

    @property
    def start_heading(self) -> Tensor:
        """``[B]`` the actor's current heading in its own frame (zero)."""
        return torch.zeros_like(self.current_speed)
