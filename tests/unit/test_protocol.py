"""The wire contract: keys, round trips, and what the edge decoder drops (and counts)."""

from __future__ import annotations

import logging
import math
import random
from typing import Any

import msgspec
import pytest
from helpers import example_messages, obs_fields

from swarm_agent import protocol
from swarm_agent.protocol import (
    MESSAGE_TYPES,
    PROTOCOL_VERSION,
    Belief,
    Clock,
    Cmd,
    DropCounter,
    EdgeDecoder,
    Keys,
    Message,
    MicPacket,
    MissionState,
    ObsBatch,
    Plan,
    Pose,
    Proximity,
    check_namespace,
    encode,
)

KEY = "swarm/test/robot/1/x"


def _drops() -> DropCounter:
    return DropCounter(logging.getLogger("test.protocol"), interval_s=3600.0)


def _raw(fields: Any) -> bytes:
    """A payload encoded without the Struct, so it can hold what the Struct forbids."""
    return msgspec.msgpack.encode(fields)


# -- round trips -------------------------------------------------------------------------


def test_every_message_type_has_an_example() -> None:
    assert {type(m) for m in example_messages()} == set(MESSAGE_TYPES.values())


@pytest.mark.parametrize("message", example_messages(), ids=lambda m: type(m).__name__)
def test_round_trip(message: Message) -> None:
    drops = _drops()
    decoder = EdgeDecoder(type(message), drops)
    decoded = decoder.decode(KEY, encode(message))
    assert decoded == message
    assert type(decoded) is type(message)
    assert decoded is not None and decoded.version == PROTOCOL_VERSION
    assert drops.total == 0


@pytest.mark.parametrize("topic", sorted(MESSAGE_TYPES))
def test_message_types_table_matches_keys(topic: str) -> None:
    keys = Keys("ns")
    key = getattr(keys, topic)
    key = key(5) if callable(key) else key
    assert key.endswith("/" + topic)


def test_handler_passes_only_valid_messages() -> None:
    drops = _drops()
    seen: list[tuple[str, Pose]] = []
    handle = EdgeDecoder(Pose, drops).handler(lambda key, pose: seen.append((key, pose)))
    pose = Pose(t=1.0, x=0.1, y=0.2, yaw=0.3)
    handle(KEY, encode(pose))
    handle(KEY, b"\x00garbage")
    handle(KEY, encode(Clock(t=1.0, tick=1, lockstep=False)))
    assert seen == [(KEY, pose)]
    assert drops.counts[KEY] == 2


def test_unknown_fields_from_a_newer_sender_are_ignored() -> None:
    drops = _drops()
    payload = _raw(
        {"version": PROTOCOL_VERSION, "t": 1.0, "x": 0.0, "y": 0.0, "yaw": 0.0, "quality": 0.9}
    )
    assert EdgeDecoder(Pose, drops).decode(KEY, payload) == Pose(t=1.0, x=0.0, y=0.0, yaw=0.0)
    assert drops.total == 0


# -- what the edge drops ---------------------------------------------------------------------


def _plan_fields(**overrides: Any) -> dict[str, Any]:
    fields: dict[str, Any] = {
        "version": PROTOCOL_VERSION, "robot": 1, "seq": 1, "t": 0.0, "x": 0.0, "y": 0.0, "yaw": 0.0,
        "waypoint": None, "activity": "driving", "algorithm": "pso",
    }  # fmt: skip
    fields.update(overrides)
    return fields


_POSE = {"version": PROTOCOL_VERSION, "t": 1.0, "x": 0.0, "y": 0.0, "yaw": 0.0}
_MIC = {"version": PROTOCOL_VERSION, "t": 1.0, "amplitudes": [1, 2, 3, 4]}
# Arrays nested this deep make msgspec raise RecursionError on every supported Python.
DEEPER_THAN_ANY_LIMIT = 100_000
_NESTED_NIL = b"\x91" * DEEPER_THAN_ANY_LIMIT + b"\xc0"  # [[[...[nil]...]]]

BAD_PAYLOADS: list[tuple[str, type[Message], bytes]] = [
    ("empty", Pose, b""),
    ("garbage", Pose, b"\xc1\xff\x00 not msgpack at all"),
    ("truncated", Pose, encode(Pose(t=1.0, x=0.5, y=0.5, yaw=0.0))[:-3]),
    ("trailing bytes", Pose, encode(Pose(t=1.0, x=0.5, y=0.5, yaw=0.0)) + b"\x00"),
    ("not a map", Pose, _raw([1, 2, 3])),
    ("wrong type: clock as pose", Pose, encode(Clock(t=1.0, tick=3, lockstep=True))),
    ("wrong type: pose as mic", MicPacket, encode(Pose(t=1.0, x=0.0, y=0.0, yaw=0.0))),
    ("wrong field type", Pose, _raw({**_POSE, "x": "left"})),
    ("missing field", Pose, _raw({"version": PROTOCOL_VERSION, "t": 1.0, "x": 0.0, "y": 0.0})),
    ("a newer version", Pose, _raw({**_POSE, "version": PROTOCOL_VERSION + 1})),
    ("version 0", MissionState, _raw({"version": 0, "phase": "running", "t": 1.0})),
    ("pose x NaN", Pose, _raw({**_POSE, "x": math.nan})),
    ("pose y inf", Pose, _raw({**_POSE, "y": math.inf})),
    ("pose yaw NaN", Pose, _raw({**_POSE, "yaw": math.nan})),
    ("pose t NaN", Pose, _raw({**_POSE, "t": math.nan})),
    ("amplitude 4096", MicPacket, _raw({**_MIC, "amplitudes": [1, 2, 3, 4096]})),
    ("amplitude -1", MicPacket, _raw({**_MIC, "amplitudes": [-1, 2, 3, 4]})),
    ("three amplitudes", MicPacket, _raw({**_MIC, "amplitudes": [1, 2, 3]})),
    ("five amplitudes", MicPacket, _raw({**_MIC, "amplitudes": [1, 2, 3, 4, 5]})),
    ("amplitude float", MicPacket, _raw({**_MIC, "amplitudes": [1.5, 2, 3, 4]})),
    ("cmd v NaN", Cmd, _raw({"version": PROTOCOL_VERSION, "t": 1.0, "v": math.nan, "omega": 0.0})),
    ("obs t short", ObsBatch, _raw(obs_fields(t=[1.0, 1.1]))),
    ("obs x long", ObsBatch, _raw(obs_fields(x=[0.1, 0.2, 0.3, 0.4]))),
    ("obs spl empty", ObsBatch, _raw(obs_fields(spl=[]))),
    ("obs spl NaN", ObsBatch, _raw(obs_fields(spl=[50.0, math.nan, 52.0]))),
    ("obs negative robot", ObsBatch, _raw(obs_fields(robot=-1))),
    ("plan bad activity", Plan, _raw(_plan_fields(activity="dancing"))),
    ("plan waypoint of three", Plan, _raw(_plan_fields(waypoint=[0.1, 0.2, 0.3]))),
    (
        "mission bad phase",
        MissionState,
        _raw({"version": PROTOCOL_VERSION, "phase": "paused", "t": 1.0}),
    ),
    (
        "clock tick as string",
        Clock,
        _raw({"version": PROTOCOL_VERSION, "t": 1.0, "tick": "3", "lockstep": True}),
    ),
    # A clock message is what an agent's whole control loop runs on: a non-finite time must
    # not get past the edge any more than a non-finite pose or command does.
    (
        "clock t NaN",
        Clock,
        _raw({"version": PROTOCOL_VERSION, "t": math.nan, "tick": 3, "lockstep": True}),
    ),
    (
        "clock t inf",
        Clock,
        _raw({"version": PROTOCOL_VERSION, "t": math.inf, "tick": 3, "lockstep": True}),
    ),
    (
        "clock t negative",
        Clock,
        _raw({"version": PROTOCOL_VERSION, "t": -0.5, "tick": 3, "lockstep": True}),
    ),
    # Found by fuzzing (tests/unit/test_fuzz_protocol.py): these were accepted or raised.
    # An agent on the wall clock takes now - MissionState.t as its mission start.
    (
        "mission t inf",
        MissionState,
        _raw({"version": PROTOCOL_VERSION, "phase": "running", "t": math.inf}),
    ),
    (
        "mission t NaN",
        MissionState,
        _raw({"version": PROTOCOL_VERSION, "phase": "aborted", "t": math.nan}),
    ),
    (
        "proximity t NaN",
        Proximity,
        _raw({"version": PROTOCOL_VERSION, "t": math.nan, "values": [1] * 8}),
    ),
    ("obs stamp NaN", ObsBatch, _raw(obs_fields(stamp=math.nan))),
    # msgspec raised RecursionError skipping an unknown field of arrays nested 1000 deep.
    # Its bound is the interpreter's C recursion limit (about 1,000 on 3.11, 1,500 on 3.12,
    # 8,000 on 3.13, where 1,000 deep decodes), so nest deeper than any of them.
    ("nested unknown field", Pose, _raw({**_POSE, "z": None})[:-1] + _NESTED_NIL),
]


@pytest.mark.parametrize(
    ("message_type", "payload"),
    [(t, p) for _, t, p in BAD_PAYLOADS],
    ids=[name for name, _, _ in BAD_PAYLOADS],
)
def test_bad_payload_is_dropped_and_counted(message_type: type[Message], payload: bytes) -> None:
    drops = _drops()
    decoder = EdgeDecoder(message_type, drops)
    assert decoder.decode(KEY, payload) is None
    assert decoder.decode(KEY, payload) is None
    assert drops.counts == {KEY: 2}
    assert drops.total == 2


def test_random_bytes_never_decode() -> None:
    rng = random.Random(1234)
    drops = _drops()
    decoders = {name: EdgeDecoder(cls, drops) for name, cls in MESSAGE_TYPES.items()}
    sent = 0
    for _ in range(300):
        payload = rng.randbytes(rng.randint(0, 64))
        for name, decoder in decoders.items():
            assert decoder.decode(f"swarm/ns/{name}", payload) is None
            sent += 1
    assert drops.total == sent
    assert drops.counts == {f"swarm/ns/{name}": 300 for name in MESSAGE_TYPES}


def test_drops_are_counted_per_key() -> None:
    drops = _drops()
    decoder = EdgeDecoder(Pose, drops)
    keys = Keys("count")
    for _ in range(3):
        decoder.decode(keys.pose(0), b"junk")
    decoder.decode(keys.pose(1), b"junk")
    decoder.decode(keys.pose(1), encode(Pose(t=0.0, x=0.0, y=0.0, yaw=0.0)))
    assert drops.counts == {keys.pose(0): 3, keys.pose(1): 1}
    assert drops.total == 4


# -- rate-limited logging -------------------------------------------------------------------


class _FakeTime:
    def __init__(self) -> None:
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now


def _drop_records(caplog: pytest.LogCaptureFixture) -> list[logging.LogRecord]:
    return [r for r in caplog.records if r.name == "test.drops"]


def test_second_drop_within_the_interval_does_not_log_again(
    caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    clock = _FakeTime()
    monkeypatch.setattr(protocol, "time", clock)
    drops = DropCounter(logging.getLogger("test.drops"), interval_s=5.0)
    decoder = EdgeDecoder(Pose, drops)
    with caplog.at_level(logging.WARNING, logger="test.drops"):
        decoder.decode(KEY, b"junk")
        assert len(_drop_records(caplog)) == 1
        assert KEY in _drop_records(caplog)[0].getMessage()
        clock.now += 1.0
        decoder.decode(KEY, b"junk")
        clock.now += 3.9
        decoder.decode(KEY, b"junk")
        assert len(_drop_records(caplog)) == 1
        assert drops.counts[KEY] == 3
        # Once the interval has passed it logs again and says how many it kept quiet about.
        clock.now += 0.2
        decoder.decode(KEY, b"junk")
        records = _drop_records(caplog)
        assert len(records) == 2
        assert "+2 more" in records[1].getMessage()
        assert drops.counts[KEY] == 4


def test_rate_limit_is_per_key(
    caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(protocol, "time", _FakeTime())
    drops = DropCounter(logging.getLogger("test.drops"), interval_s=5.0)
    with caplog.at_level(logging.WARNING, logger="test.drops"):
        drops.drop("swarm/a/mission", "bad")
        drops.drop("swarm/a/clock", "bad")
        drops.drop("swarm/a/mission", "bad")
        drops.drop("swarm/a/clock", "bad")
    messages = [r.getMessage() for r in _drop_records(caplog)]
    assert len(messages) == 2
    assert any("swarm/a/mission" in m for m in messages)
    assert any("swarm/a/clock" in m for m in messages)
    assert drops.counts == {"swarm/a/mission": 2, "swarm/a/clock": 2}


def test_the_log_line_says_why(caplog: pytest.LogCaptureFixture) -> None:
    drops = DropCounter(logging.getLogger("test.drops"))
    with caplog.at_level(logging.WARNING, logger="test.drops"):
        EdgeDecoder(Pose, drops).decode(KEY, _raw({**_POSE, "version": 9}))
    (record,) = _drop_records(caplog)
    assert "version 9" in record.getMessage()
    assert record.levelno == logging.WARNING


# -- key expressions ------------------------------------------------------------------------


def test_keys_build_the_documented_expressions() -> None:
    keys = Keys("lab")
    assert keys.namespace == "lab"
    assert keys.prefix == "swarm/lab"
    assert keys.pose(3) == "swarm/lab/robot/3/pose"
    assert keys.mic(3) == "swarm/lab/robot/3/mic"
    assert keys.cmd(3) == "swarm/lab/robot/3/cmd"
    assert keys.obs(3) == "swarm/lab/robot/3/obs"
    assert keys.plan(3) == "swarm/lab/robot/3/plan"
    assert keys.alive(3) == "swarm/lab/robot/3/alive"
    assert keys.obs("*") == "swarm/lab/robot/*/obs"
    assert keys.mission == "swarm/lab/mission"
    assert keys.clock == "swarm/lab/clock"
    assert keys.everything == "swarm/lab/**"


def test_namespaces_keep_missions_apart() -> None:
    assert Keys("a").pose(0) != Keys("b").pose(0)
    assert Keys("m-1.x_y").mission == "swarm/m-1.x_y/mission"


@pytest.mark.parametrize("leaf", ["pose", "mic", "cmd", "obs", "plan", "belief", "alive"])
@pytest.mark.parametrize("robot", [0, 7, 12, 9999])
def test_robot_id_of_parses_robot_keys(leaf: str, robot: int) -> None:
    keys = Keys("ns")
    assert keys.robot_id_of(keys.robot(robot, leaf)) == robot


@pytest.mark.parametrize(
    "key",
    ["swarm/ns/mission", "swarm/ns/clock", "swarm/ns/robot/abc/pose", "swarm/ns/robot", ""],
)
def test_robot_id_of_is_none_for_other_keys(key: str) -> None:
    assert Keys("ns").robot_id_of(key) is None


@pytest.mark.parametrize("name", ["lab", "m-A-0-123-abcdef", "a.b_c-D9"])
def test_check_namespace_accepts_single_chunks(name: str) -> None:
    assert check_namespace(name) == name


@pytest.mark.parametrize("name", ["a/b", "/lab", "lab/", "*", "**", "la*", "a b", "", "$x"])
def test_check_namespace_rejects_unsafe_names(name: str) -> None:
    with pytest.raises(ValueError, match="namespace"):
        check_namespace(name)
    with pytest.raises(ValueError):
        Keys(name)


@pytest.mark.parametrize("t", [math.nan, math.inf, -math.inf])
def test_a_mic_packet_with_a_non_finite_time_is_dropped(t: float) -> None:
    drops = DropCounter(logging.getLogger("test"))
    payload = msgspec.msgpack.encode(
        {"version": PROTOCOL_VERSION, "t": t, "amplitudes": [1, 2, 3, 4]}
    )
    assert EdgeDecoder(MicPacket, drops).decode("k/mic", payload) is None
    assert drops.counts["k/mic"] == 1


@pytest.mark.parametrize("chunk", ["01", "+1", "1_0", "-1", "\u0661"])
def test_robot_ids_must_be_canonical(chunk: str) -> None:
    assert Keys("ns").robot_id_of(f"swarm/ns/robot/{chunk}/alive") is None


def _belief_fields(**changes: Any) -> dict[str, Any]:
    fields: dict[str, Any] = dict(
        robot=0, seq=1, t=1.0, x_min=-1.0, x_max=1.0, y_min=-1.0, y_max=1.0, nx=2, ny=2,
        mean_db=[1.0, 2.0, 3.0, 4.0], std_db=[0.1, 0.1, 0.1, 0.1],
    )  # fmt: skip
    fields.update(changes)
    return fields


@pytest.mark.parametrize(
    "changes",
    [
        {"mean_db": [1.0, 2.0, 3.0]},
        {"std_db": [0.1] * 5},
        {"x_min": 2.0},
        {"t": math.nan},
        {"expected_source": (math.inf, 0.0)},
        {"nx": 1, "mean_db": [1.0, 2.0], "std_db": [0.1, 0.1]},
    ],
)
def test_a_malformed_belief_is_dropped_at_the_edge(changes: dict[str, Any]) -> None:
    drops = _drops()
    decoder = EdgeDecoder(Belief, drops)
    payload = msgspec.msgpack.encode(_belief_fields(**changes))
    assert decoder.decode("swarm/ns/robot/0/belief", payload) is None
    assert drops.total == 1
    assert decoder.decode("swarm/ns/robot/0/belief", msgspec.msgpack.encode(_belief_fields()))
