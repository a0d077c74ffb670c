"""Trajectory figures (paper Fig. 7a): paths, starts, source and success circle.

``draw_trajectories`` is the one drawing of a mission's paths; the harness draws it from a
run's summary and ``swarm-mission replay`` from a recording.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from sim.harness.results import RunResult
from swarm_agent.config import MissionFile
from swarm_agent.summary import MissionSummary

Bounds = tuple[float, float, float, float]
Track = tuple[Sequence[float], Sequence[float]]
MARGIN_M = 0.05


def draw_arena(ax: Axes, bounds: Bounds) -> None:
    """The arena's outline, a small margin around it, equal axes."""
    x_min, x_max, y_min, y_max = bounds
    ax.add_patch(
        Rectangle((x_min, y_min), x_max - x_min, y_max - y_min, fill=False, linewidth=1.5,
                  edgecolor="black")
    )  # fmt: skip
    ax.set_xlim(x_min - MARGIN_M, x_max + MARGIN_M)
    ax.set_ylim(y_min - MARGIN_M, y_max + MARGIN_M)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")


def draw_source(ax: Axes, source: Sequence[float] | None, radius: float) -> None:
    """The source as a star inside its success circle (nothing when unknown)."""
    if not source:
        return
    x, y = float(source[0]), float(source[1])
    ax.add_patch(Circle((x, y), radius, color="tab:red", alpha=0.15))
    ax.plot(x, y, marker="*", color="tab:red", markersize=16, linestyle="none", label="source")


def draw_trajectories(
    ax: Axes,
    bounds: Bounds,
    tracks: Mapping[int, Track],
    *,
    source: Sequence[float] | None,
    success_radius_m: float,
    finder: int | None = None,
) -> None:
    """Every robot's path with its start (circle) and end (square); the finder ringed."""
    draw_arena(ax, bounds)
    draw_source(ax, source, success_radius_m)
    for robot in sorted(tracks):
        xs, ys = tracks[robot]
        if not xs:
            continue
        (line,) = ax.plot(xs, ys, linewidth=1.4, label=f"robot {robot}")
        ax.plot(xs[0], ys[0], marker="o", color=line.get_color(), markersize=6)
        ax.plot(xs[-1], ys[-1], marker="s", color=line.get_color(), markersize=5)
        if robot == finder:
            ax.plot(
                xs[-1], ys[-1], marker="o", markersize=14, markerfacecolor="none",
                markeredgecolor="black", linestyle="none", label=f"found by robot {robot}",
            )  # fmt: skip
    ax.plot([], [], marker="o", color="grey", linestyle="none", label="start")
    ax.plot([], [], marker="s", color="grey", linestyle="none", label="end")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, borderaxespad=0.0)


def trajectory_figure() -> tuple[Figure, Axes]:
    return plt.subplots(figsize=(6.4, 5.2), dpi=120)


def plot_trajectories(
    summary: MissionSummary, result: RunResult, mission: MissionFile, path: Path
) -> Path:
    """One run's figure from its summary (``sim.json`` or ``supervisor.json``)."""
    arena = mission.arena
    fig, ax = trajectory_figure()
    tracks = {
        robot: ([p[1] for p in track], [p[2] for p in track])
        for robot, track in enumerate(summary.trajectories)
    }
    draw_trajectories(
        ax,
        (arena.x_min, arena.x_max, arena.y_min, arena.y_max),
        tracks,
        source=summary.source,
        success_radius_m=mission.mission.success_radius_m,
        finder=summary.who if summary.phase == "found" else None,
    )
    outcome = result.outcome
    time_s = summary.mission_time_s
    ax.set_title(
        f"{result.case} · {result.algorithm} · {result.noise}"
        f" · run {result.run}\n"
        f"{outcome} at {time_s:.1f} s (ideal {result.ideal_time_s:.1f} s)",
        fontsize=9,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
