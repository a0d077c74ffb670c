"""The simulated sound field: a point source, an optional reflection, and microphone noise.

The level follows the paper (section V-B, DESIGN section 8) so that simulated missions see
the same signal the algorithms were designed for. Noise is drawn once per microphone packet
and returned as a value (``PacketNoise``) rather than applied in place, so the draw and its
effect can be tested apart and the caller owns the random generator.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING, overload

import numpy as np
from numpy.typing import NDArray

from swarm_agent.config import Source
from swarm_agent.errors import ConfigError

if TYPE_CHECKING:
    from sim.maps.field_map import GriddedField

P_REF_PA = 20e-6
MIN_DISTANCE_M = 0.01
MIC_COUNT = 4

FloatArray = NDArray[np.float64]
Point = tuple[float, float]

_LN10_OVER_10 = math.log(10.0) / 10.0


@overload
def point_source_spl(p0_pa: float, source_xy: Point, x: float, y: float) -> float: ...
@overload
def point_source_spl(
    p0_pa: float, source_xy: Point, x: FloatArray, y: FloatArray
) -> FloatArray: ...
def point_source_spl(
    p0_pa: float, source_xy: Point, x: float | FloatArray, y: float | FloatArray
) -> float | FloatArray:
    """SPL in dB of a point source: ``20 log10(p0 / (sqrt(2) r) / p_ref)``.

    The distance is floored at 1 cm so the level stays finite at the source
    (about 85 dB there with the paper's p0, about 45 dB at 1 m).
    """
    return _point_spl(p0_pa, source_xy, x, y)


def _point_spl(
    p0_pa: float, source_xy: Point, x: float | FloatArray, y: float | FloatArray
) -> float | FloatArray:
    sx, sy = source_xy
    if isinstance(x, int | float) and isinstance(y, int | float):
        return _scalar_point_spl(p0_pa, sx, sy, x, y)
    dist = np.hypot(np.asarray(x, dtype=np.float64) - sx, np.asarray(y, dtype=np.float64) - sy)
    r_arr = np.maximum(dist, MIN_DISTANCE_M)
    return np.asarray(20.0 * np.log10(p0_pa / (math.sqrt(2.0) * r_arr) / P_REF_PA))


def _scalar_point_spl(p0_pa: float, sx: float, sy: float, x: float, y: float) -> float:
    r = max(math.hypot(x - sx, y - sy), MIN_DISTANCE_M)
    return 20.0 * math.log10(p0_pa / (math.sqrt(2.0) * r) / P_REF_PA)


@overload
def energetic_sum(a: float, b: float) -> float: ...
@overload
def energetic_sum(a: FloatArray, b: float | FloatArray) -> FloatArray: ...
def energetic_sum(a: float | FloatArray, b: float | FloatArray) -> float | FloatArray:
    """``10 log10(10^(a/10) + 10^(b/10))``: levels of incoherent sources add as powers.

    Computed with ``logaddexp`` so very different levels neither overflow nor lose the
    louder one.
    """
    return _energetic_sum(a, b)


def _energetic_sum(a: float | FloatArray, b: float | FloatArray) -> float | FloatArray:
    total = np.logaddexp(np.multiply(a, _LN10_OVER_10), np.multiply(b, _LN10_OVER_10))
    result = np.asarray(total / _LN10_OVER_10, dtype=np.float64)
    if result.ndim == 0:
        return float(result)
    return result


@dataclass(frozen=True)
class PacketNoise:
    """The noise one microphone packet receives, drawn once for all four microphones.

    ``floor_db`` is an incoherent level (motor noise) that adds energetically to each
    microphone's SPL; ``offset_db`` is added to all four microphones afterwards and
    ``spikes_db`` to each one (an outlier sits on one microphone only).
    """

    offset_db: float = 0.0
    spikes_db: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    floor_db: float | None = None
    outlier_mic: int | None = None

    def apply(self, spl_per_mic: Sequence[float] | FloatArray) -> FloatArray:
        """Noisy SPL per microphone for the true SPL per microphone."""
        spl = np.asarray(spl_per_mic, dtype=np.float64)
        if spl.shape != (MIC_COUNT,):
            raise ValueError(f"expected {MIC_COUNT} microphone levels, got shape {spl.shape}")
        if self.floor_db is not None:
            spl = np.asarray(_energetic_sum(spl, self.floor_db), dtype=np.float64)
        return np.asarray(spl + self.offset_db + np.asarray(self.spikes_db), dtype=np.float64)


def energetic_sum_scalar(a: float, b: float) -> float:
    """``energetic_sum`` for two floats, with the math module (no numpy overhead)."""
    high, low = (a, b) if a >= b else (b, a)
    return high + 10.0 * math.log10(1.0 + 10.0 ** ((low - high) / 10.0))


CLEAN = PacketNoise()

MEASURED_GRID_M = 0.01
"""Grid step (m) on which a measured map is evaluated once, then read bilinearly."""


def measured_field(source: Source) -> GriddedField:
    """The noise-free field of ``source.measured_csv``: the RBF (linear kernel) of its
    samples on a 1 cm grid over their bounding box. Beyond the box the nearest edge's
    level holds, and levels stay within the range the file holds (see
    ``sim.maps.field_map``). A bad file is a ``ConfigError`` naming the key."""
    # Imported here: scipy's interpolation costs start-up time a point source never needs.
    from sim.maps.field_map import GriddedField, MapDataError, load_samples  # noqa: PLC0415

    if source.measured_csv is None:
        raise ConfigError("source.measured_csv", "required with kind = 'measured'")
    try:
        samples = load_samples(source.measured_csv)
        return GriddedField.from_samples(samples, samples.bounds, MEASURED_GRID_M)
    except (MapDataError, ValueError, np.linalg.LinAlgError) as error:
        raise ConfigError("source.measured_csv", str(error)) from None


class SoundField:
    """The true SPL anywhere in the arena, and the noise variant the mission asks for.

    ``position`` overrides ``source.position`` (a benchmark case places the source); a
    reflection stays where the mission file puts it.
    """

    def __init__(self, source: Source, position: Point | None = None) -> None:
        self.source = source
        where = position if position is not None else source.position
        self.position: Point = (float(where[0]), float(where[1]))
        self.measured: GriddedField | None = None
        if source.kind == "measured":
            self.measured = measured_field(source)
        self.level_at: Callable[[float, float], float] = self._scalar_level()
        """``true_spl`` for one point as plain floats: the simulator's per-microphone path,
        without the type dispatch (the same arithmetic, so the same bits)."""

    def _scalar_level(self) -> Callable[[float, float], float]:
        if self.measured is not None:
            return self.measured.at
        p0 = self.source.p0_pa
        direct = partial(_scalar_point_spl, p0, *self.position)
        reflection = self.source.reflection
        if reflection is None:
            return direct
        image = partial(_scalar_point_spl, p0, *reflection.position)
        gain = reflection.gain_db

        def with_image(x: float, y: float) -> float:
            return energetic_sum_scalar(direct(x, y), image(x, y) + gain)

        return with_image

    @overload
    def true_spl(self, x: float, y: float) -> float: ...
    @overload
    def true_spl(self, x: FloatArray, y: FloatArray) -> FloatArray: ...
    def true_spl(self, x: float | FloatArray, y: float | FloatArray) -> float | FloatArray:
        """Noise-free SPL in dB: the source, plus its reflection's power if there is one.

        With a measured source: the map's level (``measured_field``).
        """
        if self.measured is not None:
            if isinstance(x, int | float) and isinstance(y, int | float):
                return self.measured.at(float(x), float(y))
            return self.measured.values(np.asarray(x), np.asarray(y))
        direct = _point_spl(self.source.p0_pa, self.position, x, y)
        reflection = self.source.reflection
        if reflection is None:
            return direct
        image = _point_spl(self.source.p0_pa, reflection.position, x, y)
        if isinstance(direct, float) and isinstance(image, float):
            return energetic_sum_scalar(direct, image + reflection.gain_db)
        return _energetic_sum(direct, image + reflection.gain_db)

    def noise(self, driving_fraction: float, rng: np.random.Generator) -> PacketNoise:
        """Draw the noise of one packet.

        ``driving_fraction`` is the faster wheel's speed over the firmware limit (0..1);
        only the lab-like variant uses it. Lab-like always draws the same count of numbers,
        so a robot's noise stream does not shift with whether it happens to be driving.
        """
        variant = self.source.noise
        if variant == "clean":
            return CLEAN
        if variant == "noisy":
            return PacketNoise(offset_db=self._noisy_offset(rng))
        offset, outlier_mic, spike, floor = self._lab_like_draw(driving_fraction, rng)
        spikes = [0.0] * MIC_COUNT
        if outlier_mic is not None:
            spikes[outlier_mic] = spike
        return PacketNoise(
            offset_db=offset,
            spikes_db=(spikes[0], spikes[1], spikes[2], spikes[3]),
            floor_db=floor,
            outlier_mic=outlier_mic,
        )

    def noisy_levels(
        self, levels: Sequence[float], driving_fraction: float, rng: np.random.Generator
    ) -> list[float]:
        """``noise(...).apply(levels)`` in plain floats, with the same draws: the
        simulator's path (every robot, every tick), so no ``PacketNoise`` and no numpy."""
        variant = self.source.noise
        if variant == "clean":
            return list(levels)
        if variant == "noisy":
            offset = self._noisy_offset(rng)
            return [level + offset + 0.0 for level in levels]
        offset, outlier_mic, spike, floor = self._lab_like_draw(driving_fraction, rng)
        out = []
        for mic, true_level in enumerate(levels):
            level = true_level if floor is None else energetic_sum_scalar(true_level, floor)
            out.append(level + offset + (spike if mic == outlier_mic else 0.0))
        return out

    def _noisy_offset(self, rng: np.random.Generator) -> float:
        return self.source.noise_model.sigma_db * rng.standard_normal()

    def _lab_like_draw(
        self, driving_fraction: float, rng: np.random.Generator
    ) -> tuple[float, int | None, float, float | None]:
        """The lab-like packet's offset, outlier microphone (or None), its spike and the
        motor-noise floor (None when parked), always from five draws in this order.

        ``sigma * standard_normal()`` is ``normal(0, sigma)`` to the bit, and the int32
        draw takes the same bits as the default int64 one; both save half the call
        (this runs for every robot at every tick).
        """
        model = self.source.noise_model
        s = min(max(float(driving_fraction), 0.0), 1.0)
        common = model.lab_sigma_db * rng.standard_normal()
        outlier_draw = rng.random()
        mic = int(rng.integers(MIC_COUNT, dtype=np.int32))
        low, high = model.outlier_db
        spike = low + (high - low) * rng.random()  # rng.uniform's bits, 3x faster
        jitter = model.motor_noise_db * s * rng.standard_normal()
        outlier_mic = mic if outlier_draw < model.outlier_probability else None
        floor = model.motor_noise_floor_db + 10.0 * math.log10(s) if s > 0.0 else None
        return common + jitter, outlier_mic, spike, floor
