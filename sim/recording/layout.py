"""The Foxglove layout of docs/foxglove-layout.json, built with foxglove-sdk's layout types.

``python -m sim.recording.layout > docs/foxglove-layout.json`` writes it again (a unit test
checks the file is what this makes). The layout names topics only, never a namespace, so
it opens every recording (``docs/recordings.md`` says what each panel shows).
"""

from __future__ import annotations

import json
import sys

import foxglove.layouts as fl

from sim.recording.foxglove_channels import (
    ARENA_TOPIC,
    PALETTE,
    PLANS_TOPIC,
    ROBOTS_TOPIC,
    WORLD,
)
from swarm_agent.protocol import KEY_ROOT

ROBOTS = 4  # the paper's team; a larger one gets its robots 4.. added in Foxglove
MISSION_TOPIC = f"/{KEY_ROOT}/mission"
BELIEF_SHOWN = 0  # the robot whose belief map the 3D panel shows (one at a time reads best)


def raw_topic(robot: int, leaf: str) -> str:
    return f"/{KEY_ROOT}/robot/{robot}/{leaf}"


def _hex(robot: int) -> str:
    return "#" + "".join(f"{round(c * 255):02x}" for c in PALETTE[robot % len(PALETTE)])


def scene_panel(robots: int) -> fl.ThreeDeePanel:
    """The arena from above in the world frame: robots, waypoints, source, one belief."""
    topics: dict[str, fl.BaseRendererTopicSettings] = {
        ARENA_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
        ROBOTS_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
        PLANS_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
    }
    for robot in range(robots):
        topics[f"/robot/{robot}/belief"] = fl.BaseRendererGridTopicSettings(
            visible=robot == BELIEF_SHOWN, color_mode="colormap", color_field="mean_db",
            color_map="turbo", explicit_alpha=0.7, draw_behind=True, frame_locked=True,
        )  # fmt: skip
        topics[f"/robot/{robot}/pose"] = fl.BaseRendererPoseTopicSettings(visible=False)
    config = fl.ThreeDeeConfig(
        follow_tf=WORLD,
        fixed_frame=WORLD,
        follow_mode="follow-none",
        camera_state=fl.ThreeDeeCameraState(
            perspective=False, distance=3.2, target=(0.0, 0.0, 0.0), phi=0.0, theta_offset=0.0
        ),
        scene=fl.BaseRendererSceneSettings(
            transforms=fl.BaseRendererTransforms(show_label=False, axis_size=0.05)
        ),
        topics=topics,
    )
    return fl.ThreeDeePanel(title="arena", config=config)


def spl_panel(robots: int) -> fl.PlotPanel:
    """Each robot's filtered sound level over mission time, sample by sample."""
    series = [
        fl.PlotSeries(
            value=f"{raw_topic(robot, 'obs')}.spl[:]",
            x_value_path=f"{raw_topic(robot, 'obs')}.t[:]",
            label=f"robot {robot}",
            color=_hex(robot),
            show_line=False,
        )
        for robot in range(robots)
    ]
    config = fl.PlotConfig(
        paths=series, x_axis_val="custom", x_axis_label="mission time (s)",
        y_axis_label="SPL (dB)", show_legend=True,
    )  # fmt: skip
    return fl.PlotPanel(title="sound level (obs.spl)", config=config)


def states_panel(robots: int) -> fl.StateTransitionsPanel:
    """The mission phase, and what each agent is doing (its plans' activity)."""
    series = [fl.StateTransitionsSeries(value=f"{MISSION_TOPIC}.phase", label="mission")]
    series += [
        fl.StateTransitionsSeries(
            value=f"{raw_topic(robot, 'plan')}.activity", label=f"robot {robot}"
        )
        for robot in range(robots)
    ]
    return fl.StateTransitionsPanel(
        title="mission phase", config=fl.StateTransitionsConfig(paths=series, show_points=True)
    )


def build_layout(robots: int = ROBOTS) -> fl.Layout:
    """The 3D panel on the left, the sound levels and the states on the right."""
    right = fl.SplitContainer(
        direction="column",
        items=[fl.SplitItem(content=spl_panel(robots)), fl.SplitItem(content=states_panel(robots))],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=3, content=scene_panel(robots)),
                fl.SplitItem(proportion=2, content=right),
            ],
        )
    )


def layout_json(robots: int = ROBOTS) -> str:
    """The layout as the indented JSON of the docs file (the SDK writes it on one line)."""
    return json.dumps(json.loads(build_layout(robots).to_json()), indent=2) + "\n"


def layout_topics(document: object) -> set[str]:
    """Every topic a layout names: topic settings' keys and the topics of message paths."""
    found: set[str] = set()
    if isinstance(document, dict):
        for key, value in document.items():
            if key == "topics" and isinstance(value, dict):
                found.update(value)
            if key in ("value", "xValuePath") and isinstance(value, str):
                found.add(value.split(".", 1)[0])
            found |= layout_topics(value)
    elif isinstance(document, list):
        for item in document:
            found |= layout_topics(item)
    return found


if __name__ == "__main__":
    sys.stdout.write(layout_json())
