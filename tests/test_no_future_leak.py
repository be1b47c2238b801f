"""No model input and no evaluated population sees the future, on every source.

Each test changes (or deletes) the future of one evaluated actor where the source reads it (the
scenario for the town and AV2 motion, whose velocities are recorded states; the annotation
files for the AV2 sensor logs and nuScenes, whose converters derive velocities from positions),
builds the samples again, and checks that every net input of every actor present both times
(the :class:`~ptnet.data.batch.Batch` fields except the labels) and the evaluated population
(who has ``population != NOT_EVALUATED``, with which group and fallback reason) are identical
bit for bit, while the changed actor's labels did change.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import fields
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ptnet.data.batch import Batch
from ptnet.data.samples.builder import build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.data.samples.population import NOT_EVALUATED
from ptnet.data.samples.scene import SceneConfig
from ptnet.data.samples.store import SampleSet
from ptnet.data.sources.av2.motion import MOTION_CURRENT_INDEX, Av2MotionSource
from ptnet.data.sources.av2.sensor import Av2SensorSource
from ptnet.data.sources.synthetic.generate import generate_scenarios
from tests.test_av2 import (  # noqa: F401  (samples_root is a fixture)
    ALL_VAL,
    DT,
    FUTURE,
    HISTORY,
    MOTION_ID,
    SENSOR_LOGS,
    _copy_tree,
    samples_root,
)
from tests.test_export_av2 import SMALL_TOWN

# ruff: noqa: F811 (the imported fixture is a parameter of the tests)

LABELS = ("future", "future_exact", "future_heading", "future_speed", "goal_match", "has_future")
"""The ground-truth fields of a :class:`Batch`, which may change with the future."""
INPUTS = tuple(
    f.name for f in fields(Batch) if f.name not in (*LABELS, "scene", "population", "fallback")
)
"""Every other field a net reads (``scene`` is an index into the scenario list, no content;
``population`` and ``fallback`` are compared as the evaluated population)."""

SCENE = SceneConfig(enabled=True)
"""Every source builds the scene context too (the neighbours' histories and the lanes), so
that those inputs are checked as well."""

Actor = tuple[str, str]
"""(scenario id, track id): one sample."""


def by_actor(samples: SampleSet) -> dict[Actor, int]:
    """Sample row of every actor."""
    scenes = samples.tensors["scene"].tolist()
    return {
        (samples.scene_ids[scene], track): row
        for row, (scene, track) in enumerate(zip(scenes, samples.track_ids, strict=True))
    }


def evaluated(samples: SampleSet, rows: dict[Actor, int]) -> dict[Actor, tuple[int, int]]:
    """(population group, fallback reason) of every evaluated actor."""
    population, fallback = samples.tensors["population"], samples.tensors["fallback"]
    return {
        actor: (int(population[row]), int(fallback[row]))
        for actor, row in rows.items()
        if population[row] != NOT_EVALUATED
    }


def assert_no_future_leak(
    before: SampleSet, after: SampleSet, changed: Actor, scenes: set[str] | None = None
) -> None:
    """The evaluated population and the inputs of every actor built both times are the same
    in ``before`` and ``after`` (of the scenarios ``scenes``; None: all), the ``changed``
    actor is evaluated in both and its future differs."""
    rows = [
        {a: r for a, r in by_actor(s).items() if scenes is None or a[0] in scenes}
        for s in (before, after)
    ]
    population = evaluated(before, rows[0])
    assert changed in population, "the changed actor must be evaluated"
    assert evaluated(after, rows[1]) == population
    for actor in rows[0].keys() & rows[1].keys():
        for name in INPUTS:
            np.testing.assert_array_equal(
                before.tensors[name][rows[0][actor]].numpy(),
                after.tensors[name][rows[1][actor]].numpy(),
                err_msg=f"input {name} of {actor}",
            )
    first, second = (
        s.tensors["future"][r[changed]] for s, r in zip((before, after), rows, strict=True)
    )
    assert not np.array_equal(first.numpy(), second.numpy()), "the future must have changed"


def fastest_evaluated(samples: SampleSet, scene: str | None = None) -> Actor:
    """The evaluated actor with a recorded future (of scenario ``scene``) moving fastest now."""
    tensors = samples.tensors
    candidates = [
        (float(tensors["current_speed"][row]), actor)
        for actor, row in by_actor(samples).items()
        if tensors["population"][row] != NOT_EVALUATED
        and bool(tensors["has_future"][row])
        and (scene is None or actor[0] == scene)
    ]
    return max(candidates)[1]


def test_the_town_inputs_and_population_ignore_an_actors_future():
    scenarios = generate_scenarios(dataclasses.replace(SMALL_TOWN, num_logs=2), seed=0)
    config = SampleConfig(interaction=True, scene=SCENE)  # the leader fields too
    before = build_samples(scenarios, config, HISTORY, FUTURE, DT)
    for scenario in scenarios:
        changed = fastest_evaluated(before, scenario.id)
        c = scenario.current_index
        (index,) = [i for i, t in enumerate(scenario.tracks) if t.id == changed[1]]
        track = scenario.tracks[index]
        faster = track.position.copy()
        faster[c + 1 :] += 2.0 * (faster[c + 1 :] - faster[c])  # three times as far
        jumping = track.position.copy()
        jumping[c + 30 :] += 500.0  # a teleport: the training filter drops it
        lost = track.valid.copy()
        lost[c + 5 :] = False  # it leaves the view: its future is deleted
        for change in ({"position": faster}, {"position": jumping}, {"valid": lost}):
            tracks = list(scenario.tracks)
            tracks[index] = dataclasses.replace(track, **change)
            modified = dataclasses.replace(scenario, tracks=tracks)
            after = build_samples([modified], config, HISTORY, FUTURE, DT)
            assert_no_future_leak(before, after, changed, {scenario.id})


def test_the_av2_motion_inputs_and_population_ignore_the_focal_future(samples_root, tmp_path):
    root = _copy_tree(samples_root / "motion_forecasting", tmp_path / "motion")
    parquet = root / "val" / MOTION_ID / f"scenario_{MOTION_ID}.parquet"
    source = Av2MotionSource(root, splits=ALL_VAL)
    config = SampleConfig(population="focal", scene=SCENE)
    (scenario,) = source.load(f"val/{MOTION_ID}")
    before = build_samples([scenario], config, 49, FUTURE, DT)
    focal = next(track.id for track in scenario.tracks if track.focal)
    table = pd.read_parquet(parquet)
    future = (table["track_id"] == focal) & (table["timestep"] > MOTION_CURRENT_INDEX)
    table.loc[future, ["position_x", "velocity_x"]] += [3.0, 1.0]  # faster and off its lane
    table = table[~(future & (table["timestep"] > MOTION_CURRENT_INDEX + 40))]  # 2 s deleted
    table.to_parquet(parquet)
    (modified,) = source.load(f"val/{MOTION_ID}")
    after = build_samples([modified], config, 49, FUTURE, DT)
    assert_no_future_leak(before, after, (scenario.id, focal))


def test_the_av2_sensor_inputs_and_population_ignore_an_actors_later_sweeps(samples_root, tmp_path):
    root = _copy_tree(samples_root / "sensor", tmp_path / "sensor")
    log = root / "val" / SENSOR_LOGS[0]
    source = Av2SensorSource(root, HISTORY, FUTURE, DT, splits=ALL_VAL)
    config = SampleConfig(scene=SCENE)
    scenarios = list(source.load(f"val/{SENSOR_LOGS[0]}"))
    window = scenarios[3]  # current step 50 of the log (1 s between windows)
    now = int(window.id[-4:]) + window.current_index
    before = build_samples(scenarios, config, HISTORY, FUTURE, DT)
    changed = fastest_evaluated(before, window.id)
    table = pd.read_feather(log / "annotations.feather")
    stamps = table["timestamp_ns"].to_numpy(np.int64)
    step = np.round((stamps - stamps.min()) * 1e-9 / DT).astype(int)
    rows = table["track_uuid"].to_numpy(str) == changed[1]
    # a metre along the ego's x at the next two sweeps (a centred velocity fit reads them),
    # and every sweep from 2 s on deleted
    table.loc[rows & (step > now) & (step <= now + 2), "tx_m"] += 1.0
    table = table[~(rows & (step > now + 20))].reset_index(drop=True)
    table.to_feather(log / "annotations.feather")
    after = build_samples(list(source.load(f"val/{SENSOR_LOGS[0]}")), config, HISTORY, FUTURE, DT)
    # the windows whose current step is at or before the change's
    unchanged = {s.id for s in scenarios if int(s.id[-4:]) + s.current_index <= now}
    assert len(unchanged) == 4
    assert_no_future_leak(before, after, changed, unchanged)


def test_the_nuscenes_inputs_and_population_ignore_an_instances_future(tmp_path):
    pytest.importorskip("nuscenes")
    from ptnet.data.sources.nuscenes.source import NuScenesSource
    from tests.nuscenes_fixture import write_nuscenes_fixture

    now = 4  # the first challenge keyframe
    config = SampleConfig(population="predict", scene=SCENE)
    built = []
    for name, change in (("before", False), ("after", True)):
        dataset = write_nuscenes_fixture(tmp_path / name)  # a root per devkit instance
        if change:
            _change_straight_car_future(dataset, now)
        source = NuScenesSource(dataset["root"], dataset["version"])
        scenes = sorted(dataset["samples"])
        current = {f"{scene}-{dataset['samples'][scene][now]}" for scene in scenes}
        scenarios = [s for scene in scenes for s in source.load(scene) if s.id in current]
        assert len(scenarios) == 3
        built.append(build_samples(scenarios, config, 4, 12, 0.5))
    scene = scenes[0]
    changed = (
        f"{scene}-{dataset['samples'][scene][now]}",
        dataset["instances"][scene]["straight_car"],
    )
    assert_no_future_leak(*built, changed)


def _change_straight_car_future(dataset: dict, now: int) -> None:
    """In every scene of the nuScenes fixture ``dataset``, the straight car's annotations after
    keyframe ``now``: 2 m farther per keyframe and 1 m to the left, none after ``now + 2`` (the
    chain of ``next`` tokens ends there)."""
    path = Path(dataset["root"]) / dataset["version"] / "sample_annotation.json"
    records = json.loads(path.read_text())
    for scene, samples in dataset["samples"].items():
        instance = dataset["instances"][scene]["straight_car"]
        keyframe = {token: k for k, token in enumerate(samples)}
        for record in records:
            k = keyframe.get(record["sample_token"])
            if record["instance_token"] != instance or k is None or k <= now:
                continue
            record["translation"][0] += 2.0 * (k - now)
            record["translation"][1] += 1.0
            if k == now + 2:
                record["next"] = ""
    path.write_text(json.dumps(records))
