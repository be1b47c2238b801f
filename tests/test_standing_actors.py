"""Standing actors: served by the model with their goal paths (start from rest, or stay); the
stationary fallback only where no lane path exists (hand-made T-junction of
:mod:`ptnet.data.handbuilt`)."""

from __future__ import annotations

import numpy as np
import torch

from ptnet.contracts.fallback import FALLBACK_REASONS
from ptnet.data.batch import Batch
from ptnet.data.handbuilt import TURN_RADIUS, t_junction_lanes, track
from ptnet.data.samples.builder import build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.data.samples.labels import LABEL_KINDS
from ptnet.data.samples.population import PRIMARY
from ptnet.data.scenario import Scenario
from ptnet.models.fallback import Fallbacks
from ptnet.models.nets.constant_velocity import ConstantVelocity

DT, HISTORY, FUTURE = 0.1, 20, 60
START_DELAY = 1.0
"""s the actor keeps standing after the current step before it starts."""


def standing_start_scene(offset: tuple[float, float] = (0.0, 0.0), accel: float = 2.0):
    """An actor standing on the stem of the T-junction 20 m before it over its whole history,
    starting ``START_DELAY`` s after the current step with ``accel`` m/s^2 (0: it stays),
    straight north; moved by ``offset`` metres (far away: off every lane)."""
    t = DT * np.arange(-HISTORY, FUTURE + 1)
    moving = np.clip(t - START_DELAY, 0.0, None)
    north = -TURN_RADIUS - 20.0 + 0.5 * accel * moving**2
    positions = np.stack([np.zeros_like(t), north], -1) + np.asarray(offset)
    actor = track("starter", positions, DT)
    heading = np.full(len(t), np.pi / 2)  # the box heading of a standing car: north
    actor = type(actor)(
        actor.id, actor.type, positions, heading, actor.velocity, actor.valid, focal=True
    )
    return Scenario(
        f"standing-{accel:g}-{offset}", "handbuilt", DT, HISTORY, t_junction_lanes(), [actor]
    )


def built(scene: Scenario, population: str):
    return build_samples([scene], SampleConfig(population=population), HISTORY, FUTURE, DT)


def test_a_standing_actor_that_starts_gets_its_lane_paths_its_lane_label_and_the_model():
    samples = built(standing_start_scene(), "focal")
    tensors = samples.tensors
    assert tensors["current_speed"][0] < 0.5  # it stands at the current step
    assert tensors["population"][0] == PRIMARY
    assert FALLBACK_REASONS[int(tensors["fallback"][0])] == ""  # the model serves it
    lane_paths = tensors["goal_mask"][0] & ~tensors["goal_is_map_free"][0]
    assert lane_paths.sum() >= 2  # left and right at the junction ahead
    ends_north = tensors["goal_paths"][0, lane_paths, :, 0].max(-1).values  # actor frame: x north
    assert (ends_north > 15.0).all()  # every lane path runs ahead, through the junction
    assert LABEL_KINDS[int(tensors["label_kind"][0])] == "lane"
    assert tensors["trainable"][0]  # it moves more than min_motion over the window: trains
    assert "standing now, served by the model: 1;" in samples.summary.population_line()
    batch = Batch.from_tensors(tensors, torch.tensor([0]))
    net = ConstantVelocity(FUTURE, DT)(batch)
    assert torch.equal(Fallbacks(None, DT, FUTURE)(net, batch).trajectories, net.trajectories)


def test_population_moving_leaves_the_standing_actor_out_of_the_scores_but_trains_on_it():
    samples = built(standing_start_scene(), "moving")
    assert samples.summary.not_evaluated["standing"] == 1
    assert samples.tensors["trainable"].tolist() == [True]
    assert samples.tensors["population"].tolist() == [0]


def test_a_standing_actor_that_stays_is_the_model_s_on_a_lane_and_the_fallback_s_off_the_map():
    stays = built(standing_start_scene(accel=0.0), "focal").tensors
    assert FALLBACK_REASONS[int(stays["fallback"][0])] == ""
    assert not stays["trainable"][0]  # parked over the window: scored, never trained on
    off_map = built(standing_start_scene(offset=(400.0, 0.0), accel=0.0), "focal")
    tensors = off_map.tensors
    assert not (tensors["goal_mask"][0] & ~tensors["goal_is_map_free"][0]).any()
    assert FALLBACK_REASONS[int(tensors["fallback"][0])] == "stationary"
    assert off_map.summary.fallbacks["stationary"] == 1
