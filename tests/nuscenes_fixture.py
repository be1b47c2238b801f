"""A tiny nuScenes dataset on disk, in the formats the real devkit reads.

:func:`write_nuscenes_fixture` writes under a root folder:

- ``<version>/*.json``: the 13 tables :class:`nuscenes.nuscenes.NuScenes` loads, with consistent
  tokens (32 hex digits, as in the real tables; never an underscore, which separates the parts of
  a prediction challenge token);
- ``maps/<token>.png``: the semantic-prior mask each ``map`` record names (tiny; the devkit only
  checks that it exists until a mask is asked for);
- ``maps/expansion/<location>.json``: a map-expansion (version 1.3) map per location;
- ``maps/prediction/prediction_scenes.json``: scene name -> ``"<instance>_<sample>"`` tokens.

The world (metres, global frame, x east, y north): an eastbound approach lane (x 100 -> 160,
y = 100) ends at a junction, where a straight lane connector continues east (to x = 180, then an
exit lane to x = 240) and a right-turn connector (radius 10 m, centre (160, 90)) turns south
(exit lane x = 170, y 90 -> 30). A westbound road (y = 104) runs the other way through the
junction. A STOP_SIGN stop line covers the approach lane at x 154..156; a PED_CROSSING stop line
covers the eastbound exit lane at x 182..184, before a pedestrian crossing.

Every scene holds the same traffic, sampled at 2 Hz (keyframe timestamps jitter by a few
milliseconds, as real ones do): a car turning right through the connector (6 m/s), a car going
straight (8 m/s), a bus on the westbound road (7 m/s, not annotated at keyframe 5), a parked car,
a pedestrian on the walkway (first annotated at keyframe 4) and a barrier (a category the
converter leaves out). The challenge asks for the two moving cars and the parked car at
keyframes 4 to 7.
"""

from __future__ import annotations

import hashlib
import json
import math
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from PIL import Image

from ptnet.data.sources.nuscenes.devkit import TABLES

SCENES = (
    ("train", "scene-0301", "boston-seaport"),
    ("val", "scene-0001", "boston-seaport"),
    ("test", "scene-0003", "singapore-onenorth"),
)
"""(our split, scene name, log location). The names are official nuScenes scene names:
``scene-0301`` is a train scene after the first 200 (challenge split "train"), ``scene-0001``
one of the first 200 train scenes (challenge split "train_val"), ``scene-0003`` a val scene
(challenge split "val")."""

CHALLENGE_KEYFRAMES = (4, 5, 6, 7)
"""Keyframes of every scene that are challenge samples ("now" steps)."""

CHALLENGE_AGENTS = ("turning_car", "straight_car", "parked_car")
"""Agents the challenge asks to predict at every challenge keyframe."""

LANE_HALF_WIDTH = 2.0
TURN_RADIUS = 10.0
FIRST_TIMESTAMP = 1_533_151_603_547_590
"""Microseconds since the Unix epoch of the first keyframe of the first scene."""

Pose = tuple[float, float, float]
"""``(x, y, yaw)``: metres and radians, counter-clockwise from +x."""


def _token(*parts: object) -> str:
    """A deterministic 32-hex-digit table token."""
    return hashlib.md5("/".join(map(str, parts)).encode()).hexdigest()


def _map_token(*parts: object) -> str:
    """A deterministic map-expansion token (UUID text, as in the real maps)."""
    return str(uuid.UUID(hex=_token("map", *parts)))


def _yaw_quaternion(yaw: float) -> list[float]:
    """Rotation ``[w, x, y, z]`` by ``yaw`` radians about +z."""
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


# -- traffic ----------------------------------------------------------------------------------


def _turning_car(t: float) -> Pose:
    """Along the approach lane from x = 120, right through the connector, then south."""
    s = 20.0 + 6.0 * t  # metres from the start of the approach lane
    if s <= 60.0:
        return 100.0 + s, 100.0, 0.0
    angle = (s - 60.0) / TURN_RADIUS
    if angle <= math.pi / 2:
        return 160.0 + TURN_RADIUS * math.sin(angle), 90.0 + TURN_RADIUS * math.cos(angle), -angle
    return 170.0, 90.0 - (s - 60.0 - TURN_RADIUS * math.pi / 2), -math.pi / 2


def _always(keyframe: int) -> bool:
    return True


@dataclass(frozen=True)
class _Agent:
    name: str
    category: str
    attribute: str
    size: tuple[float, float, float]  # width, length, height (metres)
    pose: Callable[[float], Pose]  # seconds since the first keyframe -> pose
    keyframes: Callable[[int], bool]  # keyframe index -> annotated there


AGENTS = (
    _Agent("turning_car", "vehicle.car", "vehicle.moving", (1.9, 4.6, 1.7), _turning_car, _always),
    _Agent(
        "straight_car",
        "vehicle.car",
        "vehicle.moving",
        (1.8, 4.4, 1.5),
        lambda t: (130.0 + 8.0 * t, 100.0, 0.0),
        _always,
    ),
    _Agent(
        "bus",
        "vehicle.bus.rigid",
        "vehicle.moving",
        (2.9, 11.5, 3.4),
        lambda t: (235.0 - 7.0 * t, 104.0, math.pi),
        lambda k: k != 5,
    ),
    _Agent(
        "parked_car",
        "vehicle.car",
        "vehicle.parked",
        (1.9, 4.5, 1.6),
        lambda t: (130.0, 112.0, math.pi / 2),
        _always,
    ),
    _Agent(
        "pedestrian",
        "human.pedestrian.adult",
        "pedestrian.moving",
        (0.7, 0.7, 1.8),
        lambda t: (140.0 + 1.4 * (t - 2.0), 109.0, 0.0),
        lambda k: k >= 4,
    ),
    _Agent(
        "barrier",
        "movable_object.barrier",
        "",
        (0.5, 2.0, 1.0),
        lambda t: (158.0, 96.5, 0.0),
        _always,
    ),
)

ATTRIBUTES = ("vehicle.moving", "vehicle.parked", "pedestrian.moving")
EGO_POSE: Pose = (150.0, 113.0, 0.0)
"""The ego vehicle waits in the car park; it is not annotated (as in nuScenes)."""


def _keyframe_time(index: int) -> float:
    """Seconds from a scene's first keyframe to keyframe ``index``: 2 Hz with a few ms jitter."""
    return 0.5 * index + 0.001 * ((7 * index) % 9 - 4) * (index > 0)


# -- tables -----------------------------------------------------------------------------------


def _write_tables(folder: Path, num_keyframes: int) -> dict:
    """Write the 13 tables; returns the scenes' sample tokens, instance tokens and challenge."""
    tables: dict[str, list[dict]] = {name: [] for name in TABLES}
    categories = sorted({agent.category for agent in AGENTS})
    for name in categories:
        tables["category"].append(
            {"token": _token("category", name), "name": name, "description": name}
        )
    for name in ATTRIBUTES:
        tables["attribute"].append(
            {"token": _token("attribute", name), "name": name, "description": name}
        )
    for level, label in enumerate(("v0-40", "v40-60", "v60-80", "v80-100"), start=1):
        tables["visibility"].append(
            {"token": str(level), "level": label, "description": f"visibility {label}"}
        )
    lidar = _token("sensor", "LIDAR_TOP")
    tables["sensor"].append({"token": lidar, "channel": "LIDAR_TOP", "modality": "lidar"})

    samples: dict[str, list[str]] = {}
    instances: dict[str, dict[str, str]] = {}
    challenge: dict[str, list[str]] = {}
    logs_by_location: dict[str, list[str]] = {}
    for scene_index, (_, scene_name, location) in enumerate(SCENES):
        log = _token("log", scene_name)
        logs_by_location.setdefault(location, []).append(log)
        tables["log"].append(
            {
                "token": log,
                "logfile": f"n015-2018-08-01-16-32-59+0800-{scene_name}",
                "vehicle": "n015",
                "date_captured": "2018-08-01",
                "location": location,
            }
        )
        calibration = _token("calibrated_sensor", scene_name)
        tables["calibrated_sensor"].append(
            {
                "token": calibration,
                "sensor_token": lidar,
                "translation": [0.94, 0.0, 1.84],
                "rotation": _yaw_quaternion(-math.pi / 2),
                "camera_intrinsic": [],
            }
        )
        start = FIRST_TIMESTAMP + scene_index * 60_000_000
        times = [start + round(1e6 * _keyframe_time(k)) for k in range(num_keyframes)]
        tokens = [_token("sample", scene_name, k) for k in range(num_keyframes)]
        samples[scene_name] = tokens
        scene = _token("scene", scene_name)
        tables["scene"].append(
            {
                "token": scene,
                "log_token": log,
                "nbr_samples": num_keyframes,
                "first_sample_token": tokens[0],
                "last_sample_token": tokens[-1],
                "name": scene_name,
                "description": "junction with a right turn, a stop sign and a parked car",
            }
        )
        for k, (token, time) in enumerate(zip(tokens, times, strict=True)):
            tables["sample"].append(
                {
                    "token": token,
                    "timestamp": time,
                    "prev": tokens[k - 1] if k > 0 else "",
                    "next": tokens[k + 1] if k + 1 < num_keyframes else "",
                    "scene_token": scene,
                }
            )
            data = _token("sample_data", scene_name, k)
            tables["ego_pose"].append(
                {
                    "token": data,
                    "timestamp": time,
                    "rotation": _yaw_quaternion(EGO_POSE[2]),
                    "translation": [EGO_POSE[0], EGO_POSE[1], 0.0],
                }
            )
            tables["sample_data"].append(
                {
                    "token": data,
                    "sample_token": token,
                    "ego_pose_token": data,
                    "calibrated_sensor_token": calibration,
                    "timestamp": time,
                    "fileformat": "pcd",
                    "is_key_frame": True,
                    "height": 0,
                    "width": 0,
                    "filename": f"samples/LIDAR_TOP/{scene_name}__LIDAR_TOP__{time}.pcd.bin",
                    "prev": _token("sample_data", scene_name, k - 1) if k > 0 else "",
                    "next": (
                        _token("sample_data", scene_name, k + 1) if k + 1 < num_keyframes else ""
                    ),
                }
            )
        instances[scene_name] = {}
        for agent in AGENTS:
            instance = _token("instance", scene_name, agent.name)
            instances[scene_name][agent.name] = instance
            annotated = [k for k in range(num_keyframes) if agent.keyframes(k)]
            ann_tokens = [_token("sample_annotation", instance, k) for k in annotated]
            for i, k in enumerate(annotated):
                x, y, yaw = agent.pose(_keyframe_time(k))
                tables["sample_annotation"].append(
                    {
                        "token": ann_tokens[i],
                        "sample_token": tokens[k],
                        "instance_token": instance,
                        "visibility_token": "4",
                        "attribute_tokens": (
                            [_token("attribute", agent.attribute)] if agent.attribute else []
                        ),
                        "translation": [x, y, 0.5 * agent.size[2]],
                        "size": list(agent.size),
                        "rotation": _yaw_quaternion(yaw),
                        "prev": ann_tokens[i - 1] if i > 0 else "",
                        "next": ann_tokens[i + 1] if i + 1 < len(ann_tokens) else "",
                        "num_lidar_pts": 120,
                        "num_radar_pts": 3,
                    }
                )
            tables["instance"].append(
                {
                    "token": instance,
                    "category_token": _token("category", agent.category),
                    "nbr_annotations": len(ann_tokens),
                    "first_annotation_token": ann_tokens[0],
                    "last_annotation_token": ann_tokens[-1],
                }
            )
        challenge[scene_name] = [
            f"{instances[scene_name][name]}_{tokens[k]}"
            for k in CHALLENGE_KEYFRAMES
            for name in CHALLENGE_AGENTS
        ]
    for location, logs in logs_by_location.items():
        token = _token("map", location)
        filename = f"maps/{token}.png"
        Image.new("L", (4, 4), color=255).save(folder.parent / filename)
        tables["map"].append(
            {"token": token, "log_tokens": logs, "category": "semantic_prior", "filename": filename}
        )
    for name, records in tables.items():
        (folder / f"{name}.json").write_text(json.dumps(records, indent=0))
    return {"samples": samples, "instances": instances, "challenge": challenge}


# -- map expansion ----------------------------------------------------------------------------


def _straight_path(start: tuple[float, float], end: tuple[float, float]) -> dict:
    """An arcline path going straight from ``start`` to ``end``."""
    yaw = math.atan2(end[1] - start[1], end[0] - start[0])
    return {
        "start_pose": [start[0], start[1], yaw],
        "end_pose": [end[0], end[1], yaw],
        "shape": "LSL",
        "radius": 999.999,
        "segment_length": [0.0, math.dist(start, end), 0.0],
    }


def _right_turn_path(start: Pose, radius: float) -> dict:
    """An arcline path turning right (clockwise) by 90 degrees from pose ``start``."""
    x, y, yaw = start
    cx, cy = x + radius * math.sin(yaw), y - radius * math.cos(yaw)  # centre, right of start
    end_yaw = yaw - math.pi / 2
    end = (cx - radius * math.sin(end_yaw), cy + radius * math.cos(end_yaw))
    return {
        "start_pose": [x, y, yaw],
        "end_pose": [end[0], end[1], end_yaw],
        "shape": "RSR",
        "radius": radius,
        "segment_length": [radius * math.pi / 2, 0.0, 0.0],
    }


def _path_points(path: dict, count: int = 9) -> list[tuple[float, float]]:
    """``count`` points along an arcline path made by the two builders above."""
    x, y, yaw = path["start_pose"]
    length = sum(path["segment_length"])
    points = []
    for i in range(count):
        s = length * i / (count - 1)
        if path["shape"] == "RSR":
            r = path["radius"]
            turned = s / r
            cx, cy = x + r * math.sin(yaw), y - r * math.cos(yaw)
            heading = yaw - turned
            points.append((cx - r * math.sin(heading), cy + r * math.cos(heading)))
        else:
            points.append((x + s * math.cos(yaw), y + s * math.sin(yaw)))
    return points


def _rectangle(x0: float, x1: float, y0: float, y1: float) -> list[tuple[float, float]]:
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


class _MapWriter:
    """Collects the records of one map-expansion file."""

    def __init__(self, location: str):
        self.location = location
        self.layers: dict[str, list[dict]] = {
            name: []
            for name in (
                "polygon",
                "line",
                "node",
                "drivable_area",
                "road_segment",
                "road_block",
                "lane",
                "ped_crossing",
                "walkway",
                "stop_line",
                "carpark_area",
                "road_divider",
                "lane_divider",
                "traffic_light",
                "lane_connector",
            )
        }
        self.arcline_path_3: dict[str, list[dict]] = {}
        self.connectivity: dict[str, dict[str, list[str]]] = {}
        self.tokens: dict[str, str] = {}

    def token(self, name: str) -> str:
        """The token of the record called ``name`` (made on first use)."""
        return self.tokens.setdefault(name, _map_token(self.location, name))

    def _nodes(self, points: list[tuple[float, float]]) -> list[str]:
        tokens = []
        for x, y in points:
            token = _map_token(self.location, "node", len(self.layers["node"]))
            self.layers["node"].append({"token": token, "x": x, "y": y})
            tokens.append(token)
        return tokens

    def polygon(self, points: list[tuple[float, float]]) -> str:
        token = _map_token(self.location, "polygon", len(self.layers["polygon"]))
        self.layers["polygon"].append(
            {"token": token, "exterior_node_tokens": self._nodes(points), "holes": []}
        )
        return token

    def line(self, points: list[tuple[float, float]]) -> str:
        token = _map_token(self.location, "line", len(self.layers["line"]))
        self.layers["line"].append({"token": token, "node_tokens": self._nodes(points)})
        return token

    def lane(self, name: str, paths: list[dict], connector: bool = False) -> None:
        """A lane (or lane connector) with a polygon ``LANE_HALF_WIDTH`` either side of it."""
        centre = [p for path in paths for p in _path_points(path)]
        left, right = [], []
        for i, (x, y) in enumerate(centre):
            a, b = centre[max(i - 1, 0)], centre[min(i + 1, len(centre) - 1)]
            yaw = math.atan2(b[1] - a[1], b[0] - a[0])
            nx, ny = -math.sin(yaw) * LANE_HALF_WIDTH, math.cos(yaw) * LANE_HALF_WIDTH
            left.append((x + nx, y + ny))
            right.append((x - nx, y - ny))
        record = {"token": self.token(name), "polygon_token": self.polygon(left + right[::-1])}
        if connector:
            self.layers["lane_connector"].append(record)
        else:
            record |= {
                "lane_type": "CAR",
                "from_edge_line_token": self.line([left[0], right[0]]),
                "to_edge_line_token": self.line([left[-1], right[-1]]),
                "left_lane_divider_segments": [],
                "right_lane_divider_segments": [],
            }
            self.layers["lane"].append(record)
        self.arcline_path_3[record["token"]] = paths

    def connect(self, before: str, after: str) -> None:
        for name in (before, after):
            self.connectivity.setdefault(self.token(name), {"incoming": [], "outgoing": []})
        self.connectivity[self.token(before)]["outgoing"].append(self.token(after))
        self.connectivity[self.token(after)]["incoming"].append(self.token(before))

    def json(self) -> dict:
        return {
            "version": "1.3",
            "canvas_edge": [300.0, 300.0],
            **self.layers,
            "arcline_path_3": self.arcline_path_3,
            "connectivity": self.connectivity,
        }


def _junction_map(location: str) -> _MapWriter:
    """The junction of the module docstring as map-expansion records."""
    m = _MapWriter(location)
    m.lane(
        "approach",
        [
            _straight_path((100.0, 100.0), (130.0, 100.0)),
            _straight_path((130.0, 100.0), (160.0, 100.0)),
        ],
    )
    m.lane("straight_connector", [_straight_path((160.0, 100.0), (180.0, 100.0))], connector=True)
    m.lane("right_connector", [_right_turn_path((160.0, 100.0, 0.0), TURN_RADIUS)], connector=True)
    m.lane("east_exit", [_straight_path((180.0, 100.0), (240.0, 100.0))])
    m.lane("south_exit", [_straight_path((170.0, 90.0), (170.0, 30.0))])
    m.lane("west_entry", [_straight_path((240.0, 104.0), (180.0, 104.0))])
    m.lane("west_connector", [_straight_path((180.0, 104.0), (160.0, 104.0))], connector=True)
    m.lane("west_exit", [_straight_path((160.0, 104.0), (100.0, 104.0))])
    for before, after in (
        ("approach", "straight_connector"),
        ("approach", "right_connector"),
        ("straight_connector", "east_exit"),
        ("right_connector", "south_exit"),
        ("west_entry", "west_connector"),
        ("west_connector", "west_exit"),
    ):
        m.connect(before, after)

    road = m.polygon(
        [(100, 98), (160, 98), (168, 30), (172, 30), (180, 98), (240, 98), (240, 106), (100, 106)]
    )
    m.layers["drivable_area"].append({"token": m.token("drivable_area"), "polygon_tokens": [road]})
    m.layers["road_segment"].append(
        {
            "token": m.token("junction"),
            "polygon_token": m.polygon(_rectangle(160, 180, 80, 106)),
            "is_intersection": True,
            "drivable_area_token": m.token("drivable_area"),
        }
    )
    m.layers["road_block"].append(
        {
            "token": m.token("approach_block"),
            "polygon_token": m.polygon(_rectangle(100, 160, 98, 102)),
            "from_edge_line_token": m.line([(100, 98), (100, 102)]),
            "to_edge_line_token": m.line([(160, 98), (160, 102)]),
            "road_segment_token": None,
        }
    )
    m.layers["road_divider"].append(
        {
            "token": m.token("divider"),
            "line_token": m.line([(100, 102), (160, 102)]),
            "road_segment_token": None,
        }
    )
    m.layers["ped_crossing"].append(
        {
            "token": m.token("crossing"),
            "polygon_token": m.polygon(_rectangle(185, 189, 97, 107)),
            "road_segment_token": None,
        }
    )
    m.layers["walkway"].append(
        {"token": m.token("walkway"), "polygon_token": m.polygon(_rectangle(100, 240, 107, 111))}
    )
    m.layers["carpark_area"].append(
        {
            "token": m.token("carpark"),
            "polygon_token": m.polygon(_rectangle(120, 160, 111, 120)),
            "orientation": math.pi / 2,
            "road_block_token": None,
        }
    )
    for name, kind, x0, crossings in (
        ("stop_sign", "STOP_SIGN", 154.0, []),
        ("crossing_stop", "PED_CROSSING", 182.0, [m.token("crossing")]),
    ):
        m.layers["stop_line"].append(
            {
                "token": m.token(name),
                "polygon_token": m.polygon(_rectangle(x0, x0 + 2.0, 98.0, 102.0)),
                "stop_line_type": kind,
                "ped_crossing_tokens": crossings,
                "traffic_light_tokens": [],
                "road_block_token": m.token("approach_block") if kind == "STOP_SIGN" else None,
            }
        )
    return m


# -- the whole dataset ------------------------------------------------------------------------


def write_nuscenes_fixture(
    root: Path, version: str = "v1.0-trainval", num_keyframes: int = 20
) -> dict:
    """Write the dataset of the module docstring under ``root`` and describe it.

    Args:
        root: dataset root (the devkit's ``dataroot``); created if missing.
        version: name of the table folder.
        num_keyframes: keyframes per scene (2 Hz), at least 8 (the challenge keyframes).

    Returns:
        ``root``, ``version``; ``scenes``: our split -> scene name; ``locations``: scene name ->
        log location; ``map_files``: location -> map-expansion file; ``samples``: scene name ->
        keyframe sample tokens in time order; ``instances``: scene name -> agent name (see
        :data:`AGENTS`) -> instance token; ``challenge``: scene name -> challenge tokens;
        ``lanes``: location -> lane name -> lane token; ``stop_lines``: location -> name
        (``"stop_sign"``, ``"crossing_stop"``) -> stop line token.
    """
    if num_keyframes < max(CHALLENGE_KEYFRAMES) + 1:
        raise ValueError(f"num_keyframes must be >= {max(CHALLENGE_KEYFRAMES) + 1}")
    root = Path(root)
    tables = root / version
    for folder in (tables, root / "maps" / "expansion", root / "maps" / "prediction"):
        folder.mkdir(parents=True, exist_ok=True)
    written = _write_tables(tables, num_keyframes)
    (root / "maps" / "prediction" / "prediction_scenes.json").write_text(
        json.dumps(written["challenge"])
    )
    map_files, lanes, stop_lines = {}, {}, {}
    for location in sorted({location for _, _, location in SCENES}):
        writer = _junction_map(location)
        map_files[location] = root / "maps" / "expansion" / f"{location}.json"
        map_files[location].write_text(json.dumps(writer.json()))
        records = writer.layers["lane"] + writer.layers["lane_connector"]
        by_token = {token: name for name, token in writer.tokens.items()}
        lanes[location] = {by_token[r["token"]]: r["token"] for r in records}
        stop_lines[location] = {
            by_token[r["token"]]: r["token"] for r in writer.layers["stop_line"]
        }
    return {
        "root": root,
        "version": version,
        "scenes": {split: name for split, name, _ in SCENES},
        "locations": {name: location for _, name, location in SCENES},
        "map_files": map_files,
        **written,
        "lanes": lanes,
        "stop_lines": stop_lines,
    }
