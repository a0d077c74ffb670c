"""The motor watchdog of one robot: which wheel speeds are safe to send right now.

Sans-IO: the bridge feeds it commands, agent liveliness and mission states with the
time they arrived (its own monotonic clock: clocks of other hosts are never compared),
and asks it for the wheel speeds before every packet. Anything short of "a live agent
sent a fresh command while the mission runs" gives zero, and the reason says which
guard tripped. With a geofence, the command is also cut by the fence at the robot's
latest pose, and a robot without a fresh pose stops: the fence cannot be checked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import get_args

from swarm_agent.epuck import twist_to_steps
from swarm_agent.geofence import Geofence
from swarm_agent.protocol import WheelReason


@dataclass(frozen=True)
class WheelDecision:
    left: int
    right: int
    reason: WheelReason
    pose_t: float = -1.0

    @property
    def moving(self) -> bool:
        return self.left != 0 or self.right != 0

    @property
    def commanded(self) -> bool:
        """The agent's command drives the wheels (perhaps cut by the geofence)."""
        return self.reason in ("cmd", "geofence")


STOPPED: dict[WheelReason, WheelDecision] = {
    reason: WheelDecision(0, 0, reason)
    for reason in get_args(WheelReason)
    if reason not in ("cmd", "geofence")  # the two that may drive
}


class MotorGuard:
    """Zero unless the agent is alive, its last command is fresh and the mission runs.

    ``cmd_timeout_s`` bounds how long a command stays valid (the agent sends one per
    control period, 50 Hz by default); ``mission_timeout_s`` bounds how long a mission
    state does (the supervisor repeats it twice a second), so a dead supervisor stops
    the robots too. With a ``fence``, ``pose_timeout_s`` bounds how long a pose does
    (the mocap bridge stops publishing a body it lost), and the command is fenced at it.
    """

    def __init__(
        self,
        *,
        cmd_timeout_s: float = 0.5,
        mission_timeout_s: float = 2.0,
        fence: Geofence | None = None,
        pose_timeout_s: float = 0.25,
    ) -> None:
        self.cmd_timeout_s = cmd_timeout_s
        self.mission_timeout_s = mission_timeout_s
        self.fence = fence
        self.pose_timeout_s = pose_timeout_s
        self._cmd: tuple[float, float, float] | None = None
        self._cmd_at = float("-inf")
        self._pose: tuple[float, float, float, float] | None = None
        self._pose_at = float("-inf")
        self._alive = False
        self._phase: str | None = None
        self._phase_at = float("-inf")
        self._shutdown = False

    def on_cmd(self, v: float, omega: float, now: float, *, pose_t: float = -1.0) -> None:
        self._cmd = (v, omega, pose_t)
        self._cmd_at = now

    def on_pose(self, x: float, y: float, yaw: float, t: float, now: float) -> None:
        """The robot's tracked pose; only a newer one (by its stamp ``t``) is fresh."""
        if self._pose is not None and t <= self._pose[3]:
            return  # a mocap bridge stuck on its last frame must not look fresh
        self._pose = (x, y, yaw, t)
        self._pose_at = now

    def on_agent(self, alive: bool) -> None:
        self._alive = alive
        if not alive:
            self._cmd = None  # a returning agent must send a new command first

    def on_mission(self, phase: str, now: float) -> None:
        self._phase = phase
        self._phase_at = now

    def shutdown(self) -> None:
        """From now on every decision is zero: the bridge is going down."""
        self._shutdown = True

    def decide(self, now: float) -> WheelDecision:
        if self._shutdown:
            return STOPPED["shutdown"]
        if not self._alive:
            return STOPPED["agent-gone"]
        if self._phase is None or now - self._phase_at > self.mission_timeout_s:
            return STOPPED["no-mission"]
        if self._phase != "running":
            return STOPPED["mission-not-running"]
        if self._cmd is None or now - self._cmd_at > self.cmd_timeout_s:
            return STOPPED["no-cmd"]
        v, omega, pose_t = self._cmd
        reason: WheelReason = "cmd"
        if self.fence is not None:
            if self._pose is None or now - self._pose_at > self.pose_timeout_s:
                return STOPPED["no-pose"]
            x, y, yaw, _ = self._pose
            fenced = self.fence.limit(x, y, yaw, v, omega)
            v, omega = fenced.v, fenced.omega
            reason = "geofence" if fenced.limited else "cmd"
        left, right = twist_to_steps(v, omega)
        return WheelDecision(left, right, reason, pose_t)

    def next_change(self, now: float) -> float | None:
        """When ``decide`` will next change by itself (a timeout expiring), if ever."""
        if self._shutdown or not self._alive or self._phase != "running":
            return None
        deadlines = [self._phase_at + self.mission_timeout_s]
        if self._cmd is not None:
            deadlines.append(self._cmd_at + self.cmd_timeout_s)
        if self.fence is not None and self._pose is not None:
            deadlines.append(self._pose_at + self.pose_timeout_s)
        upcoming = [d for d in deadlines if d >= now]
        return min(upcoming) if upcoming else None
