"""Trajectory figures of a run (paper Fig. 7a): paths, starts, source and success circle."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Circle, Rectangle

from swarm_agent.config import MissionFile


def plot_trajectories(
    summary: dict[str, Any], result: dict[str, Any], mission: MissionFile, path: Path
) -> Path:
    arena = mission.arena
    fig, ax = plt.subplots(figsize=(6.4, 5.2), dpi=120)
    ax.add_patch(
        Rectangle(
            (arena.x_min, arena.y_min),
            arena.x_max - arena.x_min,
            arena.y_max - arena.y_min,
            fill=False,
            linewidth=1.5,
            edgecolor="black",
        )
    )
    source = summary.get("source")
    if source:
        ax.add_patch(Circle(source, mission.mission.success_radius_m, color="tab:red", alpha=0.15))
        ax.plot(
            *source, marker="*", color="tab:red", markersize=16, linestyle="none", label="source"
        )
    for robot, track in enumerate(summary.get("trajectories", [])):
        if not track:
            continue
        xs = [p[1] for p in track]
        ys = [p[2] for p in track]
        (line,) = ax.plot(xs, ys, linewidth=1.4, label=f"robot {robot}")
        ax.plot(xs[0], ys[0], marker="o", color=line.get_color(), markersize=6)
        ax.plot(xs[-1], ys[-1], marker="s", color=line.get_color(), markersize=5)
    ax.plot([], [], marker="o", color="grey", linestyle="none", label="start")
    ax.plot([], [], marker="s", color="grey", linestyle="none", label="end")
    outcome = result.get("outcome", "?")
    time_s = summary.get("mission_time_s", float("nan"))
    ax.set_title(
        f"{result.get('case')} · {result.get('algorithm')} · {result.get('noise')}"
        f" · run {result.get('run')}\n"
        f"{outcome} at {time_s:.1f} s (ideal {result.get('ideal_time_s', float('nan')):.1f} s)",
        fontsize=9,
    )
    margin = 0.05
    ax.set_xlim(arena.x_min - margin, arena.x_max + margin)
    ax.set_ylim(arena.y_min - margin, arena.y_max + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, borderaxespad=0.0)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
