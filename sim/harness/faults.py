"""Fault injection for one run: what to pass to each process, and when to hit which.

Network faults (drop, delay) become ``--net-fault`` options of the processes that
receive the key; process faults (kill, stop, restart) are carried out by the harness
at a mission time it reads from the run's own clock: ``swarm-sim``'s ``clock`` messages,
or, on the wall clock (``--backend fake-epuck``), the supervisor's ``running`` state.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import zenoh

from swarm_agent.faults import (
    AGENT_KEYS,
    BRIDGE_TARGET,
    SIM_KEYS,
    SIM_TARGET,
    Fault,
    FaultSyntaxError,
    LinkFault,
    ProcessFault,
    parse_fault,
)
from swarm_agent.protocol import FINAL_PHASES, Clock, DropCounter, EdgeDecoder, Keys, MissionState
from swarm_agent.transport import opened_session, payload_handler

log = logging.getLogger("swarm_mission")


def parse_run_faults(texts: Sequence[str], robots: int, backend: str = "processes") -> list[Fault]:
    """Parse and check faults against the team and backend: ``ValueError`` says which one
    is wrong and why."""
    faults: list[Fault] = []
    for text in texts:
        try:
            fault = parse_fault(text)
        except FaultSyntaxError as error:
            raise ValueError(str(error)) from None
        robot = fault.target if isinstance(fault, ProcessFault) else SIM_TARGET
        if isinstance(robot, int) and not 0 <= robot < robots:
            raise ValueError(f"{text!r}: no robot {robot} in a team of {robots}")
        if robot == BRIDGE_TARGET and backend != "fake-epuck":
            raise ValueError(f"{text!r}: needs --backend fake-epuck (swarm-sim plays the bridges)")
        if isinstance(fault, LinkFault) and backend == "fake-epuck" and fault.key not in AGENT_KEYS:
            raise ValueError(
                f"{text!r}: with --backend fake-epuck only agents take drop and delay faults "
                f"({', '.join(AGENT_KEYS)}); the e-puck bridge receives cmd"
            )
        faults.append(fault)
    return faults


def net_fault_args(faults: Sequence[Fault], keys: Sequence[str]) -> list[str]:
    """``--net-fault`` options for a process that receives ``keys``."""
    args: list[str] = []
    for fault in faults:
        if isinstance(fault, LinkFault) and fault.key in keys:
            args += ["--net-fault", str(fault)]
    return args


def agent_fault_args(faults: Sequence[Fault]) -> list[str]:
    return net_fault_args(faults, AGENT_KEYS)


def sim_fault_args(faults: Sequence[Fault]) -> list[str]:
    return net_fault_args(faults, SIM_KEYS)


def applied_process_faults(
    applied: Sequence[dict[str, Any]],
) -> list[tuple[ProcessFault, dict[str, Any]]]:
    """The process faults of a results row's ``faults`` that were applied, parsed again."""
    found = []
    for row in applied:
        if row.get("applied_t") is None:
            continue
        fault = parse_fault(row["fault"])
        if isinstance(fault, ProcessFault):
            found.append((fault, row))
    return found


@dataclass
class AppliedFault:
    """One fault of a run, as the results record it."""

    fault: str
    at_s: float | None = None
    applied_t: float | None = None  # mission time it was applied at (None: not applied)
    applied_wall: float | None = None  # time.time() when applied
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "fault": self.fault,
            "at_s": self.at_s,
            "applied_t": self.applied_t,
            "applied_wall": self.applied_wall,
            "note": self.note,
        }


@dataclass
class FaultInjector:
    """Carries out a run's process faults at their mission times, on a thread of its own.

    ``act(fault)`` does the deed (signals, spawning) and returns a note; it runs on this
    object's thread. Mission time comes from a Zenoh session of its own: on the
    simulated clock every tick says it; on the wall clock the first ``running`` state
    fixes mission time 0 and the rest is counted here.
    """

    faults: Sequence[Fault]
    keys: Keys
    conf: zenoh.Config
    act: Callable[[ProcessFault], str]
    simulated_clock: bool = True
    applied: list[AppliedFault] = field(default_factory=list)
    stop: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        self._cv = threading.Condition()
        self._t: float | None = None
        self._start_wall: float | None = None
        self._ended = False
        self._drops = DropCounter(log)
        self._thread: threading.Thread | None = None
        self._pending = sorted(
            (f for f in self.faults if isinstance(f, ProcessFault)), key=lambda f: f.at_s
        )
        for fault in self.faults:
            if isinstance(fault, LinkFault):
                self.applied.append(AppliedFault(str(fault), note="from the start, on receipt"))

    def start(self) -> None:
        if self._pending:
            self._thread = threading.Thread(target=self._run, name="faults", daemon=True)
            self._thread.start()

    def close(self) -> list[dict[str, Any]]:
        """Stop, and report every fault: applied or not, and when."""
        self.stop.set()
        with self._cv:
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for fault in self._pending:
            self.applied.append(
                AppliedFault(str(fault), fault.at_s, note="not applied: the mission ended first")
            )
        self._pending = []
        return [a.to_dict() for a in self.applied]

    def judge_stopped(self) -> bool:
        """Whether a ``stop:sim`` fault froze the judge (it will not end the mission)."""
        return any(
            fault.action == "stop" and fault.target == SIM_TARGET
            for fault, _ in applied_process_faults([a.to_dict() for a in self.applied])
        )

    def _on_clock(self, _key: str, message: Clock) -> None:
        with self._cv:
            if message.phase == "running":
                self._t = message.t
            elif message.phase in FINAL_PHASES:
                self._ended = True
            self._cv.notify_all()

    def _on_mission(self, _key: str, state: MissionState) -> None:
        with self._cv:
            if state.phase == "running" and self._start_wall is None:
                self._start_wall = time.monotonic() - state.t
            elif state.phase in FINAL_PHASES:
                self._ended = True
            self._cv.notify_all()

    def _now(self) -> float | None:
        if self.simulated_clock:
            return self._t
        if self._start_wall is None:
            return None
        return time.monotonic() - self._start_wall

    def _run(self) -> None:
        with opened_session(self.conf) as session:
            if self.simulated_clock:
                handler = EdgeDecoder(Clock, self._drops).handler(self._on_clock)
                key = self.keys.clock
            else:
                handler = EdgeDecoder(MissionState, self._drops).handler(self._on_mission)
                key = self.keys.mission
            subscriber = session.declare_subscriber(key, payload_handler(handler))
            try:
                self._loop()
                # Stay until the run ends: a restarted agent is this thread's child, and
                # PR_SET_PDEATHSIG (see processes.spawn) fires when the spawning thread ends.
                self.stop.wait()
            finally:
                subscriber.undeclare()

    def _loop(self) -> None:
        while self._pending and not self.stop.is_set():
            with self._cv:
                now = self._now()
                due = now is not None and now >= self._pending[0].at_s
                if not due:
                    if self._ended:
                        return
                    self._cv.wait(0.01 if self.simulated_clock else 0.005)
                    continue
                fault = self._pending.pop(0)
            try:
                note = self.act(fault)
            except Exception as error:  # a fault that cannot be applied must not end the run
                log.exception("fault %s failed", fault)
                note = f"failed: {error}"
            applied = AppliedFault(str(fault), fault.at_s, now, time.time(), note)
            self.applied.append(applied)
            log.warning("fault %s applied at t=%.2f s: %s", fault, now or 0.0, note)
