"""Fused CPU Pure Pursuit rollout: compiled loops for the forward pass and its hand-derived adjoint.
One job, one file (about 950 lines): the forward kernel and its adjoint are one derivation, step
by step (the backward pass reads what the forward one saves, in its layout, and runs the adjoint
of each of its steps in reverse order), so a change to either changes both; numba caches the
kernels by this file.

The same sim-step law as the reference
:func:`ptnet.models.decoders.pure_pursuit.pure_pursuit_rollout` (see there for the law, the units
and the guarantees), written as numba loops over rollout lanes and sim steps instead of about 75
small tensor operations per step. Lanes take the sim steps in lockstep, in blocks of
:data:`BLOCK_LANES`: each step is a scalar loop over the block's lanes for what reads the path
(the target segment's search, its geometry; one lane's step does not wait for the last's) and a
branch-free loop for the steering, the motion and their adjoint, which the compiler vectorises
(a block's values live in one work buffer whose rows lie a compile-time constant apart, and lane
indices are unsigned: otherwise numba's negative-index wrap-around and run-time overlap checks
keep it scalar). A lane stepped one by one spent most of its time waiting on its own chain of
divisions, square roots and polynomials.

The forward pass saves only what the backward pass needs: the
state at the start of every sim step (x, y, the heading's cosine and sine, speed), the cosine
and sine of the half turns in the step's speed law (the previous step's turn and the turn
bound) and the steering's tanh, so that the backward pass evaluates no transcendental function
(they are most of a step's cost), and the chosen target segment (with whether the lookahead
circle was left on it). The heading's cosine and sine follow each step's turn by a rotation
through the half turn's cosine and sine, which the next step's speed law needs anyway.
Those cosines and sines and the steering's tanh come from polynomials and a rational function
near zero, where almost every sim step's values lie, and from libm beyond
(:func:`_half_angle_cos_sin`, :func:`_tanh`): within 4e-16 of libm's values, at a fraction of
its cost (libm's calls were more than half of the forward pass). The vectorised loop takes the
polynomials for every lane and redoes, with libm, the few lanes whose step left their range:
the outputs are those of the lanes stepped one by one, to the bit.
Each lane has its own lookahead (``sq_lookaheads``, squared, metres^2: data, not
differentiated), floored per sim step at ``min_lookahead_steps`` travel bounds (not
differentiated either). The backward pass recomputes each step from that state and runs the step's
adjoint in reverse order. Both compute in float64 whatever the input dtype, but read their
inputs and write their outputs and gradients in the inputs' own dtype (float32 for the nets;
numba compiles and caches one version per dtype), the positions as ``[R, T, 2]``: no copy in
another dtype or layout is made around them (those copies and their autograd nodes once took
about as long as the kernels themselves on the bench's batch) but for the commands, taken in the
blocks' lane order ``[T, R]`` (their gradient put back), and the path gradients, summed in
float64 and rounded once. Wherever two
values read from a float32 array meet, one is taken as ``np.float64(...)`` first (with a
float64 operand numba promotes by itself): numba's ``float()`` keeps a float32 a float32, and
float32 minus float32 is a float32 subtraction.

Lanes are independent, but lanes that share a path (the temporal modes of one goal) add to the
same path gradient, so lanes run sorted by path, in one run of blocks per numba thread with no
path split between runs (``numba.set_num_threads``; the training run sets it to torch's
intra-op thread count).

The kernels compile on first use (seconds) and numba caches them on disk (``cache=True``: in
``__pycache__`` next to this file, or in numba's user-wide cache folder where that is not
writable), so later processes only load them.
"""

from __future__ import annotations

import time
from math import cos, inf, sin, sqrt, tanh
from typing import NamedTuple

import numba
import numpy as np
import torch
from numba import njit, prange
from torch import Tensor

COLUMNS = ("heading", "speed", "acceleration", "curvature")
"""The kernels' output columns beside the positions ``[R, T, 2]``, each ``[R, T]``."""

STATE_COLUMNS = 10
"""Values the forward pass saves per sim step: x, y, the heading's cosine and sine, speed, the
cosine and sine of half the previous step's turn, the steering's ``tanh(u)`` and the cosine and
sine of half the turn bound."""


def _start_numba_threads() -> None:
    """Start numba's thread pool now and keep torch's intra-op thread count. With numba's
    OpenMP threading layer, starting the pool (on the first parallel kernel or the first
    ``numba.set_num_threads``) resets OpenMP's thread count to ``NUMBA_NUM_THREADS``, and torch
    shares that OpenMP runtime: a run set to 1 thread would silently train on all cores."""
    threads = torch.get_num_threads()
    numba.get_num_threads()
    torch.set_num_threads(threads)


_start_numba_threads()


def numpy_view(tensor: Tensor) -> np.ndarray:
    """``tensor``'s values as a contiguous numpy array for the kernels (a view where it is
    contiguous already; no autograd history)."""
    return tensor.detach().contiguous().numpy()


class Law(NamedTuple):
    """Everything the kernels need besides the tensors (see ``pure_pursuit_rollout``)."""

    substeps: int  # sim steps per output step
    window: int  # segments searched per sim step after the first
    sim_dt: float  # s
    curvature_limit: float  # 1/m, max_curvature - curvature_margin
    max_centripetal: float  # m/s^2, 0 for no centripetal limit
    half_step_gain: float  # m/s, half the most speed a sim step adds (0 with the Euler step)
    end_speed_weight: float  # share of the end speed in a step's travel: 0.5 trapezoidal, 0 Euler
    min_segment_sq: float  # m^2, shorter segments never hold the target
    tangency: float  # relative discriminant below which the circle only grazes a segment
    max_heading_step: float  # rad per sim step
    min_lookahead_steps: float  # a sim step's lookahead spans at least this many travel bounds
    speed_eps: float  # clamp of speeds in the curvature limits


@njit(cache=True, inline="always", error_model="numpy")
def _segment(paths, m, j, x, y, sq_lookahead):
    """Segment ``j`` of path ``m`` seen from an actor at ``(x, y)``: ``(start_x, start_y,
    delta_x, delta_y, sq_len, rel_x, rel_y, half_b, disc)``, with ``rel`` the start relative
    to the actor and ``disc`` the (quarter) discriminant of the segment's line with the
    lookahead circle (radius ``L = sqrt(sq_lookahead)``), ``half_b^2 - sq_len (|rel|^2 - L^2)``."""
    start_x = np.float64(paths[m, j, 0])
    start_y = np.float64(paths[m, j, 1])
    delta_x = np.float64(paths[m, j + 1, 0]) - start_x
    delta_y = np.float64(paths[m, j + 1, 1]) - start_y
    sq_len = delta_x * delta_x + delta_y * delta_y
    rel_x = start_x - x
    rel_y = start_y - y
    half_b = rel_x * delta_x + rel_y * delta_y
    disc = half_b * half_b - sq_len * (rel_x * rel_x + rel_y * rel_y - sq_lookahead)
    return start_x, start_y, delta_x, delta_y, sq_len, rel_x, rel_y, half_b, disc


@njit(cache=True, inline="always", error_model="numpy")
def _ray_segment(paths, m, law):
    """Index of path ``m``'s last segment longer than ``sqrt(min_segment_sq)``, the one that
    extends beyond its end point as a ray; -1 for a path without one."""
    for j in range(paths.shape[1] - 2, -1, -1):
        delta_x = np.float64(paths[m, j + 1, 0]) - paths[m, j, 0]
        delta_y = np.float64(paths[m, j + 1, 1]) - paths[m, j, 1]
        if delta_x * delta_x + delta_y * delta_y > law.min_segment_sq:
            return j
    return -1


@njit(cache=True, inline="always", error_model="numpy")
def _search(paths, m, ray, first, count, x, y, sq_lookahead, law):
    """Target segment of an actor at ``(x, y)`` on path ``m``: the first of segments
    ``first .. first + count - 1`` (clipped to the last) on which the path leaves the lookahead
    circle, segment ``ray`` (:func:`_ray_segment`) extended beyond its end point as a ray; else
    the first of those whose end point's squared distance is closest to ``L^2``. Returns
    ``(segment, found, fraction)``: the target is ``start + fraction delta`` of that segment
    (the circle's exit, ``fraction > 1`` on the ray, or its end point)."""
    last = paths.shape[1] - 2
    best = -1
    best_miss = 0.0
    for k in range(count):
        j = min(first + k, last)
        sq_len, _, _, half_b, disc = _segment(paths, m, j, x, y, sq_lookahead)[4:]
        if sq_len > law.min_segment_sq and disc > law.tangency * sq_len * sq_lookahead:
            exit_s = (sqrt(disc) - half_b) / sq_len
            if exit_s >= 0.0 and (exit_s <= 1.0 or j == ray):
                return j, True, exit_s
        end_x = paths[m, j + 1, 0] - x
        end_y = paths[m, j + 1, 1] - y
        miss = abs(end_x * end_x + end_y * end_y - sq_lookahead)
        if best < 0 or miss < best_miss:
            best = j
            best_miss = miss
    return best, False, 1.0


SHORT_HALF_ANGLE = 0.2
"""rad: half angles up to this take :func:`_half_angle_cos_sin`'s polynomials (a sim step's half
turn is below 0.07 rad on the bench's batch), larger ones libm's cos and sin."""

SHORT_TANH = 0.625
"""|u| up to this takes :func:`_tanh`'s rational function (99.8 % of the steps on the bench's
batch), larger values libm's tanh."""


@njit(cache=True, inline="always", error_model="numpy")
def _half_angle_cos_sin(angle):
    """``(cos(angle / 2), sin(angle / 2))``: :func:`_half_angle_polynomials` up to
    :data:`SHORT_HALF_ANGLE`, libm's cos and sin beyond."""
    x = 0.5 * angle
    if abs(x) > SHORT_HALF_ANGLE:
        return cos(x), sin(x)
    return _half_angle_polynomials(angle)


@njit(cache=True, inline="always", error_model="numpy")
def _half_angle_polynomials(angle):
    """``(cos(angle / 2), sin(angle / 2))`` from their Taylor polynomials to the 10th and 11th
    power: truncation error below 1e-17 up to :data:`SHORT_HALF_ANGLE`, a fraction of libm's
    cost, and no branch (the lockstep loop runs it for every lane)."""
    x = 0.5 * angle
    z = x * x
    c = 1.0 + z * (-0.5 + z * (1 / 24 + z * (-1 / 720 + z * (1 / 40320 + z * (-1 / 3628800)))))
    sin_tail = 1 / 362880 + z * (-1 / 39916800)
    s = 1.0 + z * (-1 / 6 + z * (1 / 120 + z * (-1 / 5040 + z * sin_tail)))
    return c, x * s


@njit(cache=True, inline="always", error_model="numpy")
def _tanh(u):
    """``tanh(u)``: :func:`_tanh_rational` up to :data:`SHORT_TANH`, libm's tanh beyond."""
    if abs(u) > SHORT_TANH:
        return tanh(u)
    return _tanh_rational(u)


@njit(cache=True, inline="always", error_model="numpy")
def _tanh_rational(u):
    """``tanh(u)`` from Lambert's continued fraction ``u / (1 + u^2 / (3 + u^2 / (5 + ...)))``
    cut after 15, as one rational function: within 4e-16 of the true value up to
    :data:`SHORT_TANH` (libm is within 1e-16), a fraction of libm's cost, and no branch."""
    z = u * u
    numerator = 2027025.0 + z * (270270.0 + z * (6930.0 + z * 36.0))
    denominator = 2027025.0 + z * (945945.0 + z * (51975.0 + z * (630.0 + z)))
    return u * numerator / denominator


@njit(cache=True, inline="always", error_model="numpy")
def _step_sq_lookahead(speed, sq_lookahead, law):
    """The sim step's squared lookahead (metres^2) from its starting speed: ``max(L,
    min_lookahead_steps t_hat)^2``, ``t_hat = (speed + half_step_gain) sim_dt`` the step's
    travel bound; data, like ``L``: not differentiated."""
    floor = law.min_lookahead_steps * ((speed + law.half_step_gain) * law.sim_dt)
    return max(sq_lookahead, floor * floor)


@njit(cache=True, inline="always", error_model="numpy")
def _steer(target_x, target_y, x, y, cos_h, sin_h, speed, sq_lookahead, law):
    """The sim step's steering toward the target from the state at its start (position,
    cosine and sine of the heading, speed): ``(lateral, speed_bound, travel_bound,
    heading_limit, centripetal_limit, limit, u, tanh_u, curvature, turn_bound)``
    (:func:`_steering_limits` and :func:`_saturate`)."""
    limits = _steering_limits(target_x, target_y, x, y, cos_h, sin_h, speed, sq_lookahead, law)
    return _saturate(limits, _tanh(limits[6]))


@njit(cache=True, inline="always", error_model="numpy")
def _steering_limits(target_x, target_y, x, y, cos_h, sin_h, speed, sq_lookahead, law):
    """The steering before its saturation: ``(lateral, speed_bound, travel_bound,
    heading_limit, centripetal_limit, limit, u)``. The step's speed and travel are at most
    ``speed_bound = speed + half_step_gain`` and ``travel_bound = speed_bound sim_dt``;
    ``limit = K_t`` is ``min(heading_limit, curvature_limit, centripetal_limit)`` (the last
    +inf without a centripetal limit) from those bounds and ``u = 2 lateral / (L^2 limit)``."""
    lateral = cos_h * (target_y - y) - sin_h * (target_x - x)
    speed_bound = speed + law.half_step_gain
    travel_bound = speed_bound * law.sim_dt
    heading_limit = law.max_heading_step / max(travel_bound, law.speed_eps)
    limit = min(heading_limit, law.curvature_limit)
    centripetal_limit = inf
    if law.max_centripetal > 0.0:
        centripetal_limit = law.max_centripetal / max(speed_bound * speed_bound, law.speed_eps)
        limit = min(limit, centripetal_limit)
    u = 2.0 * lateral / (sq_lookahead * limit)
    return lateral, speed_bound, travel_bound, heading_limit, centripetal_limit, limit, u


@njit(cache=True, inline="always", error_model="numpy")
def _saturate(limits, tanh_u):
    """:func:`_steering_limits`' tuple with ``tanh_u = tanh(u)``, the curvature ``limit tanh_u``
    and ``turn_bound = travel_bound curvature`` appended (the backward pass passes the forward
    pass's saved ``tanh_u`` rather than evaluate the tanh again)."""
    curvature = limits[5] * tanh_u
    return (*limits, tanh_u, curvature, limits[2] * curvature)


@njit(cache=True, inline="always", error_model="numpy")
def _previous_turn_factor(cos_half_previous, law):
    """``cos(previous_turn / 2)`` (given) with the trapezoidal step, 1 with the Euler step."""
    return cos_half_previous if law.end_speed_weight > 0.0 else 1.0


@njit(cache=True, inline="always", error_model="numpy")
def _advance(command, speed, curvature, cos_half_bound, cos_half_previous, law):
    """The step's speed and motion from ``cos(turn_bound / 2)`` and ``cos(previous_turn / 2)``:
    ``accel = command cos(turn_bound / 2)`` (times ``cos(previous_turn / 2)`` with the
    trapezoidal step), ``new_speed = max(speed + accel dt, 0)``, ``travel = (speed + w
    (new_speed - speed)) dt`` with ``w = end_speed_weight`` (0.5: the mean speed; 0: the start
    speed) and ``turn = travel curvature``; returns ``(new_speed, travel, turn)``."""
    accel = command * cos_half_bound * _previous_turn_factor(cos_half_previous, law)
    new_speed = max(speed + accel * law.sim_dt, 0.0)
    travel = (speed + law.end_speed_weight * (new_speed - speed)) * law.sim_dt
    return new_speed, travel, travel * curvature


@njit(cache=True, inline="always", error_model="numpy")
def _motion_step(
    x, y, cos_h, sin_h, speed, cos_half_turn, target, sq_lookahead, command, law, tanh_of,
    half_angle,
):  # fmt: skip
    """One sim step's steering and motion toward ``target = (target_x, target_y)`` from the
    state at its start: ``(x, y, cos_h, sin_h, speed, turn, cos_half_turn, sin_half_turn,
    tanh_u, cos_half_bound, sin_half_bound, curvature, short)`` after it, with the step's tanh
    and half turn bound that the backward pass reads, from ``tanh_of`` and ``half_angle``:
    :func:`_tanh` and :func:`_half_angle_cos_sin`, or their branch-free polynomials (which the
    compiler vectorises), the same where ``short`` (every argument within :data:`SHORT_TANH`
    and :data:`SHORT_HALF_ANGLE`)."""
    limits = _steering_limits(target[0], target[1], x, y, cos_h, sin_h, speed, sq_lookahead, law)
    u = limits[6]
    steering = _saturate(limits, tanh_of(u))
    tanh_u, curvature, turn_bound = steering[7], steering[8], steering[9]
    cos_half_bound, sin_half_bound = half_angle(turn_bound)
    new_speed, travel, turn = _advance(
        command, speed, curvature, cos_half_bound, cos_half_turn, law
    )
    x = x + cos_h * travel
    y = y + sin_h * travel
    cos_half_turn, sin_half_turn = half_angle(turn)
    # Rotate the heading by the turn: cos(turn) = 1 - 2 sin^2(turn / 2), sin(turn) =
    # 2 sin(turn / 2) cos(turn / 2).
    cos_turn = 1.0 - 2.0 * sin_half_turn * sin_half_turn
    sin_turn = 2.0 * sin_half_turn * cos_half_turn
    cos_h, sin_h = cos_h * cos_turn - sin_h * sin_turn, sin_h * cos_turn + cos_h * sin_turn
    short = (
        (abs(u) <= SHORT_TANH)
        & (abs(0.5 * turn_bound) <= SHORT_HALF_ANGLE)
        & (abs(0.5 * turn) <= SHORT_HALF_ANGLE)
    )
    return (
        x, y, cos_h, sin_h, new_speed, turn, cos_half_turn, sin_half_turn, tanh_u,
        cos_half_bound, sin_half_bound, curvature, short,
    )  # fmt: skip


BLOCK_LANES = 64
"""Lanes that take the sim steps together: enough for the vectorised loops and the search
loop's independent lanes to fill the core, few enough that a block's work rows stay in the
first-level cache."""

# Rows of a block's work buffer, each BLOCK_LANES long: lane i's value in row r is
# work[r * BLOCK_LANES + i] (one 1-D buffer with rows a compile-time constant apart, so that the
# compiler sees the rows do not overlap and vectorises the motion loop without run-time overlap
# checks; written out rather than through a helper, whose 130 inlined calls took numba seconds
# to compile). The first STATE_COLUMNS are the sim step's saved state, in its order.
X, Y, COS, SIN, SPEED, COS_HALF_TURN, SIN_HALF_TURN, TANH_U, COS_HALF_BOUND, SIN_HALF_BOUND = range(
    STATE_COLUMNS
)
TARGET_X, TARGET_Y, STEP_SQ, COMMAND = range(10, 14)
NEXT = 14  # the 7 state rows after the step, X to SIN_HALF_TURN
TURN, CURVATURE, SHORT, HEADING, ACCEL_SUM, CURVATURE_SUM = range(21, 27)
WORK_ROWS = 27


@njit(cache=True, inline="always", error_model="numpy")
def _motion_into(work, law, i, tanh_of, half_angle):
    """:func:`_motion_step` of the block's lane ``i`` (unsigned: no negative-index wrap-around,
    which keeps a loop from vectorising) from its work rows into them; returns whether the
    step was in the polynomials' range."""
    result = _motion_step(
        work[X * BLOCK_LANES + i],
        work[Y * BLOCK_LANES + i],
        work[COS * BLOCK_LANES + i],
        work[SIN * BLOCK_LANES + i],
        work[SPEED * BLOCK_LANES + i],
        work[COS_HALF_TURN * BLOCK_LANES + i],
        (work[TARGET_X * BLOCK_LANES + i], work[TARGET_Y * BLOCK_LANES + i]),
        work[STEP_SQ * BLOCK_LANES + i],
        work[COMMAND * BLOCK_LANES + i],
        law,
        tanh_of,
        half_angle,
    )
    (
        work[(NEXT + X) * BLOCK_LANES + i],
        work[(NEXT + Y) * BLOCK_LANES + i],
        work[(NEXT + COS) * BLOCK_LANES + i],
        work[(NEXT + SIN) * BLOCK_LANES + i],
        work[(NEXT + SPEED) * BLOCK_LANES + i],
        work[TURN * BLOCK_LANES + i],
        work[(NEXT + COS_HALF_TURN) * BLOCK_LANES + i],
        work[(NEXT + SIN_HALF_TURN) * BLOCK_LANES + i],
        work[TANH_U * BLOCK_LANES + i],
        work[COS_HALF_BOUND * BLOCK_LANES + i],
        work[SIN_HALF_BOUND * BLOCK_LANES + i],
        work[CURVATURE * BLOCK_LANES + i],
        short,
    ) = result
    work[SHORT * BLOCK_LANES + i] = 1.0 if short else 0.0
    return short


@njit(cache=True, inline="always", error_model="numpy")
def _block_forward(
    paths, rows, lane_order, start, lanes, commands, speed, sq_lookaheads, law, positions,
    columns, state, segments, work, searches,
):  # fmt: skip
    """Lanes ``lane_order[start:start + lanes]`` (``lanes`` at most :data:`BLOCK_LANES`)
    through every sim step together, in ``work [WORK_ROWS * BLOCK_LANES]`` and ``searches
    [2, BLOCK_LANES]`` (target and ray segments). Each step is a search loop (the target
    segments, scalar, the lanes independent) and a motion loop (the steering and the step,
    branch-free, vectorised), redone with libm for the rare lanes outside the polynomials'
    range; with ``state`` non-empty, the step's state goes to ``state[step, :, start + i]``
    and its segment code to ``segments[step, start + i]``."""
    num_segments = paths.shape[1] - 1
    count_lanes = np.uint64(lanes)
    first = np.uint64(start)
    for i in range(lanes):
        for row in range(WORK_ROWS):
            work[row * BLOCK_LANES + i] = 0.0
        work[COS * BLOCK_LANES + i] = 1.0
        work[SPEED * BLOCK_LANES + i] = speed[lane_order[start + i]]
        work[COS_HALF_TURN * BLOCK_LANES + i] = 1.0
        searches[0, i] = 0
        searches[1, i] = _ray_segment(paths, rows[lane_order[start + i]], law)
    k = 0
    sub = 0
    for step in range(commands.shape[0] * law.substeps):
        count = num_segments if step == 0 else min(law.window, num_segments)
        for i in range(lanes):
            r = lane_order[start + i]
            m = rows[r]
            x = work[X * BLOCK_LANES + i]
            y = work[Y * BLOCK_LANES + i]
            step_sq = _step_sq_lookahead(work[SPEED * BLOCK_LANES + i], sq_lookaheads[r], law)
            segment, found, fraction = _search(
                paths, m, searches[1, i], searches[0, i], count, x, y, step_sq, law
            )
            start_x = np.float64(paths[m, segment, 0])
            start_y = np.float64(paths[m, segment, 1])
            end_x = np.float64(paths[m, segment + 1, 0])
            end_y = np.float64(paths[m, segment + 1, 1])
            work[TARGET_X * BLOCK_LANES + i] = start_x + fraction * (end_x - start_x)
            work[TARGET_Y * BLOCK_LANES + i] = start_y + fraction * (end_y - start_y)
            work[STEP_SQ * BLOCK_LANES + i] = step_sq
            work[COMMAND * BLOCK_LANES + i] = commands[k, start + i]
            searches[0, i] = segment
            if state.shape[0]:
                segments[step, start + i] = segment if found else -1 - segment
        outside = 0
        for i in range(count_lanes):
            outside += not _motion_into(work, law, i, _tanh_rational, _half_angle_polynomials)
        if outside:
            for i in range(count_lanes):
                if work[SHORT * BLOCK_LANES + i] == 0.0:
                    _motion_into(work, law, i, _tanh, _half_angle_cos_sin)
        if state.shape[0]:
            for column in range(STATE_COLUMNS):
                for i in range(count_lanes):
                    state[step, column, first + i] = work[column * BLOCK_LANES + i]
        for i in range(count_lanes):
            speed_change = work[(NEXT + SPEED) * BLOCK_LANES + i] - work[SPEED * BLOCK_LANES + i]
            work[ACCEL_SUM * BLOCK_LANES + i] += speed_change / law.sim_dt
            work[HEADING * BLOCK_LANES + i] += work[TURN * BLOCK_LANES + i]
            work[CURVATURE_SUM * BLOCK_LANES + i] += work[CURVATURE * BLOCK_LANES + i]
        for row in range(SIN_HALF_TURN + 1):
            for i in range(count_lanes):
                work[row * BLOCK_LANES + i] = work[(NEXT + row) * BLOCK_LANES + i]
        sub += 1
        if sub == law.substeps:
            for i in range(lanes):
                r = lane_order[start + i]
                positions[r, k, 0] = work[X * BLOCK_LANES + i]
                positions[r, k, 1] = work[Y * BLOCK_LANES + i]
                columns[0, r, k] = work[HEADING * BLOCK_LANES + i]
                columns[1, r, k] = work[SPEED * BLOCK_LANES + i]
                columns[2, r, k] = work[ACCEL_SUM * BLOCK_LANES + i] / law.substeps
                columns[3, r, k] = work[CURVATURE_SUM * BLOCK_LANES + i] / law.substeps
                work[ACCEL_SUM * BLOCK_LANES + i] = 0.0
                work[CURVATURE_SUM * BLOCK_LANES + i] = 0.0
            k += 1
            sub = 0


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def _forward_kernel(
    paths, rows, lane_order, run_starts, commands, speed, sq_lookaheads, law, positions,
    columns, state, segments, work, searches,
):  # fmt: skip
    """Every lane: the lanes in ``lane_order`` (their place in it indexes ``commands [T, R]``,
    ``state [steps, STATE_COLUMNS, R]`` and ``segments [steps, R]``, both empty when nothing is
    saved) in runs ``run_starts[g]:run_starts[g + 1]``, which run in parallel, each in blocks
    of :data:`BLOCK_LANES` (:func:`_block_forward`) with its own ``work`` and ``searches``
    rows. The blocks are inlined here: numba declares a parallel kernel's arrays free of
    aliases, and compiled as functions of their own the blocks' loops stayed scalar."""
    for run in prange(run_starts.shape[0] - 1):
        for start in range(run_starts[run], run_starts[run + 1], BLOCK_LANES):
            lanes = min(BLOCK_LANES, run_starts[run + 1] - start)
            _block_forward(
                paths, rows, lane_order, start, lanes, commands, speed, sq_lookaheads, law,
                positions, columns, state, segments, work[run], searches[run],
            )  # fmt: skip


@njit(cache=True, inline="always", error_model="numpy")
def _motion_adjoint(adj_x, adj_y, adj_turn, adj_curvature, cos_h, sin_h, travel, curvature):
    """Adjoint of ``x += cos_h travel``, ``y += sin_h travel``, ``turn = travel curvature``:
    the adjoints of ``cos_h``, ``sin_h``, ``travel`` and the curvature (its output term
    included)."""
    adj_cos = adj_x * travel
    adj_sin = adj_y * travel
    adj_travel = adj_x * cos_h + adj_y * sin_h + adj_turn * curvature
    adj_curvature += adj_turn * travel
    return adj_cos, adj_sin, adj_travel, adj_curvature


@njit(cache=True, inline="always", error_model="numpy")
def _speed_adjoint(
    adj_new_speed, adj_accel_sum, adj_travel, command, half_bound, half_previous, law
):  # fmt: skip
    """Adjoint of :func:`_advance`'s speed (the clamp's gradient passed straight through) and
    travel, and of the output's sum of ``(new_speed - speed) / dt``, given the cosine and sine
    of half the turn bound and of half the previous turn (``half_bound``, ``half_previous``):
    returns the adjoints of the step's starting speed, of the command, of ``turn_bound`` and of
    ``previous_turn``."""
    dt = law.sim_dt
    weight = law.end_speed_weight
    adj_raw = adj_new_speed + adj_accel_sum / dt + weight * dt * adj_travel
    adj_speed = adj_raw - adj_accel_sum / dt + (1.0 - weight) * dt * adj_travel
    adj_accel = adj_raw * dt
    cos_bound, sin_bound = half_bound
    cos_previous = _previous_turn_factor(half_previous[0], law)
    adj_command = adj_accel * cos_bound * cos_previous
    adj_turn_bound = -0.5 * adj_accel * command * sin_bound * cos_previous
    adj_previous_turn = 0.0
    if weight > 0.0:
        adj_previous_turn = -0.5 * adj_accel * command * cos_bound * half_previous[1]
    return adj_speed, adj_command, adj_turn_bound, adj_previous_turn


@njit(cache=True, inline="always", error_model="numpy")
def _saturation_adjoint(adj_curvature, u, tanh_u, sq_lookahead):
    """Adjoint of ``curvature = limit tanh(u)``, ``u = 2 lateral / (L^2 limit)``: the
    adjoints of ``lateral`` and ``limit``."""
    sech2 = 1.0 - tanh_u * tanh_u
    adj_lateral = adj_curvature * 2.0 * sech2 / sq_lookahead
    adj_limit = adj_curvature * (tanh_u - u * sech2)
    return adj_lateral, adj_limit


@njit(cache=True, inline="always", error_model="numpy")
def _limit_adjoint(
    adj_limit, adj_speed, adj_travel, speed, travel, heading_limit, centripetal_limit, law
):
    """Adjoint of ``limit = min(min(heading_limit, curvature_limit), centripetal_limit)``
    (ties split evenly), ``heading_limit = max_heading_step / max(travel, eps)`` and
    ``centripetal_limit = max_centripetal / max(speed^2, eps)``: adds into the adjoints of
    ``speed`` and ``travel`` and returns them."""
    capped = min(heading_limit, law.curvature_limit)
    adj_capped = adj_limit
    if law.max_centripetal > 0.0:
        adj_centripetal = 0.0
        if capped > centripetal_limit:
            adj_capped = 0.0
            adj_centripetal = adj_limit
        elif capped == centripetal_limit:
            adj_capped = 0.5 * adj_limit
            adj_centripetal = 0.5 * adj_limit
        sq_speed = speed * speed
        if sq_speed >= law.speed_eps:
            adj_speed -= adj_centripetal * law.max_centripetal * 2.0 * speed / (sq_speed * sq_speed)
    if heading_limit <= law.curvature_limit and travel >= law.speed_eps:
        adj_travel -= adj_capped * law.max_heading_step / (travel * travel)
    return adj_speed, adj_travel


@njit(cache=True, inline="always", error_model="numpy")
def _lateral_adjoint(
    adj_lateral, adj_cos, adj_sin, adj_x, adj_y, adj_heading, target_x, target_y, x, y, cos_h,
    sin_h,
):  # fmt: skip
    """Adjoint of ``lateral = cos_h (target_y - y) - sin_h (target_x - x)`` and of
    ``(cos_h, sin_h) = (cos, sin)(heading)``: returns the adjoints of the target point and
    the updated adjoints of ``x``, ``y`` and the heading."""
    adj_cos += adj_lateral * (target_y - y)
    adj_sin -= adj_lateral * (target_x - x)
    adj_target_x = -adj_lateral * sin_h
    adj_target_y = adj_lateral * cos_h
    adj_x += adj_lateral * sin_h
    adj_y -= adj_lateral * cos_h
    adj_heading += cos_h * adj_sin - sin_h * adj_cos
    return adj_target_x, adj_target_y, adj_x, adj_y, adj_heading


@njit(cache=True, inline="always", error_model="numpy")
def _target_adjoint(
    j, found, fraction, geometry, adj_target_x, adj_target_y, adj_x, adj_y, sq_lookahead,
    grad_path,
):  # fmt: skip
    """Adjoint of ``target = start + fraction delta`` on segment ``j`` of the lane's path,
    with ``fraction`` the circle's exit when ``found`` (else 1; above 1 on the ray past the
    path's end, the same expression): adds into ``grad_path[j]`` and ``grad_path[j + 1]``
    (that path's gradient, ``[P, 2]``) and returns the updated adjoints of ``x`` and ``y``."""
    _, _, delta_x, delta_y, sq_len, rel_x, rel_y, half_b, disc = geometry
    adj_start_x = adj_target_x
    adj_start_y = adj_target_y
    adj_delta_x = fraction * adj_target_x
    adj_delta_y = fraction * adj_target_y
    if found:
        # fraction = (sqrt(disc) - half_b) / sq_len, disc = half_b^2 - sq_len offset
        root = sqrt(disc)
        offset = rel_x * rel_x + rel_y * rel_y - sq_lookahead
        adj_fraction = adj_target_x * delta_x + adj_target_y * delta_y
        adj_half_b = -adj_fraction / sq_len
        adj_sq_len = -adj_fraction * fraction / sq_len
        adj_disc = adj_fraction / (sq_len * 2.0 * root)
        adj_half_b += 2.0 * half_b * adj_disc
        adj_sq_len -= offset * adj_disc
        adj_offset = -sq_len * adj_disc
        adj_rel_x = 2.0 * rel_x * adj_offset + delta_x * adj_half_b
        adj_rel_y = 2.0 * rel_y * adj_offset + delta_y * adj_half_b
        adj_delta_x += rel_x * adj_half_b + 2.0 * delta_x * adj_sq_len
        adj_delta_y += rel_y * adj_half_b + 2.0 * delta_y * adj_sq_len
        adj_start_x += adj_rel_x
        adj_start_y += adj_rel_y
        adj_x -= adj_rel_x
        adj_y -= adj_rel_y
    grad_path[j, 0] += adj_start_x - adj_delta_x
    grad_path[j, 1] += adj_start_y - adj_delta_y
    grad_path[j + 1, 0] += adj_delta_x
    grad_path[j + 1, 1] += adj_delta_y
    return adj_x, adj_y


# Rows of a block's backward work buffer after the STATE_COLUMNS state rows, each BLOCK_LANES
# long: the lane's running adjoints, the sim step's inputs, its target geometry (from the path,
# for the target's adjoint) and the target's adjoint (from the adjoint loop).
ADJ_X, ADJ_Y, ADJ_HEADING, ADJ_SPEED, ADJ_PREVIOUS_TURN, ADJ_COMMAND_SUM = range(10, 16)
ADJ_ACCEL_SUM, ADJ_CURVATURE = 16, 17  # the step's share of the outputs' gradients
# TARGET_X, TARGET_Y, STEP_SQ and COMMAND as in the forward buffer (rows 10-13) would clash
# with the adjoints: the backward buffer has its own.
B_TARGET_X, B_TARGET_Y, B_STEP_SQ, B_COMMAND, FRACTION = range(18, 23)
GEOMETRY = 23  # the 9 :func:`_segment` values of the target segment
ADJ_TARGET_X, ADJ_TARGET_Y = 32, 33
BACKWARD_ROWS = 34


@njit(cache=True, inline="always", error_model="numpy")
def _step_adjoint(work, law, i):
    """The adjoint of the block's lane ``i``'s sim step (``i`` unsigned) from its state rows
    back to its target point: updates its running adjoints and writes the target's
    (``ADJ_TARGET_X``, ``ADJ_TARGET_Y``); branch-free, vectorised. The step is recomputed
    from its saved state first (its tanh read, not evaluated)."""
    x = work[X * BLOCK_LANES + i]
    y = work[Y * BLOCK_LANES + i]
    cos_h = work[COS * BLOCK_LANES + i]
    sin_h = work[SIN * BLOCK_LANES + i]
    speed = work[SPEED * BLOCK_LANES + i]
    half_previous = (work[COS_HALF_TURN * BLOCK_LANES + i], work[SIN_HALF_TURN * BLOCK_LANES + i])
    half_bound = (work[COS_HALF_BOUND * BLOCK_LANES + i], work[SIN_HALF_BOUND * BLOCK_LANES + i])
    step_sq = work[B_STEP_SQ * BLOCK_LANES + i]
    command = work[B_COMMAND * BLOCK_LANES + i]
    target_x = work[B_TARGET_X * BLOCK_LANES + i]
    target_y = work[B_TARGET_Y * BLOCK_LANES + i]
    (
        _, speed_bound, travel_bound, heading_limit, centripetal_limit, limit, u, tanh_u,
        curvature, turn_bound,
    ) = _saturate(
        _steering_limits(target_x, target_y, x, y, cos_h, sin_h, speed, step_sq, law),
        work[TANH_U * BLOCK_LANES + i],
    )  # fmt: skip
    travel = _advance(command, speed, curvature, half_bound[0], half_previous[0], law)[1]

    adj_x = work[ADJ_X * BLOCK_LANES + i]
    adj_y = work[ADJ_Y * BLOCK_LANES + i]
    adj_heading = work[ADJ_HEADING * BLOCK_LANES + i]

    # heading += turn, and the next step's cosine factor of this turn.
    adj_turn = adj_heading + work[ADJ_PREVIOUS_TURN * BLOCK_LANES + i]
    adj_cos, adj_sin, adj_travel, adj_curvature = _motion_adjoint(
        adj_x, adj_y, adj_turn, work[ADJ_CURVATURE * BLOCK_LANES + i], cos_h, sin_h, travel,
        curvature,
    )  # fmt: skip
    adj_speed, adj_command, adj_turn_bound, adj_previous_turn = _speed_adjoint(
        work[ADJ_SPEED * BLOCK_LANES + i], work[ADJ_ACCEL_SUM * BLOCK_LANES + i], adj_travel,
        command, half_bound, half_previous, law,
    )  # fmt: skip
    work[ADJ_PREVIOUS_TURN * BLOCK_LANES + i] = adj_previous_turn
    work[ADJ_COMMAND_SUM * BLOCK_LANES + i] += adj_command
    adj_curvature += adj_turn_bound * travel_bound
    adj_lateral, adj_limit = _saturation_adjoint(adj_curvature, u, tanh_u, step_sq)
    adj_speed_bound, adj_travel_bound = _limit_adjoint(
        adj_limit, 0.0, adj_turn_bound * curvature, speed_bound, travel_bound, heading_limit,
        centripetal_limit, law,
    )  # fmt: skip
    adj_speed = adj_speed + (adj_speed_bound + adj_travel_bound * law.sim_dt)
    work[ADJ_SPEED * BLOCK_LANES + i] = adj_speed
    adj_target_x, adj_target_y, adj_x, adj_y, adj_heading = _lateral_adjoint(
        adj_lateral, adj_cos, adj_sin, adj_x, adj_y, adj_heading, target_x, target_y, x, y,
        cos_h, sin_h,
    )  # fmt: skip
    work[ADJ_TARGET_X * BLOCK_LANES + i] = adj_target_x
    work[ADJ_TARGET_Y * BLOCK_LANES + i] = adj_target_y
    work[ADJ_X * BLOCK_LANES + i] = adj_x
    work[ADJ_Y * BLOCK_LANES + i] = adj_y
    work[ADJ_HEADING * BLOCK_LANES + i] = adj_heading


@njit(cache=True, inline="always", error_model="numpy")
def _target_into(paths, m, j, found, step_sq, work, i):
    """The block's lane ``i``'s target point on segment ``j`` of path ``m`` (the circle's exit
    where ``found``, else the segment's end), its squared lookahead and the segment's
    :func:`_segment` values into its backward work rows, one by one (numba's parallel array
    analysis fails on a nested tuple of them)."""
    x = work[X * BLOCK_LANES + i]
    y = work[Y * BLOCK_LANES + i]
    start_x, start_y, delta_x, delta_y, sq_len, rel_x, rel_y, half_b, disc = _segment(
        paths, m, j, x, y, step_sq
    )
    fraction = (sqrt(disc) - half_b) / sq_len if found else 1.0
    work[B_STEP_SQ * BLOCK_LANES + i] = step_sq
    work[B_TARGET_X * BLOCK_LANES + i] = start_x + fraction * delta_x
    work[B_TARGET_Y * BLOCK_LANES + i] = start_y + fraction * delta_y
    work[FRACTION * BLOCK_LANES + i] = fraction
    work[GEOMETRY * BLOCK_LANES + i] = start_x
    work[(GEOMETRY + 1) * BLOCK_LANES + i] = start_y
    work[(GEOMETRY + 2) * BLOCK_LANES + i] = delta_x
    work[(GEOMETRY + 3) * BLOCK_LANES + i] = delta_y
    work[(GEOMETRY + 4) * BLOCK_LANES + i] = sq_len
    work[(GEOMETRY + 5) * BLOCK_LANES + i] = rel_x
    work[(GEOMETRY + 6) * BLOCK_LANES + i] = rel_y
    work[(GEOMETRY + 7) * BLOCK_LANES + i] = half_b
    work[(GEOMETRY + 8) * BLOCK_LANES + i] = disc


@njit(cache=True, inline="always", error_model="numpy")
def _block_backward(
    paths, rows, lane_order, path_index, start, lanes, commands, sq_lookaheads, law, state,
    segments, grads, grad_paths, grad_commands, grad_speed, work,
):  # fmt: skip
    """Adjoint of :func:`_block_forward` for lanes ``lane_order[start:start + lanes]`` and the
    output gradients ``grads`` (:class:`OutputGradients`), in ``work [BACKWARD_ROWS *
    BLOCK_LANES]``: adds into ``grad_paths [G, P, 2]`` (float64, row ``path_index[start + i]``
    for lane ``i``) and writes ``grad_commands [T, R]`` (lanes in ``lane_order``) and
    ``grad_speed [R]``. Each sim step, in reverse order, is a loop that reads its saved state,
    the outputs' gradients and the target segment (scalar), the step's adjoint (vectorised)
    and the target point's adjoint into the path's gradient (scalar)."""
    substeps = law.substeps
    count_lanes = np.uint64(lanes)
    first = np.uint64(start)
    for row in range(ADJ_X, ADJ_COMMAND_SUM + 1):
        for i in range(count_lanes):
            work[row * BLOCK_LANES + i] = 0.0
    k = commands.shape[0] - 1
    sub = substeps - 1
    for step in range(commands.shape[0] * substeps - 1, -1, -1):
        for column in range(STATE_COLUMNS):
            for i in range(count_lanes):
                work[column * BLOCK_LANES + i] = state[step, column, first + i]
        for i in range(lanes):
            r = lane_order[start + i]
            if sub == substeps - 1:
                if grads.present[0]:
                    work[ADJ_X * BLOCK_LANES + i] += grads.positions[r, k, 0]
                    work[ADJ_Y * BLOCK_LANES + i] += grads.positions[r, k, 1]
                if grads.present[1]:
                    work[ADJ_HEADING * BLOCK_LANES + i] += grads.heading[r, k]
                if grads.present[2]:
                    work[ADJ_SPEED * BLOCK_LANES + i] += grads.speed[r, k]
            accel_sum = grads.acceleration[r, k] / substeps if grads.present[3] else 0.0
            work[ADJ_ACCEL_SUM * BLOCK_LANES + i] = accel_sum
            curvature = grads.curvature[r, k] / substeps if grads.present[4] else 0.0
            work[ADJ_CURVATURE * BLOCK_LANES + i] = curvature
            work[B_COMMAND * BLOCK_LANES + i] = commands[k, start + i]
            code = segments[step, start + i]
            found = code >= 0
            j = code if found else -1 - code
            step_sq = _step_sq_lookahead(work[SPEED * BLOCK_LANES + i], sq_lookaheads[r], law)
            _target_into(paths, rows[r], j, found, step_sq, work, i)
        for i in range(count_lanes):
            _step_adjoint(work, law, i)
        for i in range(lanes):
            code = segments[step, start + i]
            found = code >= 0
            geometry = (
                work[GEOMETRY * BLOCK_LANES + i], work[(GEOMETRY + 1) * BLOCK_LANES + i],
                work[(GEOMETRY + 2) * BLOCK_LANES + i], work[(GEOMETRY + 3) * BLOCK_LANES + i],
                work[(GEOMETRY + 4) * BLOCK_LANES + i], work[(GEOMETRY + 5) * BLOCK_LANES + i],
                work[(GEOMETRY + 6) * BLOCK_LANES + i], work[(GEOMETRY + 7) * BLOCK_LANES + i],
                work[(GEOMETRY + 8) * BLOCK_LANES + i],
            )  # fmt: skip
            work[ADJ_X * BLOCK_LANES + i], work[ADJ_Y * BLOCK_LANES + i] = _target_adjoint(
                code if found else -1 - code,
                found,
                work[FRACTION * BLOCK_LANES + i],
                geometry,
                work[ADJ_TARGET_X * BLOCK_LANES + i],
                work[ADJ_TARGET_Y * BLOCK_LANES + i],
                work[ADJ_X * BLOCK_LANES + i],
                work[ADJ_Y * BLOCK_LANES + i],
                work[B_STEP_SQ * BLOCK_LANES + i],
                grad_paths[path_index[start + i]],
            )
        sub -= 1
        if sub < 0:
            for i in range(count_lanes):
                grad_commands[k, first + i] = work[ADJ_COMMAND_SUM * BLOCK_LANES + i]
                work[ADJ_COMMAND_SUM * BLOCK_LANES + i] = 0.0
            k -= 1
            sub = substeps - 1
    for i in range(lanes):
        grad_speed[lane_order[start + i]] = work[ADJ_SPEED * BLOCK_LANES + i]


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def _backward_kernel(
    paths, rows, lane_order, run_starts, path_index, commands, sq_lookaheads, law, state,
    segments, grads, grad_paths, grad_commands, grad_speed, work,
):  # fmt: skip
    """Adjoint of :func:`_forward_kernel`: the runs in parallel (a path's lanes all in one
    run, so that runs add into disjoint rows of ``grad_paths [G, P, 2]``, float64, zeros),
    each in blocks of :data:`BLOCK_LANES` (:func:`_block_backward`) with its own ``work``."""
    for run in prange(run_starts.shape[0] - 1):
        for start in range(run_starts[run], run_starts[run + 1], BLOCK_LANES):
            lanes = min(BLOCK_LANES, run_starts[run + 1] - start)
            _block_backward(
                paths, rows, lane_order, path_index, start, lanes, commands, sq_lookaheads, law,
                state, segments, grads, grad_paths, grad_commands, grad_speed, work[run],
            )  # fmt: skip


class LaneOrder(NamedTuple):
    """The lanes sorted by path row (:func:`_lane_order`): ``lane_order [R]``, ``run_starts
    [runs + 1]`` (where each thread's run starts in that order), ``path_index [R]`` (each sorted
    lane's path among the distinct ones) and ``lane_paths [G]`` (those distinct path rows)."""

    lane_order: np.ndarray
    run_starts: np.ndarray
    path_index: np.ndarray
    lane_paths: np.ndarray


def _lane_order(rows: np.ndarray, runs: int) -> LaneOrder:
    """Lanes sorted by path row, cut into at most ``runs`` runs of about equal length at path
    starts (a path's lanes stay in one run, so that a run alone adds into its paths'
    gradients)."""
    lane_order = np.argsort(rows, kind="stable").astype(np.int64)
    sorted_rows = rows[lane_order]
    starts_path = np.diff(sorted_rows, prepend=-1) != 0
    path_starts = np.flatnonzero(starts_path)
    path_index = np.cumsum(starts_path) - 1
    run_starts = np.zeros(1, np.int64)
    if len(path_starts):
        wanted = np.arange(1, runs) * len(rows) // runs
        last = len(path_starts) - 1
        cuts = path_starts[np.minimum(np.searchsorted(path_starts, wanted), last)]
        run_starts = np.unique(np.concatenate([[0], cuts[cuts > 0], [len(rows)]]))
    return LaneOrder(lane_order, run_starts.astype(np.int64), path_index, sorted_rows[starts_path])


class OutputGradients(NamedTuple):
    """The backward kernel's output gradients, in the outputs' dtype: ``positions [R, T, 2]``
    and the :data:`COLUMNS` ``[R, T]``; ``present [5]`` (bool) says which of the five autograd
    passed (an absent one is a ``[1, 1(, 2)]`` placeholder that is not read)."""

    positions: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    acceleration: np.ndarray
    curvature: np.ndarray
    present: np.ndarray


def _output_gradients(grad_outputs: tuple, dtype: torch.dtype) -> OutputGradients:
    """:class:`OutputGradients` in ``dtype`` of autograd's ``grad_outputs`` (five tensors or
    None)."""
    present = np.array([grad is not None for grad in grad_outputs])
    placeholders = (torch.zeros(1, 1, 2, dtype=dtype), *(torch.zeros(1, 1, dtype=dtype),) * 4)
    arrays = [
        numpy_view((placeholder if grad is None else grad).to(dtype))
        for grad, placeholder in zip(grad_outputs, placeholders, strict=True)
    ]
    return OutputGradients(*arrays, present)


def _run_forward(paths, rows, commands, speed, sq_lookaheads, law: Law, save: bool):
    """The forward kernel on numpy inputs (``paths``, ``commands [R, T]`` and ``speed [R]`` of
    one dtype; ``sq_lookaheads [R]``, each lane's squared lookahead): the positions
    ``[R, T, 2]`` and the :data:`COLUMNS` ``[4, R, T]`` in the inputs' dtype, and what the
    backward pass reads: the :class:`LaneOrder` (a run per numba thread),
    the commands in that order ``[T, R]``, the state at the start of every sim step
    ``[steps, STATE_COLUMNS, R]`` (x, y, cosine and sine of the heading, speed, cosine and sine
    of half the previous turn, the steering's tanh, cosine and sine of half the turn bound;
    lanes in that order) and the segment codes ``[steps, R]`` (``-1 - segment`` where the
    circle is not left on it); both empty without ``save``."""
    lanes, num_steps = commands.shape
    saved = num_steps * law.substeps if save else 0
    order = _lane_order(rows, numba.get_num_threads())
    lane_order, run_starts = order.lane_order, order.run_starts
    ordered_commands = np.ascontiguousarray(commands[lane_order].T)
    positions = np.empty((lanes, num_steps, 2), paths.dtype)
    columns = np.empty((len(COLUMNS), lanes, num_steps), paths.dtype)
    state = np.empty((saved, STATE_COLUMNS, lanes))
    segments = np.empty((saved, lanes), dtype=np.int32)
    runs = len(run_starts) - 1
    _forward_kernel(
        paths, rows, lane_order, run_starts, ordered_commands, speed, sq_lookaheads, law,
        positions, columns, state, segments, np.empty((runs, WORK_ROWS * BLOCK_LANES)),
        np.empty((runs, 2, BLOCK_LANES), np.int64),
    )  # fmt: skip
    return positions, columns, (order, ordered_commands, state, segments)


def _kernel_inputs(paths, commands, initial_speed, rows, lookaheads) -> tuple:
    """The numpy arrays the kernels read: ``paths``, ``commands`` and ``initial_speed`` in
    ``paths``' dtype (views where they are contiguous in it already), the rows as int64 and
    the squared lookaheads in float64."""
    dtype = paths.dtype
    return (
        numpy_view(paths),
        numpy_view(rows.to(torch.int64)),
        numpy_view(commands.to(dtype)),
        numpy_view(initial_speed.to(dtype)),
        numpy_view(lookaheads.to(torch.float64)) ** 2,
    )


class FusedRollout(torch.autograd.Function):
    """``(paths [M, P, 2], commands [R, T], initial_speed [R], rows [R], lookaheads [R], law)``
    to the positions ``[R, T, 2]`` and the four :data:`COLUMNS`, each ``[R, T]``, in ``paths``'
    dtype (float32 or float64; the commands and speeds are read in it): lane ``r`` executes the
    (already clamped) commanded accelerations ``commands[r]`` along path ``rows[r]`` with
    lookahead ``lookaheads[r]`` (metres). Differentiable in paths, commands and initial speed
    through the hand-derived adjoint (not in the lookaheads)."""

    @staticmethod
    def forward(ctx, paths, commands, initial_speed, rows, lookaheads, law):
        paths_np, rows_np, commands_np, speed_np, sq_lookaheads = _kernel_inputs(
            paths, commands, initial_speed, rows, lookaheads
        )
        positions, columns, saved = _run_forward(
            paths_np, rows_np, commands_np, speed_np, sq_lookaheads, law, save=True
        )
        ctx.kernel_inputs = (paths_np, rows_np, sq_lookaheads, law)
        ctx.saved = saved
        ctx.dtype = paths.dtype
        return torch.from_numpy(positions), *(torch.from_numpy(column) for column in columns)

    @staticmethod
    def backward(ctx, *grad_outputs):
        paths, rows, sq_lookaheads, law = ctx.kernel_inputs
        (lane_order, run_starts, path_index, lane_paths), commands, state, segments = ctx.saved
        path_grads = np.zeros((len(lane_paths), *paths.shape[1:]))
        ordered_grad_commands = np.empty(commands.shape, paths.dtype)
        grad_speed = np.empty(commands.shape[1], paths.dtype)
        _backward_kernel(
            paths, rows, lane_order, run_starts, path_index, commands, sq_lookaheads, law, state,
            segments, _output_gradients(grad_outputs, ctx.dtype), path_grads,
            ordered_grad_commands, grad_speed,
            np.empty((len(run_starts) - 1, BACKWARD_ROWS * BLOCK_LANES)),
        )  # fmt: skip
        if len(lane_paths) == paths.shape[0]:
            grad_paths = path_grads.astype(paths.dtype, copy=False)
        else:
            grad_paths = np.zeros(paths.shape, paths.dtype)
            grad_paths[lane_paths] = path_grads
        grad_commands = np.empty(ordered_grad_commands.shape[::-1], paths.dtype)
        grad_commands[lane_order] = ordered_grad_commands.T
        return (
            torch.from_numpy(grad_paths),
            torch.from_numpy(grad_commands),
            torch.from_numpy(grad_speed),
            None,
            None,
            None,
        )


def fused_rollout(
    paths: Tensor,
    commands: Tensor,
    initial_speed: Tensor,
    rows: Tensor,
    lookaheads: Tensor,
    law: Law,
) -> tuple[Tensor, ...]:
    """The positions ``[R, T, 2]`` and the four :data:`COLUMNS` ``[R, T]`` of
    :class:`FusedRollout`, in ``paths``' dtype; where autograd is not needed (no grad mode, or
    no input requires grad) the forward kernel runs alone and saves nothing."""
    if torch.is_grad_enabled() and any(t.requires_grad for t in (paths, commands, initial_speed)):
        return FusedRollout.apply(paths, commands, initial_speed, rows, lookaheads, law)
    inputs = _kernel_inputs(paths, commands, initial_speed, rows, lookaheads)
    positions, columns = _run_forward(*inputs, law, save=False)[:2]
    return torch.from_numpy(positions), *(torch.from_numpy(column) for column in columns)


def warm_up() -> float:
    """Compile both kernels, or load them from numba's disk cache, on a one-lane rollout (the
    kernels' types are the nets': float32 inputs; any law values, the types do not depend on
    them); returns the seconds it took."""
    start = time.perf_counter()
    law = Law(1, 4, 0.1, 0.295, 9.0, 0.4, 0.5, 1e-6, 1e-6, 1.5, 2.0, 1e-6)
    path = torch.stack([torch.arange(20.0), torch.zeros(20)], dim=-1)[None]
    commands = torch.zeros(1, 2, requires_grad=True)
    speed = torch.ones(1)
    rows, lookaheads = torch.zeros(1, dtype=torch.long), torch.full((1,), 5.0)
    positions = fused_rollout(path, commands, speed, rows, lookaheads, law)[0]
    positions.sum().backward()
    return time.perf_counter() - start


KERNELS = (_forward_kernel, _backward_kernel)


def kernels_loaded_from_cache(kernels: tuple = KERNELS) -> int:
    """How many of ``kernels`` (numba dispatchers; by default the rollout's two) numba loaded
    from its disk cache in this process."""
    return sum(sum(kernel.stats.cache_hits.values()) > 0 for kernel in kernels)
