"""Wires one ``AgentCore`` to Zenoh: the only agent module that knows about the network.

Two ways to be driven:

* simulated clock: every ``Clock`` message from ``swarm-sim`` is one control step, and in
  lockstep the step's ``Cmd`` answers the tick (after any decision made in it, so the
  simulator waits for the planner and the planning time is charged explicitly);
* wall clock (the lab): a control thread steps at ``agent.control_rate_hz`` and decisions
  run on a worker thread so that planning never blocks the control loop.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from swarm_agent.clock import Clock, SimulatedClock, WallClock
from swarm_agent.core import AgentCore, DecisionRequest, Gap, StepOutput
from swarm_agent.faults import LinkFaults
from swarm_agent.history import parse_range, range_parameters
from swarm_agent.lockstep import AgentDriver, barrier
from swarm_agent.protocol import (
    Clock as ClockMessage,
)
from swarm_agent.protocol import (
    Cmd,
    DropCounter,
    EdgeDecoder,
    Keys,
    MicPacket,
    MissionState,
    ObsBatch,
    Plan,
    Pose,
    encode,
)
from swarm_agent.report import agent_report, cpu_seconds, encode_report
from swarm_agent.transport import (
    LeaveCheck,
    fast_publisher,
    join_handler_threads,
    liveliness_handler,
    opened_session,
    payload_handler,
)

log = logging.getLogger("swarm_agent")

STOP_REPEATS = 3
BARRIER_TIMEOUT_S = 1.5  # below the simulator's tick_timeout_s default (2 s)
# At the stop, how long the main thread waits for the control thread to finish the tick it
# is in. Its answer is refused once the last zero command is out (``_send_stop(final=
# True)``), so this is no safety wait: a decision cannot be interrupted, and one still
# running (a slow planner, a loaded machine) must not hold the exit (issue 14, item 8).
CONTROL_JOIN_S = 0.5
MAX_TICK_JUMP = 10_000
MAX_TIME_JUMP_S = 100.0
# History: how long a starting agent waits for the swarm's observations, how long a
# barrier waits before it asks for what is missing, and how often it asks again.
RECOVERY_TIMEOUT_S = 1.0
FETCH_AFTER_S = 0.02
FETCH_AGAIN_S = 0.25
# Wall clock: no mission state this long stops the robot. (The supervisor's token gone
# for ``agent.supervisor_grace_s`` ends the mission for this agent.)
MISSION_SILENCE_S = 2.0


@dataclass(frozen=True)
class _Deferred:
    """A lockstep tick stepped on Zenoh's thread whose decision runs on the control thread."""

    message: ClockMessage
    out: StepOutput
    request: DecisionRequest


class AgentNode:
    """One robot's agent process."""

    def __init__(
        self,
        core: AgentCore,
        keys: Keys,
        *,
        simulated_clock: bool,
        exit_on_end: bool,
        stats_path: Path | None = None,
        link_faults: LinkFaults | None = None,
    ) -> None:
        self.core = core
        self.link_faults = link_faults or LinkFaults(())
        self.keys = keys
        self.robot_id = core.robot_id
        self.driver = AgentDriver(core)
        self.clock: Clock = self.driver.clock if simulated_clock else WallClock()
        self.exit_on_end = exit_on_end
        self.stats_path = stats_path
        self.drops = DropCounter(log)
        self.stop = threading.Event()
        self._lock = threading.RLock()
        self._arrived = threading.Condition(self._lock)
        # Ticks to handle on the control thread; None only wakes it (at the stop).
        self._ticks: queue.SimpleQueue[ClockMessage | _Deferred | None] = queue.SimpleQueue()
        self._tick_lock = threading.Lock()
        self._order = threading.Lock()
        # Taken by every put on the robot's keys: after the final zero command
        # (``_closed``) nothing else goes out, whichever thread is still running.
        self._publish_lock = threading.Lock()
        self._closed = False
        self._pending = 0
        self._peers: set[int] = set()
        # Background decisions (wall clock, real time), one at a time on the planner thread:
        # a daemon, since a decision cannot be interrupted and one still running at the stop
        # must not hold the exit (a ThreadPoolExecutor's worker is joined at Python's exit).
        self._plans: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._cmd_pub: Any = None
        self._obs_pub: Any = None
        self._plan_pub: Any = None
        self._belief_pub: Any = None
        self._end_seen_at: float | None = None
        self._ended_t: float | None = None  # clock time when this agent saw the end
        self._simulated = simulated_clock
        if not simulated_clock:
            core.mission_timeout_s = MISSION_SILENCE_S
        self._session: Any = None
        self._fetches: queue.SimpleQueue[list[str]] = queue.SimpleQueue()
        self._fetched_at: dict[Gap, float] = {}
        self._obs_decoder = EdgeDecoder(ObsBatch, self.drops)
        self._plan_decoder = EdgeDecoder(Plan, self.drops)
        self._supervisor_left_at: float | None = None

    # -- Zenoh callbacks ---------------------------------------------------------------

    def _on_sensor(self, _key: str, message: Pose | MicPacket) -> None:
        with self._arrived:
            if self._simulated:
                self.driver.on_sensor(message)
                self._arrived.notify_all()
            elif isinstance(message, Pose):
                self.core.on_pose(message, self.clock.now())
            else:
                self.core.on_mic(message, self.clock.now())

    def _on_mission(self, _key: str, state: MissionState) -> None:
        with self._lock:
            before = self.core.phase
            self.core.on_mission(state, None if self._simulated else self.clock.now())
            after = self.core.phase
        if before != after:
            log.info(
                "mission %s at t=%.2f s%s",
                after,
                state.t,
                f" ({state.reason})" if state.reason else "",
            )
        self._check_end()

    def _check_end(self) -> None:
        if self.core.finished and self._end_seen_at is None:
            self._end_seen_at = time.monotonic()
            self._ended_t = self.clock.now()
            self._send_stop()
            if self.exit_on_end:
                self.stop.set()

    def _on_supervisor_join(self, _key: str) -> None:
        left = self._supervisor_left_at
        with self._lock:
            self.core.on_supervisor(True)
            if left is not None:
                self.core.stats.supervisor_absent_s += time.monotonic() - left
        if left is not None:
            log.info("the supervisor is back")
        self._supervisor_left_at = None

    def _on_supervisor_leave(self, _key: str) -> None:
        # Safety first: nobody judges the mission now, so the robot stops at once.
        with self._lock:
            self.core.on_supervisor(False)
            self.core.stats.supervisor_lost += 1
        self._supervisor_left_at = time.monotonic()
        self._send_stop()
        log.warning("the supervisor left: the robot stops")

    def _check_supervisor(self) -> None:
        """Abort when the supervisor stayed away (a killed or hung simulator)."""
        left = self._supervisor_left_at
        grace = self.core.settings.supervisor_grace_s
        if left is None or time.monotonic() - left < grace or self.core.finished:
            return
        with self._lock:
            self.core.abort("the supervisor left")
        log.error("mission aborted: the supervisor left %.1f s ago", time.monotonic() - left)
        self._check_end()

    # -- history -------------------------------------------------------------------------

    def _on_history_query(self, query: Any) -> None:
        """Answer with every held batch (or own plan) of the robot and seq range asked."""
        key = str(query.key_expr)
        leaf = key.rsplit("/", 2)[-2] if key.endswith("/history") else ""
        bounds = parse_range(query.parameters.get("from"), query.parameters.get("to"))
        if leaf not in ("obs", "plan") or bounds is None:
            self.drops.drop(key, f"history query {query.selector} not understood")
            return
        first, stop = bounds
        robot = self.keys.robot_id_of(key)
        with self._lock:
            if leaf == "obs":
                messages: list[Any] = list(self.core.archive.select(robot, first, stop))
            elif robot in (None, self.robot_id):
                messages = self.core.plan_history.select(first, stop)
            else:
                messages = []
        for message in messages:
            query.reply(self.keys.history(message.robot, leaf), encode(message))

    def _on_reply(self, reply: Any) -> None:
        sample = getattr(reply, "ok", None)
        if sample is None:
            return
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        try:
            if key.endswith("/obs/history"):
                batch = self._obs_decoder.decode(key, payload)
                if batch is not None:
                    self._on_obs(key, batch)  # the same checks as a live batch
            elif key.endswith("/plan/history"):
                plan = self._plan_decoder.decode(key, payload)
                if plan is not None:
                    self._on_plan(key, plan)
        except Exception:
            log.exception("history reply on %s failed", key)

    def _request(self, gaps: list[Gap]) -> None:
        """Ask the swarm for missing messages (on the fetch thread, never waiting here)."""
        now = time.monotonic()
        due = [g for g in gaps if now - self._fetched_at.get(g, -math.inf) >= FETCH_AGAIN_S]
        if due:
            for gap in due:
                self._fetched_at[gap] = now
            self.core.stats.gaps_requested += len(due)
            self._fetches.put(
                [
                    f"{self.keys.history(g.robot, g.leaf)}?{range_parameters(g.first, g.stop)}"
                    for g in due
                ]
            )

    def _request_everything(self) -> None:
        """Ask for every batch the swarm holds: a peer just became reachable, and it may
        hold what the peers reached before did not (a restart's recovery goes on here)."""
        self._fetches.put([f"{self.keys.history('*', 'obs')}?{range_parameters(0, None)}"])

    def _fetch_loop(self) -> None:
        while not self.stop.is_set():
            try:
                selectors = self._fetches.get(timeout=0.5)
            except queue.Empty:
                continue
            for selector in selectors:
                try:
                    self._session.get(
                        selector,
                        self._on_reply,
                        consolidation=zenoh.ConsolidationMode.NONE,
                        timeout=RECOVERY_TIMEOUT_S,
                    )
                except Exception:  # a closing session
                    return

    def _recover(self, session: Any) -> None:
        """Before joining, take in everything the swarm observed so far.

        A fresh mission has no peers yet and this returns at once; an agent restarted
        mid-mission gets its peers' batches and its own earlier ones (peers keep them).
        """
        started = time.monotonic()
        replies = session.get(
            f"{self.keys.history('*', 'obs')}?{range_parameters(0, None)}",
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=RECOVERY_TIMEOUT_S,
        )
        for reply in replies:
            self._on_reply(reply)
        held = self.core.archive.samples
        if held:
            log.info(
                "recovered %d samples (%d of them own) from the swarm's history in %.3f s",
                held,
                self.core.stats.restored_samples,
                time.monotonic() - started,
            )

    def _on_obs(self, key: str, batch: ObsBatch) -> None:
        if self.keys.robot_id_of(key) != batch.robot:
            self.drops.drop(key, f"obs claims robot {batch.robot}")
            return
        with self._arrived:
            self.core.on_peer_obs(batch)
            self._arrived.notify_all()

    def _on_plan(self, key: str, plan: Plan) -> None:
        if self.keys.robot_id_of(key) != plan.robot:
            self.drops.drop(key, f"plan claims robot {plan.robot}")
            return
        with self._arrived:
            self.core.on_peer_plan(plan, self.clock.now())
            self._arrived.notify_all()

    def _on_join(self, key: str) -> None:
        robot = self.keys.robot_id_of(key)
        if robot is None or robot == self.robot_id:
            return
        if robot not in self._peers:
            self._peers.add(robot)
            with self._arrived:
                self.core.on_peer_joined(robot)
            log.info("peer %d joined (%d peers)", robot, len(self._peers))
            if self._session is not None:
                self._request_everything()

    def _on_leave(self, key: str) -> None:
        robot = self.keys.robot_id_of(key)
        if robot is None or robot == self.robot_id:
            return
        self._peers.discard(robot)
        with self._arrived:
            self.core.on_peer_left(robot, self.clock.now())
            self._arrived.notify_all()  # a barrier may be waiting for this peer
        log.warning("peer %d left (%d peers)", robot, len(self._peers))

    def _on_clock(self, key: str, message: ClockMessage) -> None:
        # A tick whose inputs are all here is handled at once; one that must wait, or that
        # needs a decision, goes to the control thread: a wait must never hold Zenoh's
        # thread (it delivers the very messages waited for, and the keep-alives).
        clock = self.clock
        assert isinstance(clock, SimulatedClock)
        if clock.started and (
            message.tick > clock.tick + MAX_TICK_JUMP or message.t > clock.now() + MAX_TIME_JUMP_S
        ):
            self.drops.drop(key, f"clock jumps from tick {clock.tick} to {message.tick}")
            return
        with self._order:
            inline = self._pending == 0 and self._tick_lock.acquire(blocking=False)
            if not inline:
                self._enqueue(message)
        if not inline:
            return
        try:
            if self._ready(message):
                self._handle_tick(message, inline=True)
            else:
                with self._order:
                    self._enqueue(message)
        except Exception:
            self._tick_failed(message)
        finally:
            self._tick_lock.release()

    def _tick_failed(self, message: ClockMessage) -> None:
        """A bug must not leave the last command standing: log, answer zero, go on."""
        log.exception("tick %d failed; the robot stops", message.tick)
        stopped = StepOutput(0.0, 0.0, "stopped")
        self.driver.recent.clear()
        self._publish(stopped, message.t, message.tick)

    def _enqueue(self, message: ClockMessage | _Deferred) -> None:
        self.core.stats.queued_ticks += 1
        self._pending += 1
        self._ticks.put(message)

    def _ready(self, message: ClockMessage) -> bool:
        with self._lock:
            return self.driver.ready(message)

    def _tick_loop(self) -> None:
        while not self.stop.is_set():
            try:
                message = self._ticks.get(timeout=0.5)
            except queue.Empty:
                continue
            if message is None:
                continue
            tick = message.message if isinstance(message, _Deferred) else message
            try:
                with self._tick_lock:
                    if isinstance(message, _Deferred):
                        self._finish_deferred(message)
                    else:
                        self._handle_tick(message)
            except Exception:
                self._tick_failed(tick)
            finally:
                with self._order:
                    self._pending -= 1

    def _handle_tick(self, message: ClockMessage, *, inline: bool = False) -> None:
        driver = self.driver
        if driver.is_repeat(message):
            # A repeated tick (the simulator re-asks while it waits): answer again, and
            # the ticks before it too, since with lag_ticks = 1 it waits for an older one.
            for tick, t, out in list(driver.recent):
                self._publish(out, t, tick, commands_only=True)
            return
        with self._lock:
            if not driver.begin(message):
                return
        if message.phase is not None and message.phase != self.core.phase:
            self._on_mission(self.keys.clock, MissionState(phase=message.phase, t=message.t))
        if message.lockstep and not inline:
            self._await_barrier(message)  # waits for what ``_ready`` found missing
            if self.stop.is_set():
                return  # leaving: no decision, no answer (``run`` sends the last zero)
        with self._lock:
            driver.apply_barrier(message)
        out, request = self._control_step(message.t)
        if request is not None:
            if not message.lockstep:
                self._decide_in_background(request)
            elif inline:
                # Planning may take long: never on Zenoh's thread. The command for this
                # tick is sent once the decision is made, so the world waits for it.
                with self._order:
                    self._enqueue(_Deferred(message, out, request))
                return
            else:
                self._decide_now(request, message.t)
        self._publish(out, message.t, message.tick)

    def _finish_deferred(self, item: _Deferred) -> None:
        if self.stop.is_set():
            return  # leaving: a decision now would only hold the exit
        self._decide_now(item.request, item.message.t)
        self._publish(item.out, item.message.t, item.message.tick)

    def _await_barrier(self, message: ClockMessage) -> None:
        """Wait (bounded) for the tick's own sensors and the peer messages it names."""
        deadline = time.monotonic() + BARRIER_TIMEOUT_S
        with self._arrived:
            while not self.driver.has_sensors(message):
                if self.stop.is_set():
                    return  # leaving (``run`` wakes this wait): not a timeout
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    self.core.stats.barrier_timeouts += 1
                    log.warning("tick %d: no pose or microphone packet of this tick", message.tick)
                    break
                self._arrived.wait(remaining)
            self.driver.release_sensors(message.t)
            started = time.monotonic()
            while (missing := self.core.missing_for(message.sent)) > 0:
                if time.monotonic() - started >= FETCH_AFTER_S:
                    # Lost on the way (or never sent to us): the swarm's history has it.
                    self._request(self.core.missing_ranges(message.sent))
                remaining = min(deadline - time.monotonic(), FETCH_AFTER_S)
                if self.stop.is_set():
                    return
                if deadline - time.monotonic() <= 0:
                    self.core.stats.barrier_timeouts += 1
                    log.warning(
                        "tick %d: %d peer messages did not arrive in %.1f s; going on without",
                        message.tick,
                        missing,
                        BARRIER_TIMEOUT_S,
                    )
                    break
                self._arrived.wait(remaining)

    # -- control -------------------------------------------------------------------------

    def _control_step(self, now: float) -> tuple[StepOutput, DecisionRequest | None]:
        with self._lock:
            out, request, gaps = self.driver.control_step(now)
        if gaps:
            self._request(gaps)
        return out, request

    def _decide_now(self, request: DecisionRequest, now: float) -> None:
        """Decide on this thread (lockstep: the world waits), charging the time spent."""
        started = time.perf_counter()
        try:
            proposal = self.core.run_decision(request)
        except Exception:
            log.exception("algorithm %s failed to decide", self.core.algorithm.name)
            with self._lock:
                self.core.abandon_decision()
            return
        elapsed = time.perf_counter() - started
        with self._lock:
            self.core.finish_decision(proposal, now, charge_s=elapsed)
        self._export_belief(request)

    def _decide_in_background(self, request: DecisionRequest) -> None:
        def work() -> None:
            started = time.perf_counter()
            try:
                proposal = self.core.run_decision(request)
                elapsed = time.perf_counter() - started
                with self._lock:
                    # In the lab the robot stood still while it planned: nothing to charge.
                    self.core.finish_decision(
                        proposal, self.clock.now(), charge_s=0.0, wall_s=elapsed
                    )
            except Exception:
                log.exception("algorithm %s failed to decide", self.core.algorithm.name)
                with self._lock:
                    self.core.abandon_decision()
                return
            self._export_belief(request)

        self._plans.put(work)

    def _plan_loop(self) -> None:
        """The planner thread: background decisions in order, none begun after the stop."""
        while (work := self._plans.get()) is not None and not self.stop.is_set():
            try:
                work()
            except Exception:  # the thread must live on for the next decision
                log.exception("a background decision failed")

    def _export_belief(self, request: DecisionRequest) -> None:
        """Publish the belief after a decision, when one is due (never fails the mission)."""
        try:
            message = self.core.belief_message(request)
        except Exception:
            log.exception("algorithm %s failed to export its belief", self.core.algorithm.name)
            return
        if message is None or self._belief_pub is None:
            return
        with self._publish_lock:
            if not self._closed:
                self._belief_pub.put(encode(message))

    def _publish(
        self, out: StepOutput, now: float, tick: int, *, commands_only: bool = False
    ) -> None:
        # Peers' messages go first: the counts in the command promise they were sent.
        with self._publish_lock:
            if self._closed:
                return  # the final zero command is out: it stays the last word
            if not commands_only:
                if out.obs is not None:
                    self._obs_pub.put(encode(out.obs))
                if out.plan is not None:
                    self._plan_pub.put(encode(out.plan))
            cmd = self.driver.answer(out, now, tick, peers=len(self._peers), repeat=commands_only)
            self._cmd_pub.put(encode(cmd))

    def _send_stop(self, *, final: bool = False) -> None:
        """Command zero (``STOP_REPEATS`` times); ``final``: and nothing after it, ever."""
        if self._cmd_pub is None:
            return
        now = self.clock.now()
        tick = self.clock.tick if isinstance(self.clock, SimulatedClock) else -1
        stop = Cmd(
            t=now, v=0.0, omega=0.0, peers=len(self._peers), lockstep=barrier(self.core, tick)
        )
        with self._publish_lock:
            if self._closed:
                return
            self._closed = final
            for _ in range(STOP_REPEATS):
                self._cmd_pub.put(encode(stop))

    def _wall_loop(self) -> None:
        period = 1.0 / self.core.settings.control_rate_hz
        deadline = time.monotonic()
        while not self.stop.is_set():
            now = self.clock.now()
            try:
                out, request = self._control_step(now)
                if request is not None:
                    self._decide_in_background(request)
                self._publish(out, now, -1)
            except Exception:
                # Keep the loop alive (it is what stops the robot on a stale pose), but
                # never leave the last command standing after a failure.
                log.exception("control step failed; the robot stops")
                self._send_stop()
            deadline += period
            delay = deadline - time.monotonic()
            if delay < -period:
                deadline = time.monotonic()
            else:
                self.stop.wait(max(0.0, delay))

    # -- lifecycle -------------------------------------------------------------------------

    def run(self, conf: zenoh.Config) -> int:
        """Run until the mission ends (with ``exit_on_end``) or ``stop`` is set."""
        keys = self.keys
        drops = self.drops
        simulated = isinstance(self.clock, SimulatedClock)
        planner = threading.Thread(target=self._plan_loop, name="planner", daemon=True)
        planner.start()
        with opened_session(conf) as session:
            self._cmd_pub = fast_publisher(session, keys.cmd(self.robot_id))
            self._obs_pub = session.declare_publisher(keys.obs(self.robot_id))
            self._plan_pub = session.declare_publisher(keys.plan(self.robot_id))
            self._belief_pub = session.declare_publisher(keys.belief(self.robot_id))
            subscriptions = [
                (keys.pose(self.robot_id), EdgeDecoder(Pose, drops).handler(self._on_sensor)),
                (keys.mic(self.robot_id), EdgeDecoder(MicPacket, drops).handler(self._on_sensor)),
                (keys.mission, EdgeDecoder(MissionState, drops).handler(self._on_mission)),
                (keys.obs("*"), EdgeDecoder(ObsBatch, drops).handler(self._on_obs)),
                (keys.plan("*"), EdgeDecoder(Plan, drops).handler(self._on_plan)),
            ]
            if simulated:
                subscriptions.append(
                    (keys.clock, EdgeDecoder(ClockMessage, drops).handler(self._on_clock))
                )
            faults = self.link_faults
            leaves = ["pose", "mic", "mission", "obs", "plan", "clock"]
            subscribers = [
                session.declare_subscriber(key, payload_handler(faults.wrap(leaf, handler)))
                for leaf, (key, handler) in zip(leaves, subscriptions, strict=False)
            ]
            self._session = session
            history = session.declare_queryable(self.keys.history("*", "*"), self._on_history_query)
            fetcher = threading.Thread(target=self._fetch_loop, name="history", daemon=True)
            fetcher.start()
            self._recover(session)
            liveliness = session.liveliness()
            leave_check = LeaveCheck(session, self._on_join)
            peers = liveliness.declare_subscriber(
                keys.alive("*"),
                liveliness_handler(self._on_join, self._on_leave, after_leave=leave_check),
                history=True,
            )
            # A leave can be a link being replaced (see LeaveCheck): look again before the
            # grace is over, or a false leave would abort the mission.
            supervisor_check = LeaveCheck(session, self._on_supervisor_join)
            supervisor = liveliness.declare_subscriber(
                keys.supervisor,
                liveliness_handler(
                    self._on_supervisor_join,
                    self._on_supervisor_leave,
                    after_leave=supervisor_check,
                ),
                history=True,
            )
            token = liveliness.declare_token(keys.alive(self.robot_id))
            log.info(
                "robot %d up: algorithm %s, %s clock, namespace %s",
                self.robot_id,
                self.core.algorithm.name,
                "simulated" if simulated else "wall",
                keys.namespace,
            )
            loop = self._tick_loop if simulated else self._wall_loop
            control = threading.Thread(target=loop, name="control", daemon=True)
            control.start()
            self._wait(simulated)
            self.stop.set()
            self._ticks.put(None)  # wakes the control thread if it waits for a tick
            with self._arrived:
                self._arrived.notify_all()  # ... or in a barrier (it checks ``stop``)
            leave_check.stop.set()
            supervisor_check.stop.set()
            # Nothing may answer a tick after the stop: first silence the inputs.
            for subscriber in subscribers:
                subscriber.undeclare()
            control.join(timeout=CONTROL_JOIN_S)
            if control.is_alive():
                log.info("the control thread is still busy (deciding?): leaving without it")
            self._send_stop(final=True)  # safety first: zero, before anything else goes
            token.undeclare()
            peers.undeclare()
            supervisor.undeclare()
            history.undeclare()
            self.link_faults.close()
        self._plans.put(None)  # a decision still running is left to the exit
        self._write_stats()
        join_handler_threads()
        return 0

    def _wait(self, simulated: bool) -> None:
        waited = 0
        while not self.stop.wait(0.1):
            self._check_supervisor()
            waited += 1
            if waited % 10:
                continue
            clock = self.clock
            if isinstance(clock, SimulatedClock) and not clock.started and waited % 100 == 0:
                log.warning("no simulated clock on %s yet (is swarm-sim running?)", self.keys.clock)
        if self._end_seen_at is not None:
            # Give the last messages a moment to leave before the session closes.
            time.sleep(0.05)

    def _write_stats(self) -> None:
        stats = self.core.stats
        with self._lock:  # a control thread still deciding may finish meanwhile
            report = agent_report(
                self.core, dropped=self.drops.counts, ended_t=self._ended_t, cpu_s=cpu_seconds()
            )
        log.info(
            "robot %d done: %d decisions, %d samples, %d malformed messages dropped",
            self.robot_id,
            stats.decisions,
            stats.samples,
            self.drops.total,
        )
        if self.stats_path is not None:
            self.stats_path.parent.mkdir(parents=True, exist_ok=True)
            self.stats_path.write_bytes(encode_report(report))
