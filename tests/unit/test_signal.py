"""The signal pipeline: centre weighting, outlier removal, smoothing, calibration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_agent.calibration import AmplitudeCalibration
from swarm_agent.config import SignalSettings
from swarm_agent.epuck import MIC_BODY_RADIUS_CM, MIC_MAX_AMPLITUDE
from swarm_agent.signal import (
    CENTRE_WEIGHTS,
    OutlierFilter,
    SignalPipeline,
    Smoother,
    mic_weights,
    weighted_centre_amplitude,
)

PAPER_INSETS_CM = (0.35, 0.35, 1.25, 0.2)  # paper order: front, left, right, back
PACKET_INDEX_OF_PAPER_K = (3, 1, 0, 2)  # packet order: right, left, back, front


def _paper_phi(sens: list[float]) -> float:
    """The paper's expression, written out term by term; ``sens`` is in packet order."""
    r, d = MIC_BODY_RADIUS_CM, PAPER_INSETS_CM
    paper = [sens[PACKET_INDEX_OF_PAPER_K[k]] for k in range(4)]
    denominator = 2 * r / (r - d[0]) + r / (r - d[2]) + r / (r - d[3])
    return sum(paper[k] * r / (r - d[k]) / denominator for k in range(4))


def test_weights_follow_the_paper_formula() -> None:
    r, d = 3.5, (1.25, 0.35, 0.2, 0.35)  # packet order: right, left, back, front
    raw = [r / (r - dk) for dk in d]
    assert mic_weights() == pytest.approx(raw)
    denominator = 2 * raw[3] + raw[0] + raw[2]  # paper: 2*w_front + w_right + w_back
    weights = CENTRE_WEIGHTS
    assert weights == pytest.approx([w / denominator for w in raw])
    assert sum(weights) == pytest.approx(1.0)
    # The deepest-set microphone (right, 1.25 cm) counts most, the back one (0.2 cm) least.
    assert max(weights) == weights[0]
    assert min(weights) == weights[2]


@pytest.mark.parametrize("value", [0.0, 1.0, 123.0, 4095.0])
def test_equal_amplitudes_give_that_amplitude(value: float) -> None:
    assert weighted_centre_amplitude([value] * 4) == pytest.approx(value)


def test_unequal_amplitudes_match_the_paper() -> None:
    sens = [100.0, 200.0, 300.0, 400.0]
    assert weighted_centre_amplitude(sens) == pytest.approx(_paper_phi(sens))
    assert weighted_centre_amplitude(tuple(int(s) for s in sens)) == pytest.approx(_paper_phi(sens))


def test_weighting_needs_four_values() -> None:
    with pytest.raises(ValueError):
        weighted_centre_amplitude([1.0, 2.0, 3.0])


def test_outlier_filter_drops_a_spike() -> None:
    f = OutlierFilter(window=5, margin_db=None)
    assert f.margin_db == 5.0  # the paper's threshold: median + n
    kept = [f.accept(v) for v in [50.0, 50.5, 49.8, 50.2, 50.1, 90.0, 50.3, 50.0]]
    assert kept == [True, True, True, True, True, False, True, True]


def test_outlier_filter_keeps_a_trend() -> None:
    f = OutlierFilter(window=5, margin_db=None)
    rising = [40.0 + 1.5 * i for i in range(30)]
    assert all(f.accept(v) for v in rising)
    falling = [rising[-1] - 3.0 * i for i in range(1, 20)]
    assert all(f.accept(v) for v in falling)  # drops are never outliers


def test_outlier_filter_follows_a_sustained_step() -> None:
    f = OutlierFilter(window=5, margin_db=2.0)
    for _ in range(5):
        assert f.accept(60.0)
    # A real jump: the first two are taken for outliers, then the median has moved.
    assert [f.accept(80.0) for _ in range(4)] == [False, False, True, True]


def test_outlier_margin_is_configurable() -> None:
    f = OutlierFilter(window=3, margin_db=0.5)
    assert f.accept(10.0)
    assert f.accept(11.0)  # median(10, 11) + 0.5 = 11.0: not above the threshold
    assert not f.accept(13.0)  # median(10, 11, 13) + 0.5 = 11.5
    g = OutlierFilter(window=3, margin_db=20.0)
    assert g.accept(10.0)
    assert g.accept(25.0)


def test_outlier_filter_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError):
        OutlierFilter(window=0, margin_db=None)
    with pytest.raises(ValueError):
        OutlierFilter(window=3, margin_db=-1.0)


def test_smoother_averages_the_last_n() -> None:
    s = Smoother(3)
    assert [s.update(v) for v in [1.0, 2.0, 3.0, 4.0, 10.0]] == pytest.approx(
        [1.0, 1.5, 2.0, 3.0, 17.0 / 3.0]
    )
    one = Smoother(1)
    assert [one.update(v) for v in [5.0, 7.0]] == [5.0, 7.0]


@pytest.mark.parametrize("spl", [45.0, 60.0, 72.5, 85.0])
def test_pipeline_round_trips_the_calibration(spl: float) -> None:
    calibration = AmplitudeCalibration(offset_db=17.76, gain_db=20.0)
    pipeline = SignalPipeline(SignalSettings(window=5, smoothing=3), calibration)
    amplitude = calibration.to_amplitude(spl)
    out = [pipeline.process([amplitude] * 4) for _ in range(10)]
    assert all(value is not None for value in out)
    # Only the ADC's integer rounding separates the result from the true level.
    assert out[-1] == pytest.approx(spl, abs=0.05)
    assert pipeline.accepted == 10
    assert pipeline.dropped == 0


def test_pipeline_drops_spikes_and_counts() -> None:
    calibration = AmplitudeCalibration()
    pipeline = SignalPipeline(SignalSettings(window=5, smoothing=2), calibration)
    quiet = calibration.to_amplitude(55.0)
    loud = calibration.to_amplitude(85.0)
    results = [pipeline.process([quiet] * 4) for _ in range(5)]
    assert pipeline.process([loud, loud, loud, loud]) is None
    results.append(pipeline.process([quiet] * 4))
    assert all(r is not None and math.isclose(r, 55.0, abs_tol=0.1) for r in results)
    assert (pipeline.accepted, pipeline.dropped) == (6, 1)


def test_pipeline_weights_before_calibrating() -> None:
    calibration = AmplitudeCalibration()
    pipeline = SignalPipeline(SignalSettings(window=1, smoothing=1), calibration)
    sens = [100, 400, 250, 30]
    expected = calibration.to_spl(_paper_phi([float(s) for s in sens]))
    assert pipeline.process(sens) == pytest.approx(expected)


def test_amplitudes_are_the_rounded_model_clipped_to_the_adc() -> None:
    calibration = AmplitudeCalibration(offset_db=17.76, gain_db=20.0)
    levels = [float(x) for x in np.linspace(-40.0, 120.0, 4001)]  # both clips included
    model = [round(10.0 ** ((x - 17.76) / 20.0)) for x in levels]
    expected = [min(max(a, 0), MIC_MAX_AMPLITUDE) for a in model]
    assert calibration.to_amplitudes(levels) == expected
    assert [calibration.to_amplitude(x) for x in levels] == expected
    assert {0, MIC_MAX_AMPLITUDE} <= set(calibration.to_amplitudes(levels))
