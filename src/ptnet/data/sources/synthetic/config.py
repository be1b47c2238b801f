"""The synthetic town generator's configuration: every knob in one frozen dataclass."""

from __future__ import annotations

from dataclasses import dataclass, fields
from numbers import Integral, Real
from types import UnionType
from typing import Any, Union, get_args, get_origin, get_type_hints

import numpy as np

Range = tuple[float, float]


@dataclass(frozen=True)
class SyntheticTownConfig:
    """Every knob of the synthetic town generator. Ranges ``(low, high)`` are drawn uniformly.

    Units: metres, seconds, radians, metres per second (squared); curvature in 1/m.
    """

    num_logs: int = 48
    log_duration: float = 30.0
    """Seconds of recorded driving per log (after warm-up)."""
    warmup: float = 5.0
    """Seconds simulated before recording starts."""
    vehicles_per_log: int = 24
    parked_per_log: int = 3
    """Stationary vehicles at the road side (they test the motion filter)."""
    history_steps: int = 20
    future_steps: int = 60
    dt: float = 0.1
    """Recording step, seconds."""
    sim_dt: float = 0.02
    """Simulation step, seconds; ``dt`` must be a whole multiple of it."""
    window_stride: float = 2.0
    """Seconds between the starts of consecutive windows of a log."""
    towns: int = 8
    """Distinct road networks; log ``l`` uses town ``l % towns``."""

    grid_x: int = 4
    grid_y: int = 4
    """Intersections along x and y."""
    block_size: Range = (40.0, 120.0)
    """Spacing between adjacent intersection centres (widened where the boxes need it)."""
    lane_width: float = 3.5
    two_lane_probability: float = 0.4
    """Chance that a street has two lanes per direction instead of one."""
    speed_limit: Range = (11.0, 17.0)
    """Per-street speed limit, m/s."""
    centerline_spacing: float = 1.5
    connector_spacing: float = 1.0
    curve_probability: float = 0.35
    curve_min_length: float = 40.0
    """Roads shorter than this stay straight."""
    curve_max_curvature: float = 0.02
    """Peak curvature of a curved road is drawn in [0.4, 1] times this."""
    curve_max_offset: float = 8.0
    """Largest lateral excursion of a curved road from its grid line."""
    right_turn_radius: Range = (6.0, 9.0)
    left_turn_radius: Range = (12.0, 18.0)
    stop_sign_probability: float = 0.35
    """Chance that an intersection is an all-way stop (each town gets at least one)."""

    desired_speed_factor: Range = (0.85, 1.15)
    """Desired speed relative to the speed limit."""
    time_headway: Range = (1.0, 2.0)
    min_gap: Range = (1.5, 3.0)
    max_acceleration: Range = (1.2, 2.5)
    comfortable_deceleration: Range = (1.5, 3.0)
    lateral_acceleration_comfort: Range = (2.0, 3.0)
    """Curve speed: sqrt(this / curvature)."""
    stop_wait: Range = (1.0, 2.0)
    """Seconds standing at a stop line before going."""
    wheelbase: Range = (2.7, 3.0)
    overhang: Range = (0.7, 1.0)
    """Front and rear overhang beyond the axles (each drawn separately)."""
    max_steering_angle: float = 0.55
    max_steering_rate: float = 0.8
    """Radians per second."""
    max_lateral_acceleration: float = 6.0
    """Speed-dependent steering limit: curvature <= this / speed^2 (tyre grip)."""
    acceleration_limits: Range = (-7.0, 3.5)
    stanley_gain: float = 1.5
    """Cross-track gain of the rear-axle lane-keeping steering law, 1/s."""
    corner_cut_left: Range = (0.4, 1.0)
    corner_cut_right: Range = (0.15, 0.55)
    """Per-driver offset (metres) towards the inside of left / right turns at full cut; from
    ``python -m ptnet.tasks.calibrate``: real offsets in left / right turns lie +0.63 / -0.31 m from
    the straight-lane mean (+0.35 m); the town reaches about 0.85 of the drawn amount (the
    15 m curvature average is below full at the ends of a turn)."""
    corner_cut_curvature: float = 0.05
    """Path curvature (1/m, averaged over 15 m) at and above which the cut is full (below, in
    proportion); the town's turns have |k| of 0.055 to 0.17."""
    lane_drift_std: Range = (0.15, 0.45)
    """Per-driver standard deviation of the slow lateral drift within the lane, metres; from
    ``python -m ptnet.tasks.calibrate``: real within-vehicle offset std 0.25 m (p10 0.04, p90 0.53,
    tracker noise included), measured within runs on one lane."""
    lane_drift_time: Range = (2.0, 6.0)
    """Per-driver time constant of the drift, seconds: real runs on one lane last 2 to 5 s
    and still show the 0.25 m above (longer constants leave the town well below it)."""
    max_lane_offset: float = 1.2
    """Corner cut plus drift stay within this distance (metres) of the path (real left turns:
    p90 1.84 m left of the lane centre)."""

    straight_weight: float = 2.0
    """At a junction, going straight is this many times as likely as each available turn."""
    lane_change_length: Range = (30.0, 50.0)
    """Length of the lateral transition of a lane change (scaled with speed within this)."""
    off_map_probability: float = 0.15
    """Chance that a vehicle leaves the lane graph during the log and stops there."""
    off_map_after: Range = (20.0, 200.0)
    """Metres driven on the route before looking for a place to leave the map."""
    driveway_fraction: float = 0.5
    """Of the vehicles leaving the map: share turning into a driveway (others pull over)."""
    pull_over_offset: Range = (2.8, 3.4)
    """Lateral offset right of the lane centre of pulled-over and parked vehicles."""
    driveway_radius: Range = (5.5, 8.0)
    halt_probability: float = 0.0
    """Chance that a driven vehicle halts in its lane during the log (double-parked, loading,
    waiting) and stands there for ``halt_duration`` while the traffic behind it queues; 0 keeps
    the town as it was. ``python -m ptnet.tasks.calibrate`` measures what real recordings show."""
    halt_after: Range = (0.0, 150.0)
    """Metres driven on the route before the halt (moved past junctions and stop lines)."""
    halt_duration: Range = (10.0, 60.0)
    """Seconds a halted vehicle stands before driving on."""

    position_noise: Range = (0.1, 0.2)
    """Standard deviation of the AR(1) history position noise, per vehicle."""
    heading_noise: float = 0.02
    velocity_noise: float = 0.2
    noise_correlation: float = 0.9
    """AR(1) coefficient of the history noise between recording steps."""
    parked_noise_scale: float = 0.1
    """Parked vehicles get this fraction of the noise."""

    def __post_init__(self) -> None:
        hints = get_type_hints(type(self))
        for item in fields(self):
            value = getattr(self, item.name)
            check_scalar_type(item.name, value, hints[item.name])
            if item.type == "Range":
                low, high = (float(v) for v in value)
                if not low <= high:
                    raise ValueError(f"{item.name}: low {low} > high {high}")
                object.__setattr__(self, item.name, (low, high))
        if not 0.0 <= self.halt_probability <= 1.0:
            raise ValueError(f"halt_probability must be in [0, 1], got {self.halt_probability}")
        if abs(self.dt / self.sim_dt - round(self.dt / self.sim_dt)) > 1e-6:
            raise ValueError(f"dt {self.dt} is not a multiple of sim_dt {self.sim_dt}")
        if self.window_steps > self.recorded_steps:
            raise ValueError(
                f"a window of {self.window_steps} steps exceeds the log "
                f"({self.recorded_steps} steps)"
            )
        if min(self.grid_x, self.grid_y) < 2:
            raise ValueError("the grid needs at least 2 x 2 intersections")
        if self.num_logs < 1 or self.vehicles_per_log < 1 or self.towns < 1:
            raise ValueError("num_logs, vehicles_per_log and towns must be positive")

    @property
    def window_steps(self) -> int:
        """Recording steps per window: history + current + future."""
        return self.history_steps + 1 + self.future_steps

    @property
    def recorded_steps(self) -> int:
        """Recording steps per log (both ends of ``log_duration`` included)."""
        return int(round(self.log_duration / self.dt)) + 1

    @property
    def sim_steps(self) -> int:
        """Simulation steps from the start of the warm-up to the last recording, both in."""
        ratio = int(round(self.dt / self.sim_dt))
        return int(round(self.warmup / self.sim_dt)) + (self.recorded_steps - 1) * ratio + 1

    @property
    def window_starts(self) -> np.ndarray:
        """``[W]`` first recording step of each window."""
        stride = int(round(self.window_stride / self.dt))
        return np.arange(0, self.recorded_steps - self.window_steps + 1, max(stride, 1))


def check_scalar_type(name: str, value: Any, kind: Any) -> None:
    """Check that a field ``name`` typed ``kind`` (bool, int, float, str, or an optional one;
    other types pass) holds such a value: any integer for an int (numpy's too), any real number
    for a float, never a bool for a number.

    Raises:
        ValueError: naming the field, its type and the value.
    """
    options = get_args(kind) if get_origin(kind) in (Union, UnionType) else (kind,)
    scalars = {bool: (bool, np.bool_), int: (Integral,), float: (Real,), str: (str,)}
    if not all(option in scalars or option is type(None) for option in options):
        return
    if value is None and type(None) in options:
        return
    for option in (o for o in options if o in scalars):
        numeric = option in (int, float)
        if isinstance(value, scalars[option]) and not (numeric and isinstance(value, bool)):
            return
    expected = kind.__name__ if isinstance(kind, type) else str(kind)
    raise ValueError(f"{name}: expected {expected}, got {value!r}")


def parse_value(text: str, kind: Any) -> Any:
    """``text`` as a value of type ``kind``: bool (true / false, yes / no, 1 / 0), int, float,
    str, a tuple of them (comma-separated, e.g. ``10,60``) or an optional one (``none``).

    Raises:
        ValueError: saying what was expected.
    """
    text = text.strip()
    origin, args = get_origin(kind), get_args(kind)
    if origin in (Union, UnionType):
        if text.lower() == "none" and type(None) in args:
            return None
        for option in (a for a in args if a is not type(None)):
            try:
                return parse_value(text, option)
            except ValueError:
                continue
        raise ValueError(f"expected a value of type {kind}, got {text!r}")
    if origin is tuple:
        parts = text.split(",")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(parse_value(part, args[0]) for part in parts)
        if len(parts) != len(args):
            raise ValueError(f"expected {len(args)} comma-separated values, got {text!r}")
        return tuple(parse_value(part, a) for part, a in zip(parts, args, strict=True))
    if kind is bool:
        if text.lower() in ("true", "yes", "1"):
            return True
        if text.lower() in ("false", "no", "0"):
            return False
        raise ValueError(f"expected true or false, got {text!r}")
    if kind in (int, float, str):
        try:
            return kind(text)
        except ValueError:
            raise ValueError(f"expected {kind.__name__}, got {text!r}") from None
    raise ValueError(f"a value of type {kind} cannot be given on the command line")
