"""What the judge of a mission reports at its end: the contract between ``swarm-sim`` or
``swarm-supervisor`` (which write it, ``--summary FILE``), the in-process engine (which
returns it) and ``swarm-mission`` (which reads it into a results row and a plot).

Typed, so that a reader gets fields, not ``.get()`` guesses, and a file that is not a
summary is recognised as such (``read_summary`` gives None, never a half-read outcome).
"""

from __future__ import annotations

from pathlib import Path

import msgspec

from swarm_agent.protocol import MissionPhase

Track = list[tuple[float, float, float]]  # (t, x, y), mission seconds and metres


class MissionSummary(msgspec.Struct, kw_only=True, frozen=True):
    """A mission's outcome and counts. Fields only a simulator has default to empty."""

    case: str
    phase: MissionPhase
    reason: str = ""
    who: int | None = None
    mission_time_s: float
    ideal_time_s: float | None = None
    collisions: int = 0
    robots: int
    source: tuple[float, float]
    noise: str
    starts: list[list[float]]
    trajectories: list[Track]
    dropped_messages: dict[str, int] = {}
    dropped_total: int = 0
    ticks: int = 0
    sim_wall_time_s: float = 0.0
    tick_timeouts: int = 0
    # Agents the world went on without while it ran (left, or did not answer in time).
    lost_agents: list[int] = []
    cpu_s: float = 0.0
    # time.monotonic() when the mission started running (one clock for every process of
    # a host): the harness takes its start-up time from it.
    running_monotonic: float | None = None


class AgentTotals(msgspec.Struct, kw_only=True, frozen=True):
    """What the harness reads of an agent's report (``swarm-agent --stats``), which holds
    more (``swarm_agent.report.agent_report``)."""

    decisions: int = 0
    samples: int = 0
    dropped_total: int = 0


def encode_summary(summary: MissionSummary) -> bytes:
    return msgspec.json.encode(summary) + b"\n"


def write_summary(path: Path, summary: MissionSummary) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(encode_summary(summary))


def read_summary(path: Path) -> MissionSummary | None:
    """The summary in ``path``; None if there is none or it is not one."""
    try:
        return msgspec.json.decode(path.read_bytes(), type=MissionSummary)
    except (OSError, msgspec.DecodeError, msgspec.ValidationError):
        return None


def read_totals(path: Path) -> AgentTotals | None:
    try:
        return msgspec.json.decode(path.read_bytes(), type=AgentTotals)
    except (OSError, msgspec.DecodeError, msgspec.ValidationError):
        return None
