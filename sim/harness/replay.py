"""``swarm-mission replay FILE.mcap``: what a recording holds, and its figures redrawn."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

from sim.recording.reader import Recording, read_recording
from swarm_agent.config import load_mission
from swarm_agent.console import LEVELS
from swarm_agent.errors import ConfigError

log = logging.getLogger("swarm_mission")


def add_parsers(commands: Any) -> None:
    replay = commands.add_parser(
        "replay",
        help="summarise a swarm-record recording and redraw its figures",
        description=(
            "Read FILE (an MCAP file from swarm-record or swarm-mission run), decode every "
            "message, print a summary (namespace, duration, messages per topic, the "
            "mission's outcome, robots) and draw DIR/STEM-trajectories.{png,pdf} and "
            "DIR/STEM-belief-rN.{png,pdf} (one robot's posterior mean at a few times)."
        ),
    )
    replay.set_defaults(func=replay_command)
    replay.add_argument("recording", type=Path, metavar="FILE", help="the .mcap file")
    replay.add_argument("--out", type=Path, metavar="DIR", help="figures (default: FILE's dir)")
    replay.add_argument(
        "--source", metavar="X,Y", help="mark the true source (a recording does not hold it)"
    )
    replay.add_argument(
        "--config",
        type=Path,
        help="mission file: its arena, success radius and the source of --case (or of its "
        "only case)",
    )
    replay.add_argument("--case", help="the case of --config whose source to mark")
    replay.add_argument(
        "--robot",
        type=int,
        help="whose belief to draw (default: the finder, else the first robot with beliefs)",
    )
    replay.add_argument(
        "--times",
        metavar="T1,T2,...",
        help="mission times of the belief panels (default: three evenly spaced beliefs)",
    )
    replay.add_argument("--no-figures", action="store_true", help="only print the summary")
    replay.add_argument("--log-level", choices=LEVELS, default="info")


def _floats(option: str, text: str, count: int | None = None) -> list[float]:
    try:
        values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ConfigError(option, f"{text!r} is not a comma-separated list of numbers") from None
    if not values or (count is not None and len(values) != count):
        raise ConfigError(option, f"expected {count or 'some'} numbers, got {text!r}")
    return values


def summary_lines(recording: Recording) -> list[str]:
    final = recording.final
    lines = [
        f"recording: {recording.path}",
        f"namespace: {recording.namespace}",
        f"duration:  {recording.duration_s:.1f} s of wall time, "
        f"{sum(recording.counts.values())} messages on {len(recording.counts)} channels, "
        f"{recording.decoded} decoded",
    ]
    if final is None:
        lines.append("mission:   no mission state recorded")
    else:
        who = f" by robot {final.who}" if final.who is not None else ""
        reason = f" ({final.reason})" if final.reason else ""
        lines.append(f"mission:   {final.phase} at {final.t:.2f} s{who}{reason}")
    robots = recording.robots
    lines.append(f"robots:    {', '.join(map(str, robots)) if robots else 'none'}")
    joins = sum(1 for _, _, kind in recording.liveliness if kind == "put")
    leaves = len(recording.liveliness) - joins
    lines.append(f"liveliness: {joins} joins, {leaves} leaves")
    width = max((len(topic) for topic in recording.counts), default=5)
    lines.append("")
    lines.append(f"{'topic':<{width}}  {'schema':<12}  messages")
    for topic in sorted(recording.counts):
        schema = recording.schemas.get(topic, "")
        lines.append(f"{topic:<{width}}  {schema:<12}  {recording.counts[topic]}")
    return lines


def _default_robot(recording: Recording) -> int | None:
    final = recording.final
    if final is not None and final.who is not None and recording.beliefs.get(final.who):
        return final.who
    with_beliefs = sorted(robot for robot, beliefs in recording.beliefs.items() if beliefs)
    return with_beliefs[0] if with_beliefs else None


def replay_command(args: argparse.Namespace) -> int:
    source: tuple[float, float] | None = None
    arena = None
    radius = 0.2
    if args.config is not None:
        mission = load_mission(args.config)
        arena = mission.arena
        radius = mission.mission.success_radius_m
        if args.case:
            source = mission.case(args.case).source
        elif len(mission.cases) == 1:
            source = mission.cases[0].source
    elif args.case:
        raise ConfigError("--case", "needs --config")
    if args.source:
        x, y = _floats("--source", args.source, 2)
        source = (x, y)
    times = _floats("--times", args.times) if args.times else None
    try:
        recording = read_recording(args.recording)
    except ValueError as error:
        raise ConfigError("recording", str(error)) from None
    for line in summary_lines(recording):
        print(line)
    if args.no_figures:
        return 0
    out = args.out or args.recording.parent
    stem = args.recording.stem
    from sim.recording.figures import (  # noqa: PLC0415 (matplotlib: a second of start-up)
        plot_belief_panels,
        plot_recorded_trajectories,
    )

    written = plot_recorded_trajectories(
        recording, out / f"{stem}-trajectories", source=source, arena=arena,
        success_radius_m=radius,
    )  # fmt: skip
    robot = args.robot if args.robot is not None else _default_robot(recording)
    if robot is None:
        log.warning("no belief messages in the recording: no belief figure")
    elif not recording.beliefs.get(robot):
        raise ConfigError("--robot", f"the recording has no belief of robot {robot}")
    else:
        written += plot_belief_panels(
            recording, robot, out / f"{stem}-belief-r{robot}", times=times, source=source
        )
    print()
    for path in written:
        print(f"figure: {path}")
    return 0
