"""The bridge on Zenoh: frames from the supervised reader become ``Pose`` and ``Tracking``.

Every good frame of a mapped body is published at once on ``robot/ID/pose`` (a
``fast_publisher``: a full queue drops a pose rather than delay the next one), stamped
with the wall time at which the frame arrived. ``robot/ID/tracking`` carries every
change of tracking state and a report per body each second. Loss is also checked on a
timer, since frames can stop altogether (a dead link) or keep coming without a body.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import zenoh

from bridges.mocap.faults import FaultFilter
from bridges.mocap.reader import ReaderSupervisor
from bridges.mocap.tracking import PoseUpdate, Tracker, TrackingUpdate
from swarm_agent.protocol import Keys, encode
from swarm_agent.transport import fast_publisher, opened_session

log = logging.getLogger("mocap")

TICK_S = 0.05  # loss detection and reports run at least this often
RATE_REPORT_AFTER_S = 2.0


class MocapNode:
    """One bridge process: a reader supervisor, a tracker and the publishers."""

    def __init__(
        self,
        keys: Keys,
        bodies: dict[str, int],
        supervisor: ReaderSupervisor,
        *,
        lost_after_s: float,
        faults: FaultFilter | None = None,
    ) -> None:
        self.keys = keys
        self.bodies = bodies
        self.names = {robot: name for name, robot in bodies.items()}
        self.supervisor = supervisor
        self.lost_after_s = lost_after_s
        self.faults = faults or FaultFilter([])
        self.stop = threading.Event()
        self.poses_sent = 0
        self._rate_start: float | None = None
        self._rate_frames = 0
        self._rate_logged = False

    def run(self, conf: zenoh.Config) -> int:
        """Publish until ``stop`` is set; raises ``FatalReaderError`` if retrying is futile."""
        with opened_session(conf) as session:
            poses = {robot: fast_publisher(session, self.keys.pose(robot)) for robot in self.names}
            tracking = {
                robot: session.declare_publisher(self.keys.tracking(robot)) for robot in self.names
            }
            tracker = Tracker(self.bodies, now=time.monotonic(), lost_after_s=self.lost_after_s)
            token = session.liveliness().declare_token(self.keys.bridge("mocap"))
            mapping = ", ".join(f"{name}={robot}" for name, robot in self.bodies.items())
            log.info(
                "mocap bridge up: %s, namespace %r, bodies %s",
                self.supervisor.where,
                self.keys.namespace,
                mapping,
            )
            try:
                while not self.stop.is_set():
                    for frame in self.supervisor.poll(TICK_S):
                        now = time.monotonic()
                        self._count_rate(now)
                        bodies = self.faults.apply(frame.bodies, now)
                        updates = tracker.on_frame(bodies, now=now, wall=frame.wall)
                        self._publish(updates, poses, tracking)
                    self._publish(
                        tracker.on_tick(now=time.monotonic(), wall=time.time()), poses, tracking
                    )
            finally:
                token.undeclare()
                self.supervisor.close()
        log.info("mocap bridge stopped after %d poses", self.poses_sent)
        return 0

    def _publish(
        self,
        updates: list[PoseUpdate] | list[TrackingUpdate] | list[PoseUpdate | TrackingUpdate],
        poses: dict[int, Any],
        tracking: dict[int, Any],
    ) -> None:
        for update in updates:
            if isinstance(update, PoseUpdate):
                poses[update.robot].put(encode(update.pose))
                self.poses_sent += 1
                continue
            tracking[update.robot].put(encode(update.tracking))
            if update.change:
                state = update.tracking
                name = f"robot {update.robot} ({state.body})"
                if state.tracked:
                    log.info("%s: tracked", name)
                else:
                    log.warning("%s: lost: %s", name, state.reason)

    def _count_rate(self, now: float) -> None:
        """Log the frame rate once, a few seconds in: the first thing to check in the lab."""
        if self._rate_logged:
            return
        if self._rate_start is None:
            self._rate_start = now
        self._rate_frames += 1
        elapsed = now - self._rate_start
        if elapsed >= RATE_REPORT_AFTER_S:
            self._rate_logged = True
            log.info("%s: %.1f frames/s", self.supervisor.where, (self._rate_frames - 1) / elapsed)
