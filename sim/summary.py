"""What the simulator reports at the end of a run (``swarm-sim --summary``), whichever
transport drove the world: the judge's outcome, the counts and the trajectories."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sim.world import World
from swarm_agent.config import MissionFile

TRAJECTORY_PERIOD_S = 0.1


def sim_summary(
    world: World,
    mission: MissionFile,
    *,
    case_name: str,
    phase: str,
    reason: str,
    ticks: int,
    wall_s: float,
    tick_timeouts: int,
    cpu_s: float,
    dropped: Mapping[str, int],
    running_monotonic: float | None = None,
) -> dict[str, Any]:
    """The summary as JSON values; trajectories every ``TRAJECTORY_PERIOD_S`` and the last
    point."""
    stride = max(1, round(TRAJECTORY_PERIOD_S * mission.sim.rate_hz))
    return {
        "case": case_name,
        "phase": phase,
        "reason": reason,
        "who": world.who,
        "mission_time_s": world.t,
        "ideal_time_s": world.ideal_time_s(mission.agent.nominal_speed_mps),
        "collisions": world.collisions,
        "robots": len(world.robots),
        "ticks": ticks,
        "sim_wall_time_s": wall_s,
        "tick_timeouts": tick_timeouts,
        # time.monotonic() when the mission started running (one clock for every process
        # of a host): the harness takes its start-up time from it.
        "running_monotonic": running_monotonic,
        "cpu_s": cpu_s,
        "dropped_messages": dict(dropped),
        "dropped_total": sum(dropped.values()),
        "source": list(world.source),
        "noise": mission.source.noise,
        "starts": [[b.start_x, b.start_y] for b in world.robots],
        "trajectories": [
            [list(p) for p in track[::stride]] + ([list(track[-1])] if track else [])
            for track in world.trajectories
        ],
    }
