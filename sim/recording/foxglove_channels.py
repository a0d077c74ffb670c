"""Foxglove's well-known schemas, derived from a mission's raw messages (sans-IO).

Foxglove's 3D panel draws only its own schemas, so next to the raw channels a recording
holds, made from the same messages with ``foxglove-sdk``'s types (protobuf):

=====================  ===========================  =====================================
topic                  schema                       from
=====================  ===========================  =====================================
``/tf``                ``foxglove.FrameTransform``  every ``pose``: ``world`` -> ``robot_N``
``/robot/N/pose``      ``foxglove.PoseInFrame``     every ``pose`` of robot N
``/robot/N/belief``    ``foxglove.Grid``            every ``belief`` (``mean_db``, ``std_db``)
``/scene/arena``       ``foxglove.SceneUpdate``     the mission (arena, source, success
                                                    circle), once; else the first belief's
                                                    bounds as the arena
``/scene/robots``      ``foxglove.SceneUpdate``     each robot's first ``pose``: its body
``/scene/plans``       ``foxglove.SceneUpdate``     every ``plan``: each robot's waypoint
=====================  ===========================  =====================================

Every message is stamped with the recorder's log time (the raw channels' time axis), so
transforms and entities line up in Foxglove's playback; mission time stays in the raw
messages. Each scene update holds every entity of its topic, so the latest one (all a
panel reads after a seek) is complete.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import foxglove.messages as fm
import numpy as np
from foxglove import Schema

from sim.recording.schemas import leaf_of, robot_of
from swarm_agent.config import ResolvedMission
from swarm_agent.protocol import Belief, Message, Plan, Pose

WORLD = "world"
TF_TOPIC = "/tf"
ARENA_TOPIC = "/scene/arena"
ROBOTS_TOPIC = "/scene/robots"
PLANS_TOPIC = "/scene/plans"
ROBOT_DIAMETER_M = 0.075  # an e-puck2
ROBOT_HEIGHT_M = 0.05
LINE_M = 0.01
CIRCLE_POINTS = 72
# One colour per robot id (matplotlib's tab10), RGB in 0..1.
PALETTE = (
    (0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
    (0.58, 0.4, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5),
    (0.74, 0.74, 0.13), (0.09, 0.75, 0.81),
)  # fmt: skip

Bounds = tuple[float, float, float, float]  # x_min, x_max, y_min, y_max
# One Foxglove message: (topic, schema, protobuf bytes).
FoxgloveMessage = tuple[str, Schema, bytes]


@dataclass(frozen=True)
class Scene:
    """What a recording cannot learn from the messages: the world of the mission."""

    arena: Bounds | None = None
    source: tuple[float, float] | None = None
    success_radius_m: float = 0.2

    @classmethod
    def of(cls, resolved: ResolvedMission) -> Scene:
        arena = resolved.mission.arena
        return cls(
            arena=(arena.x_min, arena.x_max, arena.y_min, arena.y_max),
            source=(resolved.case.source[0], resolved.case.source[1]),
            success_radius_m=resolved.mission.mission.success_radius_m,
        )


@dataclass
class FoxgloveChannels:
    """Raw message in, the Foxglove messages it makes out; keeps what scenes need."""

    scene: Scene = field(default_factory=Scene)
    _arena_sent: bool = False
    _robots: list[int] = field(default_factory=list)
    _plans: dict[int, Plan] = field(default_factory=dict)

    def convert(self, key: str, log_time_ns: int, message: Message) -> list[FoxgloveMessage]:
        stamp = _timestamp(log_time_ns)
        out: list[FoxgloveMessage] = []
        if not self._arena_sent and (self.scene.arena or self.scene.source):
            out.append(self._arena(stamp, self.scene.arena))
        robot = robot_of(key)
        if robot is None:
            return out
        leaf = leaf_of(key)
        if leaf == "pose" and isinstance(message, Pose):
            out += _pose(robot, stamp, message)
            if robot not in self._robots:
                self._robots.append(robot)
                out.append(self._bodies(stamp))
        elif leaf == "plan" and isinstance(message, Plan) and message.robot == robot:
            self._plans[robot] = message
            out.append(self._waypoints(stamp, robot))
        elif leaf == "belief" and isinstance(message, Belief) and message.robot == robot:
            if not self._arena_sent:
                bounds = (message.x_min, message.x_max, message.y_min, message.y_max)
                out.append(self._arena(stamp, bounds))
            out.append(_message(f"/robot/{robot}/belief", _grid(stamp, message)))
        return out

    def _arena(self, stamp: fm.Timestamp, bounds: Bounds | None) -> FoxgloveMessage:
        """The arena's edge (grey), the source (red) and its success circle."""
        self._arena_sent = True
        entities = []
        if bounds is not None:
            x0, x1, y0, y1 = bounds
            corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
            entities.append(_entity(stamp, "arena", lines=[_loop(corners, (0.6, 0.6, 0.6))]))
        source = self.scene.source
        if source is not None:
            sx, sy = source
            r = self.scene.success_radius_m
            circle = [
                (sx + r * math.cos(a), sy + r * math.sin(a))
                for a in np.linspace(0.0, 2 * math.pi, CIRCLE_POINTS, endpoint=False)
            ]
            red = (0.84, 0.15, 0.16)
            sphere = fm.SpherePrimitive(
                pose=_pose_of(sx, sy, 0.025), size=fm.Vector3(x=0.05, y=0.05, z=0.05),
                color=_color(red),
            )  # fmt: skip
            entities.append(_entity(stamp, "source", spheres=[sphere]))
            entities.append(_entity(stamp, "success-circle", lines=[_loop(circle, red)]))
        return _message(ARENA_TOPIC, fm.SceneUpdate(entities=entities))

    def _bodies(self, stamp: fm.Timestamp) -> FoxgloveMessage:
        """Each robot's body, locked to its frame ``robot_N`` (moved by ``/tf``)."""
        entities = []
        for robot in self._robots:
            rgb = _rgb(robot)
            body = fm.CylinderPrimitive(
                pose=_pose_of(0.0, 0.0, ROBOT_HEIGHT_M / 2),
                size=fm.Vector3(x=ROBOT_DIAMETER_M, y=ROBOT_DIAMETER_M, z=ROBOT_HEIGHT_M),
                bottom_scale=1.0, top_scale=1.0, color=_color(rgb),
            )  # fmt: skip
            heading = fm.ArrowPrimitive(
                pose=_pose_of(0.0, 0.0, ROBOT_HEIGHT_M + 0.005), shaft_length=0.04,
                shaft_diameter=0.008, head_length=0.02, head_diameter=0.02,
                color=_color((1.0, 1.0, 1.0)),
            )  # fmt: skip
            label = fm.TextPrimitive(
                pose=_pose_of(0.0, 0.0, ROBOT_HEIGHT_M + 0.06), billboard=True,
                font_size=14.0, scale_invariant=True, color=_color(rgb), text=str(robot),
            )  # fmt: skip
            entity = fm.SceneEntity(
                timestamp=stamp, frame_id=f"robot_{robot}", id=f"robot/{robot}",
                frame_locked=True, cylinders=[body], arrows=[heading], texts=[label],
            )  # fmt: skip
            entities.append(entity)
        return _message(ROBOTS_TOPIC, fm.SceneUpdate(entities=entities))

    def _waypoints(self, stamp: fm.Timestamp, changed: int) -> FoxgloveMessage:
        """Each robot's waypoint (a sphere) and the leg to it from where it planned."""
        entities = []
        deletions = []
        for robot, plan in sorted(self._plans.items()):
            if plan.waypoint is None:
                if robot == changed:
                    deletions.append(fm.SceneEntityDeletion(timestamp=stamp, id=f"plan/{robot}"))
                continue
            wx, wy = plan.waypoint
            rgb = _rgb(robot)
            leg = fm.LinePrimitive(
                type=fm.LinePrimitiveLineType.LineStrip, thickness=LINE_M / 2,
                points=[fm.Point3(x=plan.x, y=plan.y, z=0.0), fm.Point3(x=wx, y=wy, z=0.0)],
                color=_color(rgb, 0.8),
            )  # fmt: skip
            marker = fm.SpherePrimitive(
                pose=_pose_of(wx, wy, 0.0), size=fm.Vector3(x=0.03, y=0.03, z=0.03),
                color=_color(rgb, 0.8),
            )  # fmt: skip
            entities.append(_entity(stamp, f"plan/{robot}", lines=[leg], spheres=[marker]))
        return _message(PLANS_TOPIC, fm.SceneUpdate(deletions=deletions, entities=entities))


def _pose(robot: int, stamp: fm.Timestamp, pose: Pose) -> list[FoxgloveMessage]:
    position = fm.Vector3(x=pose.x, y=pose.y, z=0.0)
    rotation = _yaw(pose.yaw)
    transform = fm.FrameTransform(
        timestamp=stamp, parent_frame_id=WORLD, child_frame_id=f"robot_{robot}",
        translation=position, rotation=rotation,
    )  # fmt: skip
    in_frame = fm.PoseInFrame(
        timestamp=stamp, frame_id=WORLD, pose=fm.Pose(position=position, orientation=rotation)
    )
    return [_message(TF_TOPIC, transform), _message(f"/robot/{robot}/pose", in_frame)]


def _grid(stamp: fm.Timestamp, belief: Belief) -> fm.Grid:
    """The belief's grid points as the centres of cells, ``mean_db`` and ``std_db`` as
    little-endian float32 per cell, rows along y (the belief's own order)."""
    dx = (belief.x_max - belief.x_min) / (belief.nx - 1)
    dy = (belief.y_max - belief.y_min) / (belief.ny - 1)
    cells = np.column_stack([belief.mean_db, belief.std_db]).astype("<f4")
    float32 = fm.PackedElementFieldNumericType.Float32
    return fm.Grid(
        timestamp=stamp,
        frame_id=WORLD,
        pose=_pose_of(belief.x_min - dx / 2, belief.y_min - dy / 2, 0.0),
        column_count=belief.nx,
        cell_size=fm.Vector2(x=dx, y=dy),
        row_stride=8 * belief.nx,
        cell_stride=8,
        fields=[
            fm.PackedElementField(name="mean_db", offset=0, type=float32),
            fm.PackedElementField(name="std_db", offset=4, type=float32),
        ],
        data=cells.tobytes(),
    )


WellKnown = fm.FrameTransform | fm.PoseInFrame | fm.Grid | fm.SceneUpdate
_SCHEMAS: dict[type, Schema] = {}


def _message(topic: str, message: WellKnown) -> FoxgloveMessage:
    schema = _SCHEMAS.get(type(message))
    if schema is None:
        schema = _SCHEMAS[type(message)] = message.get_schema()
    return topic, schema, message.encode()


def _timestamp(log_time_ns: int) -> fm.Timestamp:
    return fm.Timestamp(log_time_ns // 1_000_000_000, log_time_ns % 1_000_000_000)


def _yaw(yaw: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _pose_of(x: float, y: float, z: float) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=fm.Quaternion(w=1.0))


def _rgb(robot: int) -> tuple[float, float, float]:
    return PALETTE[robot % len(PALETTE)]


def _color(rgb: tuple[float, float, float], alpha: float = 1.0) -> fm.Color:
    return fm.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=alpha)


def _loop(points: list[tuple[float, float]], rgb: tuple[float, float, float]) -> fm.LinePrimitive:
    return fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineLoop, thickness=LINE_M,
        points=[fm.Point3(x=x, y=y, z=0.0) for x, y in points], color=_color(rgb),
    )  # fmt: skip


def _entity(
    stamp: fm.Timestamp,
    entity_id: str,
    *,
    lines: list[fm.LinePrimitive] | None = None,
    spheres: list[fm.SpherePrimitive] | None = None,
) -> fm.SceneEntity:
    return fm.SceneEntity(
        timestamp=stamp, frame_id=WORLD, id=entity_id, lines=lines, spheres=spheres
    )
