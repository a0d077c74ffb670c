"""What an agent reports at exit (``swarm-agent --stats``), whichever transport drove it."""

from __future__ import annotations

import dataclasses
import resource
from collections.abc import Mapping
from typing import Any

from swarm_agent.core import AgentCore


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
) -> dict[str, Any]:
    """The agent's counters and what it holds, as JSON values."""
    robot = core.robot_id
    own = core.archive.batches.get(robot, {})
    return {
        "robot": robot,
        "algorithm": core.algorithm.name,
        "phase": core.phase,
        "abort_reason": core.abort_reason,  # when this agent ended it itself
        "dropped_messages": dict(dropped),
        "dropped_total": sum(dropped.values()),
        "signal_dropped": core.pipeline.dropped,
        "signal_accepted": core.pipeline.accepted,
        "cpu_s": cpu_s,
        "plans_sent": core.plans_sent,
        "obs_sent": core.obs_sent,
        "ended_t": ended_t,
        # Own batches' send times by seq, and the seqs held of every robot: whether
        # every observation reached every peer can be read off the reports.
        "obs_stamps": [own[seq].stamp for seq in sorted(own)],
        "held_obs": {str(r): runs for r, runs in core.archive.held_runs().items()},
        **dataclasses.asdict(core.stats),
    }
