"""Faults a test run can inject, and the network faults any process can apply to its inputs.

One grammar for every fault of every program, ``KIND:TARGET[=VALUE][@START[+DURATION]]``
(``split_fault``); each program takes the kinds it can inject. Here, for
``swarm-mission run --fault``, ``mission.faults`` and the ``--net-fault`` option of
``swarm-agent`` and ``swarm-sim``:

* ``kill:ROBOT@T``, ``stop:ROBOT@T``, ``restart:ROBOT@T``: SIGKILL, SIGSTOP or start
  again (killing it first if it runs) robot ROBOT's agent at mission time T seconds;
* ``kill:sim@T``, ``stop:sim@T``: the same to the simulator (or the lab supervisor);
* ``kill:bridge@T``, ``stop:bridge@T``: the same to the e-puck bridge (fake-epuck runs);
* ``drop:KEY=P``: lose a fraction P (0..1) of the messages on KEY;
* ``delay:KEY=MS``: deliver every message on KEY MS milliseconds late.

``swarm-fake-epuck --fault`` takes ``garbage|truncate|silent|close:ROBOT@START[+DURATION]``
and ``swarm-mocap-bridge --fault`` ``occlude:BODY@START[+DURATION]``, parsed by the same
``split_fault``.

KEY is one of ``obs``, ``plan``, ``pose``, ``mic`` (received by agents) or ``cmd``
(received by the simulator). Network faults act where a message is received, after Zenoh
delivered it, as a lossy or slow link would: the sender's history still holds a dropped
message, which is what lets a receiver fill the gap.
"""

from __future__ import annotations

import argparse
import heapq
import logging
import math
import random
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

from swarm_agent.errors import ConfigError, SwarmSearchError

ProcessAction = Literal["kill", "stop", "restart"]
LinkAction = Literal["drop", "delay"]
AGENT_KEYS = ("obs", "plan", "pose", "mic")
SIM_KEYS = ("cmd",)
LINK_KEYS = AGENT_KEYS + SIM_KEYS
SIM_TARGET = "sim"
BRIDGE_TARGET = "bridge"
MAX_DELAY_MS = 10_000.0

log = logging.getLogger(__name__)


def _exact(value: float) -> str:
    """``value`` in short form, unless that would round it: the text goes to other processes."""
    short = f"{value:g}"
    return short if float(short) == value else repr(value)


class FaultSyntaxError(SwarmSearchError, ValueError):
    """A fault that cannot be parsed; the message names the fault and what was expected."""


GRAMMAR = "KIND:TARGET[=VALUE][@START[+DURATION]]"


@dataclass(frozen=True)
class FaultParts:
    """A fault's text cut into the parts of ``GRAMMAR``; None where a part is absent."""

    text: str
    kind: str
    target: str
    value: str | None
    start: str | None
    duration: str | None

    def start_s(self, since: str = "mission time") -> float:
        """START in seconds: required, finite, not negative."""
        if self.start is None:
            raise FaultSyntaxError(f"{self.text!r}: missing @START ({since}, in seconds)")
        start = _number(self.start, "time", self.text)
        if start < 0:
            raise FaultSyntaxError(f"{self.text!r}: time must be >= 0")
        return start

    def duration_s(self) -> float | None:
        """+DURATION in seconds if given: finite and positive."""
        if self.duration is None:
            return None
        duration = _number(self.duration, "duration", self.text)
        if duration <= 0:
            raise FaultSyntaxError(f"{self.text!r}: the duration must be positive")
        return duration

    def refuse(self, part: str, why: str) -> None:
        """A part this kind does not take (``=VALUE``, ``@START``, ``+DURATION``)."""
        given = {"=VALUE": self.value, "@START": self.start, "+DURATION": self.duration}
        if given[part] is not None:
            raise FaultSyntaxError(f"{self.text!r}: {self.kind} takes no {part}: {why}")


def split_fault(text: str, usage: str = f"expected {GRAMMAR}") -> FaultParts:
    """The parts of one fault; ``FaultSyntaxError`` (the fault, then ``usage``) if it has
    no ``KIND:TARGET``."""
    fault = text.strip()
    kind, sep, rest = fault.partition(":")
    if not sep or not rest:
        raise FaultSyntaxError(f"{fault!r}: {usage}")
    head, at, when = rest.partition("@")
    target, eq, value = head.partition("=")
    start, plus, duration = when.partition("+")
    return FaultParts(
        text=fault,
        kind=kind,
        target=target,
        value=value if eq else None,
        start=start if at else None,
        duration=duration if at and plus else None,
    )


@dataclass(frozen=True)
class ProcessFault:
    """Something done to a process at mission time ``at_s``."""

    action: ProcessAction
    target: int | Literal["sim", "bridge"]
    at_s: float

    def __str__(self) -> str:
        return f"{self.action}:{self.target}@{_exact(self.at_s)}"


@dataclass(frozen=True)
class LinkFault:
    """Something done to every message received on one key, from the start."""

    action: LinkAction
    key: str
    value: float  # a fraction for drop, milliseconds for delay

    def __str__(self) -> str:
        return f"{self.action}:{self.key}={_exact(self.value)}"


Fault = ProcessFault | LinkFault

_USAGE = (
    "expected kill|stop|restart:ROBOT@T, kill|stop:sim@T, kill|stop:bridge@T, drop:KEY=P "
    "or delay:KEY=MS "
    f"(KEY one of {', '.join(LINK_KEYS)})"
)


def _number(text: str, what: str, fault: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise FaultSyntaxError(f"{fault!r}: {what} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise FaultSyntaxError(f"{fault!r}: {what} must be finite")
    return value


def parse_fault(text: str) -> Fault:
    """One fault from its text form; ``FaultSyntaxError`` names what is wrong."""
    parts = split_fault(text, _USAGE)
    fault, action, target_text = parts.text, parts.kind, parts.target
    if action in ("kill", "stop", "restart"):
        at_s = parts.start_s()
        parts.refuse("+DURATION", "it happens once")
        if target_text in (SIM_TARGET, BRIDGE_TARGET):
            if action == "restart":
                raise FaultSyntaxError(f"{fault!r}: only an agent can be restarted mid-run")
            parts.refuse("=VALUE", "it names a process")
            return ProcessFault(action, target_text, at_s)  # type: ignore[arg-type]
        if not (target_text.isascii() and target_text.isdigit()):
            raise FaultSyntaxError(
                f"{fault!r}: target {target_text!r} is not a robot id, sim or bridge"
            )
        parts.refuse("=VALUE", "it names a process")
        return ProcessFault(action, int(target_text), at_s)  # type: ignore[arg-type]
    if action in ("drop", "delay"):
        if parts.value is None:
            raise FaultSyntaxError(f"{fault!r}: missing ={'P' if action == 'drop' else 'MS'}")
        key = target_text
        if key not in LINK_KEYS:
            raise FaultSyntaxError(f"{fault!r}: key {key!r} is not one of {', '.join(LINK_KEYS)}")
        value = _number(parts.value, "value", fault)
        if action == "drop" and not 0.0 <= value <= 1.0:
            raise FaultSyntaxError(f"{fault!r}: a drop fraction must be within 0..1")
        if action == "delay" and not 0.0 <= value <= MAX_DELAY_MS:
            raise FaultSyntaxError(f"{fault!r}: a delay must be within 0..{MAX_DELAY_MS:g} ms")
        parts.refuse("@START", "it acts on every message of the run")
        return LinkFault(action, key, value)  # type: ignore[arg-type]
    raise FaultSyntaxError(f"{fault!r}: unknown fault {action!r}; {_USAGE}")


def parse_faults(texts: Iterable[str]) -> list[Fault]:
    return [parse_fault(text) for text in texts]


class LinkFaults:
    """Applies drop and delay faults to received messages, one key at a time.

    Decisions come from one seeded generator per key, so a faulty run is as repeatable
    as its delivery order allows. Delayed messages are handed over in order, on one
    thread of this object's own; a wrapped handler must be thread-safe, as Zenoh
    handlers are anyway.
    """

    def __init__(self, faults: Sequence[LinkFault], *, seed: int = 0) -> None:
        self.drop = {f.key: f.value for f in faults if f.action == "drop"}
        self.delay_s = {f.key: f.value / 1000.0 for f in faults if f.action == "delay"}
        self.dropped: dict[str, int] = {}
        self._rngs = {key: random.Random(f"{seed}:{key}") for key in LINK_KEYS}
        self._queue: list[tuple[float, int, Callable[[], None]]] = []
        self._order = 0
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closed = False

    def __bool__(self) -> bool:
        return bool(self.drop or self.delay_s)

    def wrap(self, key: str, handle: Callable[[str, bytes], None]) -> Callable[[str, bytes], None]:
        """``handle`` behind the faults configured for ``key`` (itself if there are none)."""
        fraction = self.drop.get(key, 0.0)
        delay_s = self.delay_s.get(key, 0.0)
        if fraction <= 0.0 and delay_s <= 0.0:
            return handle
        rng = self._rngs[key]

        def faulty(key_expr: str, payload: bytes) -> None:
            if fraction > 0.0 and rng.random() < fraction:
                self.dropped[key] = self.dropped.get(key, 0) + 1
                return
            if delay_s > 0.0:
                self._later(delay_s, lambda: handle(key_expr, payload))
            else:
                handle(key_expr, payload)

        return faulty

    def _later(self, delay_s: float, call: Callable[[], None]) -> None:
        with self._cv:
            if self._closed:
                return
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="delay", daemon=True)
                self._thread.start()
            self._order += 1
            heapq.heappush(self._queue, (time.monotonic() + delay_s, self._order, call))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._closed and (
                    not self._queue or self._queue[0][0] > time.monotonic()
                ):
                    timeout = self._queue[0][0] - time.monotonic() if self._queue else None
                    self._cv.wait(timeout)
                if self._closed:
                    return
                _, _, call = heapq.heappop(self._queue)
            try:
                call()
            except Exception:  # never lose the thread, nor the failure
                log.exception("delayed message handler failed")

    def close(self) -> None:
        """Drop what is still delayed and end the delivery thread."""
        with self._cv:
            self._closed = True
            self._queue.clear()
            self._cv.notify_all()


def add_net_fault_argument(parser: argparse.ArgumentParser, keys: Sequence[str]) -> None:
    """``--net-fault`` for a process that receives ``keys`` (tests and fault campaigns)."""
    parser.add_argument(
        "--net-fault",
        action="append",
        default=[],
        metavar="FAULT",
        help=(
            "lose or delay received messages, for fault tests: drop:KEY=P or delay:KEY=MS "
            f"with KEY one of {', '.join(keys)} (repeatable)"
        ),
    )


def link_faults_from(texts: Sequence[str], keys: Sequence[str], *, seed: int) -> LinkFaults:
    """Parse ``--net-fault`` values; a ``ConfigError`` names the option."""
    faults: list[LinkFault] = []
    for text in texts:
        try:
            fault = parse_fault(text)
        except FaultSyntaxError as error:
            raise ConfigError("--net-fault", str(error)) from None
        if not isinstance(fault, LinkFault):
            raise ConfigError("--net-fault", f"{text!r} is not a network fault (drop or delay)")
        if fault.key not in keys:
            raise ConfigError(
                "--net-fault", f"{text!r}: this process receives {', '.join(keys)}, not {fault.key}"
            )
        faults.append(fault)
    return LinkFaults(faults, seed=seed)
