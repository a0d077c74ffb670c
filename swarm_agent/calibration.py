"""Microphone amplitude to sound pressure level, and back.

The model is ``spl = offset_db + gain_db * log10(amplitude)``: a microphone's amplitude is
proportional to sound pressure, so a gain of 20 dB per decade is the physical default and
the offset absorbs the microphone's sensitivity. ``swarm-calibrate`` fits both numbers
against a reference meter and writes them to a small JSON file the agent reads.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

import msgspec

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
        amplitude = 10.0 ** ((spl - self.offset_db) / self.gain_db)
        return int(min(max(round(amplitude), 0), MIC_MAX_AMPLITUDE))

    def save(self, path: str | Path) -> None:
        Path(path).write_bytes(msgspec.json.format(msgspec.json.encode(self)) + b"\n")

    @classmethod
    def from_settings(cls, settings: CalibrationSettings) -> AmplitudeCalibration:
        """The agent's calibration: the coefficients file when given, else the inline numbers."""
        if settings.file:
            return cls.load(settings.file)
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
