"""Waypoint following for one differential-drive robot, with collision negotiation.

Sans-IO: the caller passes the latest pose, the waypoint, the time step and what peers last
said about themselves, and gets a body twist back. The rules (DESIGN section 5):

- Turn towards the waypoint with a heading PID; drive only when roughly facing it
  (|bearing error| <= 60 degrees), slower when close; stop within the tolerance.
- A peer closer than the safe distance and in front (within +-75 degrees of the heading) is
  negotiated: if both robots are moving, the lower id yields (stands still).
- Yielding has a limit (``yield_patience_s``): a peer of higher id may be unable to pass
  because its own waypoint lies behind us, and both would wait forever. Once the patience
  is used up the lower id steers too, until no moving peer of higher id is in front.
- The higher id, or anyone facing a peer that stands still, steers around it at half speed:
  it turns away from the side of its course the peer is on and follows the tangent of a
  circle around the peer (bending outwards when close) until the peer no longer lies
  within +-75 degrees of the way to the waypoint. Checking the way to the waypoint as well
  as the heading is what keeps a robot from dithering in front of a parked peer: turning
  away moves the peer out of the heading cone, turning back brings it in again, and the
  robot would never make progress. A peer beyond the waypoint is not in the way.
- Never drive forward into a body whose centre is closer than one body diameter plus 1 cm
  and ahead of the axle (any forward motion would bring it closer); the robot turns away
  from it instead.
- The twist is finally scaled to the wheels' firmware limit (``epuck.clamp_twist``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from swarm_agent.config import AgentSettings, PidGains
from swarm_agent.epuck import BODY_DIAMETER_M, clamp_twist

TURN_IN_PLACE_RAD = math.radians(60.0)
"""Beyond this bearing error the robot turns in place instead of driving."""

FRONT_HALF_ANGLE_RAD = math.radians(75.0)
"""A peer within this angle of the heading is 'in front' for negotiation."""

CONTACT_DISTANCE_M = BODY_DIAMETER_M + 0.03  # margin for peers positions up to 0.2 s old
"""Centre distance below which driving forward towards a body is forbidden."""

STEER_SPEED_FACTOR = 0.5
"""Forward speed is scaled by this while steering around a peer."""

STEER_OUTWARD_RAD = math.radians(30.0)
"""How far beyond the tangent the steering course bends away at contact distance."""

YIELD_PATIENCE_S = 5.0
"""After yielding this long without the way clearing, steer around instead."""


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class Pid:
    """A PID controller with output limit and anti-windup.

    Anti-windup is by conditional integration: while the output is saturated and the error
    would push it further into saturation the integral is frozen; the integral term alone is
    also kept within the limit. The derivative acts on the error and is zero on the first
    update after ``reset`` (no derivative kick). ``angular=True`` wraps the error difference
    into [-pi, pi) so a bearing error crossing +-pi does not look like a huge jump.
    A non-positive ``dt`` gives a proportional-plus-integral output without changing state.
    """

    def __init__(self, gains: PidGains, limit: float | None = None, *, angular: bool = False):
        if limit is not None and limit <= 0:
            raise ValueError("limit must be positive")
        self.gains = gains
        self.limit = limit
        self.angular = angular
        self._integral = 0.0
        self._previous: float | None = None

    def reset(self) -> None:
        """Forget the integral and the previous error."""
        self._integral = 0.0
        self._previous = None

    def _clip(self, value: float) -> float:
        limit = self.limit
        if limit is None:
            return value
        return -limit if value < -limit else (limit if value > limit else value)

    def update(self, error: float, dt: float) -> float:
        """The control output for ``error`` after ``dt`` seconds, within +-limit."""
        kp, ki, kd = self.gains.kp, self.gains.ki, self.gains.kd
        proportional = kp * error
        if not (dt > 0.0 and math.isfinite(dt)):
            return self._clip(proportional + ki * self._integral)
        derivative = 0.0
        if self._previous is not None and kd != 0.0:
            delta = error - self._previous
            if self.angular:
                delta = wrap_angle(delta)
            derivative = kd * delta / dt
        self._previous = error
        if ki != 0.0:
            candidate = self._integral + error * dt
            if self.limit is not None:
                bound = self.limit / ki
                candidate = min(max(candidate, -bound), bound)
            unclipped = proportional + ki * candidate + derivative
            saturated = self.limit is not None and abs(unclipped) > self.limit
            if not (saturated and unclipped * error > 0.0):
                self._integral = candidate
        return self._clip(proportional + ki * self._integral + derivative)


class Neighbour(NamedTuple):
    """What a peer last said about itself: its id, centre position and whether it moves."""

    robot: int
    x: float
    y: float
    moving: bool


class NavCommand(NamedTuple):
    """A body twist (m/s, rad/s) and why: ``arrived`` at the waypoint, ``yielding`` to a peer."""

    v: float
    omega: float
    arrived: bool
    yielding: bool


STOP = NavCommand(v=0.0, omega=0.0, arrived=False, yielding=False)


class _Seen(NamedTuple):
    """A peer relative to us: centre distance, bearing from our heading, from our course."""

    distance: float
    direction: float
    bearing: float
    off_course: float


class Navigator:
    """Turns (pose, waypoint, peers) into a twist for robot ``robot_id``; one per robot."""

    def __init__(
        self,
        settings: AgentSettings,
        robot_id: int,
        *,
        yield_patience_s: float = YIELD_PATIENCE_S,
    ) -> None:
        self.settings = settings
        self.robot_id = robot_id
        self.yield_patience_s = yield_patience_s
        self.heading = Pid(settings.heading, settings.max_omega_rps, angular=True)
        self.speed = Pid(settings.speed, settings.nominal_speed_mps)
        self._waypoint: tuple[float, float] | None = None
        self._steering = False
        self._yielded_s = 0.0
        self._reach = max(settings.safe_distance_m, CONTACT_DISTANCE_M)

    def reset(self) -> None:
        """Forget the controllers' state (e.g. after a pose timeout)."""
        self.heading.reset()
        self.speed.reset()
        self._yielded_s = 0.0

    def command(  # noqa: PLR0917 - the public signature mirrors the control loop's data
        self,
        x: float,
        y: float,
        yaw: float,
        waypoint: tuple[float, float] | None,
        dt: float,
        neighbours: Sequence[Neighbour] = (),
    ) -> NavCommand:
        """The twist for this control step. No waypoint gives a zero command.

        Promises: ``v >= 0``; ``|omega| <= max_omega_rps``; both wheels within the firmware
        limit; ``arrived`` (with a zero twist) within ``waypoint_tolerance_m``; ``yielding``
        (with a zero twist) while giving way to a moving peer of higher id.
        """
        if waypoint != self._waypoint:
            self._waypoint = waypoint
            self.reset()
        if waypoint is None:
            return STOP
        settings = self.settings
        dx, dy = waypoint[0] - x, waypoint[1] - y
        distance = math.hypot(dx, dy)
        if distance <= settings.waypoint_tolerance_m:
            return NavCommand(v=0.0, omega=0.0, arrived=True, yielding=False)

        course = math.atan2(dy, dx)
        # Only peers within reach of any rule below can change the command; the rest are
        # dropped before their bearings are worked out (16 robots: 15 peers every step).
        seen: list[_Seen] = []
        if neighbours:
            reach, me = self._reach, self.robot_id
            neighbours = [
                peer
                for peer in neighbours
                if peer.robot != me and math.hypot(peer.x - x, peer.y - y) < reach
            ]
            seen = [self._see(peer, x, y, yaw, course) for peer in neighbours]
        # Most steps have no peer within reach: the rules are not even asked then.
        if neighbours and self._must_yield(neighbours, seen):
            if self._yielded_s < self.yield_patience_s:
                self._yielded_s += max(dt, 0.0)
                return NavCommand(v=0.0, omega=0.0, arrived=False, yielding=True)
        else:
            self._yielded_s = 0.0

        obstacle = self._in_the_way(neighbours, seen, distance) if neighbours else None
        if (obstacle is not None) != self._steering:
            self._steering = obstacle is not None
            self.heading.reset()
        target = course if obstacle is None else self._around(obstacle)
        error = wrap_angle(target - yaw)
        omega = self.heading.update(error, dt)
        cruise = min(max(self.speed.update(distance, dt), 0.0), settings.nominal_speed_mps)
        if obstacle is not None:
            v = STEER_SPEED_FACTOR * cruise * max(math.cos(error), 0.0)
        elif abs(error) > TURN_IN_PLACE_RAD:
            v = 0.0
        else:
            v = cruise * math.cos(error)

        block = self._blocking(neighbours, seen) if neighbours else None
        if block is not None:
            v = 0.0
            omega = self._turn_away(omega, block)
        v, omega = clamp_twist(v, omega)
        return NavCommand(v=v, omega=omega, arrived=False, yielding=False)

    def _turn_away(self, omega: float, body: _Seen) -> float:
        """At least half the turn rate away from ``body`` (right if it is on the left)."""
        side = -1.0 if body.bearing >= 0.0 else 1.0
        rate = abs(omega) if omega * side > 0.0 else 0.0
        return side * max(rate, 0.5 * self.settings.max_omega_rps)

    def _see(self, peer: Neighbour, x: float, y: float, yaw: float, course: float) -> _Seen:
        px, py = peer.x - x, peer.y - y
        direction = math.atan2(py, px)
        return _Seen(
            distance=math.hypot(px, py),
            direction=direction,
            bearing=wrap_angle(direction - yaw),
            off_course=wrap_angle(direction - course),
        )

    def _is_peer(self, peer: Neighbour) -> bool:
        return peer.robot != self.robot_id

    def _must_yield(self, neighbours: Sequence[Neighbour], seen: Sequence[_Seen]) -> bool:
        """A moving peer of higher id is close and in front."""
        safe = self.settings.safe_distance_m
        return any(
            self._is_peer(peer)
            and peer.moving
            and self.robot_id < peer.robot
            and rel.distance < safe
            and abs(rel.bearing) <= FRONT_HALF_ANGLE_RAD
            for peer, rel in zip(neighbours, seen, strict=True)
        )

    def _in_the_way(
        self, neighbours: Sequence[Neighbour], seen: Sequence[_Seen], to_waypoint: float
    ) -> _Seen | None:
        """The nearest close peer in front or on our course, nearer than the waypoint.

        Peers we would yield to count too: we only get here once patience has run out.
        """
        safe = self.settings.safe_distance_m
        nearest: _Seen | None = None
        for peer, rel in zip(neighbours, seen, strict=True):
            if not self._is_peer(peer) or rel.distance >= safe or rel.distance >= to_waypoint:
                continue
            ahead = abs(rel.bearing) <= FRONT_HALF_ANGLE_RAD
            on_course = abs(rel.off_course) <= FRONT_HALF_ANGLE_RAD
            if (ahead or on_course) and (nearest is None or rel.distance < nearest.distance):
                nearest = rel
        return nearest

    def _around(self, obstacle: _Seen) -> float:
        """Heading that passes ``obstacle`` on the far side from its side of our course.

        A peer left of the course (or dead on it) is passed on the right, so two robots
        meeting head-on both keep right and part. The heading is the tangent of a circle
        around the peer, bent outwards the closer it is, so contact is never approached.
        """
        side = 1.0 if obstacle.off_course >= 0.0 else -1.0
        safe = max(self.settings.safe_distance_m, CONTACT_DISTANCE_M + 1e-6)
        urgency = (safe - obstacle.distance) / (safe - CONTACT_DISTANCE_M)
        urgency = min(max(urgency, 0.0), 1.0)
        return obstacle.direction - side * (math.pi / 2 + STEER_OUTWARD_RAD * urgency)

    def _blocking(self, neighbours: Sequence[Neighbour], seen: Sequence[_Seen]) -> _Seen | None:
        """The nearest body so close ahead that any forward motion would approach it."""
        nearest: _Seen | None = None
        for peer, rel in zip(neighbours, seen, strict=True):
            touching = rel.distance < CONTACT_DISTANCE_M and abs(rel.bearing) < math.pi / 2
            nearer = nearest is None or rel.distance < nearest.distance
            if self._is_peer(peer) and touching and nearer:
                nearest = rel
        return nearest
