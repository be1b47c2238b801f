"""Does a trained goal net use the interaction features? The checks that ``python -m
ptnet.tasks.interaction_check ckpt_path=<file> [data=...] [check.split=test]`` runs.

Two checks of a PTNet or GoalNet checkpoint trained with ``data.samples.interaction=true``:

* **the standing car** (:func:`ptnet.data.handbuilt.stopped_car_scene`): at the T-junction an
  actor drives up the stem at each of ``check.speeds`` (holding ``check.past_accel`` over its
  history), with a car standing ``check.gap`` metres ahead on the left branch, on the right
  branch, or nowhere. For each branch, the most probable mode on it: its progress along the
  branch after the horizon (metres), its speed at 2 s and at the end (m/s), its mean
  acceleration over the first 2 s (m/s^2), and whether it stops short of the standing car
  (progress below ``gap`` minus :data:`CAR_LENGTH`); and the share of the probability of the
  branch's modes that the modes stopping short hold;
* **the leader hidden**: on the samples of ``check.split``, the actors whose labelled goal
  path has a leader slower than ``check.slow_leader`` within ``check.near_leader`` metres: the
  predicted progress over the horizon (most probable mode on the labelled goal) with the
  leader as built and with it set to "no leader" (:func:`hide_leaders`), against the ground
  truth's; its mean absolute error and the share that travels past the leader's current
  position.

Prints the tables and writes ``interaction_check.json`` and ``standing_car.png`` (speed
profiles of the standing-car scenes at the highest speed) into the run's output dir. For a PTNet
trained with ``model.leader_cap.enabled=true`` both checks run with its cap, which reads the
batch's leader fields: hiding the leader hides it from the features and the cap alike.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import matplotlib
import numpy as np
import torch
from hydra.utils import instantiate

from ptnet.data.batch import Batch
from ptnet.data.datamodule import ordered_loader
from ptnet.data.features import hide_leader_features
from ptnet.data.handbuilt import branch_goals, stopped_car_scene
from ptnet.data.samples.builder import build_samples
from ptnet.data.samples.store import SampleSet
from ptnet.models.prediction import Prediction

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

log = logging.getLogger(__name__)

CAR_LENGTH = 4.5
"""Metres; a mode stops short of the standing car when its progress stays this far behind it."""

BRANCHES = ("left", "right")
PLACEMENTS = (None, "left", "right")
"""Where the standing car is: nowhere, on the left branch, on the right branch."""


def progress(trajectories: torch.Tensor) -> torch.Tensor:
    """``[..., T]`` distance travelled (metres) along ``trajectories [..., T, 2]`` from the
    origin of the actor frame."""
    steps = torch.diff(trajectories, dim=-2, prepend=torch.zeros_like(trajectories[..., :1, :]))
    return steps.norm(dim=-1).cumsum(-1)


def best_mode_on_goal(prediction: Prediction, goal: torch.Tensor) -> torch.Tensor:
    """``[B]`` the most probable mode of each sample whose goal is ``goal [B]``."""
    if prediction.goal_index is None:
        raise ValueError(
            "the interaction check needs a goal net (ptnet, goalnet): its modes name their goal"
        )
    on_goal = (prediction.goal_index == goal[:, None]) & prediction.mode_mask
    if not on_goal.any(-1).all():
        raise ValueError("a goal path has no mode of the net: is it a goal net?")
    scores = torch.where(
        on_goal, prediction.log_probs, torch.full_like(prediction.log_probs, -torch.inf)
    )
    return scores.argmax(-1)


def standing_car_check(
    module, data: dict, speeds: list[float], past_accel: float, gap: float, dt: float
) -> tuple[list[dict], dict]:
    """Rows (speed, car, branch; of the most probable mode on the branch its progress m, speed
    at 2 s and at the end m/s, mean acceleration over the first 2 s m/s^2 and whether it stops
    short; the probability share of the branch's modes that stop short) of the standing-car
    scenes, and the speed profiles ``{(speed, car, branch): [T]}``."""
    sample_config = instantiate(data["samples"])
    rows, profiles = [], {}
    two_seconds = int(round(2.0 / dt))
    for speed in speeds:
        for car in PLACEMENTS:
            scene = stopped_car_scene(car, speed, past_accel, gap, marks_intersection=True)
            samples = build_samples(
                [scene], sample_config, data["history_steps"], data["future_steps"], data["dt"]
            )
            batch = Batch.from_tensors(samples.tensors, slice(0, 1)).trim_goals()
            with torch.no_grad():
                prediction = module.net(batch)
            probabilities = prediction.probabilities()[0]
            for branch, goal in branch_goals(samples).items():
                mode = best_mode_on_goal(prediction, torch.tensor([goal]))[0]
                on_branch = prediction.goal_index[0] == goal
                short = progress(prediction.trajectories[0])[:, -1] < gap - CAR_LENGTH
                stop_share = probabilities[on_branch & short].sum() / probabilities[on_branch].sum()
                travelled = progress(prediction.trajectories[0, mode])
                speed_profile = torch.diff(travelled, prepend=travelled.new_zeros(1)) / dt
                rows.append(
                    {
                        "speed": speed,
                        "car": car or "none",
                        "branch": branch,
                        "progress": float(travelled[-1]),
                        "speed_2s": float(speed_profile[two_seconds - 1]),
                        "speed_end": float(speed_profile[-1]),
                        "accel_0_2s": float((speed_profile[two_seconds - 1] - speed) / 2.0),
                        "stops_short": bool(travelled[-1] < gap - CAR_LENGTH),
                        "stop_share": float(stop_share),
                    }
                )
                profiles[(speed, car or "none", branch)] = speed_profile.numpy()
    return rows, profiles


def hide_leaders(batch: Batch, reach: float) -> Batch:
    """``batch`` with no leader on any goal path (gap ``reach`` metres, speed and acceleration
    0, not present), in the goal features the net reads and in the leader fields its cap
    reads."""
    return dataclasses.replace(
        batch,
        goal_features=hide_leader_features(batch.goal_features, reach),
        leader_gap=torch.full_like(batch.leader_gap, reach),
        leader_speed=torch.zeros_like(batch.leader_speed),
        leader_accel=torch.zeros_like(batch.leader_accel),
        leader_present=torch.zeros_like(batch.leader_present),
    )


def hidden_leader_check(
    module, samples: SampleSet, batch_size: int, slow: float, near: float, reach: float
) -> dict:
    """The leader-hidden comparison (module docstring) over ``samples``."""
    found = {"gap": [], "truth": [], "built": [], "hidden": []}
    for batch in ordered_loader(samples, batch_size):
        batch = batch.trim_goals()
        label = torch.where(batch.goal_match, torch.arange(batch.goal_match.shape[1]), 10**9)
        label = label.min(-1).values
        labelled = label < 10**9
        goal = label.clamp(max=batch.goal_match.shape[1] - 1)
        rows = torch.arange(len(batch))
        gap, speed, _, present = (values[rows, goal] for values in batch.leader)
        chosen = labelled & present & (gap < near) & (speed.abs() < slow)
        if not chosen.any():
            continue
        for name, inputs in (("built", batch), ("hidden", hide_leaders(batch, reach))):
            with torch.no_grad():
                prediction = module.net(inputs)
            mode = best_mode_on_goal(prediction, goal)
            found[name].append(progress(prediction.trajectories[rows, mode])[chosen, -1])
        found["truth"].append(progress(batch.future)[chosen, -1])
        found["gap"].append(gap[chosen])
    if not found["gap"]:
        return {"actors": 0}
    values = {name: torch.cat(v).double() for name, v in found.items()}
    result = {"actors": len(values["gap"]), "gap_median": float(values["gap"].median())}
    for name in ("truth", "built", "hidden"):
        result[f"progress_{name}"] = float(values[name].mean())
        result[f"past_leader_{name}"] = float((values[name] > values["gap"]).double().mean())
    for name in ("built", "hidden"):
        result[f"abs_error_{name}"] = float((values[name] - values["truth"]).abs().mean())
    return result


def plot_profiles(profiles: dict, speed: float, dt: float, path: Path) -> Path:
    """Speed profiles of the standing-car scenes at ``speed``: one panel per branch."""
    fig, axes = plt.subplots(1, len(BRANCHES), figsize=(10, 3.8), sharey=True)
    styles = {"none": ":", "left": "-", "right": "--"}
    for ax, branch in zip(axes, BRANCHES, strict=True):
        for car, style in styles.items():
            profile = profiles[(speed, car, branch)]
            time = dt * np.arange(1, len(profile) + 1)
            ax.plot(time, profile, style, label=f"car on {car}" if car != "none" else "no car")
        ax.set_title(f"mode on the {branch} branch")
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("predicted speed [m/s]")
    axes[-1].legend()
    fig.suptitle(f"actor at {speed:g} m/s, a car standing ahead on one branch")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def format_table(rows: list[dict]) -> str:
    lines = [
        "speed  car    branch  progress [m]  v(2 s)  v(end)  a(0-2 s)  stops short  P(stop short)"
    ]
    for r in rows:
        lines.append(
            f"{r['speed']:5.1f}  {r['car']:5s}  {r['branch']:6s}  {r['progress']:12.1f}"
            f"  {r['speed_2s']:6.2f}  {r['speed_end']:6.2f}  {r['accel_0_2s']:+8.2f}"
            f"  {'yes' if r['stops_short'] else 'no ':11s}  {r['stop_share']:13.2f}"
        )
    return "\n".join(lines)
