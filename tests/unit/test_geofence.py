"""The geofence: commands are cut so that no robot is driven out of the arena plus margin."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_agent.config import Arena, parse_mission
from swarm_agent.errors import ConfigError
from swarm_agent.geofence import Geofence

FENCE = Geofence.around(Arena())  # x and y in [-1.1, 1.1], 0.25 s look-ahead

coordinate = st.floats(-3.0, 3.0, allow_nan=False)
angle = st.floats(-10.0, 10.0, allow_nan=False)
speed = st.floats(-0.5, 0.5, allow_nan=False)
turn = st.floats(-10.0, 10.0, allow_nan=False)


def _drive(
    fence: Geofence, pose: tuple[float, float, float], v: float, omega: float
) -> list[float]:
    """The distance outside the fence along the arc driven for the horizon (exact unicycle)."""
    x, y, yaw = pose
    distances = []
    for i in range(1, 41):
        t = fence.horizon_s * i / 40
        if abs(omega) > 1e-9:
            px = x + v / omega * (math.sin(yaw + omega * t) - math.sin(yaw))
            py = y - v / omega * (math.cos(yaw + omega * t) - math.cos(yaw))
        else:
            px, py = x + v * t * math.cos(yaw), y + v * t * math.sin(yaw)
        distances.append(fence.outside(px, py))
    return distances


def test_the_fence_is_the_arena_plus_the_margin() -> None:
    arena = Arena(x_min=-2.0, x_max=1.0, y_min=0.0, y_max=3.0, geofence_margin_m=0.2)
    fence = Geofence.around(arena)
    assert (fence.x_min, fence.x_max, fence.y_min, fence.y_max) == (-2.2, 1.2, -0.2, 3.2)
    assert fence.horizon_s == arena.geofence_horizon_s == 0.25
    assert Arena().geofence_margin_m == pytest.approx(0.10)
    assert fence.outside(0.0, 0.0) == 0.0 and fence.outside(1.5, 3.6) == pytest.approx(0.5)


def test_a_robot_well_inside_keeps_its_command() -> None:
    for yaw in (0.0, 1.0, -2.5, math.pi):
        for v, omega in ((0.12, 0.0), (-0.12, 3.0), (0.14, -4.0)):
            fenced = FENCE.limit(0.2, -0.3, yaw, v, omega)
            assert (fenced.v, fenced.omega, fenced.limited) == (v, omega, False)


def test_a_robot_beyond_the_fence_cannot_drive_further_out_but_can_turn_and_come_back() -> None:
    out = FENCE.limit(1.3, 0.0, 0.0, 0.12, 1.5)  # beyond x_max, facing out
    assert out.v == 0.0 and out.omega == 1.5 and out.limited
    reversing_out = FENCE.limit(1.3, 0.0, math.pi, -0.12, 0.0)  # facing in, backing out
    assert reversing_out.v == 0.0 and reversing_out.limited
    back = FENCE.limit(1.3, 0.0, math.pi, 0.12, 0.0)  # facing in, driving in
    assert back.v == 0.12 and not back.limited
    reversing_in = FENCE.limit(1.3, 0.0, 0.0, -0.12, 0.0)  # facing out, backing in
    assert reversing_in.v == -0.12 and not reversing_in.limited


def test_a_robot_on_the_fence_line_is_stopped_towards_it() -> None:
    fenced = FENCE.limit(0.3, -1.1, -math.pi / 2, 0.1, 0.0)
    assert fenced.v == 0.0 and fenced.limited


def test_nearing_the_fence_slows_so_that_the_look_ahead_just_reaches_it() -> None:
    x = FENCE.x_max - 0.01  # 1 cm inside; at 0.12 m/s the look-ahead covers 3 cm
    fenced = FENCE.limit(x, 0.0, 0.0, 0.12, 0.0)
    assert fenced.limited
    assert fenced.v == pytest.approx(0.01 / FENCE.horizon_s)
    diagonal = FENCE.limit(x, 0.0, math.pi / 3, 0.12, 0.0)  # half of v is outward
    assert diagonal.v == pytest.approx(0.01 / FENCE.horizon_s / 0.5)


def test_turning_towards_the_wall_counts_where_it_turns_to() -> None:
    x = FENCE.x_max - 0.02  # parallel to the wall: the straight look-ahead stays inside
    assert not FENCE.limit(x, 0.0, math.pi / 2, 0.12, 0.0).limited
    assert FENCE.limit(x, 0.0, math.pi / 2, 0.12, -4.0).limited  # turning right, towards it
    assert not FENCE.limit(x, 0.0, math.pi / 2, 0.12, 4.0).limited  # turning away


@pytest.mark.parametrize(
    "values",
    [
        (math.nan, 0.0, 0.0, 0.1, 0.0),
        (0.0, math.inf, 0.0, 0.1, 0.0),
        (0.0, 0.0, math.nan, 0.1, 0.0),
        (0.0, 0.0, 0.0, math.nan, 0.0),
        (0.0, 0.0, 0.0, 0.1, -math.inf),
    ],
)
def test_a_non_finite_input_is_a_stop(values: tuple[float, float, float, float, float]) -> None:
    fenced = FENCE.limit(*values)
    assert (fenced.v, fenced.omega, fenced.limited) == (0.0, 0.0, True)


@settings(max_examples=400, deadline=None)
@given(x=coordinate, y=coordinate, yaw=angle, v=speed, omega=turn)
def test_no_command_takes_a_robot_further_out_within_the_horizon(
    x: float, y: float, yaw: float, v: float, omega: float
) -> None:
    fenced = FENCE.limit(x, y, yaw, v, omega)
    assert math.isfinite(fenced.v) and fenced.omega == omega
    assert abs(fenced.v) <= abs(v) and fenced.v * v >= 0.0  # only ever slower, same sense
    start = FENCE.outside(x, y)
    for distance in _drive(FENCE, (x, y, yaw), fenced.v, omega):
        assert distance <= start + 1e-9


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-0.8, 0.8), y=st.floats(-0.8, 0.8), yaw=angle, v=speed, omega=turn)
def test_far_from_the_fence_commands_pass_unchanged(
    x: float, y: float, yaw: float, v: float, omega: float
) -> None:
    # 0.3 m from the fence, farther than 0.5 m/s covers in the 0.25 s look-ahead
    fenced = FENCE.limit(x, y, yaw, v, omega)
    assert (fenced.v, fenced.omega, fenced.limited) == (v, omega, False)


@given(
    values=st.tuples(*(st.floats(allow_nan=True, allow_infinity=True),) * 5),
)
def test_never_nan_whatever_the_input(values: tuple[float, float, float, float, float]) -> None:
    fenced = FENCE.limit(*values)
    assert math.isfinite(fenced.v) and math.isfinite(fenced.omega)
    if not all(math.isfinite(value) for value in values):
        assert (fenced.v, fenced.omega) == (0.0, 0.0)


@pytest.mark.parametrize(
    ("document", "field"),
    [
        ({"arena": {"geofence_margin_m": -0.1}}, "arena.geofence_margin_m"),
        ({"arena": {"geofence_horizon_s": 0}}, "arena.geofence_horizon_s"),
        ({"arena": {"geofence_horizon_s": "long"}}, "arena.geofence_horizon_s"),
        ({"lab": {"epuck": {"geofence": "yes"}}}, "lab.epuck.geofence"),
        ({"lab": {"epuck": {"pose_timeout_s": 0}}}, "lab.epuck.pose_timeout_s"),
    ],
)
def test_bad_fence_settings_name_the_field(document: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError) as caught:
        parse_mission(document)
    assert caught.value.field == field and "\n" not in str(caught.value)


def test_a_fence_must_be_a_finite_non_empty_rectangle() -> None:
    with pytest.raises(ValueError, match="empty"):
        Geofence(x_min=1.0, x_max=1.0, y_min=0.0, y_max=1.0, horizon_s=0.1)
    with pytest.raises(ValueError, match="horizon"):
        Geofence(x_min=0.0, x_max=1.0, y_min=0.0, y_max=1.0, horizon_s=0.0)
