"""The supervisor on Zenoh: waits for the swarm, starts the mission, judges, ends it.

It publishes ``mission`` twice a second while it runs (the e-puck bridge stops every
robot when that goes quiet for ``lab.epuck.mission_timeout_s``), and judges from the
poses the motion-capture bridge (or ``swarm-fake-epuck``) publishes.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from bridges.supervisor.judge import MissionJudge
from swarm_agent.protocol import (
    FINAL_PHASES,
    Cmd,
    DropCounter,
    EdgeDecoder,
    Keys,
    MissionState,
    Pose,
    encode,
)
from swarm_agent.summary import MissionSummary, write_summary
from swarm_agent.transport import (
    LeaveCheck,
    liveliness_handler,
    opened_session,
    payload_handler,
)

log = logging.getLogger("supervisor")

STATE_PERIOD_S = 0.5
# A bridge gone this long (not a link being replaced) ends the mission: see _supervise.
BRIDGE_GRACE_S = 1.0
POSE_FRESH_S = 0.5
FINAL_REPEATS = 3


class Supervisor:
    """Supervises one mission of the robots in ``judge.robots``."""

    def __init__(
        self,
        judge: MissionJudge,
        keys: Keys,
        *,
        wait_for_agents_s: float = 120.0,
        nominal_speed_mps: float = 0.12,
        summary_path: Path | None = None,
        case_name: str = "",
    ) -> None:
        self.judge = judge
        self.keys = keys
        self.wait_for_agents_s = wait_for_agents_s
        self.nominal_speed_mps = nominal_speed_mps
        self.summary_path = summary_path
        self.case_name = case_name
        self.drops = DropCounter(log)
        self.stop = threading.Event()
        self._lock = threading.Lock()
        self._alive: set[int] = set()
        self._peers_seen: dict[int, int] = {}
        self._pose_at: dict[int, float] = {}
        self._publisher: Any = None
        self._bridges: set[str] = set()
        self._bridges_gone: dict[str, float] = {}

    # -- callbacks -------------------------------------------------------------------------

    def _robot(self, key: str) -> int | None:
        robot = self.keys.robot_id_of(key)
        return robot if robot in self.judge.robots else None

    def _on_pose(self, key: str, pose: Pose) -> None:
        robot = self._robot(key)
        if robot is None:
            return
        now = time.monotonic()
        with self._lock:
            self._pose_at[robot] = now
            self.judge.on_pose(robot, pose.x, pose.y, now)

    def _on_cmd(self, key: str, cmd: Cmd) -> None:
        robot = self._robot(key)
        if robot is not None:
            with self._lock:
                self._peers_seen[robot] = cmd.peers

    def _on_join(self, key: str) -> None:
        robot = self._robot(key)
        if robot is not None:
            with self._lock:
                self._alive.add(robot)
            log.info("agent %d is up", robot)

    def _on_leave(self, key: str) -> None:
        robot = self._robot(key)
        if robot is not None:
            with self._lock:
                self._alive.discard(robot)
            log.warning("agent %d left", robot)

    def _on_bridge(self, key: str) -> None:
        name = key.rsplit("/", 1)[-1]
        with self._lock:
            self._bridges.add(name)
            self._bridges_gone.pop(name, None)
        log.info("the %s bridge is up", name)

    def _on_bridge_gone(self, key: str) -> None:
        name = key.rsplit("/", 1)[-1]
        with self._lock:
            self._bridges.discard(name)
            self._bridges_gone.setdefault(name, time.monotonic())
        log.warning("the %s bridge left", name)

    def _lost_bridge(self, now: float) -> str:
        """Why the mission cannot go on without a bridge ("" when it can)."""
        for name, since in sorted(self._bridges_gone.items()):
            if now - since >= BRIDGE_GRACE_S:
                what = "nobody can drive the robots" if name == "epuck" else "no poses"
                return f"the {name} bridge left: {what}"
        return ""

    # -- the mission ---------------------------------------------------------------------------

    def _missing(self, now: float) -> str:
        """Why the mission cannot start yet ("" when it can)."""
        robots = self.judge.robots
        absent = sorted(set(robots) - self._alive)
        if absent:
            return f"agents {absent} are not up"
        untracked = [r for r in robots if now - self._pose_at.get(r, -1e9) > POSE_FRESH_S]
        if untracked:
            return f"no pose of robots {untracked} (is the mocap bridge running?)"
        alone = [r for r in robots if self._peers_seen.get(r, -1) < len(robots) - 1]
        if alone:
            return f"agents {alone} do not see all their peers yet"
        return ""

    def _publish(self, now: float) -> None:
        judge = self.judge
        state = MissionState(
            phase=judge.phase, t=judge.mission_time(now), who=judge.who, reason=judge.reason
        )
        self._publisher.put(encode(state))

    def _wait_for_swarm(self) -> bool:
        deadline = time.monotonic() + self.wait_for_agents_s
        last_reason = ""
        while not self.stop.wait(STATE_PERIOD_S):
            now = time.monotonic()
            with self._lock:
                reason = self._missing(now)
                if not reason:
                    self.judge.start(now)
                    return True
                self._publish(now)
            if reason != last_reason:
                log.info("waiting: %s", reason)
                last_reason = reason
            if now > deadline:
                with self._lock:
                    self.judge.abort(now, reason)
                log.error("aborting: %s", reason)
                return False
        return False

    def _supervise(self) -> None:
        while True:
            now = time.monotonic()
            with self._lock:
                self.judge.check_time(now)
                if self.stop.is_set():
                    self.judge.abort(now, "stopped by the operator")
                if self.judge.phase == "running" and not self._alive:
                    self.judge.abort(now, "every agent left")
                lost = self._lost_bridge(now)
                if self.judge.phase == "running" and lost:
                    self.judge.abort(now, lost)
                self._publish(now)
                if self.judge.phase in FINAL_PHASES:
                    return
            self.stop.wait(STATE_PERIOD_S)

    def run(self, conf: zenoh.Config) -> int:
        keys = self.keys
        with opened_session(conf) as session:
            self._publisher = session.declare_publisher(
                keys.mission, congestion_control=zenoh.CongestionControl.BLOCK
            )
            subscribers = [
                session.declare_subscriber(
                    keys.pose("*"),
                    payload_handler(EdgeDecoder(Pose, self.drops).handler(self._on_pose)),
                ),
                session.declare_subscriber(
                    keys.cmd("*"),
                    payload_handler(EdgeDecoder(Cmd, self.drops).handler(self._on_cmd)),
                ),
            ]
            leave_check = LeaveCheck(session, self._on_join)
            alive = session.liveliness().declare_subscriber(
                keys.alive("*"),
                liveliness_handler(self._on_join, self._on_leave, after_leave=leave_check),
                history=True,
            )
            bridges = session.liveliness().declare_subscriber(
                keys.bridge("*"),
                liveliness_handler(self._on_bridge, self._on_bridge_gone),
                history=True,
            )
            # Agents stop their robots and give up when this token goes (a dead supervisor).
            token = session.liveliness().declare_token(keys.supervisor)
            log.info(
                "supervising robots %s on %s: source (%.2f, %.2f), radius %g m, limit %g s",
                self.judge.robots,
                keys.prefix,
                *self.judge.source,
                self.judge.success_radius_m,
                self.judge.time_limit_s,
            )
            if self._wait_for_swarm():
                log.info("mission running")
                self._supervise()
            elif self.judge.phase == "waiting":
                self.judge.abort(time.monotonic(), "stopped before the start")
            now = time.monotonic()
            for _ in range(FINAL_REPEATS):
                with self._lock:
                    self._publish(now)
                time.sleep(0.05)
            judge = self.judge
            log.info(
                "mission %s after %.2f s%s (%s)",
                judge.phase,
                judge.mission_time(now),
                f", robot {judge.who}" if judge.who is not None else "",
                judge.reason,
            )
            leave_check.stop.set()
            for subscriber in [*subscribers, alive, bridges]:
                subscriber.undeclare()
            token.undeclare()
        self._write_summary()
        return 0

    def summary(self) -> MissionSummary:
        judge = self.judge
        now = time.monotonic()
        ideal = judge.ideal_time_s(self.nominal_speed_mps)
        return MissionSummary(
            case=self.case_name,
            phase=judge.phase,
            reason=judge.reason,
            who=judge.who,
            mission_time_s=judge.mission_time(now),
            ideal_time_s=ideal if math.isfinite(ideal) else None,
            collisions=judge.collisions,
            robots=len(judge.robots),
            source=judge.source,
            noise="real",
            dropped_messages=dict(self.drops.counts),
            dropped_total=self.drops.total,
            starts=[list(judge.starts.get(r, ())) for r in judge.robots],
            trajectories=[judge.tracks.get(r, []) for r in judge.robots],
        )

    def _write_summary(self) -> None:
        if self.summary_path is not None:
            write_summary(self.summary_path, self.summary())
