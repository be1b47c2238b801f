"""Accuracy by traffic: the most probable mode's ADE of one or more checkpoints on the same
actors, split by the traffic around each actor at the current step
(``python -m ptnet.tasks.traffic_split``).

A scene encoder (``model/encoder=scene``) can only gain where there is a scene to encode: other
actors near the actor, above all one ahead of it in its lane. The groups come from the scene
context (:mod:`ptnet.data.samples.scene`, in the actor's frame), from the other actors observed
at the current step (a neighbour seen only earlier does not count):

* :data:`GROUPS` ``alone``, ``1-2 near``, ``3+ near``: how many other actors are within
  ``radius`` metres (of the nearest ``data.samples.scene.max_agents`` kept);
* ``leader`` / ``no leader``: whether one of them is ahead in the actor's lane, ``0 < x <
  ahead_reach`` and ``|y| < ahead_lateral`` (metres, actor frame).

The actors are the evaluated ones (``population``) with a recorded future that the model serves;
those a fallback predicts are left out and counted. The samples are built once, with the scene
context, for every checkpoint (nets without a scene encoder ignore it), so every checkpoint must
share the sample settings apart from ``data.samples.scene``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import torch

from ptnet.checkpoint import config_differences
from ptnet.data.batch import Batch
from ptnet.data.samples.store import SampleSet
from ptnet.lit_module import TrajectoryModule
from ptnet.metrics.trajectory import displacement_errors, most_probable_mode

GROUPS = ("all", "alone", "1-2 near", "3+ near", "leader", "no leader")
"""The report's rows, in order (module docstring)."""


def check_distances(radius: float, ahead_reach: float, ahead_lateral: float) -> None:
    """Raises naming the setting unless every distance is a finite number of metres > 0."""
    for name, value in (
        ("radius", radius),
        ("ahead_reach", ahead_reach),
        ("ahead_lateral", ahead_lateral),
    ):
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if not (number and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be > 0 m, got {value!r}")


def shared_samples(stored: Sequence[Mapping], names: Sequence[str]) -> dict:
    """The sample settings (``data.samples``) of the checkpoints' configs ``stored`` (their
    ``"data"`` entries; ``names`` for messages) with the scene context on: the first's, with the
    scene settings of the first one that had it on (the defaults where none did).

    Raises:
        ValueError: two checkpoints differ in a sample setting other than the scene context's,
            or in the time grid; the message names the settings and the checkpoints.
    """
    first = stored[0]
    for other, name in zip(stored[1:], names[1:], strict=True):
        differ = config_differences(
            {**first, "samples": {**first["samples"], "scene": None}},
            {**other, "samples": {**other["samples"], "scene": None}},
            "data",
        )
        if differ:
            raise ValueError(
                f"{name} was trained on other samples than {names[0]} ({', '.join(differ)}): "
                "the checkpoints must share every sample setting but data.samples.scene to be "
                "compared actor by actor"
            )
    scenes = [_scene(data) for data in stored if _scene(data).get("enabled")]
    samples = dict(first["samples"])
    samples["scene"] = {**(scenes[0] if scenes else _scene(first)), "enabled": True}
    return samples


def _scene(data: Mapping) -> dict:
    """A checkpoint's scene settings (none in one written before the scene context)."""
    return dict(data["samples"].get("scene") or {})


def served_actors(samples: SampleSet) -> tuple[np.ndarray, int]:
    """``[N]`` the evaluated actors with a recorded future that the model serves, and how many
    evaluated actors with a future a fallback predicts instead."""
    tensors = samples.tensors
    scored = tensors["has_future"].numpy() & (tensors["population"].numpy() > 0)
    served = tensors["fallback"].numpy() == 0
    return scored & served, int((scored & ~served).sum())


def most_probable_ade(module: TrajectoryModule, samples: SampleSet, batch_size: int) -> np.ndarray:
    """``[N]`` metres, each sample's most probable mode's average displacement error (the net's
    prediction, no fallback; the mode ``test/ade`` scores, :func:`most_probable_mode`)."""
    errors = np.empty(len(samples))
    module.eval()
    for start in range(0, len(samples), batch_size):
        rows = slice(start, min(len(samples), start + batch_size))
        batch = Batch.from_tensors(samples.tensors, rows).trim_goals()
        with torch.no_grad():
            prediction = module.net(batch)
        best = most_probable_mode(prediction.log_probs, prediction.mode_mask)
        ade = displacement_errors(prediction.trajectories, batch.future).mean(-1)
        errors[rows] = ade.gather(1, best[:, None])[:, 0].double().numpy()
    return errors


def traffic_groups(
    samples: SampleSet, radius: float, ahead_reach: float, ahead_lateral: float
) -> dict[str, np.ndarray]:
    """``[N]`` masks of :data:`GROUPS` from the samples' scene context at the current step."""
    tensors = samples.tensors
    if tensors.get("neighbours") is None:
        raise ValueError("the samples hold no scene context: build them with data.samples.scene")
    position = tensors["neighbours"][:, :, -1, :2].numpy()
    observed = tensors["neighbour_valid"][:, :, -1].numpy()
    near = (observed & (np.linalg.norm(position, axis=-1) < radius)).sum(-1)
    ahead = (position[..., 0] > 0) & (position[..., 0] < ahead_reach)
    leader = (observed & ahead & (np.abs(position[..., 1]) < ahead_lateral)).any(-1)
    return {
        "all": np.ones(len(samples), bool),
        "alone": near == 0,
        "1-2 near": (near >= 1) & (near <= 2),
        "3+ near": near >= 3,
        "leader": leader,
        "no leader": ~leader,
    }


def group_rows(
    errors: Mapping[str, np.ndarray], groups: Mapping[str, np.ndarray], served: np.ndarray
) -> dict[str, dict]:
    """Per group: the served actors in it, their share, each checkpoint's mean ADE (metres)
    and its ratio to the first checkpoint's (``errors``: name -> ``[N]``, in order)."""
    first = next(iter(errors))
    rows = {}
    for group in GROUPS:
        members = groups[group] & served
        count = int(members.sum())
        ade = {
            name: float(values[members].mean()) if count else None
            for name, values in errors.items()
        }
        rows[group] = {
            "actors": count,
            "share": count / max(1, int(served.sum())),
            "ade": ade,
            "ratio": {
                name: value / ade[first] if value is not None and ade[first] else None
                for name, value in ade.items()
            },
        }
    return rows


def format_table(rows: Mapping[str, dict], names: Sequence[str]) -> str:
    """The rows as text: actors, share, then each checkpoint's ADE (and, after the first, its
    ratio to the first's)."""
    labels = [f"[{k}]" for k in range(len(names))]
    header = f"{'group':<12}{'actors':>8}{'share':>8}" + "".join(
        f"{label + ' ADE':>12}" + (f"{'ratio':>8}" if k else "") for k, label in enumerate(labels)
    )
    lines = [header, "-" * len(header)]
    for group, row in rows.items():
        cells = f"{group:<12}{row['actors']:>8}{100 * row['share']:>7.1f}%"
        for k, name in enumerate(names):
            ade, ratio = row["ade"][name], row["ratio"][name]
            cells += f"{'-' if ade is None else f'{ade:.3f}':>12}"
            if k:
                cells += f"{'-' if ratio is None else f'{ratio:.3f}':>8}"
        lines.append(cells)
    lines += [f"{label} {name}" for label, name in zip(labels, names, strict=True)]
    return "\n".join(lines)
