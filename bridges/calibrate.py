"""``swarm-calibrate``: fit a robot's amplitude-to-SPL model to reference-meter readings.

Input is a CSV with a header row: one row per measurement, the robot's amplitude and the
SPL a reference sound-level meter read at the same time and place. Blank lines and lines
starting with ``#`` are skipped. The amplitude is what the agent calibrates: the weighted
centre amplitude of the four microphones. Either record that in one column
(``--amplitude-column``), or record the four raw amplitudes and name their columns with
``--mic-columns`` (packet order: right, left, back, front) so this tool combines them with
the agent's own weights.

The coefficients are written with ``AmplitudeCalibration.save``: the file that
``agent.calibration.file`` points to. See docs/calibration.md.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg  # no pyplot: no global backend
from matplotlib.figure import Figure

from swarm_agent import __version__
from swarm_agent.calibration import CalibrationFit, fit_calibration
from swarm_agent.console import console_main
from swarm_agent.epuck import MIC_MAX_AMPLITUDE
from swarm_agent.errors import ConfigError
from swarm_agent.signal import weighted_centre_amplitude

PROG = "swarm-calibrate"


@dataclass(frozen=True)
class Measurements:
    """The rows of a calibration CSV, with the file line each came from."""

    lines: tuple[int, ...]
    amplitudes: tuple[float, ...]
    spl: tuple[float, ...]
    saturated: tuple[bool, ...]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=(
            "Fit spl = offset_db + gain_db * log10(amplitude) to pairs of robot microphone "
            "amplitudes and reference-meter SPL readings, and write the coefficients file "
            "that agent.calibration.file points to."
        ),
    )
    parser.add_argument("csv", metavar="CSV", type=Path, help="measurements, with a header row")
    parser.add_argument(
        "--out",
        metavar="FILE",
        type=Path,
        default=Path("calibration.json"),
        help="coefficients file to write (default: calibration.json)",
    )
    parser.add_argument(
        "--amplitude-column",
        metavar="NAME",
        default="amplitude",
        help="column of the weighted centre amplitude (default: amplitude)",
    )
    parser.add_argument(
        "--mic-columns",
        metavar="R,L,B,F",
        default=None,
        help=(
            "instead of --amplitude-column: four columns of raw amplitudes (right, left, "
            "back, front), combined with the agent's weights"
        ),
    )
    parser.add_argument(
        "--spl-column",
        metavar="NAME",
        default="spl",
        help="column of the reference SPL in dB (default: spl)",
    )
    parser.add_argument(
        "--gain-db",
        metavar="DB",
        type=float,
        default=None,
        help="fix the gain (dB per decade; 20 is the physical value) and fit only the offset",
    )
    parser.add_argument(
        "--plot", metavar="PNG", type=Path, default=None, help="draw the points and the fit"
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    return parser


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _number(text: str, *, source: str, line: int, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ConfigError(
            f"line {line}, column {column!r}", f"{text!r} is not a number", source=source
        )
    return value


def _amplitude(text: str, *, source: str, line: int, column: str) -> float:
    value = _number(text, source=source, line=line, column=column)
    if value <= 0:
        raise ConfigError(
            f"line {line}, column {column!r}", f"amplitude {text} is not positive", source=source
        )
    return value


def read_measurements(
    path: Path, *, amplitude_columns: Sequence[str], spl_column: str
) -> Measurements:
    """Read the CSV; every problem is a ``ConfigError`` naming the file and line or column.

    ``amplitude_columns`` is one column (the centre amplitude) or four (raw microphones in
    packet order, combined with the agent's weights; a row is saturated if any is 4095).
    """
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as error:
        raise ConfigError("csv file", f"cannot read {path}: {error.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError("csv file", f"{path} is not a text file") from None
    header: list[str] | None = None
    index: dict[str, int] = {}
    lines: list[int] = []
    amplitudes: list[float] = []
    spl: list[float] = []
    saturated: list[bool] = []
    wanted = [*amplitude_columns, spl_column]
    for number, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        row = [cell.strip() for cell in next(csv.reader([raw]))]
        if header is None:
            header = row
            missing = [name for name in wanted if name not in header]
            if missing and all(_is_number(cell) for cell in header):
                raise ConfigError(
                    f"line {number}",
                    f"no header row; the first line must name the columns ({', '.join(wanted)})",
                    source=source,
                )
            if missing:
                known = ", ".join(repr(h) for h in header)
                raise ConfigError(
                    f"line {number}",
                    f"missing column {missing[0]!r} in the header (columns: {known})",
                    source=source,
                )
            index = {name: header.index(name) for name in wanted}
            continue
        if len(row) < len(header):
            raise ConfigError(
                f"line {number}",
                f"{len(row)} field(s), the header has {len(header)}",
                source=source,
            )
        mics = [
            _amplitude(row[index[name]], source=source, line=number, column=name)
            for name in amplitude_columns
        ]
        level = _number(row[index[spl_column]], source=source, line=number, column=spl_column)
        amplitude = mics[0] if len(mics) == 1 else weighted_centre_amplitude(mics)
        lines.append(number)
        amplitudes.append(amplitude)
        spl.append(level)
        saturated.append(any(m >= MIC_MAX_AMPLITUDE for m in mics))
    if header is None:
        raise ConfigError("csv file", f"{path} is empty (a header row is required)")
    return Measurements(tuple(lines), tuple(amplitudes), tuple(spl), tuple(saturated))


def report(fit: CalibrationFit, data: Measurements, out: Path) -> str:
    """The summary printed on stdout."""
    cal = fit.calibration
    gain_note = " (fixed)" if fit.gain_fixed else ""
    used_lines = [line for line, used in zip(data.lines, fit.used, strict=True) if used]
    worst = max(range(fit.points), key=lambda i: abs(fit.residuals[i]))
    lines = [
        f"wrote {out}",
        f"offset_db = {cal.offset_db:.3f}",
        f"gain_db = {cal.gain_db:.3f}{gain_note}",
        f"points: {fit.points} used, {fit.saturated} saturated dropped",
        f"residual: RMS {fit.rms_residual_db:.2f} dB, max {fit.max_residual_db:.2f} dB "
        f"({fit.residuals[worst]:+.2f} dB at line {used_lines[worst]})",
        f"amplitude range: {fit.amplitude_min:.1f} to {fit.amplitude_max:.1f} "
        f"({fit.decades:.2f} decades)",
    ]
    return "\n".join(lines)


def plot(fit: CalibrationFit, data: Measurements, path: Path) -> None:
    """Points (saturated ones hollow) and the fitted line, amplitude on a log axis."""
    figure = Figure(figsize=(6, 4), dpi=100)
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    used = np.asarray(fit.used)
    a = np.asarray(data.amplitudes)
    y = np.asarray(data.spl)
    axes.scatter(a[used], y[used], label="used", color="tab:blue", zorder=3)
    if (~used).any():
        axes.scatter(
            a[~used], y[~used], label="saturated (dropped)", facecolors="none",
            edgecolors="tab:red", zorder=3,
        )  # fmt: skip
    x = np.logspace(np.log10(a.min()), np.log10(a.max()), 100)
    cal = fit.calibration
    axes.plot(
        x,
        cal.offset_db + cal.gain_db * np.log10(x),
        color="tab:orange",
        label=f"{cal.offset_db:.2f} + {cal.gain_db:.2f} log10(a)",
    )
    axes.set_xscale("log")
    axes.set_xlabel("amplitude (weighted centre, raw ADC)")
    axes.set_ylabel("reference SPL (dB)")
    axes.set_title(f"RMS residual {fit.rms_residual_db:.2f} dB, {fit.points} points")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend()
    figure.tight_layout()
    figure.savefig(path)


def _columns(args: argparse.Namespace) -> list[str]:
    if args.mic_columns is None:
        return [args.amplitude_column]
    names = [name.strip() for name in args.mic_columns.split(",")]
    if len(names) != 4 or not all(names):
        raise ConfigError("--mic-columns", "give four column names: right,left,back,front")
    return names


@console_main(PROG)
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.gain_db is not None and not (math.isfinite(args.gain_db) and args.gain_db > 0):
        raise ConfigError("--gain-db", "must be a positive number of dB per decade")
    data = read_measurements(args.csv, amplitude_columns=_columns(args), spl_column=args.spl_column)
    try:
        fit = fit_calibration(
            data.amplitudes, data.spl, gain_db=args.gain_db, saturated=data.saturated
        )
    except ValueError as error:
        raise ConfigError("fit", str(error), source=str(args.csv)) from None
    try:
        fit.calibration.save(args.out)
    except OSError as error:
        raise ConfigError("--out", f"cannot write {args.out}: {error.strerror}") from None
    if args.plot is not None:
        try:
            plot(fit, data, args.plot)
        except OSError as error:
            raise ConfigError("--plot", f"cannot write {args.plot}: {error.strerror}") from None
    for warning in fit.warnings():
        print(f"{PROG}: warning: {warning}", file=sys.stderr)
    print(report(fit, data, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
