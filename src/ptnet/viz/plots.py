"""Figures of scenes and predictions (matplotlib, headless)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ptnet.data.geometry import from_frame  # noqa: E402


@dataclass
class ActorPrediction:
    """What a scene figure shows of one actor (numpy, actor frame unless said otherwise).

    Attributes:
        origin: ``[2]`` world position; yaw: world heading (radians).
        history: ``[H+1, 2]``; future: ``[T, 2]`` ground truth.
        trajectories: ``[M, T, 2]`` valid modes only; probabilities: ``[M]``.
        accelerations: ``[M, T]`` predicted profiles or None; gt_speed: ``[T]``.
        current_speed: m/s.
    """

    origin: np.ndarray
    yaw: float
    history: np.ndarray
    future: np.ndarray
    trajectories: np.ndarray
    probabilities: np.ndarray
    accelerations: np.ndarray | None
    gt_speed: np.ndarray
    current_speed: float


def plot_scenes(
    scenes: list[tuple[str, list[np.ndarray], list[ActorPrediction]]], path: Path
) -> Path:
    """One panel per scene, centred on its first actor: lanes (grey), each actor's history
    (blue), ground truth (green) and predicted modes (red, opacity by probability; the most
    probable mode's probability is written at its end)."""
    columns = min(2, len(scenes))
    rows = int(np.ceil(len(scenes) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(7 * columns, 7 * rows), squeeze=False)
    for ax, (name, lanes, actors) in zip(axes.flat, scenes, strict=False):
        for lane in lanes:
            ax.plot(lane[:, 0], lane[:, 1], color="0.8", lw=0.8, zorder=1)
        focus = None
        for actor in actors:
            world = lambda p, a=actor: from_frame(p, a.origin, a.yaw)  # noqa: E731
            history, future = world(actor.history), world(actor.future)
            ax.plot(history[:, 0], history[:, 1], color="tab:blue", lw=1.5, zorder=3)
            ax.plot(future[:, 0], future[:, 1], color="tab:green", lw=2.0, zorder=4)
            best = int(np.argmax(actor.probabilities))
            for m, (traj, prob) in enumerate(
                zip(actor.trajectories, actor.probabilities, strict=True)
            ):
                w = world(traj)
                ax.plot(
                    w[:, 0],
                    w[:, 1],
                    color="tab:red",
                    lw=1.2,
                    alpha=float(np.clip(0.15 + 0.85 * prob, 0, 1)),
                    zorder=5,
                )
                if m == best:
                    ax.annotate(f"{prob:.2f}", w[-1], fontsize=7, color="tab:red")
            ax.scatter(*actor.origin, s=14, color="k", zorder=6)
            if focus is None:
                focus = np.concatenate([history, future, *[world(t) for t in actor.trajectories]])
        if focus is not None:
            lo, hi = focus.min(0), focus.max(0)
            centre, half = (lo + hi) / 2, max((hi - lo).max() / 2 + 20.0, 40.0)
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_aspect("equal")
        ax.set_title(f"{name}: {len(actors)} actors")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    for ax in list(axes.flat)[len(scenes) :]:
        ax.axis("off")
    handles = [plt.Line2D([], [], color=c, lw=2) for c in ("tab:blue", "tab:green", "tab:red")]
    fig.legend(handles, ["history", "ground truth", "predicted modes"], loc="lower center", ncol=3)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_acceleration_profiles(actors: list[ActorPrediction], dt: float, path: Path) -> Path:
    """Predicted acceleration profiles (the most probable modes, opacity by probability)
    against the ground-truth acceleration (finite differences of its speeds), one panel per
    actor."""
    actors = [a for a in actors if a.accelerations is not None][:8]
    columns = min(4, max(1, len(actors)))
    rows = int(np.ceil(max(1, len(actors)) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(4 * columns, 3 * rows), squeeze=False)
    for ax, actor in zip(axes.flat, actors, strict=False):
        times = dt * np.arange(1, len(actor.gt_speed) + 1)
        speeds = np.concatenate([[actor.current_speed], actor.gt_speed])
        ax.plot(times, np.diff(speeds) / dt, color="tab:green", lw=2, label="ground truth")
        order = np.argsort(-actor.probabilities)[:6]
        for m in order:
            ax.plot(
                times,
                actor.accelerations[m],
                color="tab:red",
                lw=1.2,
                alpha=float(np.clip(0.15 + 0.85 * actor.probabilities[m], 0, 1)),
            )
        ax.set_ylim(-9, 9)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("acceleration [m/s²]")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(actors) :]:
        ax.axis("off")
    handles = [plt.Line2D([], [], color=c, lw=2) for c in ("tab:green", "tab:red")]
    fig.legend(handles, ["ground truth", "predicted profiles"], loc="lower center", ncol=2)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


@dataclass
class LabelledSample:
    """What a label-audit panel shows of one sample (numpy, actor frame).

    Attributes:
        title: e.g. the log and the label kind.
        history: ``[H+1, 2]``; future: ``[T, 2]`` ground truth.
        paths: ``[G, P, 2]`` the valid goal paths; labelled / map_free / lane_change: ``[G]``.
    """

    title: str
    history: np.ndarray
    future: np.ndarray
    paths: np.ndarray
    labelled: np.ndarray
    map_free: np.ndarray
    lane_change: np.ndarray


def plot_label_audit(samples: list[LabelledSample], path: Path) -> Path:
    """One panel per sample, in its actor frame: every goal path (thin grey; dashed for the
    map-free path), the labelled ones thick (blue: lane, purple: lane change, orange: map-free),
    the history (black) and the ground-truth future (green)."""
    columns = min(4, max(1, len(samples)))
    rows = int(np.ceil(max(1, len(samples)) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 4.2 * rows), squeeze=False)
    for ax, sample in zip(axes.flat, samples, strict=False):
        for points, label, free, change in zip(
            sample.paths, sample.labelled, sample.map_free, sample.lane_change, strict=True
        ):
            style = "--" if free else "-"
            ax.plot(points[:, 0], points[:, 1], style, color="0.7", lw=0.8, zorder=1)
            if label:
                color = "tab:orange" if free else "tab:purple" if change else "tab:blue"
                ax.plot(points[:, 0], points[:, 1], style, color=color, lw=2.5, zorder=2)
        ax.plot(sample.history[:, 0], sample.history[:, 1], color="k", lw=1.5, zorder=3)
        ax.plot(sample.future[:, 0], sample.future[:, 1], color="tab:green", lw=2, zorder=4)
        reach = np.concatenate([sample.history, sample.future])
        lo, hi = reach.min(0), reach.max(0)
        centre, half = (lo + hi) / 2, max((hi - lo).max() / 2 + 8.0, 15.0)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_aspect("equal")
        ax.set_title(sample.title, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(samples) :]:
        ax.axis("off")
    colors = ("k", "tab:green", "tab:blue", "tab:purple", "tab:orange", "0.7")
    names = (
        "history",
        "ground truth",
        "lane label",
        "lane-change label",
        "map-free label",
        "other goal paths",
    )
    handles = [plt.Line2D([], [], color=c, lw=2) for c in colors]
    fig.legend(handles, names, loc="lower center", ncol=6, fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
