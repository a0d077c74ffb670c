"""Hosts files: placement, launchers and each process's endpoints (sim/harness/hosts.py)."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import pytest

from sim.harness.faults import parse_run_faults
from sim.harness.hosts import LOOPBACK, load_hosts
from sim.harness.processes import spawn
from sim.harness.runner import RunNetwork, broken_lockstep, endpoints, judge_failure
from swarm_agent.errors import ConfigError
from swarm_agent.summary import MissionSummary

FOUR_HOSTS = """
[hosts.base]
launch = "netns swt-a"
address = "10.9.0.1"
[hosts.b]
launch = "netns swt-b"
address = "10.9.0.2"
[hosts.c]
launch = "ssh pi@robot-c"
address = "10.9.0.3"
bin = "/opt/swarm/.venv/bin"
[place]
world = "base"
recorder = "b"
agents = ["b", "c"]
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "hosts.toml"
    path.write_text(text)
    return path


def test_a_placement_puts_world_recorder_and_agents_on_their_hosts(tmp_path: Path) -> None:
    placement = load_hosts(write(tmp_path, FOUR_HOSTS))
    assert placement.world.name == "base"
    assert placement.recorder.name == "b"
    assert [placement.agent(robot).name for robot in range(5)] == ["b", "c", "b", "c", "b"]
    assert [host.name for host in placement.hosts] == ["base", "b", "c"]
    assert not placement.on_loopback


def test_defaults_are_the_first_host_for_the_world_and_every_host_for_agents(
    tmp_path: Path,
) -> None:
    text = '[hosts.x]\naddress = "127.0.0.1"\n[hosts.y]\nlaunch = "netns n"\naddress = "10.0.0.2"\n'
    placement = load_hosts(write(tmp_path, text))
    assert placement.world.name == placement.recorder.name == "x"
    assert [h.name for h in placement.agents] == ["x", "y"]
    assert placement.discovery == "connect"


def test_launchers_wrap_the_command(tmp_path: Path) -> None:
    placement = load_hosts(write(tmp_path, FOUR_HOSTS))
    agent = [str(Path(sys.executable).parent / "swarm-agent"), "--id", "1"]
    env = {"OMP_NUM_THREADS": "1", "HOME": "/root"}
    assert placement.world.command(agent, env) == ["ip", "netns", "exec", "swt-a", *agent]
    ssh = placement.agent(1).command(agent, env)
    assert ssh[0] == "ssh" and "-tt" in ssh and "BatchMode=yes" in ssh
    assert ssh[-2] == "pi@robot-c"
    remote = shlex.split(ssh[-1])
    # the remote shell gets the one-BLAS-thread setting, not this host's whole environment
    assert remote == ["env", "OMP_NUM_THREADS=1", "/opt/swarm/.venv/bin/swarm-agent", "--id", "1"]
    assert LOOPBACK.world.command(agent, env) == agent


def test_endpoints_follow_the_discovery(tmp_path: Path) -> None:
    connect = load_hosts(write(tmp_path, FOUR_HOSTS))
    world = RunNetwork(connect, 7447)
    assert world.endpoint == "tcp/10.9.0.1:7447"
    assert world.judge == ["--listen", "tcp/10.9.0.1:7447"]
    assert world.agent(0, ["tcp/10.9.0.2:9000"]) == [
        "--listen", "tcp/10.9.0.2:0",
        "--connect", "tcp/10.9.0.1:7447",
        "--connect", "tcp/10.9.0.2:9000",
    ]  # fmt: skip
    multicast = load_hosts(write(tmp_path, 'discovery = "multicast"\n' + FOUR_HOSTS))
    assert RunNetwork(multicast, 7447).agent(1, []) == ["--listen", "tcp/10.9.0.3:0"]
    router_text = FOUR_HOSTS.replace(
        'address = "10.9.0.', 'zenoh_config = "tls/{process}.json5"\naddress = "10.9.0.'
    )
    router = load_hosts(write(tmp_path, 'discovery = "router"\n' + router_text))
    agent = RunNetwork(router, 7447).agent(3, [])
    assert agent == ["--zenoh-config", str(tmp_path / "tls" / "agent-3.json5")]
    assert endpoints(router, router.world, "sim") == [
        "--zenoh-config",
        str(tmp_path / "tls" / "sim.json5"),
    ]


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("", "hosts"),
        ('[hosts.a]\nlaunch = "telnet x"\n', "hosts.a.launch"),
        ('[hosts.a]\nlaunch = "netns"\n', "hosts.a.launch"),
        ('[hosts.a]\naddress = "lab-pc"\n', "hosts.a.address"),
        ("[hosts.a]\nport = 1\n", "hosts.a.port"),
        ('[hosts.a]\n[place]\nworld = "b"\n', "place.world"),
        ('[hosts.a]\n[place]\nagents = ["a", "z"]\n', "place.agents[1]"),
        ("[hosts.a]\n[place]\nagents = []\n", "place.agents"),
        ('discovery = "router"\n[hosts.a]\n', "hosts.a.zenoh_config"),
        ('discovery = "smoke"\n[hosts.a]\n', "discovery"),
        ("[hosts.a\n", "--hosts"),
    ],
)
def test_a_bad_hosts_file_is_one_line_naming_the_field(
    tmp_path: Path, text: str, field: str
) -> None:
    with pytest.raises(ConfigError) as raised:
        load_hosts(write(tmp_path, text))
    message = str(raised.value)
    assert field in message and "\n" not in message


def test_a_missing_hosts_file_names_the_option(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--hosts"):
        load_hosts(tmp_path / "nope.toml")


def test_a_judge_whose_ssh_session_was_lost_is_named_so(tmp_path: Path) -> None:
    # ``ssh`` exits 255 when it loses its session or host: the run says that, not "crashed".
    command = ["ssh", "-o", "BatchMode=yes", "lab", "--", "sh", "-c", "exit 255"]
    ssh_like = [sys.executable, "-c", "import sys; sys.exit(255)"]
    child = spawn("swarm-sim", ssh_like, tmp_path / "sim.log")
    child.process.wait()
    child.process.args = command  # what the launcher would have started
    assert judge_failure(child) == "swarm-sim lost its ssh session (host or link gone)"
    child.process.args = ssh_like  # exit 255 of anything else is a crash
    assert judge_failure(child) == "swarm-sim crashed (exit 255)"
    child.close_log()


def _summary(lost: list[int]) -> MissionSummary:
    return MissionSummary(
        case="C1", phase="found", mission_time_s=12.5, robots=4, source=(0.0, 0.0),
        noise="clean", starts=[], trajectories=[], lost_agents=lost,
    )  # fmt: skip


def test_a_lockstep_run_without_an_agent_no_fault_took_is_broken() -> None:
    assert broken_lockstep(_summary([]), []) is None
    reason = broken_lockstep(_summary([2, 3]), [])
    assert reason == "lockstep broken: the world went on without agents [2, 3] (found at 12.5 s)"
    # A fault of the run took robot 2 away: that is what the run is about.
    faults = parse_run_faults(("kill:2@3",), 4)
    assert broken_lockstep(_summary([2]), faults) is None
    assert broken_lockstep(_summary([2, 3]), faults) == (
        "lockstep broken: the world went on without agents [3] (found at 12.5 s)"
    )
