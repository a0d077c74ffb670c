"""Judges a real mission from tracked poses: running, found, timeout or aborted.

Sans-IO: poses and times come in, phase changes come out. In simulation ``sim.world``
judges with the true poses; in the lab the motion-capture poses are the truth, so the
rule (any robot within the success radius of the source, or the time limit) is the
same and only the inputs differ.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from swarm_agent import judge
from swarm_agent.protocol import MissionPhase

TRACK_PERIOD_S = 0.1


@dataclass
class MissionJudge:
    """One mission's outcome; times are seconds on the supervisor's own clock."""

    robots: list[int]
    source: tuple[float, float]
    success_radius_m: float = 0.2
    time_limit_s: float = 300.0
    phase: MissionPhase = "waiting"
    reason: str = ""
    who: int | None = None
    started_at: float | None = None
    ended_at: float | None = None
    collisions: int = 0
    starts: dict[int, tuple[float, float]] = field(default_factory=dict)
    tracks: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)
    _latest: dict[int, tuple[float, float]] = field(default_factory=dict)
    _overlapping: set[tuple[int, int]] = field(default_factory=set)

    def mission_time(self, now: float) -> float:
        if self.started_at is None:
            return 0.0
        return (self.ended_at if self.ended_at is not None else now) - self.started_at

    def start(self, now: float) -> None:
        self.phase = "running"
        self.started_at = now
        self.starts = dict(self._latest)

    def on_pose(self, robot: int, x: float, y: float, now: float) -> None:
        if robot not in self.robots:
            return
        self._latest[robot] = (x, y)
        if self.phase != "running":
            return
        t = self.mission_time(now)
        track = self.tracks.setdefault(robot, [])
        if not track or t - track[-1][0] >= TRACK_PERIOD_S:
            track.append((t, x, y))
        self._count_collisions()
        if judge.finder([(robot, x, y)], self.source, self.success_radius_m) is not None:
            self._end("found", now, f"robot {robot} within {self.success_radius_m:g} m")
            self.who = robot

    def check_time(self, now: float) -> None:
        if self.phase == "running" and judge.timed_out(self.mission_time(now), self.time_limit_s):
            self._end("timeout", now, f"time limit {self.time_limit_s:g} s")

    def abort(self, now: float, reason: str) -> None:
        if self.phase in ("waiting", "running"):
            self._end("aborted", now, reason)

    def _end(self, phase: MissionPhase, now: float, reason: str) -> None:
        self.phase = phase
        self.reason = reason
        self.ended_at = now if self.started_at is not None else None

    def _count_collisions(self) -> None:
        overlapping = judge.overlapping_pairs((r, x, y) for r, (x, y) in self._latest.items())
        self.collisions += len(overlapping - self._overlapping)
        self._overlapping = overlapping

    def ideal_time_s(self, nominal_speed: float) -> float:
        """Time the nearest robot needs to drive straight into the success radius."""
        return judge.ideal_time_s(self.starts, self.source, self.success_radius_m, nominal_speed)
