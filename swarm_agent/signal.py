"""The paper's signal pipeline: four raw microphone amplitudes in, one filtered SPL out.

Steps (paper section III-C/D, DESIGN section 6): a weighted average of the four amplitudes
approximates the amplitude at the robot centre; the calibration turns it into dB SPL; values
far above the recent median are dropped as outliers; a moving average smooths the rest.

Everything here runs once per microphone packet (50 Hz per robot, and much faster than
real time in simulation), so the per-call path is plain Python on small deques: no numpy,
no allocation beyond the deque entries.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

from swarm_agent.calibration import AmplitudeCalibration
from swarm_agent.config import SignalSettings
from swarm_agent.epuck import MIC_BODY_RADIUS_CM, MIC_INSET_CM


def mic_weights() -> tuple[float, ...]:
    """Unnormalised weights ``w_k = r / (r - d_k)``: a microphone set deeper in the body
    hears less, so it counts more."""
    r = MIC_BODY_RADIUS_CM
    return tuple(r / (r - d) for d in MIC_INSET_CM)


def _normalised_weights() -> tuple[float, float, float, float]:
    weights = mic_weights()
    # The paper writes the denominator as 2*w_0 + w_2 + w_3; that is the plain sum because
    # d_0 == d_1. Summing keeps the average unbiased should the insets ever differ.
    total = sum(weights)
    w0, w1, w2, w3 = (w / total for w in weights)
    return w0, w1, w2, w3


CENTRE_WEIGHTS: tuple[float, float, float, float] = _normalised_weights()
"""Normalised weights of the four microphones (packet order); they sum to 1."""


def weighted_centre_amplitude(amplitudes: Sequence[float]) -> float:
    """The paper's phi: the amplitude at the robot centre from the four microphones.

    ``amplitudes`` is in packet order (right, left, back, front). Equal inputs return
    that same value, since the weights sum to 1. Raises ``ValueError`` unless exactly
    four values are given.
    """
    a0, a1, a2, a3 = amplitudes
    w0, w1, w2, w3 = CENTRE_WEIGHTS
    return float(w0 * a0 + w1 * a1 + w2 * a2 + w3 * a3)


class OutlierFilter:
    """Drops values far above the median of the recent raw values (paper: median + n).

    The window holds the last ``window`` raw values *including* dropped ones and the new
    one, so a sustained rise (a real trend, e.g. approaching the source) lifts the median
    and is accepted after a few samples, while an isolated spike is not.
    """

    def __init__(self, window: int, margin_db: float | None = None) -> None:
        if window < 1:
            raise ValueError("window must be at least 1")
        if margin_db is not None and margin_db < 0:
            raise ValueError("margin_db must not be negative")
        self.window = window
        self.margin_db = float(window) if margin_db is None else float(margin_db)
        self._values: deque[float] = deque(maxlen=window)

    def median(self) -> float:
        """Median of the values currently in the window (``nan`` when empty)."""
        values = sorted(self._values)
        count = len(values)
        if count == 0:
            return float("nan")
        mid = count // 2
        if count % 2:
            return values[mid]
        return 0.5 * (values[mid - 1] + values[mid])

    def accept(self, value: float) -> bool:
        """Record ``value`` and tell whether it is kept (not above median + margin)."""
        self._values.append(value)
        return value <= self.median() + self.margin_db

    def reset(self) -> None:
        self._values.clear()


class Smoother:
    """Moving average of the last ``n`` accepted values."""

    def __init__(self, n: int) -> None:
        if n < 1:
            raise ValueError("n must be at least 1")
        self.n = n
        self._values: deque[float] = deque(maxlen=n)

    def update(self, value: float) -> float:
        """Add ``value`` and return the mean of the last ``n`` values (fewer at start)."""
        self._values.append(value)
        return sum(self._values) / len(self._values)

    def reset(self) -> None:
        self._values.clear()


class SignalPipeline:
    """Raw microphone packet to filtered SPL: weighting, calibration, outliers, smoothing.

    ``process`` returns the smoothed SPL in dB, or None when the packet's value was
    dropped as an outlier. ``accepted`` and ``dropped`` count the outcomes.
    """

    def __init__(self, settings: SignalSettings, calibration: AmplitudeCalibration) -> None:
        self.settings = settings
        self.calibration = calibration
        self.outliers = OutlierFilter(settings.window, settings.outlier_margin_db)
        self.smoother = Smoother(settings.smoothing)
        self.accepted = 0
        self.dropped = 0

    def process(self, amplitudes: Sequence[float]) -> float | None:
        """One microphone packet (four raw amplitudes, packet order) to SPL or None."""
        spl = self.calibration.to_spl(weighted_centre_amplitude(amplitudes))
        if not self.outliers.accept(spl):
            self.dropped += 1
            return None
        self.accepted += 1
        return self.smoother.update(spl)

    def reset(self) -> None:
        """Forget the history (e.g. after a long gap in packets); counters are kept."""
        self.outliers.reset()
        self.smoother.reset()
