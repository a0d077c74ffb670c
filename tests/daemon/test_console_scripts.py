"""The console scripts as a user meets them: help, one-line errors, exit codes, signals."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest
from helpers import (
    Processes,
    agent_command,
    cleanup_namespace,
    processes_with,
    read_json,
    run_script,
    script,
    sim_command,
    wait_for,
    wait_for_text,
    write_mission,
)

SCRIPTS = ["swarm-agent", "swarm-sim", "swarm-mission"]


# -- help ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv",
    [["swarm-agent", "--help"], ["swarm-sim", "--help"], ["swarm-mission", "--help"],
     ["swarm-mission", "run", "--help"]],
    ids=["agent", "sim", "mission", "mission-run"],
)  # fmt: skip
def test_help_exits_0_and_prints_usage(argv: list[str]) -> None:
    result = run_script([script(argv[0]), *argv[1:]], timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("usage: ")
    assert " ".join(argv[:-1]) in result.stdout.splitlines()[0]
    assert "--help" in result.stdout


def test_mission_run_help_lists_its_options() -> None:
    result = run_script([script("swarm-mission"), "run", "--help"], timeout=60)
    for option in ("--runs", "--seed", "--out", "--algorithm", "--robots", "--namespace"):
        assert option in result.stdout


# -- one-line configuration errors ---------------------------------------------------------

BAD_MISSIONS = {
    "unknown key": ("[agent]\nnominal_speed = 0.1\n", "agent.nominal_speed"),
    "wrong type": ('[mission]\nrobots = "four"\n', "mission.robots"),
}


def _commands(config: Path, tmp_path: Path) -> dict[str, list[str]]:
    return {
        "swarm-mission run": [script("swarm-mission"), "run", str(config), "--out",
                              str(tmp_path / "out")],
        "swarm-sim": [script("swarm-sim"), "--config", str(config), "--no-multicast",
                      "--listen", "tcp/127.0.0.1:0"],
        "swarm-agent": [script("swarm-agent"), "--id", "0", "--config", str(config),
                        "--no-multicast", "--listen", "tcp/127.0.0.1:0"],
    }  # fmt: skip


@pytest.mark.parametrize("problem", sorted(BAD_MISSIONS))
@pytest.mark.parametrize("command", ["swarm-mission run", "swarm-sim", "swarm-agent"])
def test_bad_mission_file_exits_2_with_one_line(tmp_path: Path, problem: str, command: str) -> None:
    text, field = BAD_MISSIONS[problem]
    config = tmp_path / "bad.toml"
    config.write_text(text)
    result = run_script(_commands(config, tmp_path)[command], timeout=60, cwd=tmp_path)
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert field in lines[0]
    assert "error" in lines[0]
    assert "Traceback" not in result.stdout + result.stderr
    assert not (tmp_path / "out" / "results.json").exists()


def test_unknown_algorithm_names_the_installed_ones(tmp_path: Path) -> None:
    result = run_script(
        [script("swarm-agent"), "--id", "0", "--algorithm", "nope", "--no-multicast"],
        timeout=60,
        cwd=tmp_path,
    )
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert "'nope'" in lines[0]
    assert "random-walk" in lines[0] and "pso" in lines[0]
    listed = run_script([script("swarm-agent"), "--list-algorithms"], timeout=60)
    assert listed.returncode == 0
    for name in (line.split()[0] for line in listed.stdout.splitlines() if line.strip()):
        assert name in lines[0]


def test_mission_run_with_unknown_algorithm_exits_2(tmp_path: Path) -> None:
    config = write_mission(tmp_path / "mission.toml")
    result = run_script(
        [script("swarm-mission"), "run", str(config), "--algorithm", "nope", "--out",
         str(tmp_path / "out")],
        timeout=60,
    )  # fmt: skip
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "nope" in lines[0] and "random-walk" in lines[0], result.stderr


# -- signals ---------------------------------------------------------------------------------------


def test_sigint_to_a_waiting_sim_exits_0(tmp_path: Path, namespace: str, port: int) -> None:
    config = write_mission(tmp_path / "mission.toml")
    summary = tmp_path / "sim.json"
    with Processes(tmp_path / "logs") as procs:
        sim = procs.spawn(
            "swarm-sim", sim_command(config, port=port, namespace=namespace, summary=summary)
        )
        assert wait_for_text(sim.log_path, "waiting for agents", 30.0), sim.describe()
        assert sim.returncode is None
        sim.signal(signal.SIGINT)
        assert sim.wait(timeout=5.0) == 0, sim.describe()
    result = read_json(summary)
    assert result["phase"] == "aborted"
    assert result["mission_time_s"] == 0.0


# SIGHUP is what a process started with ``ssh -tt`` (a --hosts launcher) gets when its
# session is lost: it must stop its robot and leave as cleanly as on Ctrl-C.
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGHUP], ids=["SIGINT", "SIGHUP"])
def test_sigint_to_a_waiting_agent_exits_0_and_writes_stats(
    tmp_path: Path, namespace: str, port: int, signum: signal.Signals
) -> None:
    config = write_mission(tmp_path / "mission.toml")
    stats = tmp_path / "agent-0.json"
    with Processes(tmp_path / "logs") as procs:
        agent = procs.spawn(
            "swarm-agent 0",
            agent_command(0, config, port=port, namespace=namespace, stats=stats),
        )
        assert wait_for_text(agent.log_path, "robot 0 up", 30.0), agent.describe()
        assert agent.returncode is None
        agent.signal(signum)
        assert agent.wait(timeout=5.0) == 0, agent.describe()
        assert signum.name in agent.log(), agent.describe()
    report = read_json(stats)
    assert report["robot"] == 0
    assert report["phase"] == "waiting"
    assert report["decisions"] == 0


@pytest.mark.smoke
def test_sigint_to_mission_run_stops_everything(tmp_path: Path, namespace: str) -> None:
    config = write_mission(
        tmp_path / "mission.toml",
        robots=4,
        time_limit_s=300.0,
        cases=(("far", (-0.85, -0.85), (0.85, 0.85)),),
        success_radius_m=0.01,
    )
    out = tmp_path / "out"
    with cleanup_namespace(namespace), Processes(tmp_path / "logs") as procs:
        harness = procs.spawn(
            "swarm-mission",
            [script("swarm-mission"), "run", str(config), "--out", str(out),
             "--namespace", namespace],
        )  # fmt: skip
        sim_logs = out / "runs"

        def running() -> bool:
            return any(
                "mission running" in log.read_text(errors="replace")
                for log in sim_logs.glob("*/sim.log")
            )

        assert wait_for(running, 60.0), procs.describe()
        children = set(processes_with(namespace)) - {harness.pid}
        assert len(children) == 1 + 1 + 4, processes_with(namespace)  # sim, recorder, agents
        harness.signal(signal.SIGINT)
        assert harness.wait(timeout=10.0) == 130, harness.describe()
        assert processes_with(namespace) == {}
    (result,) = read_json(out / "results.json")
    assert result["outcome"] == "aborted"
    assert not result["success"]


@pytest.mark.parametrize(
    ("argv", "field"),
    [
        (["swarm-mission", "run", "{config}", "--fault", "kill:9@3"], "--fault"),
        (["swarm-mission", "run", "{config}", "--fault", "explode:1@3"], "--fault"),
        (["swarm-agent", "--id", "0", "--net-fault", "kill:1@3", "--no-multicast"], "--net-fault"),
        (["swarm-sim", "--net-fault", "drop:obs=0.2", "--no-multicast"], "--net-fault"),
        (
            ["swarm-agent", "--id", "0", "--net-fault", "drop:obs=2", "--no-multicast"],
            "--net-fault",
        ),
    ],
    ids=["robot-outside-team", "unknown-fault", "agent-process-fault", "sim-obs", "fraction"],
)
def test_a_bad_fault_exits_2_with_one_line(tmp_path: Path, argv: list[str], field: str) -> None:
    config = write_mission(tmp_path / "mission.toml")
    command = [script(argv[0]), *(a.replace("{config}", str(config)) for a in argv[1:])]
    result = run_script([*command, "--out", str(tmp_path / "out")] if "run" in argv else command,
                        timeout=60, cwd=tmp_path)  # fmt: skip
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and field in lines[0], result.stderr
    assert not (tmp_path / "out" / "results.json").exists()
