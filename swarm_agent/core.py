"""The mission loop of one robot (paper, Algorithm 1), with no I/O.

``AgentCore`` is told what arrives (poses, microphone packets, peers' observations and
plans, the mission state) and asked, once per control period, what to do: the wheel
command, and what to publish. Deciding the next waypoint is split in three calls so that
a runtime can run the algorithm off the control thread: ``begin_decision`` (snapshot),
``run_decision`` (touches only the algorithm), ``finish_decision`` (apply).

Safety is a status here, not an exception: a stale pose, a mission that is not running or
a pending decision all give a zero command.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import msgspec

from swarm_agent.algorithms import registry
from swarm_agent.algorithms.base import Proposal, Samples, SearchAlgorithm, finite_point
from swarm_agent.calibration import AmplitudeCalibration
from swarm_agent.config import AgentSettings, Arena, MissionFile
from swarm_agent.epuck import MAX_WHEEL_SPEED_MPS, wheel_speeds_mps
from swarm_agent.exchange import Gap, PeerExchange
from swarm_agent.geofence import Geofence
from swarm_agent.history import ObsArchive, PlanHistory
from swarm_agent.navigation import Navigator
from swarm_agent.protocol import (
    FINAL_PHASES,
    AgentActivity,
    Belief,
    MicPacket,
    MissionState,
    ObsBatch,
    Plan,
    Pose,
)
from swarm_agent.signal import SignalPipeline

HOLD_AFTER_NULL_MOVE_S = 1.0
DRIVE_MEMORY_S = 0.2
"""How long a wheel speed stays in the samples heard after it: the smoothing window
(3 packets at 50 Hz), the command's way to the wheels (2 ticks) and a margin."""
MAX_WAIT_S = 10.0


class StepOutput(NamedTuple):
    """What the runtime should do after one control step."""

    v: float
    omega: float
    activity: AgentActivity
    obs: ObsBatch | None = None
    plan: Plan | None = None
    wants_decision: bool = False


@dataclass
class DecisionRequest:
    """A snapshot handed to the algorithm, possibly on another thread."""

    position: tuple[float, float]
    t: float
    own: Samples | None
    peer_samples: list[tuple[int, Samples]]
    peer_plans: list[tuple[int, tuple[float, float] | None]]
    forgotten: list[int]
    export_belief: bool = False


class AgentStats(msgspec.Struct, kw_only=True):
    """Counters an agent reports at exit (``swarm_agent.report.AgentReport`` adds the rest)."""

    decisions: int = 0
    decision_times_s: list[float] = []  # each decision's wall time, in order
    samples: int = 0
    peer_samples: int = 0
    obs_batches_sent: int = 0
    stale_pose_stops: int = 0
    geofence_steps: int = 0
    yield_steps: int = 0
    obs_gaps: int = 0
    waypoint_timeouts: int = 0
    barrier_timeouts: int = 0
    queued_ticks: int = 0
    gaps_filled: int = 0
    gaps_requested: int = 0
    tail_gaps: int = 0  # batches a peer's plan named that had not arrived
    restored_samples: int = 0
    stale_peers_forgotten: int = 0
    supervisor_stops: int = 0
    supervisor_lost: int = 0  # times the judge's token left (a dead judge, or a partition)
    # wall seconds from such a leave to the token's return: how long the robot stood for it
    # (a Zenoh mesh may report a leave and the return within milliseconds when a link to
    # another peer closes)
    supervisor_absent_s: float = 0.0
    # (robot, clock time, why) whenever a peer's plan stopped counting: it left, or hung.
    peers_forgotten: list[tuple[int, float, str]] = []


def _wait_s(proposal: Proposal) -> float:
    """How long to stay after a "stay" proposal: its own wait if it is a sane number."""
    wait = proposal.wait_s
    try:
        wait_s = float(wait) if wait is not None else HOLD_AFTER_NULL_MOVE_S
    except (TypeError, ValueError):
        return HOLD_AFTER_NULL_MOVE_S
    if not math.isfinite(wait_s) or wait_s < 0.0:
        return HOLD_AFTER_NULL_MOVE_S
    return min(wait_s, MAX_WAIT_S)


class AgentCore:
    """One robot's mission logic: sense, filter, navigate, share, decide."""

    def __init__(
        self,
        robot_id: int,
        settings: AgentSettings,
        arena: Arena,
        algorithm: SearchAlgorithm,
        calibration: AmplitudeCalibration,
        *,
        barriers: bool = False,
    ) -> None:
        self.robot_id = robot_id
        self.settings = settings
        self.arena = arena
        self.algorithm = algorithm
        self.navigator = Navigator(settings, robot_id)
        self.fence = Geofence.around(arena)
        self.pipeline = SignalPipeline(settings.signal, calibration)
        self.stats = AgentStats()

        self.phase: str = "waiting"
        self.pose: Pose | None = None
        self.pose_received_at = -math.inf
        self.waypoint: tuple[float, float] | None = None
        self.expected_source: tuple[float, float] | None = None
        self.hold_until = -math.inf
        self.deciding = False
        # Clock reading at mission time 0. A simulated clock starts at 0 with the mission;
        # the wall clock (the lab) learns it from the supervisor's first "running" state.
        self.mission_start = 0.0
        self.abort_reason = ""

        self._waypoint_deadline = math.inf
        self._last_sample_t = -math.inf
        self._last_mic_t = -math.inf
        self._sample_period = 1.0 / settings.sample_rate_hz
        # t, x, y, spl and drive of the samples not yet sent
        self._batch: tuple[list[float], ...] = ([], [], [], [], [])
        self._drive = 0.0  # the wheels' recent speed (0..1 of the limit), for each sample
        self._drive_at = -math.inf  # when ``_drive`` was set
        self._drove_at = -math.inf  # the last step the wheels turned
        self._unsent_own: list[Samples] = []
        self._obs_seq = 0
        self._last_flush = -math.inf
        self._plan_seq = 0
        self._last_plan = -math.inf
        self._plan_period = 1.0 / settings.plan_rate_hz
        self._belief_seq = 0
        self._last_belief = -math.inf
        self._activity: AgentActivity = "waiting"
        self.peers = PeerExchange(
            robot_id, self.stats, barriers=barriers, uses_peer_data=algorithm.uses_peer_data
        )
        self.plan_history = PlanHistory()
        # Whether the mission's supervisor (simulator or lab supervisor) is there; the
        # runtime says when it is not. With ``mission_timeout_s`` (the lab), a mission
        # state must also have been heard that recently for the robot to move.
        self.supervisor_present = True
        self.mission_timeout_s: float | None = None
        self._mission_heard_at = -math.inf

    # -- events ----------------------------------------------------------------------

    @property
    def running(self) -> bool:
        return self.phase == "running"

    @property
    def finished(self) -> bool:
        return self.phase in FINAL_PHASES

    def on_mission(self, state: MissionState, now: float | None = None) -> None:
        """Follow the supervisor; with ``now`` (a wall clock), also learn the start time."""
        if self.finished:
            return
        if now is not None and state.phase == "running" and not self.running:
            self.mission_start = now - state.t
        if now is not None:
            self._mission_heard_at = now
        self.phase = state.phase

    def on_supervisor(self, present: bool) -> None:
        """The supervisor's presence: while it is gone, nobody judges the mission, so the
        robot stands still (the runtime aborts if it does not come back)."""
        self.supervisor_present = present

    def abort(self, reason: str) -> None:
        """End the mission locally (the supervisor is gone for good)."""
        if not self.finished:
            self.phase = "aborted"
            self.abort_reason = reason

    def on_pose(self, pose: Pose, now: float) -> None:
        if self.pose is not None and pose.t <= self.pose.t:
            return  # only a newer pose is news: a repeated one must not look fresh
        self.pose = pose
        self.pose_received_at = now

    def on_mic(self, packet: MicPacket, now: float) -> None:
        if packet.t <= self._last_mic_t:
            return  # a repeated packet must not weigh twice in the filters
        self._last_mic_t = packet.t
        spl = self.pipeline.process(packet.amplitudes)
        if spl is None or not self.running or not self._pose_fresh(now):
            return
        if now - self._last_sample_t < self._sample_period * 0.999:
            return
        assert self.pose is not None
        self._last_sample_t = now
        drive = self._drive if now - self._drove_at <= DRIVE_MEMORY_S else 0.0
        t, x, y, level, drives = self._batch
        t.append(now)
        x.append(self.pose.x)
        y.append(self.pose.y)
        level.append(spl)
        drives.append(drive)
        self.stats.samples += 1

    @property
    def archive(self) -> ObsArchive:
        """Every batch held, own and peers': what this agent answers history queries with."""
        return self.peers.archive

    @property
    def barriers(self) -> bool:
        return self.peers.barriers

    def on_peer_obs(self, batch: ObsBatch) -> None:
        """A batch from the swarm: a peer's, or one of this robot's own from before a restart."""
        if not batch.t:
            return
        if batch.robot == self.robot_id:
            self._restore_own(batch)
        else:
            self.peers.on_obs(batch)

    def on_peer_plan(self, plan: Plan, now: float) -> None:
        if plan.robot != self.robot_id:
            self.peers.on_plan(plan, now)

    def on_peer_joined(self, robot: int) -> None:
        """A peer is (back) in the mission: count it in barriers again."""
        self.peers.on_peer_joined(robot)

    def on_peer_left(self, robot: int, now: float | None = None) -> None:
        if robot != self.robot_id:
            self.peers.on_peer_left(robot, now)

    def missing_for(self, sent: Sequence[tuple[int, int, int]]) -> int:
        return self.peers.missing_for(sent)

    def missing_ranges(self, sent: Sequence[tuple[int, int, int]]) -> list[Gap]:
        return self.peers.missing_ranges(sent)

    def take_gaps(self) -> list[Gap]:
        return self.peers.take_gaps()

    def release(self, sent: Sequence[tuple[int, int, int]], now: float) -> None:
        self.peers.release(sent, now)

    def release_all(self, now: float) -> None:
        self.peers.release_all(now)

    @property
    def obs_sent(self) -> int:
        return self._obs_seq

    @property
    def plans_sent(self) -> int:
        return self._plan_seq

    def _restore_own(self, batch: ObsBatch) -> None:
        """One of this robot's own batches from before a restart, from the swarm's history.

        Its samples go to the algorithm as own data, and the sequence numbers carry on
        after it: peers would take a reused number for a duplicate.
        """
        if not self.archive.add(batch):
            return  # one of ours: sent by this very process
        self._unsent_own.append(Samples.from_obs(batch))
        self._obs_seq = max(self._obs_seq, batch.seq + 1)
        self.stats.restored_samples += len(batch.t)

    # -- control ---------------------------------------------------------------------

    def _supervised(self, now: float) -> bool:
        if not self.supervisor_present:
            return False
        timeout = self.mission_timeout_s
        return timeout is None or now - self._mission_heard_at <= timeout

    def _pose_fresh(self, now: float) -> bool:
        return self.pose is not None and now - self.pose_received_at <= self.settings.pose_timeout_s

    def step(self, now: float, dt: float) -> StepOutput:
        """One control period: the wheel command and what to publish now."""
        v, omega, wants_decision = 0.0, 0.0, False
        if self.running:
            self.peers.forget_stale(now)
        if not self.running:
            activity: AgentActivity = "stopped" if self.finished else "waiting"
        elif not self._supervised(now):
            activity = "stopped"
            self.stats.supervisor_stops += 1
        elif not self._pose_fresh(now):
            activity = "stopped"
            self.stats.stale_pose_stops += 1
        elif self.deciding:
            activity = "planning"
        elif now < self.hold_until:
            activity = "holding"
        else:
            assert self.pose is not None
            arrived = self.waypoint is None
            if not arrived and now > self._waypoint_deadline:
                self.stats.waypoint_timeouts += 1
                arrived = True
            if not arrived:
                near = self.peers.neighbours(now)
                nav = self.navigator.command(
                    self.pose.x, self.pose.y, self.pose.yaw, self.waypoint, dt, near
                )
                v, omega, arrived = nav.v, nav.omega, nav.arrived
                activity = "yielding" if nav.yielding else "driving"
                # The navigator heads for clamped waypoints; this is for a robot pushed
                # or slipped out of the arena, and is enforced again in the bridge.
                fenced = self.fence.limit(self.pose.x, self.pose.y, self.pose.yaw, v, omega)
                if fenced.limited:
                    v, omega = fenced.v, fenced.omega
                    self.stats.geofence_steps += 1
                if nav.yielding:
                    self.stats.yield_steps += 1
            if arrived:
                v, omega = 0.0, 0.0
                self.waypoint = None
                activity = "planning"
                wants_decision = True
        self._activity = activity
        self._note_drive(now, v, omega)
        obs = self._flush(now, force=wants_decision)
        plan = self._maybe_plan(now, force=wants_decision)
        return StepOutput(v, omega, activity, obs, plan, wants_decision)

    def _note_drive(self, now: float, v: float, omega: float) -> None:
        """Remember how fast the wheels turn: the samples heard in the next
        ``DRIVE_MEMORY_S`` carry the fastest speed of that time."""
        left, right = wheel_speeds_mps(v, omega)
        fraction = min(max(abs(left), abs(right)) / MAX_WHEEL_SPEED_MPS, 1.0)
        if fraction <= 0.0:
            return
        if fraction >= self._drive or now - self._drive_at > DRIVE_MEMORY_S:
            self._drive, self._drive_at = fraction, now
        self._drove_at = now

    def _flush(self, now: float, *, force: bool) -> ObsBatch | None:
        if not self._batch[0] or (not force and now - self._last_flush < self.settings.obs_flush_s):
            return None
        t, x, y, spl, drive = self._batch
        batch = ObsBatch(
            robot=self.robot_id, seq=self._obs_seq, stamp=now, t=t, x=x, y=y, spl=spl, drive=drive
        )
        self._unsent_own.append(Samples.from_obs(batch))
        self.archive.add(batch)
        self._batch = ([], [], [], [], [])
        self._obs_seq += 1
        self._last_flush = now
        self.stats.obs_batches_sent += 1
        return batch

    def _maybe_plan(self, now: float, *, force: bool) -> Plan | None:
        if not self.running and not self.finished:
            return None  # peers may not be listening yet; the first plan comes with the start
        if self.pose is None or (not force and now - self._last_plan < self._plan_period):
            return None
        plan = Plan(
            robot=self.robot_id,
            seq=self._plan_seq + 1,
            t=now,
            x=self.pose.x,
            y=self.pose.y,
            yaw=self.pose.yaw,
            waypoint=self.waypoint,
            activity=self._activity,
            algorithm=self.algorithm.name,
            expected_source=self.expected_source,
            samples=self.archive.samples,
            obs_sent=self._obs_seq,
        )
        self._last_plan = now
        self._plan_seq += 1
        self.plan_history.add(plan)
        return plan

    # -- deciding --------------------------------------------------------------------

    def begin_decision(self, now: float) -> DecisionRequest | None:
        """Snapshot what the algorithm needs; None when no decision is possible now."""
        if self.deciding or self.pose is None or not self.running:
            return None
        own = Samples.concatenate(self._unsent_own) if self._unsent_own else None
        samples, plans, forgotten = self.peers.take_inbox()
        request = DecisionRequest(
            position=(self.pose.x, self.pose.y),
            t=now - self.mission_start,
            own=own,
            peer_samples=samples,
            peer_plans=plans,
            forgotten=forgotten,
            export_belief=self._belief_due(now),
        )
        self._unsent_own = []
        self.deciding = True
        return request

    def _belief_due(self, now: float) -> bool:
        period = self.settings.belief_period_s
        if period <= 0 or now - self._last_belief < period:
            return False
        self._last_belief = now
        return True

    def belief_message(self, request: DecisionRequest) -> Belief | None:
        """The algorithm's belief as a message, if the request asked for one and the
        algorithm has a belief. Touches only the algorithm: call it where ``run_decision``
        ran, right after it."""
        if not request.export_belief:
            return None
        size = self.settings.belief_grid
        found = self.algorithm.belief_map(size, size)
        if found is None:
            return None
        self._belief_seq += 1
        arena = self.arena
        return Belief(
            robot=self.robot_id,
            seq=self._belief_seq,
            t=request.t,
            x_min=arena.x_min,
            x_max=arena.x_max,
            y_min=arena.y_min,
            y_max=arena.y_max,
            nx=size,
            ny=size,
            mean_db=[float(v) for v in found.mean_db.ravel()],
            std_db=[float(v) for v in found.std_db.ravel()],
            expected_source=finite_point(found.expected_source),
            samples=int(found.samples),
            algorithm=self.algorithm.name,
        )

    def run_decision(self, request: DecisionRequest) -> Proposal:
        """Tell the algorithm everything new, then ask it. Safe off the control thread."""
        algorithm = self.algorithm
        if request.own is not None:
            algorithm.tell(self.robot_id, request.own)
        for robot, samples in request.peer_samples:
            algorithm.tell(robot, samples)
        for robot in request.forgotten:
            algorithm.forget(robot)
        for robot, waypoint in request.peer_plans:
            algorithm.tell_plan(robot, waypoint)
        return algorithm.ask(request.position, request.t)

    def finish_decision(
        self, proposal: Proposal, now: float, *, charge_s: float, wall_s: float | None = None
    ) -> None:
        """Adopt a proposal. ``charge_s`` holds the robot still for the planning time spent;
        ``wall_s`` is the time the decision took (default ``charge_s``), for the report."""
        self.deciding = False
        self.stats.decisions += 1
        self.stats.decision_times_s.append(charge_s if wall_s is None else wall_s)
        self.hold_until = now + charge_s * self.settings.planning_time_charge
        margin = self.settings.arena_margin_m
        try:
            x, y = (float(v) for v in proposal.waypoint)
        except (TypeError, ValueError):
            x, y = math.nan, math.nan
        if not (math.isfinite(x) and math.isfinite(y)):
            x, y = self.pose.x if self.pose else 0.0, self.pose.y if self.pose else 0.0
        waypoint = self.arena.clamp(x, y, margin)
        self.expected_source = finite_point(proposal.expected_source)
        if self.pose is not None:
            distance = math.hypot(waypoint[0] - self.pose.x, waypoint[1] - self.pose.y)
        else:
            distance = 0.0
        if distance <= self.settings.waypoint_tolerance_m:
            self.waypoint = None
            self.hold_until = max(self.hold_until, now + _wait_s(proposal))
            return
        self.waypoint = waypoint
        self._waypoint_deadline = now + 2.0 * distance / self.settings.nominal_speed_mps + 5.0
        self._last_plan = -math.inf

    def abandon_decision(self) -> None:
        """The algorithm failed; try again on the next step."""
        self.deciding = False
        self.hold_until = -math.inf


def build_core(
    robot_id: int,
    mission: MissionFile,
    algorithm_name: str,
    seed: int,
    *,
    simulated_clock: bool = True,
    robots: int | None = None,
) -> AgentCore:
    """The core of robot ``robot_id`` as ``swarm-agent`` builds it from a mission file:
    its calibration, its seeded algorithm; barriers with a simulated clock."""
    settings = mission.agent
    calibration = AmplitudeCalibration.from_settings(settings.calibration, robot_id)
    algorithm = registry.create_for_mission(algorithm_name, mission, robot_id, seed, robots=robots)
    return AgentCore(
        robot_id, settings, mission.arena, algorithm, calibration, barriers=simulated_clock
    )
