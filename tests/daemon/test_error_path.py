"""One error path for every console script: a busy port, an unknown host, an --out that is a
file or read-only are one line ``PROG: error: ...`` and an exit code, never a traceback."""

from __future__ import annotations

import socket
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import ROOT, run_script, script, tmpfs, write_mission

from sim.harness.ports import free_tcp_port

LAB = ROOT / "examples" / "lab.toml"
DEMO = ROOT / "examples" / "demo.toml"

# Each daemon with what it needs to get as far as its Zenoh session.
DAEMONS: dict[str, list[str]] = {
    "swarm-agent": ["--id", "0", "--config", str(DEMO)],
    "swarm-sim": ["--config", str(DEMO)],
    "swarm-record": ["--out", "{tmp}/r.mcap"],
    "swarm-supervisor": ["--config", str(LAB)],
    "swarm-view": ["--port", "0"],
    "swarm-ros-mirror": [],
    "swarm-epuck-bridge": ["--config", str(LAB)],
    "swarm-mocap-bridge": ["--config", str(LAB), "--system", "mock"],
    "swarm-fake-epuck": [
        "--config",
        str(DEMO),
        "--publish-poses",
        "--robots",
        "1",
        "--base-port",
        "{port}",
    ],
}


@pytest.fixture
def busy_port() -> Iterator[int]:
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        yield int(holder.getsockname()[1])


def _one_error_line(result: subprocess.CompletedProcess[str], prog: str) -> str:
    assert "Traceback" not in result.stdout + result.stderr, result.stderr
    errors = [line for line in result.stderr.splitlines() if ": error: " in line]
    assert len(errors) == 1, result.stderr
    assert errors[0].startswith(f"{prog}: error: "), errors[0]
    return errors[0]


def _daemon(name: str, tmp_path: Path, *zenoh: str) -> list[str]:
    port = str(free_tcp_port())
    args = [arg.replace("{tmp}", str(tmp_path)).replace("{port}", port) for arg in DAEMONS[name]]
    return [script(name), *args, "--no-multicast", *zenoh]


@pytest.mark.parametrize("name", sorted(DAEMONS))
def test_a_busy_port_is_one_line(name: str, tmp_path: Path, busy_port: int) -> None:
    listen = f"tcp/127.0.0.1:{busy_port}"
    result = run_script(_daemon(name, tmp_path, "--listen", listen), timeout=60.0)
    assert result.returncode == 2, result.stdout + result.stderr
    line = _one_error_line(result, name)
    assert f"{listen}" in line and "Address already in use" in line
    assert ".rs:" not in line  # Zenoh's source locations are left out


@pytest.mark.parametrize("name", sorted(DAEMONS))
def test_an_unknown_host_is_one_line(name: str, tmp_path: Path) -> None:
    endpoint = "tcp/no-such-host.invalid:7447"
    result = run_script(_daemon(name, tmp_path, "--connect", endpoint), timeout=60.0)
    assert result.returncode == 2, result.stdout + result.stderr
    line = _one_error_line(result, name)
    assert line.endswith(f"--connect: {endpoint}: unknown host 'no-such-host.invalid'")


def _mission(tmp_path: Path, *out: str) -> subprocess.CompletedProcess[str]:
    config = write_mission(tmp_path / "m.toml")
    return run_script([script("swarm-mission"), "run", str(config), "--backend", "inprocess",
                       "--out", *out], timeout=60.0)  # fmt: skip


def test_an_out_that_is_a_file_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "taken").write_text("mine\n")
    result = _mission(tmp_path, str(tmp_path / "taken"))
    assert result.returncode == 2
    assert _one_error_line(result, "swarm-mission").endswith("taken is a file, not a folder")
    assert (tmp_path / "taken").read_text() == "mine\n"
    recorder = [script("swarm-record"), "--out", str(tmp_path / "taken" / "r.mcap"),
                "--no-multicast", "--listen", "tcp/127.0.0.1:0"]  # fmt: skip
    result = run_script(recorder, timeout=60.0)
    assert result.returncode == 2
    assert "--out: " in _one_error_line(result, "swarm-record")


@pytest.fixture
def read_only(tmp_path: Path) -> Iterator[Path]:
    with tmpfs(tmp_path / "ro", "ro,size=64k") as mount:
        yield mount


def test_a_read_only_out_is_one_line(tmp_path: Path, read_only: Path) -> None:
    result = _mission(tmp_path, str(read_only / "runs"))
    assert result.returncode == 2
    line = _one_error_line(result, "swarm-mission")
    assert line.endswith(f"--out: cannot create {read_only / 'runs'}: Read-only file system")
    recorder = [script("swarm-record"), "--out", str(read_only / "r.mcap"),
                "--no-multicast", "--listen", "tcp/127.0.0.1:0"]  # fmt: skip
    result = run_script(recorder, timeout=60.0)
    assert result.returncode == 2
    assert _one_error_line(result, "swarm-record").endswith("Read-only file system")
