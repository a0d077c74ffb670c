"""The processes of a run get their faults as options they parse."""

from __future__ import annotations

from pathlib import Path

from sim.cli import build_parser
from sim.harness.faults import parse_run_faults
from sim.harness.hosts import LOOPBACK
from sim.harness.processes import console_script
from sim.harness.runner import RunNetwork, RunSpec, _sim_commands


def test_the_simulator_command_parses_with_its_network_faults(tmp_path: Path) -> None:
    spec = RunSpec(
        config=Path("mission.toml"), case="C1", run=0, seed=1, algorithm="bs-p", robots=4,
        noise="clean", time_limit_s=30.0, faults=("drop:cmd=0.2", "drop:obs=0.1", "kill:1@3"),
    )  # fmt: skip
    faults = parse_run_faults(spec.faults, spec.robots)
    [(name, command)] = _sim_commands(spec, tmp_path, RunNetwork(LOOPBACK, 1), [], faults)
    script = console_script("swarm-sim")
    assert name == "swarm-sim" and command[: len(script)] == script
    args = build_parser().parse_args(command[len(script) :])
    assert args.net_fault == ["drop:cmd=0.2"]  # obs is for the agents, kill for the harness
