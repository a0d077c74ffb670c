"""What an agent reports at exit (``swarm-agent --stats``), whichever transport drove it."""

from __future__ import annotations

import resource
from collections.abc import Mapping

import msgspec
import numpy as np

from swarm_agent.core import AgentCore, AgentStats


class AgentReport(AgentStats, kw_only=True):
    """The agent's counters (``AgentStats``) and what it holds at the end.

    ``obs_stamps`` are its own batches' send times by seq, ``held_obs`` the seqs it holds
    of every robot (runs ``[first, stop)``, keyed by robot id as text): whether every
    observation reached every peer can be read off the reports.
    """

    robot: int
    algorithm: str
    phase: str
    abort_reason: str = ""  # when this agent ended the mission itself
    dropped_messages: dict[str, int] = {}
    dropped_total: int = 0
    signal_dropped: int = 0
    signal_accepted: int = 0
    cpu_s: float = 0.0
    plans_sent: int = 0
    obs_sent: int = 0
    ended_t: float | None = None
    obs_stamps: list[float] = []
    held_obs: dict[str, list[tuple[int, int]]] = {}
    # of ``decision_times_s``: their sum, and (None before the first decision) percentiles
    decision_wall_s: float = 0.0
    decision_p50_s: float | None = None
    decision_p95_s: float | None = None
    decision_max_s: float | None = None


def cpu_seconds() -> float:
    """CPU time of this process so far, user and system."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def agent_report(
    core: AgentCore,
    *,
    dropped: Mapping[str, int],
    ended_t: float | None,
    cpu_s: float,
) -> AgentReport:
    """The agent's counters and what it holds."""
    robot = core.robot_id
    own = core.archive.batches.get(robot, {})
    times = core.stats.decision_times_s
    p50, p95 = np.percentile(times, [50, 95]).tolist() if times else (None, None)
    return AgentReport(
        **msgspec.structs.asdict(core.stats),
        robot=robot,
        algorithm=core.algorithm.name,
        phase=core.phase,
        abort_reason=core.abort_reason,
        dropped_messages=dict(dropped),
        dropped_total=sum(dropped.values()),
        signal_dropped=core.pipeline.dropped,
        signal_accepted=core.pipeline.accepted,
        cpu_s=cpu_s,
        plans_sent=core.plans_sent,
        obs_sent=core.obs_sent,
        ended_t=ended_t,
        obs_stamps=[own[seq].stamp for seq in sorted(own)],
        held_obs={str(r): list(runs) for r, runs in core.archive.held_runs().items()},
        decision_wall_s=sum(times),
        decision_p50_s=p50,
        decision_p95_s=p95,
        decision_max_s=max(times) if times else None,
    )


def encode_report(report: AgentReport) -> bytes:
    """The report as indented JSON, as ``--stats`` writes it."""
    return msgspec.json.format(msgspec.json.encode(report), indent=2) + b"\n"
