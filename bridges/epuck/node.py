"""``swarm-epuck-bridge``'s Zenoh side: robot links in, the lab's key expressions out.

Inputs: ``robot/ID/cmd`` (the agent's twist), the agent's liveliness token
``robot/ID/alive``, ``mission`` and, with a geofence, ``robot/ID/pose`` (from the mocap
bridge). Outputs per robot: ``mic`` (the raw packet, the key
the agent reads from ``swarm-sim`` too), ``wheels`` (what was actually sent, and why),
``battery``, ``proximity`` and ``link``. The links do the talking; this only routes.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import zenoh

from bridges.epuck.guard import WheelDecision
from bridges.epuck.link import RobotLink
from bridges.epuck.protocol import Sensors
from swarm_agent.config import EpuckBridgeSettings, LabRobot
from swarm_agent.geofence import Geofence
from swarm_agent.protocol import (
    Battery,
    Cmd,
    DropCounter,
    EdgeDecoder,
    Keys,
    LinkPhase,
    LinkState,
    MicPacket,
    MissionState,
    Pose,
    Proximity,
    Wheels,
    encode,
)
from swarm_agent.transport import (
    LeaveCheck,
    fast_publisher,
    liveliness_handler,
    opened_session,
    payload_handler,
)

log = logging.getLogger("epuck_bridge")

LINK_REPORT_S = 1.0
STOP_JOIN_S = 3.0


class EpuckBridge:
    """All robots of one bridge process; ``fence`` None bridges without a geofence."""

    def __init__(
        self,
        robots: list[LabRobot],
        keys: Keys,
        settings: EpuckBridgeSettings,
        *,
        fence: Geofence | None = None,
    ) -> None:
        self.keys = keys
        self.settings = settings
        self.fence = fence
        self.drops = DropCounter(log)
        self.stop = threading.Event()
        self.links = {
            robot.id: RobotLink(robot.id, robot.host, robot.port, settings, self, fence=fence)
            for robot in robots
        }
        self._pubs: dict[tuple[int, str], Any] = {}
        self._last_battery: dict[int, float] = {}
        self._link_state: dict[int, tuple[LinkPhase, str]] = {}

    # -- link events (robot threads) ----------------------------------------------------------

    def on_link(self, robot: int, state: LinkPhase, reason: str) -> None:
        if self._link_state.get(robot) == (state, reason):
            return
        self._link_state[robot] = (state, reason)
        self._publish_link(robot)

    def _publish_link(self, robot: int) -> None:
        state, reason = self._link_state.get(robot, ("connecting", ""))
        link = self.links[robot]
        message = LinkState(
            t=time.time(),
            state=state,
            address=link.address,
            connects=link.connects,
            bad_packets=link.bad_packets,
            reason=reason,
        )
        self._put(robot, "link", message)

    def on_wheels(self, robot: int, decision: WheelDecision, packet: int) -> None:
        wheels = Wheels(
            t=time.time(),
            left=decision.left,
            right=decision.right,
            reason=decision.reason,
            packet=packet,
            pose_t=decision.pose_t,
        )
        self._put(robot, "wheels", wheels)

    def on_sensors(self, robot: int, sensors: Sensors) -> None:
        now = time.time()
        self._put(robot, "mic", MicPacket(t=now, amplitudes=sensors.microphones))
        self._put(
            robot,
            "proximity",
            Proximity(t=now, values=list(sensors.proximity), ambient=list(sensors.ambient)),
        )
        if now - self._last_battery.get(robot, float("-inf")) >= self.settings.battery_period_s:
            self._last_battery[robot] = now
            battery = Battery(t=now, raw=sensors.battery_raw, volts=sensors.battery_volts)
            self._put(robot, "battery", battery)

    def _put(self, robot: int, leaf: str, message: Any) -> None:
        publisher = self._pubs.get((robot, leaf))
        if publisher is not None:
            publisher.put(encode(message))

    # -- Zenoh callbacks --------------------------------------------------------------------------

    def _link_of(self, key: str) -> RobotLink | None:
        robot = self.keys.robot_id_of(key)
        return None if robot is None else self.links.get(robot)

    def _on_cmd(self, key: str, cmd: Cmd) -> None:
        link = self._link_of(key)
        if link is not None:
            link.on_cmd(cmd.v, cmd.omega, pose_t=cmd.pose_t)

    def _on_pose(self, key: str, pose: Pose) -> None:
        link = self._link_of(key)
        if link is not None:
            link.on_pose(pose.x, pose.y, pose.yaw, pose.t)

    def _on_mission(self, _key: str, state: MissionState) -> None:
        for link in self.links.values():
            link.on_mission(state.phase)

    def _on_join(self, key: str) -> None:
        link = self._link_of(key)
        if link is not None:
            log.info("agent %d is up", link.robot)
            link.on_agent(True)

    def _on_leave(self, key: str) -> None:
        link = self._link_of(key)
        if link is not None:
            log.warning("agent %d left: its robot stops", link.robot)
            link.on_agent(False)

    # -- lifecycle ----------------------------------------------------------------------------

    def run(self, conf: zenoh.Config) -> int:
        """Bridge until ``stop`` is set, then zero every robot before closing its link."""
        keys = self.keys
        with opened_session(conf) as session:
            for robot in self.links:
                self._pubs[(robot, "mic")] = fast_publisher(session, keys.mic(robot))
                self._pubs[(robot, "wheels")] = fast_publisher(session, keys.wheels(robot))
                self._pubs[(robot, "proximity")] = fast_publisher(session, keys.proximity(robot))
                self._pubs[(robot, "battery")] = session.declare_publisher(keys.battery(robot))
                self._pubs[(robot, "link")] = session.declare_publisher(keys.link(robot))
            cmd_decoder = EdgeDecoder(Cmd, self.drops)
            mission_decoder = EdgeDecoder(MissionState, self.drops)
            subscribers = [
                session.declare_subscriber(
                    keys.cmd("*"), payload_handler(cmd_decoder.handler(self._on_cmd))
                ),
                session.declare_subscriber(
                    keys.mission, payload_handler(mission_decoder.handler(self._on_mission))
                ),
            ]
            if self.fence is not None:
                pose_decoder = EdgeDecoder(Pose, self.drops)
                subscribers.append(
                    session.declare_subscriber(
                        keys.pose("*"), payload_handler(pose_decoder.handler(self._on_pose))
                    )
                )
            leave_check = LeaveCheck(session, self._on_join)
            alive = session.liveliness().declare_subscriber(
                keys.alive("*"),
                liveliness_handler(self._on_join, self._on_leave, after_leave=leave_check),
                history=True,
            )
            for link in self.links.values():
                link.start()
            token = session.liveliness().declare_token(keys.bridge("epuck"))
            log.info(
                "bridging robots %s on %s at %g Hz",
                ", ".join(f"{r}={link.address}" for r, link in self.links.items()),
                keys.prefix,
                self.settings.poll_hz,
            )
            if self.fence is None:
                log.warning("no geofence: commands are not checked against the arena")
            else:
                fence = self.fence
                log.info(
                    "geofence x %.2f..%.2f, y %.2f..%.2f m; no pose for %g s stops a robot",
                    fence.x_min,
                    fence.x_max,
                    fence.y_min,
                    fence.y_max,
                    self.settings.pose_timeout_s,
                )
            while not self.stop.wait(LINK_REPORT_S):
                for robot in self.links:
                    self._publish_link(robot)
            leave_check.stop.set()
            for link in self.links.values():
                link.stop()
            # One deadline for all: the links stop in parallel, and systemd's
            # TimeoutStopSec (5 s in deploy/) must cover the whole stop.
            deadline = time.monotonic() + STOP_JOIN_S
            unfinished = [
                r
                for r, link in self.links.items()
                if not link.join(max(0.0, deadline - time.monotonic()))
            ]
            for subscriber in [*subscribers, alive]:
                subscriber.undeclare()
            token.undeclare()
        unconfirmed = [r for r, link in self.links.items() if not link.stopped_cleanly]
        if unfinished or unconfirmed:
            log.error("robots %s: stop not confirmed", sorted(set(unfinished + unconfirmed)))
            return 1
        log.info("every robot stopped; %d malformed messages dropped", self.drops.total)
        return 0
