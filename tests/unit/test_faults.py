"""Fault syntax (``--fault``, ``mission.faults``, ``--net-fault``) and the network faults a
process applies to what it receives: drops and delays."""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable

import pytest

from sim.harness.faults import parse_run_faults
from swarm_agent.config import parse_mission
from swarm_agent.errors import ConfigError, SwarmSearchError
from swarm_agent.faults import (
    AGENT_KEYS,
    SIM_KEYS,
    FaultSyntaxError,
    LinkFault,
    LinkFaults,
    ProcessFault,
    link_faults_from,
    parse_fault,
    parse_faults,
)

# -- parsing: every accepted form ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("kill:2@30", ProcessFault("kill", 2, 30.0)),
        ("stop:0@0", ProcessFault("stop", 0, 0.0)),
        ("restart:13@12.5", ProcessFault("restart", 13, 12.5)),
        ("kill:sim@4", ProcessFault("kill", "sim", 4.0)),
        ("stop:sim@0.25", ProcessFault("stop", "sim", 0.25)),
        ("kill:1@1e2", ProcessFault("kill", 1, 100.0)),
        ("  kill:1@5\n", ProcessFault("kill", 1, 5.0)),
        ("drop:obs=0.3", LinkFault("drop", "obs", 0.3)),
        ("drop:plan=0", LinkFault("drop", "plan", 0.0)),
        ("drop:pose=1", LinkFault("drop", "pose", 1.0)),
        ("drop:mic=0.05", LinkFault("drop", "mic", 0.05)),
        ("drop:cmd=0.5", LinkFault("drop", "cmd", 0.5)),
        ("delay:obs=200", LinkFault("delay", "obs", 200.0)),
        ("delay:cmd=0", LinkFault("delay", "cmd", 0.0)),
        ("delay:plan=10000", LinkFault("delay", "plan", 10_000.0)),
    ],
)
def test_accepted_faults(text: str, expected: ProcessFault | LinkFault) -> None:
    fault = parse_fault(text)
    assert fault == expected
    assert type(fault.at_s if isinstance(fault, ProcessFault) else fault.value) is float


def test_a_robot_target_is_an_int_and_sim_is_the_string() -> None:
    robot = parse_fault("kill:007@1")
    sim = parse_fault("kill:sim@1")
    assert isinstance(robot, ProcessFault) and robot.target == 7
    assert isinstance(sim, ProcessFault) and sim.target == "sim"


@pytest.mark.parametrize(
    "text",
    [
        "kill:2@30",
        "stop:sim@0.25",
        "restart:4@7",
        "drop:obs=0.3",
        "delay:pose=12.5",
        "kill:1@0.123456789",
        "kill:3@1234567",
        "drop:mic=0.1234567",
        "delay:obs=1234.5678",
        "drop:plan=1e-9",
    ],
)
def test_str_round_trips(text: str) -> None:
    fault = parse_fault(text)
    again = parse_fault(str(fault))
    assert again == fault
    assert str(again) == str(fault)


def test_str_is_the_short_form() -> None:
    assert str(parse_fault("kill:2@30.0")) == "kill:2@30"
    assert str(parse_fault("stop:sim@0.25")) == "stop:sim@0.25"
    assert str(parse_fault("drop:obs=0.50")) == "drop:obs=0.5"
    assert str(parse_fault("delay:cmd=200")) == "delay:cmd=200"


def test_parse_faults_keeps_the_order() -> None:
    assert parse_faults(["drop:obs=0.1", "kill:1@2"]) == [
        LinkFault("drop", "obs", 0.1),
        ProcessFault("kill", 1, 2.0),
    ]
    assert parse_faults([]) == []


# -- parsing: every rejection is one line naming the fault --------------------------------------


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("", "expected kill|stop|restart"),
        ("kill", "expected kill|stop|restart"),
        ("kill:", "expected kill|stop|restart"),
        ("explode:1@5", "unknown fault 'explode'"),
        ("KILL:1@5", "unknown fault 'KILL'"),
        ("restart:sim@5", "can be restarted"),
        ("kill:1", "missing @START (mission time"),
        ("kill:1@", "is not a number"),
        ("kill:1@soon", "is not a number"),
        ("kill:1@-1", "time must be >= 0"),
        ("kill:1@nan", "must be finite"),
        ("kill:1@inf", "must be finite"),
        ("kill:1@5@6", "is not a number"),
        ("kill:@5", "not a robot id, sim or bridge"),
        ("kill:-1@5", "not a robot id, sim or bridge"),
        ("kill:one@5", "not a robot id, sim or bridge"),
        ("kill:1.0@5", "not a robot id, sim or bridge"),
        ("kill: 1@5", "not a robot id, sim or bridge"),
        ("kill:SIM@5", "not a robot id, sim or bridge"),
        ("kill:\u0661@5", "not a robot id, sim or bridge"),  # ARABIC-INDIC DIGIT ONE
        ("stop:\uff13@5", "not a robot id, sim or bridge"),  # FULLWIDTH DIGIT THREE
        ("kill:\u00b2@5", "not a robot id, sim or bridge"),  # SUPERSCRIPT TWO: isdigit, not int
        ("drop:obs", "missing =P"),
        ("delay:obs", "missing =MS"),
        ("drop:odom=0.5", "key 'odom' is not one of"),
        ("drop:=0.5", "key '' is not one of"),
        ("delay:OBS=5", "key 'OBS' is not one of"),
        ("drop:obs=", "is not a number"),
        ("drop:obs=half", "is not a number"),
        ("drop:obs=1.5", "within 0..1"),
        ("drop:obs=-0.1", "within 0..1"),
        ("drop:obs=nan", "must be finite"),
        ("delay:obs=-5", "within 0..10000 ms"),
        ("delay:obs=10001", "within 0..10000 ms"),
        ("delay:obs=inf", "must be finite"),
        ("drop:obs@0.5", "missing =P"),
        ("kill:1=5", "missing @START"),
        ("kill:1@5+2", "kill takes no +DURATION"),
        ("kill:1=5@3", "kill takes no =VALUE"),
        ("drop:obs=0.5@3", "drop takes no @START"),
        ("kill:1@5\nkill:2@6", "is not a number"),
    ],
)
def test_rejected_faults(text: str, says: str) -> None:
    with pytest.raises(FaultSyntaxError) as info:
        parse_fault(text)
    message = str(info.value)
    assert isinstance(info.value, ValueError)
    assert "\n" not in message, f"not one line: {message!r}"
    assert message.startswith(repr(text.strip()) + ": "), "the message names the fault"
    assert says in message


def test_parse_faults_stops_at_the_first_bad_one() -> None:
    with pytest.raises(FaultSyntaxError, match="'drop:obs=2'"):
        parse_faults(["kill:1@2", "drop:obs=2", "drop:odom=1"])


# -- mission.faults -----------------------------------------------------------------------------


def test_mission_faults_are_kept_as_written() -> None:
    faults = ["kill:1@10", "drop:obs=0.2", "stop:sim@30"]
    mission = parse_mission({"mission": {"faults": faults}})
    assert mission.mission.faults == faults
    assert parse_mission({}).mission.faults == []


@pytest.mark.parametrize(
    ("faults", "index", "says"),
    [
        (["restart:sim@5"], 0, "can be restarted"),
        (["kill:1@10", "drop:obs=2"], 1, "within 0..1"),
        (["kill:1@10", "delay:obs=5", "kill:x@3"], 2, "not a robot id"),
    ],
)
def test_a_bad_mission_fault_names_its_index(faults: list[str], index: int, says: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_mission({"mission": {"faults": faults}}, source="m.toml")
    error = info.value
    assert error.field == f"mission.faults[{index}]"
    assert repr(faults[index]) in error.problem and says in error.problem
    message = str(error)
    assert message.startswith(f"m.toml: mission.faults[{index}]: ")
    assert "\n" not in message


def test_mission_faults_must_be_strings() -> None:
    with pytest.raises(ConfigError, match=r"mission\.faults"):
        parse_mission({"mission": {"faults": [3]}})


# -- --net-fault --------------------------------------------------------------------------------


def test_net_faults_of_the_keys_received_are_taken() -> None:
    links = link_faults_from(["drop:obs=0.25", "delay:plan=40"], AGENT_KEYS, seed=1)
    assert links.drop == {"obs": 0.25}
    assert links.delay_s == {"plan": pytest.approx(0.04)}
    assert links
    assert not link_faults_from([], AGENT_KEYS, seed=1)
    assert link_faults_from(["drop:cmd=0.1"], SIM_KEYS, seed=1).drop == {"cmd": 0.1}


@pytest.mark.parametrize(
    ("text", "keys", "says"),
    [
        ("kill:1@5", AGENT_KEYS, "is not a network fault"),
        ("stop:sim@5", SIM_KEYS, "is not a network fault"),
        ("drop:cmd=0.5", AGENT_KEYS, "this process receives obs, plan, pose, mic, not cmd"),
        ("delay:obs=10", SIM_KEYS, "this process receives cmd, not obs"),
        ("drop:obs=7", AGENT_KEYS, "within 0..1"),
        ("drop:nope=0.1", AGENT_KEYS, "key 'nope'"),
    ],
)
def test_a_bad_net_fault_names_the_option(text: str, keys: tuple[str, ...], says: str) -> None:
    with pytest.raises(ConfigError) as info:
        link_faults_from([f"drop:{keys[0]}=0.1", text], keys, seed=0)
    error = info.value
    assert error.field == "--net-fault"
    assert repr(text) in error.problem and says in error.problem
    assert str(error).startswith("--net-fault: ")
    assert "\n" not in str(error)


# -- LinkFaults: drops --------------------------------------------------------------------------


class Inbox:
    """A handler that records what it is given, from any thread."""

    def __init__(self) -> None:
        self.received: list[tuple[str, bytes]] = []
        self.times: list[float] = []
        self.cv = threading.Condition()

    def __call__(self, key: str, payload: bytes) -> None:
        with self.cv:
            self.received.append((key, payload))
            self.times.append(time.monotonic())
            self.cv.notify_all()

    def wait_for(self, count: int, timeout: float = 2.0) -> bool:
        with self.cv:
            return self.cv.wait_for(lambda: len(self.received) >= count, timeout)


def _links(*faults: str, seed: int = 0) -> LinkFaults:
    parsed = [parse_fault(text) for text in faults]
    assert all(isinstance(f, LinkFault) for f in parsed)
    return LinkFaults([f for f in parsed if isinstance(f, LinkFault)], seed=seed)


def _payloads(n: int) -> list[bytes]:
    return [i.to_bytes(4, "big") for i in range(n)]


def _deliver(handle: Callable[[str, bytes], None], n: int, key: str = "t/obs") -> None:
    for payload in _payloads(n):
        handle(key, payload)


def test_no_fault_on_a_key_gives_back_the_same_handler() -> None:
    inbox = Inbox()
    links = _links("drop:obs=0.5", "delay:plan=30", "drop:mic=0", "delay:pose=0")
    assert links.wrap("cmd", inbox) is inbox
    assert links.wrap("mic", inbox) is inbox, "a drop of 0 is no fault"
    assert links.wrap("pose", inbox) is inbox, "a delay of 0 is no fault"
    assert links.wrap("obs", inbox) is not inbox
    assert LinkFaults([]).wrap("obs", inbox) is inbox
    assert not LinkFaults([])


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.75])
def test_drops_about_the_fraction_asked_for(fraction: float) -> None:
    n = 5000
    inbox = Inbox()
    links = _links(f"drop:obs={fraction}", seed=11)
    _deliver(links.wrap("obs", inbox), n)
    dropped = links.dropped["obs"]
    assert dropped + len(inbox.received) == n
    # Binomial: 4 standard deviations is at most ~0.025 of 5000 here.
    sigma = (fraction * (1 - fraction) / n) ** 0.5
    assert abs(dropped / n - fraction) <= 4 * sigma
    kept = [payload for _, payload in inbox.received]
    assert kept == sorted(kept), "what is not dropped arrives in order, at once"
    assert all(key == "t/obs" for key, _ in inbox.received)


def _kept(seed: int, fault: str = "drop:obs=0.4", n: int = 500) -> list[bytes]:
    inbox = Inbox()
    _deliver(_links(fault, seed=seed).wrap("obs", inbox), n)
    return [payload for _, payload in inbox.received]


def test_the_same_seed_drops_the_same_messages() -> None:
    assert _kept(5) == _kept(5)
    assert _kept(5) != _kept(6)


def test_each_key_has_its_own_drop_pattern() -> None:
    links = _links("drop:obs=0.5", "drop:plan=0.5", seed=2)
    obs, plan = Inbox(), Inbox()
    wrapped_obs, wrapped_plan = links.wrap("obs", obs), links.wrap("plan", plan)
    for payload in _payloads(400):
        wrapped_obs("o", payload)
        wrapped_plan("p", payload)
    assert links.dropped["obs"] + len(obs.received) == 400
    assert links.dropped["plan"] + len(plan.received) == 400
    assert [p for _, p in obs.received] != [p for _, p in plan.received]
    # And one key's pattern does not depend on traffic on another.
    alone = _links("drop:obs=0.5", seed=2)
    inbox = Inbox()
    _deliver(alone.wrap("obs", inbox), 400)
    assert inbox.received == [("t/obs", p) for _, p in obs.received]


def test_drop_one_drops_everything_and_drop_zero_nothing() -> None:
    inbox = Inbox()
    links = _links("drop:obs=1", seed=3)
    _deliver(links.wrap("obs", inbox), 300)
    assert inbox.received == []
    assert links.dropped == {"obs": 300}

    zero = _links("drop:obs=0", seed=3)
    handle = zero.wrap("obs", inbox)
    _deliver(handle, 300)
    assert len(inbox.received) == 300
    assert zero.dropped == {}


# -- LinkFaults: delays -------------------------------------------------------------------------


def test_delayed_messages_arrive_late_and_in_order() -> None:
    delay_s = 0.03
    inbox = Inbox()
    links = _links(f"delay:obs={delay_s * 1000:g}")
    try:
        handle = links.wrap("obs", inbox)
        sent_at = []
        for payload in _payloads(20):
            sent_at.append(time.monotonic())
            handle("t/obs", payload)
        assert inbox.wait_for(20)
        assert [p for _, p in inbox.received] == _payloads(20)
        for sent, arrived in zip(sent_at, inbox.times, strict=True):
            assert arrived - sent >= delay_s
    finally:
        links.close()


def test_a_delayed_handler_runs_on_another_thread() -> None:
    threads: list[threading.Thread] = []
    done = threading.Event()

    def handle(_key: str, _payload: bytes) -> None:
        threads.append(threading.current_thread())
        done.set()

    links = _links("delay:plan=20")
    try:
        links.wrap("plan", handle)("t/plan", b"x")
        assert done.wait(2.0)
        assert threads[0] is not threading.current_thread()
    finally:
        links.close()


def test_drop_and_delay_on_one_key() -> None:
    inbox = Inbox()
    links = _links("drop:obs=0.5", "delay:obs=20", seed=4)
    try:
        _deliver(links.wrap("obs", inbox), 200)
        expected = 200 - links.dropped["obs"]
        assert 0 < expected < 200
        assert inbox.wait_for(expected)
        time.sleep(0.03)
        assert len(inbox.received) == expected
        assert inbox.received == [("t/obs", p) for p in _kept(4, "drop:obs=0.5", 200)]
    finally:
        links.close()


def test_a_failing_delayed_handler_does_not_stop_delivery() -> None:
    inbox = Inbox()

    def handle(key: str, payload: bytes) -> None:
        if payload == b"bad":
            raise RuntimeError("boom")
        inbox(key, payload)

    links = _links("delay:obs=20")
    try:
        wrapped = links.wrap("obs", handle)
        wrapped("k", b"bad")
        wrapped("k", b"good")
        assert inbox.wait_for(1)
        assert inbox.received == [("k", b"good")]
    finally:
        links.close()


def test_close_ends_the_thread_and_drops_what_is_pending() -> None:
    inbox = Inbox()
    links = _links("delay:obs=1000")
    handle = links.wrap("obs", inbox)
    _deliver(handle, 5)
    thread = links._thread
    assert thread is not None and thread.is_alive()
    links.close()
    thread.join(1.0)
    assert not thread.is_alive(), "close ends the thread long before the delay is over"
    handle("t/obs", b"after close")
    assert links._thread is thread, "no new thread after close"
    assert inbox.received == [], "pending and later messages are dropped"


def test_close_without_a_delay_is_harmless() -> None:
    links = _links("drop:obs=0.5")
    links.close()
    links.close()
    assert links._thread is None


@pytest.mark.parametrize("text", ["kill:bridge@3", "stop:bridge@0.5"])
def test_the_bridge_is_a_process_target(text: str) -> None:
    fault = parse_fault(text)
    assert isinstance(fault, ProcessFault) and fault.target == "bridge"
    assert parse_fault(str(fault)) == fault


def test_a_bridge_cannot_be_restarted() -> None:
    with pytest.raises(FaultSyntaxError, match="can be restarted"):
        parse_fault("restart:bridge@3")


@pytest.mark.parametrize(
    ("faults", "backend", "problem"),
    [
        (["kill:bridge@3"], "processes", "needs --backend fake-epuck"),
        (["drop:cmd=0.2"], "fake-epuck", "the e-puck bridge receives cmd"),
        (["kill:4@3"], "sim", "no robot 4 in a team of 4"),
    ],
)
def test_run_faults_are_checked_against_team_and_backend(
    faults: list[str], backend: str, problem: str
) -> None:
    with pytest.raises(ValueError, match=problem):
        parse_run_faults(faults, 4, backend)


def test_run_faults_that_fit_the_backend_pass() -> None:
    assert len(parse_run_faults(["kill:bridge@3", "drop:pose=0.1"], 4, "fake-epuck")) == 2
    assert len(parse_run_faults(["kill:sim@3", "drop:cmd=0.1", "restart:3@1"], 4, "sim")) == 3


@pytest.mark.parametrize(
    ("when", "says"),
    [("", "missing @START"), ("@x", "time 'x' is not a number"), ("@-1", "time must be >= 0"),
     ("@1+0", "the duration must be positive"), ("@1+inf", "duration must be finite"),
     ("=3@1", "takes no =VALUE")],
)  # fmt: skip
def test_the_fake_epuck_and_the_mocap_bridge_share_the_harness_grammar(
    when: str, says: str
) -> None:
    """KIND:TARGET[=VALUE][@START[+DURATION]] everywhere, parsed once, with one wording."""
    from bridges.mocap.faults import parse_fault as parse_occlusion  # noqa: PLC0415
    from sim.fake_epuck.robot import parse_fault as parse_robot_fault  # noqa: PLC0415

    for parse, fault in ((parse_robot_fault, f"silent:1{when}"),
                         (parse_occlusion, f"occlude:body{when}")):  # fmt: skip
        with pytest.raises(SwarmSearchError, match=re.escape(says)) as info:
            parse(fault)
        assert repr(fault) in str(info.value) and "\n" not in str(info.value)
    assert parse_robot_fault("silent:1@5+2").duration_s == 2.0
    assert parse_occlusion("occlude:body@5+2").duration_s == 2.0
