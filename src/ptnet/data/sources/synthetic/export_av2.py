"""The synthetic town as an Argoverse 2 motion-forecasting dataset.

``python -m ptnet.data.sources.synthetic.export_av2 out=<dir> scenarios=N [seed=S] [val=0.1]
[test=0.1] [withhold_test_futures=true] [workers=1] [chunk_logs=32] [KEY=VALUE ...]``; every
other ``KEY=VALUE`` sets a :class:`SyntheticTownConfig` field (ranges as ``low,high``), except
``num_logs`` (as many logs as ``N`` scenarios need) and ``history_steps`` / ``future_steps`` /
``dt`` (fixed by AV2).

The logs are generated ``chunk_logs`` (default :data:`CHUNK_LOGS`) at a time and the chunk's
windows written before the next one, so memory does not grow with ``N`` (about 0.35 GB per
process for the default town). ``workers=W`` spreads the chunks over ``W`` spawned processes:
each generates a chunk, this process assigns the chunks' logs to the splits in log order, the
worker writes its chunk and takes the next; a worker's error fails the export. The files do not
depend on ``workers`` or ``chunk_logs``.

Layout (``out`` must be new or empty):

* ``<out>/{train,val,test}/<scenario_id>/scenario_<scenario_id>.parquet`` (the bytes av2's
  ``serialize_argoverse_scenario_parquet`` writes, see :func:`scenario_frame`) and
  ``log_map_archive_<scenario_id>.json`` (the AV2 map schema), readable by
  :class:`~ptnet.data.sources.av2.motion.Av2MotionSource` (``data=av2``);
* with ``withhold_test_futures=true`` (default) the test parquets hold the 50 observed steps
  only (like the AV2 test download) and ``<out>/test_full/`` holds the same scenarios with all
  110 steps in the same layout (a split folder a scorer can read); with ``false`` ``test/``
  holds all 110 steps and there is no ``test_full/``;
* ``<out>/town_export.json``: the seed, the town configuration (``num_logs``: ``ceil(N / windows
  per log) + 3`` doubled until the splits are full, the logs the exporter once generated at
  once), each scenario's split, log, town and window, and the lane id mapping (town lane id ->
  its AV2 segment ids, per town).

Scenarios: the town of :func:`generate_scenarios` with AV2's grid (10 Hz, 110 steps, the first 50
observed, ``current_index`` 49; history steps carry the town's tracker noise) in windows every
``window_stride`` seconds (default :data:`WINDOW_STRIDE`, disjoint windows) of ``log_duration``
logs. Scenario ``f"town{t}-s{seed}-log{l:04d}-step{start:03d}"`` is the window of log ``l`` (town
``t = l % towns``) starting at recording step ``start``; timestamps are ``(start + k) * 1e8`` ns
on the log's clock, ``city_name`` :data:`CITY_NAME`, ``map_id`` the town, ``slice_id``
``f"s{seed}-log{l:04d}"``. Splits are by log: logs go in order to the split furthest below its
share of ``N`` (``round(val N)`` val, ``round(test N)`` test, the rest train), a log's windows
all to one split (the last log of a split may give only some); so no log is in two splits.

The tracks and their categories: :mod:`.export_av2_scenarios`; the map: :mod:`.export_av2_map`; the
assignment of logs to splits: :mod:`.export_av2_splits`.

Not exported: the town's stop signs (AV2 maps have none; the drivers still stop at them), speed
limits, lane kinds and conflicts, vehicle sizes, and the noise-free history.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
import traceback
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, fields, replace
from difflib import get_close_matches
from functools import partial
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, get_type_hints

import numpy as np

from ptnet.config_checks import require_count
from ptnet.data.scenario import VEHICLE, Lane, Scenario
from ptnet.data.sources.synthetic.config import SyntheticTownConfig, parse_value
from ptnet.data.sources.synthetic.export_av2_map import TownMap, town_map
from ptnet.data.sources.synthetic.export_av2_scenarios import (
    CITY_NAME,
    OBSERVED_STEPS,
    SCENARIO_STEPS,
    av2_town_config,
    focal_candidates,
    scenario_frame,
    track_categories,
)
from ptnet.data.sources.synthetic.export_av2_splits import (
    SPLITS,
    LogAssignment,
    log_chunks,
    split_targets,
)
from ptnet.data.sources.synthetic.generate import generate_scenarios

WINDOW_STRIDE = 11.0
"""Default seconds between window starts: disjoint 11 s scenarios (2 per 30 s log)."""
FULL_TEST = "test_full"
MANIFEST = "town_export.json"
FIXED_FIELDS = ("num_logs", "history_steps", "future_steps", "dt")
"""Town fields the exporter sets itself."""


@dataclass(frozen=True)
class ExportedScenario:
    """Where one town window went.

    Attributes:
        scenario_id: the AV2 scenario id (and folder name).
        split: ``"train"``, ``"val"`` or ``"test"``.
        town_scenario_id: the id :func:`generate_scenarios` gives the window.
        log: log index; town: town index; start: first recording step of the window.
        focal_track_id: the focal track.
    """

    scenario_id: str
    split: str
    town_scenario_id: str
    log: int
    town: int
    start: int
    focal_track_id: str


SegmentIds = dict[int, dict[str, list[int]]]
"""Town index -> :attr:`TownMap.segment_ids`."""


class _ChunkWriter:
    """Generates a chunk of logs, chooses the focal of each window and writes the windows the
    splits take (one writer per process; it maps each town once, when it first writes it).

    Args:
        out: the export folder (split folders made).
        seed: seed of the town and of the focal draws.
        config: the town, before :func:`av2_town_config`.
        withhold_test_futures: as :func:`export_town`.
    """

    def __init__(
        self, out: Path, seed: int, config: SyntheticTownConfig, withhold_test_futures: bool
    ) -> None:
        self.out = out
        self.seed = seed
        self.config = config
        self.withhold_test_futures = withhold_test_futures
        self.maps: dict[int, tuple[TownMap, bytes]] = {}
        self.logs = range(0)
        self.usable: list[list[tuple[Scenario, int, int]]] = []

    def prepare(self, logs: range) -> list[int]:
        """Generate ``logs`` and keep each log's usable windows ``(scenario, start, focal
        index)``, those with a focal candidate; returns their number per log."""
        town_config = av2_town_config(self.config, logs.stop)
        starts = town_config.window_starts.tolist()
        self.logs = logs
        self.usable = [[] for _ in logs]
        for i, scenario in enumerate(generate_scenarios(town_config, self.seed, logs)):
            row, window = divmod(i, len(starts))  # log-major order, windows by start
            tracks = scenario.tracks
            candidates = np.flatnonzero(
                focal_candidates(
                    np.stack([t.position for t in tracks]),
                    np.stack([t.valid for t in tracks]),
                    np.array([t.type == VEHICLE for t in tracks]),
                    scenario.current_index,
                )
            )
            if len(candidates):
                rng = np.random.default_rng([self.seed, logs[row], starts[window]])
                self.usable[row].append((scenario, starts[window], int(rng.choice(candidates))))
        return [len(windows) for windows in self.usable]

    def _town_map(self, town: int, lanes: dict[str, Lane]) -> bytes:
        """The map archive of ``town`` as JSON bytes (built on first use)."""
        if town not in self.maps:
            built = town_map(lanes, self.config.lane_width)
            self.maps[town] = built, json.dumps(built.archive, separators=(",", ":")).encode()
        return self.maps[town][1]

    def write(self, taken: Sequence[tuple[str, int]]) -> tuple[list[ExportedScenario], SegmentIds]:
        """Write the first ``count`` usable windows of each prepared log to ``split`` (``taken``
        per log as :func:`assign_logs` gives it) and forget the chunk; returns what went where,
        in order, and the segment ids of the towns written."""
        exported = []
        for log, windows, (split, count) in zip(self.logs, self.usable, taken, strict=True):
            town = log % self.config.towns
            slice_id = f"s{self.seed}-log{log:04d}"
            for scenario, start, focal in windows[:count]:
                archive = self._town_map(town, scenario.lanes)
                scenario_id = f"town{town}-s{self.seed}-log{log:04d}-step{start:03d}"
                categories = track_categories(
                    np.stack([t.position for t in scenario.tracks]),
                    np.stack([t.valid for t in scenario.tracks]),
                    focal,
                )
                frame = partial(
                    scenario_frame, scenario, scenario_id, categories, start, map_id=town
                )
                full = frame(SCENARIO_STEPS, slice_id=slice_id)
                if split == "test" and self.withhold_test_futures:
                    _write(self.out / FULL_TEST / scenario_id, scenario_id, full, archive)
                    observed = frame(OBSERVED_STEPS, slice_id=slice_id)
                    _write(self.out / split / scenario_id, scenario_id, observed, archive)
                else:
                    _write(self.out / split / scenario_id, scenario_id, full, archive)
                exported.append(
                    ExportedScenario(
                        scenario_id, split, scenario.id, log, town, start, scenario.tracks[focal].id
                    )
                )
        self.logs, self.usable = range(0), []
        towns = {e.town for e in exported}
        return exported, {town: self.maps[town][0].segment_ids for town in sorted(towns)}


def _write(folder: Path, scenario_id: str, frame: Any, archive: bytes) -> None:
    """The scenario parquet of ``frame`` (:func:`scenario_frame`) and the map ``archive``
    (JSON bytes) into the new ``folder``."""
    folder.mkdir(parents=True)
    frame.to_parquet(folder / f"scenario_{scenario_id}.parquet")
    (folder / f"log_map_archive_{scenario_id}.json").write_bytes(archive)


def _export_worker(pipe: Connection, writer_args: tuple[Any, ...]) -> None:
    """A worker process: for each chunk ``logs`` the pipe sends (until ``None``), sends
    ``("windows", counts)`` (:meth:`_ChunkWriter.prepare`), receives ``taken`` and sends
    ``("written", exported, segment_ids)``; on an error sends ``("failed", error, traceback)``."""
    try:
        writer = _ChunkWriter(*writer_args)
        while (logs := pipe.recv()) is not None:
            pipe.send(("windows", writer.prepare(logs)))
            pipe.send(("written", *writer.write(pipe.recv())))
    except Exception as error:
        pipe.send(("failed", error, traceback.format_exc()))


def _export_in_workers(
    workers: int,
    writer_args: tuple[Any, ...],
    chunks: Iterator[range],
    assignment: LogAssignment,
) -> list[tuple[list[ExportedScenario], SegmentIds]]:
    """:meth:`_ChunkWriter.write`'s result for each chunk, in order, from ``workers`` spawned
    processes: each generates a chunk, the parent assigns the chunks' logs in order and the
    worker writes its chunk, then takes the next chunk until the splits are full (at most
    ``workers - 1`` chunks are generated for nothing).

    Raises:
        Exception: the error of a worker that fails (from a RuntimeError with its traceback),
            or RuntimeError if one exits without a word; the other workers are then terminated.
    """
    context = multiprocessing.get_context("spawn")
    pipes: list[Connection] = []
    processes = []
    try:
        for _ in range(workers):
            here, there = context.Pipe()
            process = context.Process(target=_export_worker, args=(there, writer_args))
            process.start()
            there.close()
            pipes.append(here)
            processes.append(process)
        chunk_logs: list[range] = []  # by chunk number
        owners: list[int] = []  # the worker of each chunk
        chunk_of_worker: dict[int, int] = {}
        windows: dict[int, Sequence[int]] = {}  # of the chunks generated but not yet assigned
        assigned = 0
        results: dict[int, tuple[list[ExportedScenario], SegmentIds]] = {}

        def hand_out(worker: int) -> None:
            chunk_of_worker[worker] = len(chunk_logs)
            chunk_logs.append(next(chunks))
            owners.append(worker)
            pipes[worker].send(chunk_logs[-1])

        for worker in range(workers):
            hand_out(worker)
        busy = set(range(workers))
        while busy:
            for pipe in wait([pipes[w] for w in busy]):
                worker = pipes.index(pipe)
                try:
                    kind, *message = pipe.recv()
                except EOFError:
                    processes[worker].join(timeout=5)
                    raise RuntimeError(
                        f"export worker {processes[worker].pid} exited with code "
                        f"{processes[worker].exitcode} before finishing its chunk"
                    ) from None
                if kind == "failed":
                    error, text = message
                    where = f"in export worker {processes[worker].pid}:\n{text}"
                    raise error from RuntimeError(where)
                if kind == "windows":
                    windows[chunk_of_worker[worker]] = message[0]
                    while assigned in windows:
                        taken = assignment.take(chunk_logs[assigned], windows.pop(assigned))
                        pipes[owners[assigned]].send(taken)
                        assigned += 1
                else:
                    results[chunk_of_worker[worker]] = (message[0], message[1])
                    if assignment.full:
                        pipe.send(None)
                        busy.discard(worker)
                    else:
                        hand_out(worker)
        for process in processes:
            process.join()
        return [results[chunk] for chunk in range(len(chunk_logs))]
    finally:
        for process in processes:
            if process.is_alive():
                process.terminate()
            process.join()


CHUNK_LOGS = 32
"""Default logs generated and written at a time (per worker): about 250 MB of memory and
140 ms per log for the default town (fewer logs per chunk cost more time per log)."""


def export_town(
    out: str | Path,
    num_scenarios: int,
    seed: int = 0,
    config: SyntheticTownConfig | None = None,
    val: float = 0.1,
    test: float = 0.1,
    withhold_test_futures: bool = True,
    workers: int = 1,
    chunk_logs: int = CHUNK_LOGS,
) -> list[ExportedScenario]:
    """Write ``num_scenarios`` town scenarios as an AV2 motion-forecasting dataset under
    ``out`` (layout and rules in the module docstring), ``chunk_logs`` logs at a time; the files
    do not depend on ``workers`` or ``chunk_logs``.

    Args:
        out: a new or empty folder.
        num_scenarios: scenarios over all splits.
        seed: seed of the town (and of the focal draws).
        config: the town (default :class:`SyntheticTownConfig` with ``window_stride``
            :data:`WINDOW_STRIDE`); ``num_logs``, ``history_steps`` and ``future_steps`` are set
            here.
        val / test: fractions of the scenarios in the val / test split.
        withhold_test_futures: test parquets with the 50 observed steps only (and the full ones
            under ``test_full/``), else with all 110.
        workers: processes that generate and write the chunks (1: this one; more: spawned
            ones, each mapping the towns it writes itself, about 1 s per default town).
        chunk_logs: logs generated at a time by each worker (memory grows with it, not with
            ``num_scenarios``).

    Returns:
        what went where, in log order (windows by start).

    Raises:
        ValueError: naming the argument that is out of range, or if ``out`` is not empty; the
            error of a worker that fails.
    """
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"out: {out} is not empty; give a new or empty folder")
    workers = require_count("workers", workers, 1, noun="worker count")
    chunk_logs = require_count("chunk_logs", chunk_logs, 1, noun="log count")
    targets = split_targets(num_scenarios, val, test)
    base = (
        config
        if config is not None
        else replace(SyntheticTownConfig(), window_stride=WINDOW_STRIDE)
    )
    per_log = len(av2_town_config(base, 1).window_starts)
    assignment = LogAssignment(targets, first_logs=-(-num_scenarios // per_log) + 3)
    chunks = log_chunks(assignment.first_logs, chunk_logs)
    for split in SPLITS:
        (out / split).mkdir(parents=True, exist_ok=True)
    writer_args = (out, seed, base, withhold_test_futures)
    if workers == 1:
        writer = _ChunkWriter(*writer_args)
        results = []
        while not assignment.full:
            logs = next(chunks)
            taken = assignment.take(logs, writer.prepare(logs))
            results.append(writer.write(taken))
    else:
        results = _export_in_workers(workers, writer_args, chunks, assignment)
    exported = [e for chunk_exported, _ in results for e in chunk_exported]
    segment_ids: SegmentIds = {}
    for _, chunk_segment_ids in results:
        segment_ids |= chunk_segment_ids
    manifest = {
        "seed": seed,
        "city_name": CITY_NAME,
        "withhold_test_futures": withhold_test_futures,
        "town_config": asdict(av2_town_config(base, assignment.num_logs)),
        "scenarios": [asdict(e) for e in exported],
        "lane_segments": {f"town{town}": segment_ids[town] for town in sorted(segment_ids)},
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return exported


OPTIONS: dict[str, type] = {
    "out": str,
    "scenarios": int,
    "seed": int,
    "val": float,
    "test": float,
    "withhold_test_futures": bool,
    "workers": int,
    "chunk_logs": int,
}
"""The exporter's own ``KEY=VALUE`` settings and their types (``out`` and ``scenarios`` are
required)."""


def parse_settings(settings: Sequence[str]) -> tuple[dict[str, Any], SyntheticTownConfig]:
    """The :func:`export_town` arguments (``num_scenarios`` from ``scenarios``) and the town
    configuration (``window_stride`` :data:`WINDOW_STRIDE` unless set) of ``KEY=VALUE``
    settings; later ones win.

    Raises:
        ValueError: naming the setting that is unknown, fixed, missing or does not parse.
    """
    town_types = get_type_hints(SyntheticTownConfig)
    town_fields = [item.name for item in fields(SyntheticTownConfig)]
    options: dict[str, Any] = {}
    town: dict[str, Any] = {"window_stride": WINDOW_STRIDE}
    for setting in settings:
        key, equals, text = setting.partition("=")
        if not equals:
            raise ValueError(f"{setting!r}: expected KEY=VALUE")
        if key in FIXED_FIELDS:
            raise ValueError(f"{key}: set by the exporter (AV2's grid, logs as scenarios need)")
        if key not in OPTIONS and key not in town_fields:
            close = get_close_matches(key, [*OPTIONS, *town_fields], n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ValueError(f"{key}: neither an exporter setting nor a town field{hint}")
        kind = OPTIONS.get(key) or town_types[key]
        try:
            value = parse_value(text.strip(), kind)
        except ValueError as error:
            raise ValueError(f"{key}={text}: {error}") from None
        (options if key in OPTIONS else town)[key] = value
    missing = [key for key in ("out", "scenarios") if key not in options]
    if missing:
        raise ValueError(f"missing setting(s) {', '.join(f'{k}=...' for k in missing)}")
    options["num_scenarios"] = options.pop("scenarios")
    return options, SyntheticTownConfig(**town)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m ptnet.data.sources.synthetic.export_av2",
        description=__doc__.splitlines()[0],
        epilog="settings: out=DIR scenarios=N [seed=0] [val=0.1] [test=0.1] "
        "[withhold_test_futures=true] [workers=1] (processes generating and writing chunks of "
        f"logs) [chunk_logs={CHUNK_LOGS}] (logs per chunk; memory grows with it) and any "
        "SyntheticTownConfig field (ranges as low,high)",
    )
    parser.add_argument("settings", nargs="*", metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        options, config = parse_settings(args.settings)
        exported = export_town(config=config, **options)
    except ValueError as error:
        parser.error(str(error))
    seconds = time.perf_counter() - start
    out = Path(options["out"])
    size = sum(path.stat().st_size for path in out.rglob("*") if path.is_file())
    counts = ", ".join(f"{s} {sum(e.split == s for e in exported)}" for s in SPLITS)
    logs = len({e.log for e in exported})
    print(
        f"{len(exported)} scenarios ({counts}) from {logs} logs into {out} in {seconds:.1f} s "
        f"({1000 * seconds / len(exported):.0f} ms per scenario), "
        f"{size / len(exported) / 1e3:.0f} kB per scenario on disk"
    )


if __name__ == "__main__":
    main()
