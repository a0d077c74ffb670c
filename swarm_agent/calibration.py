"""Microphone amplitude to sound pressure level, and back.

The model is ``spl = offset_db + gain_db * log10(amplitude)``: a microphone's amplitude is
proportional to sound pressure, so a gain of 20 dB per decade is the physical default and
the offset absorbs the microphone's sensitivity. ``swarm-calibrate`` fits both numbers
against a reference meter (``fit_calibration``, below) and writes them to a small JSON file
the agent reads.

The agent applies the model once per packet, to the weighted centre amplitude of the four
microphones (``swarm_agent.signal.weighted_centre_amplitude``), not to each microphone, so
a fit must be made on that same combined amplitude.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import msgspec
import numpy as np

from swarm_agent.epuck import MIC_MAX_AMPLITUDE
from swarm_agent.errors import ConfigError

if TYPE_CHECKING:
    from swarm_agent.config import Calibration as CalibrationSettings


class AmplitudeCalibration(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Coefficients of the amplitude-to-SPL model; the simulator uses the inverse."""

    offset_db: float = 17.76
    gain_db: float = 20.0
    model: str = "log10"

    def to_spl(self, amplitude: float) -> float:
        """SPL in dB for a raw amplitude; amplitudes below 1 count as 1 (the ADC floor)."""
        return self.offset_db + self.gain_db * math.log10(max(amplitude, 1.0))

    def to_amplitude(self, spl: float) -> int:
        """Raw amplitude the microphone reports at ``spl``, clipped to the ADC range."""
        return self.to_amplitudes((spl,))[0]

    def to_amplitudes(self, levels: Sequence[float]) -> list[int]:
        """``to_amplitude`` of each level at once: the simulator converts four microphones
        at every tick (comparisons, not the slower ``min``/``max`` calls)."""
        offset, gain = self.offset_db, self.gain_db
        out = []
        for spl in levels:
            amplitude = round(10.0 ** ((spl - offset) / gain))
            out.append(
                MIC_MAX_AMPLITUDE
                if amplitude > MIC_MAX_AMPLITUDE
                else (0 if amplitude < 0 else amplitude)
            )
        return out

    def save(self, path: str | Path) -> None:
        Path(path).write_bytes(msgspec.json.format(msgspec.json.encode(self)) + b"\n")

    @classmethod
    def from_settings(
        cls, settings: CalibrationSettings, robot_id: int = 0
    ) -> AmplitudeCalibration:
        """Robot ``robot_id``'s calibration: the coefficients file when given (``{id}`` in
        its name stands for the robot id, so each robot can have its own), else the
        inline numbers."""
        if settings.file:
            return cls.load(settings.file.replace("{id}", str(robot_id)))
        return cls(offset_db=settings.offset_db, gain_db=settings.gain_db)

    @classmethod
    def load(cls, path: str | Path) -> AmplitudeCalibration:
        try:
            raw = Path(path).read_bytes()
        except OSError as error:
            raise ConfigError(
                "agent.calibration.file", f"cannot read {path}: {error.strerror}"
            ) from None
        try:
            calibration = msgspec.json.decode(raw, type=cls)
        except (msgspec.DecodeError, msgspec.ValidationError, json.JSONDecodeError) as error:
            raise ConfigError("agent.calibration.file", f"{path}: {error}") from None
        if calibration.model != "log10" or calibration.gain_db <= 0:
            raise ConfigError("agent.calibration.file", f"{path}: unsupported model or gain")
        return calibration


GAIN_RANGE_DB: tuple[float, float] = (10.0, 30.0)
"""Fitted gains outside this range (dB per decade) are suspicious: 20 is the physics."""

RMS_WARNING_DB = 2.0
"""An RMS residual above this many dB suggests a bad point or a non-steady source."""

MIN_DECADES = 1.0
"""A fitted gain over less than this many decades of amplitude is poorly determined."""


@dataclass(frozen=True)
class CalibrationFit:
    """The result of ``fit_calibration``: the coefficients and how well they fit.

    ``used`` tells, per input point, whether it entered the fit (saturated points did not);
    ``residuals`` are measured minus fitted SPL (dB) of the used points, in input order.
    """

    calibration: AmplitudeCalibration
    gain_fixed: bool
    used: tuple[bool, ...]
    residuals: tuple[float, ...]
    amplitude_min: float
    amplitude_max: float

    @property
    def points(self) -> int:
        """Points that entered the fit."""
        return len(self.residuals)

    @property
    def saturated(self) -> int:
        """Points dropped because the microphone was saturated."""
        return len(self.used) - self.points

    @property
    def rms_residual_db(self) -> float:
        return float(np.sqrt(np.mean(np.square(self.residuals))))

    @property
    def max_residual_db(self) -> float:
        """The largest absolute residual (dB)."""
        return float(np.max(np.abs(self.residuals)))

    @property
    def decades(self) -> float:
        """The amplitude range covered, in decades."""
        return math.log10(self.amplitude_max / self.amplitude_min)

    def warnings(self) -> list[str]:
        """Reasons to distrust the fit (empty when it looks sound)."""
        found = []
        low, high = GAIN_RANGE_DB
        gain = self.calibration.gain_db
        if not low <= gain <= high:
            found.append(
                f"gain {gain:.2f} dB/decade is outside {low:g}-{high:g} (20 is the physical "
                "value); check the points or fix the gain with --gain-db 20"
            )
        if self.rms_residual_db > RMS_WARNING_DB:
            found.append(
                f"RMS residual {self.rms_residual_db:.2f} dB exceeds {RMS_WARNING_DB:g} dB; "
                "look for a bad point or an unsteady source"
            )
        if not self.gain_fixed and self.decades < MIN_DECADES:
            found.append(
                f"the points span only {self.decades:.2f} decades of amplitude, too few to "
                "pin the gain; add quieter and louder points or use --gain-db 20"
            )
        if self.saturated:
            found.append(
                f"{self.saturated} point(s) saturated at amplitude {MIC_MAX_AMPLITUDE} "
                "were dropped from the fit"
            )
        return found


def fit_calibration(
    amplitudes: Sequence[float],
    spl: Sequence[float],
    *,
    gain_db: float | None = None,
    saturated: Sequence[bool] | None = None,
) -> CalibrationFit:
    """Least-squares fit of ``spl = offset_db + gain_db * log10(amplitude)``.

    ``amplitudes`` are what the agent calibrates: weighted centre amplitudes of the four
    microphones (or one microphone's, if all four hear the same). With ``gain_db`` given,
    only the offset is fitted (the mean of ``spl - gain_db * log10(amplitude)``). Points at
    or above the ADC maximum (4095), or flagged in ``saturated``, are left out.

    Raises ``ValueError`` for mismatched lengths, a non-finite value, a non-positive
    amplitude or gain, too few usable points (2, or 1 with a fixed gain) and, when the
    gain is fitted, amplitudes that are all equal.
    """
    a = np.asarray(amplitudes, dtype=np.float64)
    y = np.asarray(spl, dtype=np.float64)
    if a.ndim != 1 or a.shape != y.shape:
        raise ValueError("amplitudes and spl must be sequences of the same length")
    flags = np.zeros(a.shape, dtype=bool) if saturated is None else np.asarray(saturated, bool)
    if flags.shape != a.shape:
        raise ValueError("saturated must have one flag per point")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(y))):
        raise ValueError("amplitudes and spl must be finite numbers")
    if np.any(a <= 0):
        raise ValueError("amplitudes must be positive")
    if gain_db is not None and not (math.isfinite(gain_db) and gain_db > 0):
        raise ValueError("a fixed gain must be a positive number")
    used = ~flags & (a < MIC_MAX_AMPLITUDE)
    needed = 1 if gain_db is not None else 2
    if int(used.sum()) < needed:
        dropped = int((~used).sum())
        note = f" ({dropped} saturated)" if dropped else ""
        raise ValueError(
            f"{int(used.sum())} usable point(s){note}; at least {needed} needed"
            + (" with a fixed gain" if gain_db is not None else "")
        )
    x = np.log10(a[used])
    y_used = y[used]
    if gain_db is None:
        if np.ptp(x) == 0.0:
            raise ValueError("all usable amplitudes are equal; the gain cannot be fitted")
        design = np.column_stack([np.ones_like(x), x])
        (offset, gain), *_ = np.linalg.lstsq(design, y_used, rcond=None)
    else:
        gain = gain_db
        offset = float(np.mean(y_used - gain * x))
    calibration = AmplitudeCalibration(offset_db=float(offset), gain_db=float(gain))
    if calibration.gain_db <= 0:
        raise ValueError(
            f"fitted gain {calibration.gain_db:.3g} dB/decade is not positive; "
            "SPL must rise with amplitude"
        )
    residuals = y_used - (calibration.offset_db + calibration.gain_db * x)
    return CalibrationFit(
        calibration=calibration,
        gain_fixed=gain_db is not None,
        used=tuple(bool(u) for u in used),
        residuals=tuple(float(r) for r in residuals),
        amplitude_min=float(a[used].min()),
        amplitude_max=float(a[used].max()),
    )
