"""``swarm-map``: the contour map of a signal scan (an ``x,y,spl`` CSV), as PNG and PDF.

The field is interpolated as in the paper (section VI): ``RBFInterpolator`` with a
linear kernel (``sim.maps.field_map``), on a grid over the samples' extent (or
``--arena``), with the samples as dots and, with ``--source``, the source as a star.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sim.maps.field_map import FieldSamples, grid_axes, interpolate, load_samples
from swarm_agent import __version__
from swarm_agent.console import console_main
from swarm_agent.errors import ConfigError


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y") from None
    return x, y


def _box(text: str) -> tuple[float, float, float, float]:
    try:
        x0, x1, y0, y1 = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not XMIN,XMAX,YMIN,YMAX") from None
    if not (x0 < x1 and y0 < y1):
        raise argparse.ArgumentTypeError(f"{text!r}: the minimum must be below the maximum")
    return x0, x1, y0, y1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-map",
        description=(
            "Draw the contour map of a signal scan (CSV with header x,y,spl; metres, dB), "
            "interpolated with scipy's RBFInterpolator (linear kernel). Writes OUT.png "
            "and OUT.pdf."
        ),
    )
    parser.add_argument("csv", type=Path, help="samples (x,y,spl), e.g. of swarm-mission scan")
    parser.add_argument("--out", type=Path, help="image to write (default: CSV with .png)")
    parser.add_argument(
        "--resolution", type=float, default=0.02, help="grid step in m (default 0.02)"
    )
    parser.add_argument("--source", type=_point, help="mark the source at X,Y (m)")
    parser.add_argument(
        "--arena", type=_box, help="XMIN,XMAX,YMIN,YMAX of the grid (default: the samples')"
    )
    parser.add_argument("--title", help="figure title (default: the CSV's name)")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    return parser


def draw_map(
    samples: FieldSamples,
    out: Path,
    *,
    resolution: float = 0.02,
    source: tuple[float, float] | None = None,
    bounds: tuple[float, float, float, float] | None = None,
    title: str = "",
) -> list[Path]:
    """Write ``out`` with .png and .pdf suffixes; returns both paths."""
    import matplotlib  # noqa: PLC0415 - Agg before pyplot, and only when drawing

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    x0, x1, y0, y1 = bounds or samples.bounds
    gx, gy = grid_axes(x0, x1, y0, y1, resolution)
    field = interpolate(samples, gx, gy)
    fig, ax = plt.subplots(figsize=(6.0, 5.0), dpi=120)
    from matplotlib.ticker import MaxNLocator  # noqa: PLC0415

    levels = MaxNLocator(16).tick_values(float(field.min()), float(field.max()))
    filled = ax.contourf(gx, gy, field, levels=levels, cmap="viridis")
    ax.contour(gx, gy, field, levels=levels, colors="k", linewidths=0.3, alpha=0.5)
    fig.colorbar(filled, ax=ax, label="SPL (dB)")
    ax.scatter(samples.x, samples.y, s=1.0, c="w", alpha=0.5, linewidths=0, label="samples")
    if source is not None:
        ax.plot(*source, marker="*", color="r", markersize=14, markeredgecolor="k",
                linestyle="none", label="source")  # fmt: skip
        ax.legend(loc="lower left", fontsize=8)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{len(samples)} samples, RBF (linear)")
    fig.tight_layout()
    written = []
    for suffix in (".png", ".pdf"):
        path = out.with_suffix(suffix)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
        written.append(path)
    plt.close(fig)
    return written


@console_main("swarm-map")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.resolution > 0:
        raise ConfigError("--resolution", "must be positive")
    samples = load_samples(args.csv)
    out = args.out or args.csv.with_suffix(".png")
    written = draw_map(
        samples,
        out,
        resolution=args.resolution,
        source=args.source,
        bounds=args.arena,
        title=args.title or "",
    )
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
