"""Wires the sans-IO ``World`` to Zenoh: ``swarm-sim``'s only module that knows the network.

The simulator plays the lab's two bridges (poses on ``robot/ID/pose`` as the mocap bridge
would, raw microphone packets on ``robot/ID/mic`` as the e-puck bridge would), obeys
``robot/ID/cmd``, supervises the mission and publishes ``mission`` and ``clock``.

Lockstep: after publishing tick ``k`` it waits for every live agent's ``Cmd`` answering
tick ``k - lag_ticks`` and applies exactly that command over the next step. With
``lag_ticks >= 1`` the agents think while the world moves (an actuation delay, as
in the lab), and the run stays deterministic because the applied command is fixed by the
tick, not by arrival order. An agent that misses ``tick_timeout_s`` is marked lagging and
no longer waited for until it answers a current tick again, so one slow or hung agent
cannot stall the world.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import zenoh

from sim.summary import sim_summary
from sim.world import World
from swarm_agent.config import MissionFile
from swarm_agent.faults import LinkFaults
from swarm_agent.lockstep import LockstepScheduler
from swarm_agent.protocol import (
    Cmd,
    DropCounter,
    EdgeDecoder,
    Keys,
    MicPacket,
    MissionPhase,
    MissionState,
    Pose,
    encode,
)
from swarm_agent.report import cpu_seconds
from swarm_agent.summary import MissionSummary, write_summary
from swarm_agent.transport import (
    LeaveCheck,
    fast_publisher,
    liveliness_handler,
    opened_session,
    payload_handler,
)

log = logging.getLogger("sim")

STATE_REPEAT_WALL_S = 0.5
RETRANSMIT_WALL_S = 0.2
HANDSHAKE_REPEAT_WALL_S = 0.05  # tick 0 while the simulator waits for its agents


class SimNode:
    """The simulated world as a Zenoh participant."""

    def __init__(
        self,
        world: World,
        mission: MissionFile,
        keys: Keys,
        *,
        lockstep: bool,
        exit_on_end: bool = True,
        summary_path: Path | None = None,
        case_name: str = "",
        wait_for: tuple[str, ...] = (),
        link_faults: LinkFaults | None = None,
    ) -> None:
        self.world = world
        self.link_faults = link_faults or LinkFaults(())
        self.wait_for = set(wait_for)
        self._ready: set[str] = set()
        self.mission = mission
        self.keys = keys
        self.lockstep = lockstep
        self.exit_on_end = exit_on_end
        self.summary_path = summary_path
        self.case_name = case_name
        self.robots = [body.robot for body in world.robots]
        self.scheduler = LockstepScheduler(
            self.robots, lag_ticks=mission.sim.lag_ticks, cmd_timeout_s=mission.sim.cmd_timeout_s
        )
        self.drops = DropCounter(log)
        self.stop = threading.Event()
        self.phase: MissionPhase = "waiting"
        self.reason = ""
        self.tick_timeouts = 0
        self._lost: set[int] = set()  # agents the running world went on without
        self.started_wall: float | None = None
        self.finished_wall: float | None = None
        self._cv = threading.Condition()
        self._pubs: dict[str, Any] = {}
        self._last_state_wall = 0.0
        self._stepping = False
        self._aborted = False
        self._ended = threading.Event()
        self._progress_wall = 0.0
        self._dt = 1.0 / mission.sim.rate_hz
        self._mic_every = 1
        self._sensor_cache: tuple[int, list[tuple[str, bytes]]] | None = None
        # The sensors of the ticks an answer may still be missing for (lag_ticks + 1):
        # with lag 1 an agent stuck on tick k's lost pose needs tick k again, not k + 1.
        self._recent_sensors: deque[tuple[int, list[tuple[str, bytes]]]] = deque(
            maxlen=mission.sim.lag_ticks + 1
        )

    # -- callbacks ---------------------------------------------------------------------

    def _on_cmd(self, key: str, cmd: Cmd) -> None:
        robot = self.keys.robot_id_of(key)
        if robot is None or not self.scheduler.knows(robot):
            self.drops.drop(key, f"no robot {robot} in this world")
            return
        with self._cv:
            needed = self.scheduler.on_cmd(robot, cmd, self.world.t)
            if cmd.lockstep is not None:
                if self._stepping and needed:
                    self._try_advance()
                self._cv.notify_all()

    def _on_join(self, key: str) -> None:
        robot = self.keys.robot_id_of(key)
        if robot is not None and self.scheduler.knows(robot):
            with self._cv:
                self.scheduler.join(robot, running=self._stepping)
                self._cv.notify_all()
            log.info("agent %d is up", robot)

    def _on_ready(self, key: str) -> None:
        with self._cv:
            self._ready.add(key.rsplit("/", 1)[-1])
            self._cv.notify_all()

    def _on_not_ready(self, key: str) -> None:
        with self._cv:
            self._ready.discard(key.rsplit("/", 1)[-1])

    def _on_leave(self, key: str) -> None:
        robot = self.keys.robot_id_of(key)
        if robot is not None and self.scheduler.knows(robot):
            with self._cv:
                self.scheduler.leave(robot)
                if self._stepping and self.world.phase == "running":
                    self._lost.add(robot)
                if self._stepping:
                    self._try_advance()
                self._cv.notify_all()
            log.warning("agent %d left: its robot stops", robot)

    # -- publishing ----------------------------------------------------------------------

    def _publish_sensors(self, tick: int, *, with_mic: bool) -> None:
        """Publish the sensors of ``tick``; a repeated tick re-sends the same bytes.

        Drawing a fresh microphone packet for every repetition of the start handshake
        would advance the noise RNG by a timing-dependent amount and break repeatability.
        """
        if self._sensor_cache is None or self._sensor_cache[0] != tick:
            world = self.world
            t = world.t
            payloads: list[tuple[str, bytes]] = []
            for robot in self.robots:
                if with_mic:
                    amplitudes = world.mic_packet(robot)
                    payloads.append((f"mic{robot}", encode(MicPacket(t=t, amplitudes=amplitudes))))
                x, y, yaw = world.pose(robot)
                payloads.append((f"pose{robot}", encode(Pose(t=t, x=x, y=y, yaw=yaw))))
            payloads.append(("clock", self._clock_payload(mic=with_mic)))
            self._sensor_cache = (tick, payloads)
            self._recent_sensors.append(self._sensor_cache)
        for name, payload in self._sensor_cache[1]:
            self._pubs[name].put(payload)

    def _clock_payload(self, *, mic: bool) -> bytes:
        """The scheduler's tick, with the barrier of the answers applied last."""
        clock = self.scheduler.clock(
            self.world.t, lockstep=self.lockstep, phase=self.phase, mic=mic
        )
        return encode(clock)

    def _publish_state(self, *, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_state_wall < STATE_REPEAT_WALL_S:
            return
        self._last_state_wall = now
        state = MissionState(
            phase=self.phase, t=self.world.t, who=self.world.who, reason=self.reason
        )
        self._pubs["mission"].put(encode(state))

    # -- the loop --------------------------------------------------------------------------

    def _apply_commands(self, need: int | None) -> None:
        """Set every robot's twist for the coming step; stop robots nobody drives."""
        with self._cv:
            self.scheduler.apply(self.world, need)

    def _try_advance(self) -> None:
        """Step the lockstep world as far as the answers allow (caller holds ``_cv``).

        Runs where the last needed answer arrives, on Zenoh's thread, so a tick costs no
        hand-over to the main thread; the main thread only watches for stalls.
        """
        world = self.world
        scheduler = self.scheduler
        while world.phase == "running" and not self.stop.is_set():
            if not scheduler.alive:
                self.reason = "every agent left"
                log.error("aborting: %s", self.reason)
                self._aborted = True
                self._ended.set()
                return
            if not scheduler.may_step():
                return
            scheduler.apply(world, scheduler.need)
            world.step(self._dt)
            scheduler.stepped()
            self._progress_wall = time.monotonic()
            if world.phase != "running":
                self._ended.set()
                return
            tick = scheduler.tick
            self._publish_sensors(tick, with_mic=tick % self._mic_every == 0)

    def _run_lockstep(self) -> None:
        """Start the lockstep world, then re-send stalled ticks and stop waiting for laggards."""
        settings = self.mission.sim
        with self._cv:
            self._stepping = True
            self._progress_wall = time.monotonic()
            self._try_advance()
        while not self._ended.is_set() and not self.stop.is_set():
            self._ended.wait(RETRANSMIT_WALL_S)
            self._publish_state()
            with self._cv:
                if self._ended.is_set() or self.world.phase != "running":
                    break
                stalled = time.monotonic() - self._progress_wall
                if stalled >= settings.tick_timeout_s:
                    late = self.scheduler.late()
                    self.scheduler.mark_lagging(late)
                    self._lost.update(late)
                    self.tick_timeouts += 1
                    log.warning(
                        "tick %d: agents %s did not answer in time; not waiting for them",
                        self.scheduler.need,
                        late,
                    )
                    self._try_advance()
                elif stalled >= RETRANSMIT_WALL_S and self._sensor_cache is not None:
                    for name, payload in [p for _, ps in self._recent_sensors for p in ps]:
                        self._pubs[name].put(payload)
        with self._cv:
            self._stepping = False

    def _wait_for_agents(self) -> bool:
        deadline = time.monotonic() + self.mission.sim.wait_for_agents_s
        everyone = set(self.robots)
        log.info("waiting for agents %s on %s", sorted(everyone), self.keys.prefix)
        next_send = time.monotonic()
        while not self.stop.is_set():
            # Tick 0 on a fixed schedule: every answer wakes this loop (to check whether
            # all are in), and re-sending on each wake-up took the cores from agents still
            # starting (measured: 560 tick-0 clocks a second with 4 agents).
            if time.monotonic() >= next_send:
                self._publish_sensors(0, with_mic=True)
                next_send = time.monotonic() + HANDSHAKE_REPEAT_WALL_S
            self._publish_state()
            with self._cv:
                scheduler = self.scheduler
                ready = self._ready >= self.wait_for and (
                    scheduler.handshake_done()
                    if self.lockstep
                    else scheduler.alive >= everyone and not scheduler.alone()
                )
                if ready:
                    return True
                self._cv.wait(timeout=max(0.0, next_send - time.monotonic()))
            if time.monotonic() > deadline:
                missing = sorted(everyone - self.scheduler.alive)
                silent = self.scheduler.silent()
                alone = self.scheduler.alone()
                absent = sorted(self.wait_for - self._ready)
                if missing:
                    self.reason = f"agents {missing} never came up"
                elif absent:
                    self.reason = f"{', '.join(absent)} never became ready (--wait-for)"
                elif alone:
                    self.reason = f"agents {alone} never saw all their peers (network?)"
                else:
                    self.reason = f"agents {silent} never answered the clock"
                log.error("aborting: %s", self.reason)
                return False
        return False

    def _run_world(self) -> None:
        world = self.world
        settings = self.mission.sim
        dt = 1.0 / settings.rate_hz
        mic_every = max(1, round(settings.rate_hz / settings.mic_rate_hz))
        period = dt / settings.speedup
        next_wall = time.monotonic()
        self._dt, self._mic_every = dt, mic_every
        if self.lockstep:
            self._run_lockstep()
            return
        scheduler = self.scheduler
        while world.phase == "running" and not self.stop.is_set():
            tick = scheduler.tick
            if tick > 0:
                self._publish_sensors(tick, with_mic=tick % mic_every == 0)
            self._publish_state()
            self._apply_commands(None)
            next_wall += period
            delay = next_wall - time.monotonic()
            if delay > 0:
                self.stop.wait(delay)
            world.step(dt)
            with self._cv:
                scheduler.stepped()

    def run(self, conf: zenoh.Config) -> int:
        keys = self.keys
        with opened_session(conf) as session:
            for robot in self.robots:
                self._pubs[f"pose{robot}"] = fast_publisher(session, keys.pose(robot))
                self._pubs[f"mic{robot}"] = fast_publisher(session, keys.mic(robot))
            self._pubs["clock"] = fast_publisher(session, keys.clock)
            self._pubs["mission"] = session.declare_publisher(
                keys.mission, congestion_control=zenoh.CongestionControl.BLOCK
            )
            on_cmd = EdgeDecoder(Cmd, self.drops).handler(self._on_cmd)
            cmd_sub = session.declare_subscriber(
                keys.cmd("*"), payload_handler(self.link_faults.wrap("cmd", on_cmd))
            )
            # Agents stop their robots and give up when this token goes (a dead simulator).
            supervisor = session.liveliness().declare_token(keys.supervisor)
            leave_check = LeaveCheck(session, self._on_join)
            alive_sub = session.liveliness().declare_subscriber(
                keys.alive("*"),
                liveliness_handler(self._on_join, self._on_leave, after_leave=leave_check),
                history=True,
            )
            ready_sub = session.liveliness().declare_subscriber(
                keys.ready("*"),
                liveliness_handler(self._on_ready, self._on_not_ready),
                history=True,
            )
            if self._wait_for_agents():
                self.phase = "running"
                self.started_wall = time.monotonic()
                log.info(
                    "mission running: %d robots, %s clock, source at (%.2f, %.2f)",
                    len(self.robots),
                    "lockstep" if self.lockstep else f"real-time x{self.mission.sim.speedup:g}",
                    *self.world.source,
                )
                self._publish_state(force=True)
                self._run_world()
                self.finished_wall = time.monotonic()
            if self.stop.is_set() or self.phase == "waiting" or self._aborted:
                self.phase = "aborted"
                self.reason = self.reason or "simulator stopped"
            else:
                self.phase = self.world.phase
            for robot in self.robots:
                self.world.stop(robot)
            for _ in range(3):
                self._publish_state(force=True)
                time.sleep(0.02)
            log.info(
                "mission %s at t=%.2f s (robot %s), %d collisions, %d malformed messages dropped",
                self.phase,
                self.world.t,
                self.world.who,
                self.world.collisions,
                self.drops.total,
            )
            cmd_sub.undeclare()
            ready_sub.undeclare()
            supervisor.undeclare()
            self.link_faults.close()
            leave_check.stop.set()
            alive_sub.undeclare()
        self._write_summary()
        return 0

    def summary(self) -> MissionSummary:
        wall = (
            (self.finished_wall or time.monotonic()) - self.started_wall
            if self.started_wall is not None
            else 0.0
        )
        return sim_summary(
            self.world,
            self.mission,
            case_name=self.case_name,
            phase=self.phase,
            reason=self.reason,
            ticks=self.scheduler.tick,
            wall_s=wall,
            tick_timeouts=self.tick_timeouts,
            lost_agents=sorted(self._lost),
            cpu_s=cpu_seconds(),
            dropped=self.drops.counts,
            running_monotonic=self.started_wall,
        )

    def _write_summary(self) -> None:
        if self.summary_path is not None:
            write_summary(self.summary_path, self.summary())
