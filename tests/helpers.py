"""Shared helpers of the process-level tests: spawning, ports, files, processes by namespace.

Every child is started with ``subprocess.Popen`` from the console scripts next to the
running interpreter, with its own log file, and is tracked by a ``Processes`` group that
kills whatever is still running when the test ends (``with Processes() as procs: ...``).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from sim.harness.ports import free_tcp_port, unique_namespace
from swarm_agent.algorithms import registry
from swarm_agent.algorithms.base import AlgorithmContext
from swarm_agent.config import Arena
from swarm_agent.protocol import (
    Barrier,
    Battery,
    Belief,
    Clock,
    Cmd,
    Keys,
    LinkState,
    Message,
    MicPacket,
    MissionState,
    ObsBatch,
    Plan,
    Pose,
    Proximity,
    Tracking,
    Wheels,
    encode,
)
from swarm_agent.transport import use_small_runtime

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent

__all__ = [
    "BIN",
    "ROOT",
    "LabMission",
    "Proc",
    "Processes",
    "agent_command",
    "agents_by_id",
    "child_env",
    "cleanup_namespace",
    "cmdline",
    "example_messages",
    "free_tcp_port",
    "kill_namespace",
    "lockstep_payloads",
    "obs_fields",
    "processes_with",
    "read_json",
    "read_trace",
    "run_script",
    "script",
    "sim_command",
    "start_lab",
    "unique_namespace",
    "wait_for",
    "wait_for_text",
    "write_mission",
]


def script(name: str) -> str:
    """Path of one of the project's console scripts in the running environment."""
    path = BIN / name
    assert path.exists(), f"console script {name} is not installed next to {sys.executable}"
    return str(path)


def child_env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


def run_script(
    argv: Sequence[str], *, timeout: float = 60.0, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    """Run a command to its end (killed after ``timeout``) and capture its output."""
    return subprocess.run(
        list(argv),
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=child_env(),
        stdin=subprocess.DEVNULL,
        check=False,
    )


# -- mission files -------------------------------------------------------------------------


def write_mission(
    path: Path,
    *,
    robots: int = 4,
    time_limit_s: float = 30.0,
    algorithm: str = "random-walk",
    seed: int = 1,
    cases: Sequence[tuple[str, Any, tuple[float, float]]] = (("A", (0.0, 0.0), (0.85, 0.85)),),
    success_radius_m: float = 0.2,
    extra: str = "",
) -> Path:
    """Write a small mission file; ``cases`` are (name, start, source) triples."""
    lines = [
        "[mission]",
        'name = "test"',
        f"robots = {robots}",
        f"time_limit_s = {float(time_limit_s)}",
        f"success_radius_m = {float(success_radius_m)}",
        f'algorithm = "{algorithm}"',
        f"seed = {seed}",
        "",
    ]
    for name, start, source in cases:
        start_toml = '"random"' if start == "random" else f"[{start[0]}, {start[1]}]"
        lines += [
            "[[cases]]",
            f'name = "{name}"',
            f"start = {start_toml}",
            f"source = [{source[0]}, {source[1]}]",
            "",
        ]
    path.write_text("\n".join(lines) + "\n" + extra)
    return path


def sim_command(
    config: Path, *, port: int, namespace: str, summary: Path, extra: Sequence[str] = ()
) -> list[str]:
    return [
        script("swarm-sim"),
        "--config", str(config),
        "--listen", f"tcp/127.0.0.1:{port}",
        "--no-multicast",
        "--namespace", namespace,
        "--summary", str(summary),
        *extra,
    ]  # fmt: skip


def agent_command(
    robot: int,
    config: Path,
    *,
    port: int,
    namespace: str,
    stats: Path,
    algorithm: str = "random-walk",
    extra: Sequence[str] = (),
) -> list[str]:
    return [
        script("swarm-agent"),
        "--id", str(robot),
        "--config", str(config),
        "--connect", f"tcp/127.0.0.1:{port}",
        "--listen", "tcp/127.0.0.1:0",
        "--no-multicast",
        "--namespace", namespace,
        "--exit-on-end",
        "--stats", str(stats),
        "--algorithm", algorithm,
        *extra,
    ]  # fmt: skip


# -- child processes ---------------------------------------------------------------------------


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def wait(self, timeout: float) -> int:
        """The exit code; a child still running after ``timeout`` seconds fails the test
        with the tail of its log (a bare ``TimeoutExpired`` would say nothing of why)."""
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"{self.name} did not exit within {timeout:g} s\n{self.describe()}"
            ) from None

    def signal(self, signum: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.popen.pid, signum)

    def describe(self, lines: int = 25) -> str:
        tail = "\n".join(self.log().splitlines()[-lines:])
        return f"--- {self.name} (pid {self.pid}, exit {self.returncode}) ---\n{tail}"


class Processes:
    """A group of children that is killed (SIGKILL, by pid) when the ``with`` block ends."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.children: list[Proc] = []

    def spawn(self, name: str, argv: Sequence[str], *, log_name: str | None = None) -> Proc:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / (log_name or f"{name.replace(' ', '-')}.log")
        with log_path.open("wb") as log_file:
            popen = subprocess.Popen(
                list(argv),
                stdin=subprocess.DEVNULL,
                stdout=log_file,
                stderr=subprocess.STDOUT,
                env=child_env(),
                start_new_session=True,
            )
        proc = Proc(name, popen, log_path)
        self.children.append(proc)
        return proc

    def wait_all(self, timeout: float) -> dict[str, int | None]:
        """Wait until every child has exited or ``timeout`` passed; exit codes by name."""
        deadline = time.monotonic() + timeout
        for child in self.children:
            with contextlib.suppress(subprocess.TimeoutExpired):
                child.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
        return {child.name: child.returncode for child in self.children}

    def describe(self) -> str:
        return "\n".join(child.describe() for child in self.children)

    def kill_all(self) -> None:
        for child in self.children:
            if child.popen.poll() is None:
                child.signal(signal.SIGKILL)
        for child in self.children:
            with contextlib.suppress(subprocess.TimeoutExpired):
                child.popen.wait(timeout=10.0)

    def __enter__(self) -> Processes:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.kill_all()


# -- waiting and looking -----------------------------------------------------------------------


def wait_for(predicate: Callable[[], Any], timeout: float, interval: float = 0.05) -> Any:
    """Poll ``predicate`` until it returns something truthy (returned) or ``timeout`` passes
    (returns the last falsy value)."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() >= deadline:
            return value
        time.sleep(interval)


def wait_for_text(path: Path, text: str, timeout: float) -> bool:
    def found() -> bool:
        try:
            return text in path.read_text(errors="replace")
        except OSError:
            return False

    return bool(wait_for(found, timeout))


def read_json(path: Path) -> Any:
    return json.loads(path.read_text())


def cmdline(pid: int) -> list[str]:
    """The argument vector of a live process (empty for a zombie or a vanished one)."""
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    return [part.decode(errors="replace") for part in raw.split(b"\0") if part]


def processes_with(text: str) -> dict[int, list[str]]:
    """Live processes (other than this one) whose command line contains ``text``."""
    found: dict[int, list[str]] = {}
    own = os.getpid()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == own:
            continue
        argv = cmdline(int(entry.name))
        if any(text in arg for arg in argv):
            found[int(entry.name)] = argv
    return found


def kill_namespace(namespace: str) -> None:
    """SIGKILL, one pid at a time, every process a test started with this namespace."""
    for pid in processes_with(namespace):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGKILL)


def agents_by_id(processes: dict[int, list[str]]) -> dict[int, int]:
    """Robot id -> pid of every ``swarm-agent --id N`` among ``processes``."""
    agents: dict[int, int] = {}
    for pid, argv in processes.items():
        is_agent = any(Path(arg).name == "swarm-agent" for arg in argv) or (
            "-m" in argv and "swarm_agent.cli" in argv
        )
        if is_agent and "--id" in argv:
            index = argv.index("--id")
            if index + 1 < len(argv):
                agents[int(argv[index + 1])] = pid
    return agents


@contextlib.contextmanager
def cleanup_namespace(namespace: str) -> Iterator[None]:
    """Whatever happens in the block, no process of ``namespace`` survives it."""
    try:
        yield
    finally:
        kill_namespace(namespace)


def observer_config(port: int) -> zenoh.Config:
    """A loopback peer that connects to the simulator listening on ``port``: how a test
    watches or disturbs a mission from its own Zenoh session."""
    use_small_runtime()
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def algorithm_context(robot_id: int = 0, seed: int = 7, robots: int = 4) -> AlgorithmContext:
    """The context an agent gives its algorithm on the paper's arena (margin 0.05 m, V*T =
    0.48 m, success radius 0.2 m), for tests that build algorithms by hand."""
    return AlgorithmContext(
        robot_id=robot_id,
        robots=robots,
        arena=Arena(),
        margin_m=0.05,
        nominal_speed_mps=0.12,
        decision_horizon_s=4.0,
        rng=registry.context_seed(seed, robot_id),
        success_radius_m=0.2,
    )


@dataclass
class Mission:
    """One started mission: its processes and where they write."""

    procs: Processes
    sim: Proc
    agents: list[Proc]
    summary_path: Path
    stats_paths: list[Path]
    namespace: str
    port: int

    def summary(self) -> dict[str, Any]:
        return read_json(self.summary_path)

    def stats(self) -> list[dict[str, Any]]:
        return [read_json(path) for path in self.stats_paths]

    def wait(self, timeout: float = 120.0) -> dict[str, int | None]:
        codes = self.procs.wait_all(timeout)
        assert all(code is not None for code in codes.values()), (
            f"processes still running after {timeout} s: {codes}\n{self.procs.describe()}"
        )
        return codes


def start_mission(
    procs: Processes,
    tmp_path: Path,
    config: Path,
    *,
    namespace: str,
    port: int,
    robots: int = 4,
    sim_extra: tuple[str, ...] = (),
    agent_extra: tuple[str, ...] = (),
    algorithm: str = "random-walk",
) -> Mission:
    """Spawn one ``swarm-sim`` and ``robots`` agents of one mission (not waited for)."""
    summary = tmp_path / "sim.json"
    sim = procs.spawn(
        "swarm-sim",
        sim_command(config, port=port, namespace=namespace, summary=summary, extra=sim_extra),
    )
    stats = [tmp_path / f"agent-{robot}.json" for robot in range(robots)]
    agents = [
        procs.spawn(
            f"swarm-agent {robot}",
            agent_command(
                robot,
                config,
                port=port,
                namespace=namespace,
                stats=stats[robot],
                algorithm=algorithm,
                extra=agent_extra,
            ),
        )
        for robot in range(robots)
    ]
    return Mission(procs, sim, agents, summary, stats, namespace, port)


# -- the lab stack on fake robots ------------------------------------------------------------


@dataclass
class LabMission:
    """The lab's processes on fake robots: supervisor, fake e-puck2s, bridge, agents."""

    procs: Processes
    supervisor: Proc
    fake: Proc
    bridge: Proc
    agents: list[Proc]
    trace_path: Path
    summary_path: Path
    namespace: str
    port: int

    def trace(self) -> list[tuple[float, int, int, int, int]]:
        """(wall time, robot, packet, left, right) of every command packet a fake got."""
        return read_trace(self.trace_path)


def read_trace(path: Path) -> list[tuple[float, int, int, int, int]]:
    try:
        lines = path.read_text().splitlines()[1:]
    except OSError:
        return []
    rows = []
    for line in lines:
        parts = line.split(",")
        if len(parts) >= 5:
            rows.append(
                (float(parts[0]), int(parts[1]), int(parts[2]), int(parts[3]), int(parts[4]))
            )
    return rows


def start_lab(
    procs: Processes,
    tmp_path: Path,
    config: Path,
    *,
    namespace: str,
    port: int,
    robots: int = 4,
    algorithm: str = "random-walk",
    fake_extra: Sequence[str] = (),
    bridge_extra: Sequence[str] = (),
) -> LabMission:
    """Spawn the lab stack on fake robots, with poses from the fake robots (not waited for)."""
    robot_ports = [free_tcp_port() for _ in range(robots)]
    zenoh_args = ["--no-multicast", "--namespace", namespace, "--lease-ms", "2000"]
    connect = ["--connect", f"tcp/127.0.0.1:{port}", "--listen", "tcp/127.0.0.1:0"]
    summary = tmp_path / "supervisor.json"
    trace = tmp_path / "fake-trace.csv"
    supervisor = procs.spawn(
        "swarm-supervisor",
        [
            script("swarm-supervisor"),
            "--config", str(config),
            "--robots", ",".join(str(r) for r in range(robots)),
            "--summary", str(summary),
            "--listen", f"tcp/127.0.0.1:{port}",
            *zenoh_args,
        ],
    )  # fmt: skip
    fake = procs.spawn(
        "swarm-fake-epuck",
        [
            script("swarm-fake-epuck"),
            "--config", str(config),
            "--robots", str(robots),
            *(arg for r, p in enumerate(robot_ports) for arg in ("--robot", f"{r}={p}")),
            "--publish-poses",
            "--trace", str(trace),
            *connect,
            *zenoh_args,
            *fake_extra,
        ],
    )  # fmt: skip
    bridge = procs.spawn(
        "swarm-epuck-bridge",
        [
            script("swarm-epuck-bridge"),
            *(arg for r, p in enumerate(robot_ports) for arg in ("--robot", f"{r}=127.0.0.1:{p}")),
            *connect,
            *zenoh_args,
            *bridge_extra,
        ],
    )  # fmt: skip
    agents = []
    for robot in range(robots):
        agent = [
            script("swarm-agent"),
            "--id", str(robot),
            "--config", str(config),
            "--algorithm", algorithm,
            "--robots", str(robots),
            "--clock", "wall",
            "--exit-on-end",
            "--stats", str(tmp_path / f"agent-{robot}.json"),
            *connect,
            *zenoh_args,
        ]  # fmt: skip
        agents.append(procs.spawn(f"swarm-agent {robot}", agent))
    return LabMission(procs, supervisor, fake, bridge, agents, trace, summary, namespace, port)


# -- example messages ---------------------------------------------------------------------


def obs_fields(**overrides: Any) -> dict[str, Any]:
    """The fields of a valid ``ObsBatch``, with ``overrides``."""
    fields: dict[str, Any] = {
        "robot": 2,
        "seq": 7,
        "t": [1.0, 1.1, 1.2],
        "x": [0.1, 0.2, 0.3],
        "y": [-0.1, -0.2, -0.3],
        "spl": [50.0, 51.5, 52.25],
    }
    if "stamp" in ObsBatch.__struct_fields__:
        fields["stamp"] = 1.25
    fields.update(overrides)
    return fields


def example_messages() -> list[Message]:
    """At least one valid message of every type on the wire (and edge cases of some)."""
    return [
        Pose(t=1.5, x=0.25, y=-0.5, yaw=3.0),
        MicPacket(t=2.0, amplitudes=(0, 1, 2048, 4095)),
        Cmd(t=3.0, v=0.1, omega=-1.5, lockstep=Barrier(tick=42, obs_sent=3, plans_sent=2)),
        Cmd(t=3.0, v=0.0, omega=0.0),
        ObsBatch(**obs_fields()),
        ObsBatch(**obs_fields(t=[], x=[], y=[], spl=[])),
        Plan(
            robot=3,
            seq=9,
            t=4.0,
            x=0.5,
            y=0.5,
            yaw=-1.0,
            waypoint=(0.75, -0.25),
            activity="driving",
            algorithm="pso",
            expected_source=(0.85, 0.85),
        ),
        Plan(
            robot=0,
            seq=1,
            t=0.0,
            x=0.0,
            y=0.0,
            yaw=0.0,
            waypoint=None,
            activity="waiting",
            algorithm="random-walk",
        ),
        Belief(
            robot=1,
            seq=2,
            t=6.0,
            x_min=-1.0,
            x_max=1.0,
            y_min=-1.0,
            y_max=1.0,
            nx=2,
            ny=3,
            mean_db=[40.0, 41.0, 42.0, 43.0, 44.0, 45.0],
            std_db=[1.0, 1.0, 0.5, 0.5, 2.0, 2.0],
            expected_source=(0.8, 0.9),
            samples=120,
            algorithm="bs-p",
        ),
        MissionState(phase="running", t=0.0),
        MissionState(phase="found", t=12.5, who=2, reason="robot 2 within 0.2 m"),
        Clock(t=0.02, tick=1, lockstep=True),
        Cmd(t=3.0, v=0.1, omega=0.2, pose_t=2.99),
        Wheels(t=5.0, left=-300, right=1100, reason="cmd", packet=17, pose_t=4.98),
        Wheels(t=5.0, left=0, right=0, reason="agent-gone", packet=18),
        Battery(t=5.0, raw=3277, volts=4.0),
        Proximity(t=5.0, values=[10, 20, 30, 40, 50, 60, 70, 80], ambient=[3000] * 8),
        LinkState(t=5.0, state="up", address="127.0.0.1:1000", connects=2, bad_packets=1),
        Tracking(t=5.0, body="epuck0", tracked=False, last_seen=4.7, frames=470, dropped=3),
    ]


@contextlib.contextmanager
def tmpfs(mount: Path, options: str) -> Iterator[Path]:
    """A small tmpfs at ``mount`` (e.g. ``size=64k``, ``ro,size=64k``): a disk that fills up
    or is read-only. Root only (permissions do not stop root, so a read-only mount is the
    honest read-only folder here); otherwise the test is skipped with the reason."""
    import pytest  # noqa: PLC0415 - helpers is imported outside pytest too

    mount.mkdir(parents=True, exist_ok=True)
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(mount)],
                          capture_output=True, text=True, check=False)  # fmt: skip
    if made.returncode != 0:
        pytest.skip(f"needs root to mount a tmpfs: {made.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def write_demo_mission(path: Path) -> Path:
    """The demo mission's settings (examples/demo.toml: 4 robots, bs-r, case C1, the noisy
    signal, lockstep) with a belief every second: what a recording test records."""
    return write_mission(
        path,
        robots=4,
        time_limit_s=300.0,
        algorithm="bs-r",
        seed=7,
        cases=(("C1", (0.0, 0.0), (0.85, 0.85)),),
        extra='[source]\nnoise = "noisy"\n\n[agent]\nbelief_period_s = 1.0\n',
    )


def lockstep_payloads(ticks: int) -> list[tuple[str, bytes]]:
    """What a 4-robot lockstep mission sends per tick: the clock, each pose and command."""
    keys = Keys("speed")
    payloads = []
    for tick in range(ticks):
        t = tick * 0.02
        payloads.append(
            (keys.clock, encode(Clock(t=t, tick=tick, lockstep=True, sent=[(0, 1, 1)] * 4)))
        )
        for robot in range(4):
            payloads.append((keys.pose(robot), encode(Pose(t=t, x=0.1, y=0.2, yaw=0.3))))
            command = Cmd(t=t, v=0.1, omega=0.0, lockstep=Barrier(tick=tick))
            payloads.append((keys.cmd(robot), encode(command)))
    return payloads
