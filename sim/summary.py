"""What the simulator reports at the end of a run (``swarm-sim --summary``), whichever
transport drove the world: the judge's outcome, the counts and the trajectories."""

from __future__ import annotations

import math
from collections.abc import Mapping

from sim.world import World
from swarm_agent.config import MissionFile
from swarm_agent.protocol import MissionPhase
from swarm_agent.summary import MissionSummary

TRAJECTORY_PERIOD_S = 0.1


def sim_summary(
    world: World,
    mission: MissionFile,
    *,
    case_name: str,
    phase: MissionPhase,
    reason: str,
    ticks: int,
    wall_s: float,
    tick_timeouts: int,
    cpu_s: float,
    lost_agents: list[int] | None = None,
    dropped: Mapping[str, int],
    running_monotonic: float | None = None,
) -> MissionSummary:
    """The world's summary; trajectories every ``TRAJECTORY_PERIOD_S`` and the last point."""
    stride = max(1, round(TRAJECTORY_PERIOD_S * mission.sim.rate_hz))
    ideal = world.ideal_time_s(mission.agent.nominal_speed_mps)
    return MissionSummary(
        case=case_name,
        phase=phase,
        reason=reason,
        who=world.who,
        mission_time_s=world.t,
        ideal_time_s=ideal if math.isfinite(ideal) else None,
        collisions=world.collisions,
        robots=len(world.robots),
        ticks=ticks,
        sim_wall_time_s=wall_s,
        tick_timeouts=tick_timeouts,
        lost_agents=sorted(lost_agents or []),
        running_monotonic=running_monotonic,
        cpu_s=cpu_s,
        dropped_messages=dict(dropped),
        dropped_total=sum(dropped.values()),
        source=world.source,
        noise=mission.source.noise,
        starts=[[b.start_x, b.start_y] for b in world.robots],
        trajectories=[
            track[::stride] + ([track[-1]] if track else []) for track in world.trajectories
        ],
    )
