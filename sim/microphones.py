"""Simulated e-puck2 microphones: the sound field sampled at the four body positions.

The simulator reports raw amplitudes, not SPL, so that the agent's real calibration and
filter pipeline runs unchanged on simulated data (DESIGN section 8).
"""

from __future__ import annotations

import math

import numpy as np

from sim.source import FloatArray, SoundField
from swarm_agent.calibration import AmplitudeCalibration
from swarm_agent.epuck import mic_offsets_m


class MicrophoneArray:
    """The four microphones of one robot model, in e-puck2 packet order."""

    def __init__(self, field: SoundField, calibration: AmplitudeCalibration) -> None:
        self.field = field
        self.calibration = calibration
        self._offsets = mic_offsets_m()
        offsets = np.asarray(self._offsets, dtype=np.float64)
        self._ox: FloatArray = offsets[:, 0]
        self._oy: FloatArray = offsets[:, 1]

    def positions(self, x: float, y: float, yaw: float) -> tuple[FloatArray, FloatArray]:
        """World x and y of each microphone for a robot centred at (x, y) facing ``yaw``."""
        c, s = math.cos(yaw), math.sin(yaw)
        return x + c * self._ox - s * self._oy, y + s * self._ox + c * self._oy

    def packet(
        self,
        x: float,
        y: float,
        yaw: float,
        *,
        driving_fraction: float,
        rng: np.random.Generator,
    ) -> tuple[int, int, int, int]:
        """One packet of raw amplitudes (0..4095), noise drawn from ``rng``."""
        # Plain floats: four numpy elements cost more in overhead than in arithmetic, and
        # this runs for every robot at every tick.
        c, s = math.cos(yaw), math.sin(yaw)
        level_at = self.field.level_at
        levels = [level_at(x + c * ox - s * oy, y + s * ox + c * oy) for ox, oy in self._offsets]
        noisy = self.field.noisy_levels(levels, driving_fraction, rng)
        a0, a1, a2, a3 = self.calibration.to_amplitudes(noisy)
        return a0, a1, a2, a3
