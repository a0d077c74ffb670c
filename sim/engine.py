"""The in-process transport: the world and every agent core in one Python process.

It drives the same sans-IO parts as ``swarm-sim`` and ``swarm-agent`` do over Zenoh (the
``World``, one ``AgentCore`` per robot, ``swarm_agent.lockstep``'s scheduler and agent
drivers) and hands them the same messages in the same order, so a lockstep mission here
is the one the processes make: the same outcome, mission time, finder, collisions and
trajectories. What a network needs (waits, re-sends, timeouts, history queries, liveliness)
has nothing to do here: no message is ever late or lost.

Not identical: wall and CPU times, and the agents' counters of the last ``lag_ticks``
ticks (in the processes an agent may or may not handle the ticks in flight when the final
state reaches it; here every agent handles every tick the world published).
"""

from __future__ import annotations

import logging
import time
from collections import deque
from dataclasses import dataclass, field

from threadpoolctl import threadpool_limits

from sim.summary import sim_summary
from sim.world import World
from swarm_agent.config import Case, MissionFile
from swarm_agent.core import AgentCore, build_core
from swarm_agent.lockstep import AgentDriver, LockstepScheduler, TickStep
from swarm_agent.protocol import Clock, MicPacket, MissionPhase, MissionState, Pose
from swarm_agent.report import AgentReport, agent_report, cpu_seconds
from swarm_agent.summary import MissionSummary

log = logging.getLogger("sim.engine")

Sensors = list[tuple[Pose, MicPacket | None]]


@dataclass
class EngineRun:
    """What one in-process run gives: the simulator's summary and every agent's report,
    in the same form as the processes write them (``sim.json``, ``agent-N.json``)."""

    summary: MissionSummary
    reports: list[AgentReport] = field(default_factory=list)


class InProcessMission:
    """One lockstep mission: ``run()`` steps it to its end."""

    def __init__(
        self, mission: MissionFile, case: Case, *, robots: int, seed: int, algorithm: str
    ) -> None:
        if mission.sim.clock != "lockstep":
            raise ValueError("the in-process engine runs the lockstep clock only")
        self.mission = mission
        self.case = case
        self.world = World(mission, case, robots=robots, seed=seed)
        self.scheduler = LockstepScheduler(
            range(robots), lag_ticks=mission.sim.lag_ticks, cmd_timeout_s=mission.sim.cmd_timeout_s
        )
        self.drivers = [
            AgentDriver(build_core(robot, mission, algorithm, seed, robots=robots))
            for robot in range(robots)
        ]
        self._dt = 1.0 / mission.sim.rate_hz
        self._mic_every = max(1, round(mission.sim.rate_hz / mission.sim.mic_rate_hz))
        self._pending: deque[tuple[Clock, Sensors]] = deque()
        self.phase: MissionPhase = "waiting"

    @property
    def cores(self) -> list[AgentCore]:
        return [driver.core for driver in self.drivers]

    # -- the world's side ---------------------------------------------------------------

    def _sensors(self, *, with_mic: bool) -> Sensors:
        """Every robot's pose and microphone packet at the world's time, as ``swarm-sim``
        draws them (one draw per tick, never per re-send)."""
        world = self.world
        t = world.t
        out: Sensors = []
        for robot in range(len(self.drivers)):
            mic = MicPacket(t=t, amplitudes=world.mic_packet(robot)) if with_mic else None
            x, y, yaw = world.pose(robot)
            out.append((Pose(t=t, x=x, y=y, yaw=yaw), mic))
        return out

    def _publish_tick(self, phase: MissionPhase) -> None:
        with_mic = self.scheduler.tick % self._mic_every == 0
        sensors = self._sensors(with_mic=with_mic)
        clock = self.scheduler.clock(self.world.t, lockstep=True, phase=phase, mic=with_mic)
        self._pending.append((clock, sensors))

    def _step_world(self) -> None:
        """Step as far as the answers allow, as ``swarm-sim`` does on each answer."""
        world, scheduler = self.world, self.scheduler
        while world.phase == "running" and scheduler.may_step():
            scheduler.apply(world, scheduler.need)
            world.step(self._dt)
            scheduler.stepped()
            if world.phase != "running":
                return
            self._publish_tick("running")

    # -- the agents' side ---------------------------------------------------------------

    def _handle(self, robot: int, clock: Clock, sensors: Sensors) -> None:
        """One agent handles one tick: what ``AgentNode`` does when it is all there."""
        driver = self.drivers[robot]
        core = driver.core
        if not driver.begin(clock):
            raise RuntimeError(f"robot {robot} was handed tick {clock.tick} twice")
        if clock.phase is not None and clock.phase != core.phase:
            core.on_mission(MissionState(phase=clock.phase, t=clock.t))
        step = driver.step(clock, sensors[robot])
        if step.request is not None:
            self._decide(core, step)
        out = step.out
        for other in self.drivers:
            if other is driver:
                continue
            if out.obs is not None:
                other.core.on_peer_obs(out.obs)
            if out.plan is not None:
                other.core.on_peer_plan(out.plan, other.clock.now())
        cmd = driver.answer(out, clock.t, clock.tick, peers=len(self.drivers) - 1)
        self.scheduler.on_cmd(robot, cmd, self.world.t)

    @staticmethod
    def _decide(core: AgentCore, step: TickStep) -> None:
        """Decide now, as a lockstep agent does (the world waits), charging the time."""
        assert step.request is not None
        started = time.perf_counter()
        try:
            proposal = core.run_decision(step.request)
        except Exception:
            log.exception("algorithm %s failed to decide", core.algorithm.name)
            core.abandon_decision()
            return
        core.finish_decision(proposal, step.t, charge_s=time.perf_counter() - started)
        try:
            core.belief_message(step.request)  # as exported: it may touch the algorithm
        except Exception:
            log.exception("algorithm %s failed to export its belief", core.algorithm.name)

    def _handle_pending(self) -> None:
        clock, sensors = self._pending.popleft()
        for robot in range(len(self.drivers)):
            self._handle(robot, clock, sensors)

    # -- the mission ---------------------------------------------------------------------

    def run(self) -> MissionPhase:
        """Handshake, then ticks until the world is judged; returns the final phase."""
        scheduler = self.scheduler
        for robot in range(len(self.drivers)):
            scheduler.join(robot, running=False)
        self._publish_tick("waiting")
        self._handle_pending()
        if not scheduler.handshake_done():
            raise RuntimeError("the agents did not answer tick 0")
        self.phase = "running"
        started = MissionState(phase="running", t=self.world.t)
        for core in self.cores:
            core.on_mission(started)
        while True:
            self._step_world()
            if self.world.phase != "running":
                break
            if not self._pending:
                raise RuntimeError(f"tick {scheduler.tick}: the world waits for nobody")
            self._handle_pending()
        while self._pending:  # the ticks in flight when the world was judged
            self._handle_pending()
        self.phase = self.world.phase
        final = MissionState(phase=self.world.phase, t=self.world.t, who=self.world.who)
        for core in self.cores:
            core.on_mission(final)
        return self.phase


def run_inprocess(
    mission: MissionFile, case: Case, *, robots: int, seed: int, algorithm: str
) -> EngineRun:
    """Run one lockstep mission in this process; the summary and reports as the processes
    write them."""
    began_cpu = cpu_seconds()
    # Built first, so that every BLAS library the algorithms use is loaded when the limit
    # is set: threadpoolctl limits only loaded libraries, and a planner on two BLAS threads
    # rounds differently from the agents' one (a first run in a fresh process differed
    # from the processes in the last bits of its trajectories).
    engine = InProcessMission(mission, case, robots=robots, seed=seed, algorithm=algorithm)
    started = time.monotonic()
    with threadpool_limits(limits=1):
        phase = engine.run()
    wall = time.monotonic() - started
    cpu = cpu_seconds() - began_cpu
    summary = sim_summary(
        engine.world,
        mission,
        case_name=case.name,
        phase=phase,
        reason="",
        ticks=engine.scheduler.tick,
        wall_s=wall,
        tick_timeouts=0,
        cpu_s=cpu,
        dropped={},
    )
    share = cpu / max(1, robots)
    reports = [
        agent_report(core, dropped={}, ended_t=engine.world.t, cpu_s=share) for core in engine.cores
    ]
    return EngineRun(summary, reports)
