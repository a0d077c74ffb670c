"""Box plots of mission times per case across algorithms (and noise variants).

One figure per case, as in the paper's result plots: a box per algorithm and noise
variant, every run drawn as a dot on top (five runs are too few for a box alone), the
ideal time as a dashed line and the time limit as a dotted one. Failed runs sit at the
limit, as in the tables; aborted runs are left out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import FixedFormatter, FixedLocator, NullFormatter

from sim.harness.results import RunResult
from swarm_agent.config import MissionFile

NOISE_COLOURS = {"clean": "tab:blue", "noisy": "tab:orange", "lab-like": "tab:red"}


def plot_mission_times(
    results: Sequence[RunResult], stem: Path, mission: MissionFile
) -> list[Path]:
    """Write ``STEM-CASE.png`` and ``.pdf`` per case; returns the paths written."""
    runs = [r for r in results if not r.aborted]
    written: list[Path] = []
    for case in dict.fromkeys(r.case for r in runs):
        mine = [r for r in runs if r.case == case]
        algorithms = list(dict.fromkeys(r.algorithm for r in mine))
        noises = list(dict.fromkeys(r.noise for r in mine))
        fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(algorithms) * len(noises), 4.0), dpi=120)
        width = 0.8 / len(noises)
        for j, noise in enumerate(noises):
            positions, data = [], []
            for i, algorithm in enumerate(algorithms):
                times = [
                    float(r.mission_time_s)
                    for r in mine
                    if r.algorithm == algorithm and r.noise == noise
                ]
                if times:
                    positions.append(i + (j - (len(noises) - 1) / 2) * width)
                    data.append(times)
            if not data:
                continue
            colour = NOISE_COLOURS.get(noise, "tab:grey")
            boxes = ax.boxplot(
                data, positions=positions, widths=width * 0.8, patch_artist=True,
                showfliers=False, medianprops={"color": "black"},
            )  # fmt: skip
            for box in boxes["boxes"]:
                box.set(facecolor=colour, alpha=0.35, edgecolor=colour)
            for x, times in zip(positions, data, strict=True):
                jitter = np.linspace(-width * 0.15, width * 0.15, len(times))
                ax.plot(x + jitter, times, "o", color=colour, markersize=3.5)
            ax.plot([], [], "s", color=colour, alpha=0.6, label=noise)
        ideals = [float(r.ideal_time_s) for r in mine if r.ideal_time_s is not None]
        finite = [i for i in ideals if math.isfinite(i)]
        if finite and len(set(round(i, 3) for i in finite)) == 1:
            ax.axhline(finite[0], color="tab:green", linestyle="--", linewidth=1, label="ideal")
        ax.axhline(
            mission.mission.time_limit_s, color="grey", linestyle=":", linewidth=1, label="limit"
        )
        ax.set_xticks(range(len(algorithms)), algorithms)
        ax.set_yscale("log")
        low, high = ax.get_ylim()
        ticks = [t for t in (1, 2, 5, 10, 20, 50, 100, 200, 300, 500, 1000) if low <= t <= high]
        ax.yaxis.set_major_locator(FixedLocator(ticks))
        ax.yaxis.set_major_formatter(FixedFormatter([f"{t:g}" for t in ticks]))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_ylabel("mission time (s, log)")
        ax.set_title(f"{case}: mission time per algorithm ({len(mine)} runs)", fontsize=9)
        ax.grid(True, axis="y", alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        fig.tight_layout()
        stem.parent.mkdir(parents=True, exist_ok=True)
        for suffix in (".png", ".pdf"):
            path = stem.parent / f"{stem.name}-{case}{suffix}"
            fig.savefig(path)
            written.append(path)
        plt.close(fig)
    return written
