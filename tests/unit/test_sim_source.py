"""The simulated sound field, its noise variants and the simulated microphones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.microphones import MicrophoneArray
from sim.source import PacketNoise, SoundField, energetic_sum, point_source_spl
from swarm_agent.calibration import AmplitudeCalibration
from swarm_agent.config import NoiseModel, Reflection, Source
from swarm_agent.epuck import mic_offsets_m

P0 = 0.00495


def test_point_source_matches_the_paper() -> None:
    assert point_source_spl(P0, (0.0, 0.0), 0.01, 0.0) == pytest.approx(84.86, abs=0.01)
    assert point_source_spl(P0, (0.0, 0.0), 1.0, 0.0) == pytest.approx(44.86, abs=0.01)
    assert point_source_spl(P0, (0.3, -0.2), 0.3, -0.2) == pytest.approx(84.86, abs=0.01)


def test_point_source_level_falls_with_distance_on_arrays() -> None:
    r = np.linspace(0.0, 2.5, 200)
    spl = point_source_spl(P0, (0.5, 0.5), 0.5 + r, np.full_like(r, 0.5))
    assert isinstance(spl, np.ndarray)
    assert spl.shape == r.shape
    assert np.all(np.diff(spl[r >= 0.01]) < 0)
    assert point_source_spl(P0, (0.5, 0.5), 0.5, 0.505) == pytest.approx(spl[0])
    doubling = point_source_spl(P0, (0.0, 0.0), 0.5, 0.0) - point_source_spl(
        P0, (0.0, 0.0), 1.0, 0.0
    )
    assert doubling == pytest.approx(20 * math.log10(2))


def test_energetic_sum() -> None:
    assert energetic_sum(45.0, 45.0) == pytest.approx(45.0 + 10 * math.log10(2))
    assert energetic_sum(80.0, -200.0) == pytest.approx(80.0)
    both = energetic_sum(np.array([40.0, 60.0]), 50.0)
    assert both == pytest.approx([50.414, 60.414], abs=1e-3)


def test_field_uses_the_case_position_over_the_mission_one() -> None:
    field = SoundField(Source(position=(0.85, 0.85)), position=(-0.5, 0.2))
    assert field.position == (-0.5, 0.2)
    assert field.true_spl(-0.5, 0.2) == pytest.approx(84.86, abs=0.01)
    assert field.true_spl(0.85, 0.85) < 50.0


def test_reflection_makes_a_local_maximum_at_its_position() -> None:
    source = Source(position=(0.85, 0.85), reflection=Reflection(position=(-0.5, -0.5)))
    field = SoundField(source)
    plain = SoundField(Source(position=(0.85, 0.85)))
    at = field.true_spl(-0.5, -0.5)
    angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = field.true_spl(-0.5 + 0.1 * np.cos(angles), -0.5 + 0.1 * np.sin(angles))
    assert np.all(ring < at)
    assert at == pytest.approx(84.86 - 6.0, abs=0.1)
    assert field.true_spl(0.85, 0.85) > at
    assert field.true_spl(0.0, 0.0) > plain.true_spl(0.0, 0.0)


def test_clean_noise_changes_nothing() -> None:
    field = SoundField(Source(noise="clean"))
    noise = field.noise(1.0, np.random.default_rng(0))
    assert noise == PacketNoise()
    assert list(noise.apply([50.0, 51.0, 52.0, 53.0])) == [50.0, 51.0, 52.0, 53.0]


def test_packet_noise_rejects_wrong_microphone_count() -> None:
    with pytest.raises(ValueError, match="4 microphone"):
        PacketNoise().apply([1.0, 2.0])


def test_noisy_offset_is_common_with_the_configured_sigma() -> None:
    field = SoundField(Source(noise="noisy", noise_model=NoiseModel(sigma_db=1.5)))
    rng = np.random.default_rng(1)
    offsets = []
    for _ in range(20_000):
        noisy = field.noise(0.0, rng).apply([50.0, 50.0, 50.0, 50.0])
        assert np.ptp(noisy) == 0.0
        offsets.append(noisy[0] - 50.0)
    assert np.std(offsets) == pytest.approx(1.5, rel=0.05)
    assert abs(np.mean(offsets)) < 0.05


def _lab_field(outlier_probability: float = 0.02) -> SoundField:
    model = NoiseModel(outlier_probability=outlier_probability)
    return SoundField(Source(noise="lab-like", noise_model=model))


def test_lab_like_outliers_come_at_the_configured_rate_on_one_microphone() -> None:
    field = _lab_field(outlier_probability=0.1)
    rng = np.random.default_rng(2)
    draws = [field.noise(0.0, rng) for _ in range(20_000)]
    spiked = [d for d in draws if d.outlier_mic is not None]
    assert len(spiked) / len(draws) == pytest.approx(0.1, rel=0.1)
    for d in spiked:
        nonzero = [k for k, spike in enumerate(d.spikes_db) if spike != 0.0]
        assert nonzero == [d.outlier_mic]
        assert 15.0 <= d.spikes_db[nonzero[0]] <= 40.0
    assert {d.outlier_mic for d in spiked} == {0, 1, 2, 3}
    calm = [d for d in draws if d.outlier_mic is None]
    assert all(d.spikes_db == (0.0, 0.0, 0.0, 0.0) for d in calm)
    assert np.std([d.offset_db for d in calm]) == pytest.approx(2.0, rel=0.05)


def test_lab_like_is_noisier_while_driving() -> None:
    field = _lab_field(outlier_probability=0.0)
    rng = np.random.default_rng(3)
    true = [45.0, 45.0, 45.0, 45.0]
    parked = np.array([field.noise(0.0, rng).apply(true)[0] for _ in range(5_000)])
    driving = np.array([field.noise(1.0, rng).apply(true)[0] for _ in range(5_000)])
    assert field.noise(0.0, rng).floor_db is None
    assert field.noise(0.5, rng).floor_db == pytest.approx(50.0 + 10 * math.log10(0.5))
    assert np.mean(parked) == pytest.approx(45.0, abs=0.1)
    assert np.mean(driving) == pytest.approx(energetic_sum(45.0, 50.0), abs=0.15)
    assert np.std(driving) == pytest.approx(math.hypot(2.0, 3.0), rel=0.05)
    assert np.std(driving) > np.std(parked)


def test_lab_like_draw_count_does_not_depend_on_driving() -> None:
    field = _lab_field()
    a, b = np.random.default_rng(4), np.random.default_rng(4)
    field.noise(0.0, a)
    field.noise(1.0, b)
    assert a.random() == b.random()


def test_clean_packet_maps_back_to_the_true_spl_within_quantisation() -> None:
    field = SoundField(Source(position=(0.2, -0.3)))
    calibration = AmplitudeCalibration(offset_db=17.76, gain_db=20.0)
    mics = MicrophoneArray(field, calibration)
    rng = np.random.default_rng(5)
    for x, y, yaw in [(0.0, 0.0, 0.0), (0.3, -0.3, 1.0), (-0.9, 0.9, -2.5), (0.25, -0.3, 3.0)]:
        packet = mics.packet(x, y, yaw, driving_fraction=0.0, rng=rng)
        mx, my = mics.positions(x, y, yaw)
        true = field.true_spl(mx, my)
        for amplitude, level in zip(packet, true, strict=True):
            assert 1 <= amplitude <= 4095
            low = calibration.to_spl(amplitude - 0.5)
            high = calibration.to_spl(amplitude + 0.5)
            assert low - 1e-9 <= level <= high + 1e-9
            assert abs(calibration.to_spl(amplitude) - level) < 0.5


def test_microphone_positions_rotate_with_yaw() -> None:
    mics = MicrophoneArray(SoundField(Source()), AmplitudeCalibration())
    offsets = mic_offsets_m()
    mx, my = mics.positions(0.5, -0.5, math.pi / 2)
    for k, (ox, oy) in enumerate(offsets):
        assert mx[k] == pytest.approx(0.5 - oy)
        assert my[k] == pytest.approx(-0.5 + ox)


def test_packet_clips_at_the_adc_range() -> None:
    field = SoundField(Source(position=(0.0, 0.0)))
    mics = MicrophoneArray(field, AmplitudeCalibration(offset_db=0.0, gain_db=20.0))
    packet = mics.packet(0.0, 0.0, 0.0, driving_fraction=0.0, rng=np.random.default_rng(0))
    assert packet == (4095, 4095, 4095, 4095)


@pytest.mark.parametrize("variant", ["clean", "noisy", "lab-like"])
@pytest.mark.parametrize("reflected", [False, True])
def test_the_per_tick_path_is_the_general_model(variant: str, reflected: bool) -> None:
    # The simulator's packet uses level_at and noisy_levels; the maps and the tests use
    # true_spl and noise().apply: the same draws, and the same levels (the scalar level to
    # the bit; the noise in plain floats against numpy's logaddexp to rounding).
    reflection = Reflection(position=(0.9, -0.4), gain_db=-6.0) if reflected else None
    model = NoiseModel(outlier_probability=0.3)  # outliers often enough to be drawn here
    field = SoundField(
        Source(position=(0.2, -0.3), noise=variant, noise_model=model, reflection=reflection)
    )
    fast, general = np.random.default_rng(11), np.random.default_rng(11)
    points = np.random.default_rng(12).uniform(-1.0, 1.0, size=(300, 2))
    for k, (x, y) in enumerate(points):
        offsets = (0.0, 0.01, 0.02, 0.03)
        levels = [field.level_at(x + d, y - d) for d in offsets]
        assert levels == [field.true_spl(float(x + d), float(y - d)) for d in offsets]
        driving = (k % 5) / 4.0
        expected = field.noise(driving, general).apply(levels)
        assert field.noisy_levels(levels, driving, fast) == pytest.approx(expected, abs=1e-9)
    assert fast.random() == general.random()


def test_the_lab_like_draws_are_the_documented_stream() -> None:
    # Recorded missions replay from their seeds only while the draws stay these five, in
    # this order, with numpy's own distributions: a faster draw must give the same bits.
    model = NoiseModel(outlier_probability=0.3)
    field = SoundField(Source(noise="lab-like", noise_model=model))
    ours, reference = np.random.default_rng(21), np.random.default_rng(21)
    low, high = model.outlier_db
    for k in range(2_000):
        s = (k % 5) / 4.0
        offset, outlier_mic, spike, floor = field._lab_like_draw(s, ours)
        common = reference.normal(0.0, model.lab_sigma_db)
        outlier_draw = reference.random()
        mic = int(reference.integers(4))
        expected_spike = reference.uniform(low, high)
        jitter = reference.normal(0.0, model.motor_noise_db * s)
        assert offset == common + jitter
        assert outlier_mic == (mic if outlier_draw < model.outlier_probability else None)
        assert spike == pytest.approx(expected_spike, abs=1e-12)
        assert (floor is None) == (s == 0.0)


def test_the_noisy_draw_is_numpys_normal() -> None:
    field = SoundField(Source(noise="noisy"))
    ours, reference = np.random.default_rng(22), np.random.default_rng(22)
    sigma = field.source.noise_model.sigma_db
    for _ in range(2_000):
        assert field.noise(0.0, ours).offset_db == reference.normal(0.0, sigma)
