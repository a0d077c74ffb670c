"""Missions placed on several hosts (``--hosts``), each host a network namespace of a bed."""

from __future__ import annotations

import threading
from pathlib import Path

from netbed import Host, NetBed

from sim.harness.hosts import load_hosts
from sim.harness.identity import differences
from sim.harness.runner import RunOutcome, RunSpec, run_mission
from swarm_agent.config import load_mission

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "examples" / "demo.toml"


def hosts_file(path: Path, hosts: list[Host], place: str, discovery: str = "connect") -> Path:
    """A hosts file with one ``netns`` host per bed host, named as in the bed."""
    lines = [f'discovery = "{discovery}"']
    for host in hosts:
        lines += [f"[hosts.{host.name}]", f'launch = "netns {host.netns}"',
                  f'address = "{host.address}"']  # fmt: skip
    path.write_text("\n".join([*lines, "[place]", place, ""]))
    return path


def demo_spec(robots: int, **changes: object) -> RunSpec:
    mission = load_mission(DEMO)
    fields: dict[str, object] = {
        "config": DEMO,
        "case": "C1",
        "run": 0,
        "seed": mission.mission.seed,
        "algorithm": mission.mission.algorithm,
        "robots": robots,
        "noise": mission.source.noise,
        "time_limit_s": mission.mission.time_limit_s,
        **changes,
    }
    return RunSpec(**fields)  # type: ignore[arg-type]


def run(spec: RunSpec, out: Path) -> RunOutcome:
    return run_mission(spec, out, threading.Event())


def test_eight_agents_on_four_hosts_found_by_multicast_run_as_on_one_host(
    netbed: NetBed, tmp_path: Path
) -> None:
    netbed.subnet("lan", "10.77.1.0/24")
    hosts = [netbed.host(f"h{i}", {"lan": f"10.77.1.{i}"}) for i in range(1, 5)]
    # The world and the recorder on hosts of their own; agents round-robin on all four.
    place = 'world = "h1"\nrecorder = "h2"\nagents = ["h3", "h4", "h1", "h2"]'
    hosts_path = hosts_file(tmp_path / "hosts.toml", hosts, place, discovery="multicast")
    placement = load_hosts(hosts_path)
    assert {placement.agent(r).name for r in range(8)} == {"h1", "h2", "h3", "h4"}

    placed = run(demo_spec(8, hosts=str(hosts_path)), tmp_path / "placed")
    single = run(demo_spec(8), tmp_path / "single")

    # Every process listened on its host's address, which only that namespace has: the
    # mission could not have run anywhere else.
    assert placed.result.success, placed.result.reason
    assert placed.result.recording is not None  # the recorder on h2 heard the whole mission
    assert differences(placed.result, placed.summary, single.result, single.summary) == []
