"""The agent's exit report: the decision times a researcher compares planners by."""

from __future__ import annotations

import msgspec
import pytest

from swarm_agent.algorithms.base import Proposal
from swarm_agent.cli import build_core
from swarm_agent.config import MissionFile
from swarm_agent.protocol import MissionState, Pose
from swarm_agent.report import AgentReport, agent_report, encode_report


def _report(decision_walls: list[float], *, charge: bool) -> AgentReport:
    core = build_core(0, MissionFile(), "pso", 3)
    core.on_mission(MissionState(phase="running", t=0.0))
    for k, wall in enumerate(decision_walls):
        now = float(k)
        core.on_pose(Pose(t=now, x=0.0, y=0.0, yaw=0.0), now)
        assert core.begin_decision(now) is not None
        if charge:  # lockstep: the planning time is charged
            core.finish_decision(Proposal(waypoint=(0.5, 0.5)), now, charge_s=wall)
        else:  # the lab: the robot stood while it planned, nothing charged
            core.finish_decision(Proposal(waypoint=(0.5, 0.5)), now, charge_s=0.0, wall_s=wall)
    return agent_report(core, dropped={}, ended_t=None, cpu_s=0.0)


@pytest.mark.parametrize("charge", [True, False])
def test_the_report_has_every_decision_time_and_their_percentiles(charge: bool) -> None:
    walls = [0.001 * k for k in range(1, 21)]  # 1 ms .. 20 ms
    report = _report(walls, charge=charge)
    assert report.decisions == 20
    assert report.decision_times_s == walls
    assert report.decision_wall_s == pytest.approx(sum(walls))
    assert report.decision_p50_s == pytest.approx(0.0105)
    assert report.decision_p95_s == pytest.approx(0.01905)
    assert report.decision_max_s == 0.020


def test_no_decision_gives_no_percentiles_and_the_json_reads_back() -> None:
    report = _report([], charge=True)
    assert (report.decision_p50_s, report.decision_p95_s, report.decision_max_s) == (None,) * 3
    again = msgspec.json.decode(encode_report(_report([0.004], charge=True)), type=AgentReport)
    assert (again.decision_p50_s, again.decision_p95_s, again.decision_max_s) == (0.004,) * 3
