"""Scaling: one swarm spread over several hosts, by team size, host count and clock.

Every row is one mission of ``swarm-mission``'s process backend placed on a bed of
network namespaces (``tests/netbed.py``: each host a namespace on one LAN, so one host is
a namespace too and every row runs the same way). Discovery is ``connect``: the world
(``swarm-sim``) and the recorder on the first host, the agents round-robin over all hosts.
The mission (written into the output folder) cannot end early: its success radius is
1 mm, so every row lasts exactly ``--mission-s`` mission seconds, the same window.

Per row it measures:

- discovery: ``startup_s``, from spawning the first process to the mission ``running``;
- speed: ticks and mission seconds per wall second of the running window, tick timeouts;
- CPU per agent per mission second over the running window (``/proc/PID/stat`` sampled
  every 0.1 s and interpolated at the simulator's running and final moments; the
  report's ``cpu_s`` also counts start-up and exit, and is kept in the JSON);
- decisions, and their wall time: mean, p50 and p95 over every agent's decisions (the
  reports' ``decision_times_s``);
- traffic, from the recording (``recording.mcap``, every message on the mission's keys
  with the recorder's receive time): messages and bytes per key kind over the running
  window; per robot per second what its agent sent (obs + plan + cmd + belief), and,
  derived as a model, what each agent receives: every peer's obs and plan (the agent
  subscribes to ``robot/*/obs`` and ``robot/*/plan``), plus its own pose and mic, the
  clock and the mission state. Bytes are MessagePack payloads as on the wire (each
  recorded JSON message decoded and encoded again), without Zenoh's framing.

A run that fails or exceeds its wall-time limit (the harness's, ``1.5 x mission + 60 s
+ 2 s a robot``, or ``--wall-limit-s``) is a row with its outcome and reason. Needs root
(``ip netns``).

Run it (``--help`` for the options)::

    .venv/bin/python tests/bench/scaling.py                       # the full sweep
    .venv/bin/python tests/bench/scaling.py --robots 4 --hosts 1,2 --mission-s 5

It writes ``OUT/scaling.json`` (every row), ``OUT/scaling.md`` (a table, the command line,
the machine) and the run folders under ``OUT/scaling-runs/`` (default ``OUT``:
``bench-results``).
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import logging
import math
import os
import platform
import shlex
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from netbed import Host, NetBed, probe  # noqa: E402

from sim.harness.runner import RunSpec, check_room, run_mission  # noqa: E402
from sim.recording.jsonform import JsonForm  # noqa: E402
from sim.recording.reader import FOXGLOVE_ENCODING  # noqa: E402
from sim.recording.schemas import LIVELINESS_LEAF, leaf_of, robot_of  # noqa: E402
from swarm_agent.config import load_mission  # noqa: E402
from swarm_agent.protocol import MESSAGE_TYPES, encode  # noqa: E402

log = logging.getLogger("scaling")

CASE = "S"
NOISE = "noisy"
SUCCESS_RADIUS_M = 0.001  # never found: every row lasts the whole mission
FINAL = ("found", "timeout", "aborted")
SENT_KINDS = ("obs", "plan", "cmd", "belief")  # what an agent publishes
PEER_KINDS = ("obs", "plan")  # what every other agent subscribes to
WORLD_KINDS = ("pose", "mic")  # per robot, from the world to its agent
SAMPLE_S = 0.1
SUBNET = "10.88.0.0/16"


def csv_ints(text: str) -> list[int]:
    return [int(part) for part in text.split(",") if part.strip()]


def csv_words(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def arena_side(robots: int, forced: float | None) -> float:
    """The arena's side (m): the paper's 2 m up to 16 robots, 4 m for larger teams."""
    if forced is not None:
        return forced
    return 2.0 if robots <= 16 else 4.0


def mission_text(
    *, robots: int, mission_s: float, algorithm: str, side: float, seed: int, wait_s: float
) -> str:
    """A mission that cannot end before its time limit (a 1 mm success radius)."""
    half = side / 2
    source = round(0.425 * side, 3)
    return f"""\
# tests/bench/scaling.py: {robots} robots, {mission_s:g} mission seconds that cannot end early.
[mission]
name = "bench-scaling"
robots = {robots}
time_limit_s = {float(mission_s)}
success_radius_m = {SUCCESS_RADIUS_M}
algorithm = "{algorithm}"
seed = {seed}

[arena]
x_min = {-half}
x_max = {half}
y_min = {-half}
y_max = {half}

[source]
noise = "{NOISE}"

[sim]
wait_for_agents_s = {float(wait_s)}

[[cases]]
name = "{CASE}"
robots = {robots}
start = "random"
source = [{source}, {source}]
"""


ROUTER_PORT = 7447
ROUTER_SCRIPT = """
import signal, sys, threading, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"router"')
conf.insert_json5("listen/endpoints", '["tcp/' + sys.argv[1] + ':7447"]')
conf.insert_json5("scouting/multicast/enabled", "false")
session = zenoh.open(conf)
print("router up", flush=True)
stop = threading.Event()
signal.signal(signal.SIGINT, lambda *_: stop.set())
stop.wait()
session.close()
"""
CLIENT_FILE = """{
  mode: "client",
  connect: { endpoints: ["tcp/ADDRESS:PORT"], timeout_ms: 30000 },
  scouting: { multicast: { enabled: false } },
}
"""


def hosts_text(hosts: list[Host], discovery: str = "connect") -> str:
    """World and recorder on the first host, agents round-robin. ``router``: every process
    a client of one Zenoh router on the first host (``client.json5`` beside the file)."""
    lines = [f'discovery = "{discovery}"']
    for host in hosts:
        lines += [f"[hosts.{host.name}]", f'launch = "netns {host.netns}"',
                  f'address = "{host.address}"']  # fmt: skip
        if discovery == "router":
            lines.append('zenoh_config = "client.json5"')
    agents = ", ".join(f'"{h.name}"' for h in hosts)
    first = hosts[0].name
    lines += ["[place]", f'world = "{first}"', f'recorder = "{first}"', f"agents = [{agents}]"]
    return "\n".join(lines) + "\n"


def start_router(host: Host, log_path: Path) -> subprocess.Popen[bytes]:
    """A plain Zenoh router on ``host`` (what zenohd would be in a lab)."""
    env = {**os.environ, "ZENOH_RUNTIME": "()"}
    with log_path.open("wb") as log_file:
        router = subprocess.Popen(
            host.command([sys.executable, "-c", ROUTER_SCRIPT, host.address]),
            stdout=log_file, stderr=subprocess.STDOUT, env=env,
        )  # fmt: skip
    deadline = time.monotonic() + 30.0
    while "router up" not in log_path.read_text(errors="replace"):
        if router.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"the Zenoh router did not start: {log_path.read_text()}")
        time.sleep(0.1)
    return router


# -- CPU over the running window ----------------------------------------------------------

TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def _stat(pid: int) -> tuple[str, float] | None:
    """(start time, CPU seconds) of ``pid`` from ``/proc``; None if it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    if fields[0] == "Z":
        return None
    return fields[19], (int(fields[11]) + int(fields[12])) * TICK_S


def _role(words: list[str]) -> str | None:
    """``agent-N``, ``sim`` or ``recorder`` for one of the run's processes (after exec)."""
    scripts = [Path(w).name for w in words[:3]]
    if "swarm-agent" in scripts and "--id" in words:
        return f"agent-{words[words.index('--id') + 1]}"
    if "swarm-sim" in scripts:
        return "sim"
    if "swarm-record" in scripts:
        return "recorder"
    return None


class CpuSampler(threading.Thread):
    """Samples the CPU time of a run's processes (named by its folder in their argv)."""

    def __init__(self, run_dir: Path, expected: int) -> None:
        super().__init__(name="cpu-sampler", daemon=True)
        self.marker = str(run_dir)
        self.expected = expected
        self.halt = threading.Event()
        self.samples: dict[str, list[tuple[float, float]]] = defaultdict(list)
        self._pids: dict[int, tuple[str, str]] = {}  # pid -> (role, start time)
        self.netns: dict[str, str] = {}  # role -> its network namespace (net:[inode])
        self._last_scan = 0.0

    def _scan(self) -> None:
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit() or int(entry.name) in self._pids:
                continue
            try:
                words = [
                    w.decode(errors="replace")
                    for w in (entry / "cmdline").read_bytes().split(b"\0")
                ]
            except OSError:
                continue
            if not any(self.marker in w for w in words):
                continue
            role = _role(words)
            stat = _stat(int(entry.name))
            if role is not None and stat is not None:
                self._pids[int(entry.name)] = (role, stat[0])
                with contextlib.suppress(OSError):
                    self.netns[role] = os.readlink(entry / "ns" / "net")

    def run(self) -> None:
        while not self.halt.wait(SAMPLE_S):
            now = time.monotonic()
            if len(self._pids) < self.expected and now - self._last_scan > 0.5:
                self._scan()
                self._last_scan = now
            for pid, (role, started) in list(self._pids.items()):
                stat = _stat(pid)
                if stat is None or stat[0] != started:
                    continue  # gone: its last sample stays
                self.samples[role].append((time.monotonic(), stat[1]))

    def cpu_between(self, start: float, end: float) -> dict[str, float]:
        """CPU seconds of each process from ``start`` to ``end`` (monotonic), interpolated."""
        return {
            role: _at(points, end) - _at(points, start)
            for role, points in self.samples.items()
            if points
        }


def _at(points: list[tuple[float, float]], t: float) -> float:
    if t <= points[0][0]:
        return points[0][1]
    for (t0, c0), (t1, c1) in itertools.pairwise(points):
        if t0 <= t <= t1:
            return c0 + (c1 - c0) * (t - t0) / (t1 - t0) if t1 > t0 else c1
    return points[-1][1]


# -- traffic from the recording -----------------------------------------------------------


@dataclass
class Traffic:
    """Messages and payload bytes in the running window of one recording."""

    window_wall_s: float = 0.0
    window_mission_s: float = 0.0
    kinds: dict[str, dict[str, int]] = field(default_factory=dict)  # kind -> msgs, bytes, json
    per_robot: dict[int, dict[str, list[int]]] = field(default_factory=dict)  # kind -> [n, b]
    whole_file: dict[str, int] = field(default_factory=dict)  # messages per kind, all of it


def read_traffic(path: Path) -> Traffic:
    """Count the recording's messages by kind (and robot) between the first ``running``
    and the first final phase the recorder heard (clock or mission state)."""
    json_form = JsonForm()
    rows: list[tuple[int, str, int | None, int, int]] = []
    start_ns: int | None = None
    end_ns: int | None = None
    first_t: float | None = None
    last_t: float | None = None
    whole: Counter[str] = Counter()
    with path.open("rb") as stream:
        for _schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            if channel.message_encoding == FOXGLOVE_ENCODING:
                continue  # derived from the raw channels: not traffic of its own
            kind = leaf_of(channel.topic)
            whole[kind] += 1
            if kind == LIVELINESS_LEAF:
                rows.append((message.log_time, kind, robot_of(channel.topic), 0, 0))
                continue
            decoded = json_form.decode(message.data, MESSAGE_TYPES[kind])
            if kind in ("clock", "mission"):
                phase = getattr(decoded, "phase", None)
                if phase == "running" and start_ns is None:
                    start_ns = message.log_time
                if phase in FINAL and start_ns is not None and end_ns is None:
                    end_ns = message.log_time
                if kind == "clock" and start_ns is not None and end_ns is None:
                    t = float(getattr(decoded, "t", 0.0))
                    first_t = t if first_t is None else first_t
                    last_t = t
            wire = len(encode(decoded))
            rows.append((message.log_time, kind, robot_of(channel.topic), wire, len(message.data)))
    traffic = Traffic(whole_file=dict(whole))
    if start_ns is None:
        return traffic
    end_ns = end_ns if end_ns is not None else rows[-1][0]
    traffic.window_wall_s = (end_ns - start_ns) / 1e9
    if first_t is not None and last_t is not None:
        traffic.window_mission_s = last_t - first_t
    kinds: dict[str, dict[str, int]] = defaultdict(
        lambda: {"messages": 0, "bytes": 0, "json_bytes": 0}
    )
    per_robot: dict[int, dict[str, list[int]]] = defaultdict(lambda: defaultdict(lambda: [0, 0]))
    for log_time, kind, robot, wire, json_bytes in rows:
        if not start_ns <= log_time < end_ns:
            continue
        kinds[kind]["messages"] += 1
        kinds[kind]["bytes"] += wire
        kinds[kind]["json_bytes"] += json_bytes
        if robot is not None:
            per_robot[robot][kind][0] += 1
            per_robot[robot][kind][1] += wire
    traffic.kinds = {k: dict(v) for k, v in sorted(kinds.items())}
    traffic.per_robot = {
        r: {k: list(v) for k, v in per_robot[r].items()} for r in sorted(per_robot)
    }
    return traffic


def traffic_rates(traffic: Traffic, robots: int, mission_s: float) -> dict[str, Any]:
    """Per robot per second (mission and wall) sent, and the derived received per agent."""
    wall = traffic.window_wall_s
    if wall <= 0 or mission_s <= 0:
        return {}

    def sent(robot: int, kinds: tuple[str, ...]) -> tuple[int, int]:
        counts = traffic.per_robot.get(robot, {})
        return (sum(counts.get(k, [0, 0])[0] for k in kinds),
                sum(counts.get(k, [0, 0])[1] for k in kinds))  # fmt: skip

    team = range(robots)
    sent_all = [sent(r, SENT_KINDS) for r in team]
    peer = [sent(r, PEER_KINDS) for r in team]
    world = [sent(r, WORLD_KINDS) for r in team]
    shared = [traffic.kinds.get(k, {"messages": 0, "bytes": 0}) for k in ("clock", "mission")]
    shared_m = sum(s["messages"] for s in shared)
    shared_b = sum(s["bytes"] for s in shared)
    peer_m, peer_b = sum(p[0] for p in peer), sum(p[1] for p in peer)
    # What agent i hears from its peers: every other agent's obs and plan.
    recv_peer = [(peer_m - peer[r][0], peer_b - peer[r][1]) for r in team]
    recv_all = [(recv_peer[r][0] + world[r][0] + shared_m, recv_peer[r][1] + world[r][1] + shared_b)
                for r in team]  # fmt: skip
    # Each publication leaves its agent once per subscriber: obs and plan to every peer and
    # the recorder, cmd to the simulator and the recorder, belief to the recorder.
    egress = []
    for r in team:
        counts = traffic.per_robot.get(r, {})
        fan = {"obs": robots, "plan": robots, "cmd": 2, "belief": 1}
        egress.append(sum(counts.get(k, [0, 0])[1] * n for k, n in fan.items()))

    def per_s(pairs: list[tuple[int, int]], index: int, seconds: float) -> dict[str, float]:
        values = [p[index] / seconds for p in pairs]
        return {"mean": statistics.fmean(values), "max": max(values), "min": min(values)}

    by_kind = {
        kind: statistics.fmean(traffic.per_robot.get(r, {}).get(kind, [0, 0])[0] for r in team)
        / mission_s
        for kind in (*SENT_KINDS, *WORLD_KINDS)
    }
    return {
        "sent_msgs_per_mission_s": per_s(sent_all, 0, mission_s),
        "sent_bytes_per_mission_s": per_s(sent_all, 1, mission_s),
        "sent_msgs_per_wall_s": per_s(sent_all, 0, wall),
        "sent_bytes_per_wall_s": per_s(sent_all, 1, wall),
        "sent_by_kind_per_mission_s": by_kind,
        "derived_recv_peer_msgs_per_mission_s": per_s(recv_peer, 0, mission_s),
        "derived_recv_peer_bytes_per_mission_s": per_s(recv_peer, 1, mission_s),
        "derived_recv_peer_msgs_per_wall_s": per_s(recv_peer, 0, wall),
        "derived_recv_peer_bytes_per_wall_s": per_s(recv_peer, 1, wall),
        "derived_recv_all_msgs_per_mission_s": per_s(recv_all, 0, mission_s),
        "derived_recv_all_bytes_per_mission_s": per_s(recv_all, 1, mission_s),
        "derived_egress_bytes_per_wall_s": statistics.fmean(egress) / wall,
        "clock_bytes_mean": (shared[0]["bytes"] / shared[0]["messages"])
        if shared[0]["messages"]
        else None,
    }


# -- one row --------------------------------------------------------------------------------


@dataclass
class Row:
    """One measured mission (or one that failed: ``outcome`` and ``reason`` say why)."""

    robots: int
    hosts: int
    clock: str
    algorithm: str
    arena_m: float
    mission_s: float
    discovery: str = "connect"
    outcome: str = "error"
    reason: str = ""
    ok: bool = False  # ran the whole window to its time limit
    row_wall_s: float = 0.0  # the whole row: bed, mission, analysis
    run_wall_s: float | None = None  # the harness's wall time, spawn to cleanup
    startup_s: float | None = None
    sim_wall_s: float | None = None
    mission_time_s: float | None = None
    ticks: int | None = None
    ticks_per_wall_s: float | None = None
    mission_s_per_wall_s: float | None = None
    tick_timeouts: int | None = None
    decisions: int | None = None
    decisions_per_agent_per_mission_s: float | None = None
    decision_mean_ms: float | None = None
    decision_p50_ms: float | None = None
    decision_p95_ms: float | None = None
    agent_cpu_per_mission_s: dict[str, float] | None = None  # running window: mean, max
    agent_cpu_total_s: dict[str, float] | None = None  # the reports' cpu_s: mean, max
    sim_cpu_per_mission_s: float | None = None
    recorder_cpu_per_mission_s: float | None = None
    agent_netns: int | None = None  # distinct network namespaces the agents ran in
    barrier_timeouts: int | None = None
    obs_gaps: int | None = None
    dropped_messages: int | None = None
    recorded_fraction: dict[str, float] | None = None  # recorded / reported (obs, plan)
    traffic: dict[str, Any] | None = None
    rates: dict[str, Any] | None = None
    load_before: float | None = None
    load_after: float | None = None
    run_dir: str | None = None
    exit_codes: dict[str, int | None] = field(default_factory=dict)


def _mean_max(values: list[float]) -> dict[str, float] | None:
    return {"mean": statistics.fmean(values), "max": max(values)} if values else None


def _read_reports(run_dir: Path, robots: int) -> list[dict[str, Any]]:
    reports = []
    for robot in range(robots):
        with contextlib.suppress(OSError, ValueError):
            reports.append(json.loads((run_dir / f"agent-{robot}.json").read_text()))
    return reports


def measure_row(
    out: Path,
    mission: Path,
    *,
    robots: int,
    hosts: int,
    clock: str,
    algorithm: str,
    side: float,
    mission_s: float,
    seed: int,
    wall_limit_s: float | None,
    discovery: str = "connect",
) -> Row:
    """Run one mission on a fresh bed of ``hosts`` namespaces and measure it."""
    row = Row(robots, hosts, clock, algorithm, side, mission_s, discovery=discovery)
    started = time.monotonic()
    row.load_before = os.getloadavg()[0]
    suffix = "" if discovery == "connect" else f"-{discovery}"
    folder = out / f"n{robots}-h{hosts}-{clock}{suffix}"
    folder.mkdir(parents=True, exist_ok=True)
    stop = threading.Event()
    timer = threading.Timer(wall_limit_s, stop.set) if wall_limit_s else None
    sampler: CpuSampler | None = None
    try:
        spec = RunSpec(
            config=mission, case=CASE, run=0, seed=seed, algorithm=algorithm, robots=robots,
            noise=NOISE, time_limit_s=mission_s, clock=clock,
            hosts=str(folder / "hosts.toml"),
        )  # fmt: skip
        check_room(spec, load_mission(mission))
        with NetBed() as bed:
            bed.subnet("lan", SUBNET)
            beds = [bed.host(f"h{i}", {"lan": f"10.88.0.{i}"}) for i in range(1, hosts + 1)]
            (folder / "hosts.toml").write_text(hosts_text(beds, discovery))
            router = None
            if discovery == "router":
                client = CLIENT_FILE.replace("ADDRESS", beds[0].address)
                (folder / "client.json5").write_text(client.replace("PORT", str(ROUTER_PORT)))
                router = start_router(beds[0], folder / "router.log")
            run_dir = folder / "runs" / spec.run_id
            sampler = CpuSampler(run_dir, robots + 2)
            sampler.start()
            if timer is not None:
                timer.start()
            try:
                outcome = run_mission(spec, folder, stop)
            finally:
                if router is not None:
                    router.send_signal(signal.SIGINT)
                    router.wait(timeout=20)
    except KeyboardInterrupt:
        stop.set()
        raise
    except Exception as error:  # one broken row must not end the sweep
        log.exception("row %d robots, %d hosts, %s failed", robots, hosts, clock)
        row.reason = f"{type(error).__name__}: {error}"
        row.row_wall_s = time.monotonic() - started
        return row
    finally:
        if timer is not None:
            timer.cancel()
        if sampler is not None:
            sampler.halt.set()
            sampler.join()
    result, summary = outcome.result, outcome.summary
    row.outcome, row.reason = result.outcome, result.reason
    if stop.is_set() and result.reason == "interrupted":
        row.reason = f"the benchmark's wall-time limit ({wall_limit_s:g} s) was exceeded"
    row.run_wall_s, row.startup_s = result.wall_time_s, result.startup_s
    row.tick_timeouts, row.decisions = result.tick_timeouts, result.decisions
    row.exit_codes, row.run_dir = result.exit_codes, result.dir
    run_dir = Path(result.dir) if result.dir else folder
    reports = _read_reports(run_dir, robots)
    if summary is not None:
        row.sim_wall_s, row.mission_time_s, row.ticks = (
            summary.sim_wall_time_s, summary.mission_time_s, summary.ticks,
        )  # fmt: skip
        row.ok = summary.phase == "timeout" and math.isclose(
            summary.mission_time_s, mission_s, abs_tol=0.05
        )
        if summary.sim_wall_time_s > 0:
            row.ticks_per_wall_s = summary.ticks / summary.sim_wall_time_s
            row.mission_s_per_wall_s = summary.mission_time_s / summary.sim_wall_time_s
        if summary.mission_time_s > 0:
            row.decisions_per_agent_per_mission_s = (
                result.decisions / robots / summary.mission_time_s
            )
        if summary.running_monotonic is not None and sampler is not None:
            end = summary.running_monotonic + summary.sim_wall_time_s
            cpu = sampler.cpu_between(summary.running_monotonic, end)
            per_s = summary.mission_time_s or mission_s
            agents = [cpu[f"agent-{r}"] / per_s for r in range(robots) if f"agent-{r}" in cpu]
            row.agent_cpu_per_mission_s = _mean_max(agents)
            if "sim" in cpu:
                row.sim_cpu_per_mission_s = cpu["sim"] / per_s
            if "recorder" in cpu:
                row.recorder_cpu_per_mission_s = cpu["recorder"] / per_s
    if sampler is not None:
        spaces = {ns for role, ns in sampler.netns.items() if role.startswith("agent-")}
        row.agent_netns = len(spaces) or None
    if reports:
        row.agent_cpu_total_s = _mean_max([float(r.get("cpu_s", 0.0)) for r in reports])
        times = [float(t) for r in reports for t in r.get("decision_times_s", [])]
        if times:
            row.decision_mean_ms = 1000 * statistics.fmean(times)
            p50, p95 = np.percentile(times, [50, 95])
            row.decision_p50_ms, row.decision_p95_ms = 1000 * float(p50), 1000 * float(p95)
        row.barrier_timeouts = sum(int(r.get("barrier_timeouts", 0)) for r in reports)
        row.obs_gaps = sum(int(r.get("obs_gaps", 0)) for r in reports)
        row.dropped_messages = sum(int(r.get("dropped_total", 0)) for r in reports)
    if result.recording:
        try:
            traffic = read_traffic(Path(result.recording))
        except Exception as error:  # a broken recording is a note, not the end of the row
            log.exception("reading %s failed", result.recording)
            row.reason = f"{row.reason}; recording unreadable: {error}".lstrip("; ")
        else:
            row.traffic = asdict(traffic)
            row.traffic.pop("per_robot")
            row.rates = traffic_rates(traffic, robots, row.mission_time_s or mission_s)
            reported = {
                "obs": sum(int(r.get("obs_sent", 0)) for r in reports),
                "plan": sum(int(r.get("plans_sent", 0)) for r in reports),
            }
            row.recorded_fraction = {
                kind: traffic.whole_file.get(kind, 0) / n for kind, n in reported.items() if n
            }
    elif row.outcome != "error":
        row.reason = f"{row.reason}; no recording".lstrip("; ")
    row.load_after = os.getloadavg()[0]
    row.row_wall_s = time.monotonic() - started
    return row


# -- output ---------------------------------------------------------------------------------


def _git(*args: str) -> str:
    try:
        return subprocess.run(
            ["git", *args], cwd=ROOT, capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "?"


def machine() -> dict[str, Any]:
    """Cores, CPU, Python, kernel, Zenoh and the git commit (with uncommitted files)."""
    model = "?"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    try:
        zenoh = metadata.version("eclipse-zenoh")
    except metadata.PackageNotFoundError:
        zenoh = "?"
    changed = [line for line in _git("status", "--porcelain").splitlines() if line.strip()]
    return {
        "cores": os.cpu_count(),
        "cpu": model,
        "python": platform.python_version(),
        "kernel": platform.release(),
        "zenoh": zenoh,
        "commit": _git("rev-parse", "HEAD"),
        "uncommitted_files": len(changed),
        "load_at_start": os.getloadavg()[0],
    }


def _f(value: float | None, digits: int = 1) -> str:
    """A number for the table; ``-`` when there is none."""
    return "-" if value is None else f"{value:.{digits}f}"


def _rate(row: Row, key: str, scale: float = 1.0, digits: int = 1) -> str:
    entry = (row.rates or {}).get(key)
    return "-" if not entry else f"{entry['mean'] / scale:.{digits}f}"


# How the agents are linked: a full mesh found by gossip, or each a client of one router.
LINKS = {"connect": "mesh", "router": "router"}
COLUMNS = (
    "robots", "hosts", "clock", "links", "algorithm", "arena", "outcome", "discovery s",
    "ticks / wall s", "mission s / wall s", "tick timeouts",
    "agent CPU s / mission s (mean, max)", "decisions", "decision ms (mean, p50, p95)",
    "sent msg/s per robot", "sent kB/s per robot", "recv msg/s per agent (derived)",
    "recv kB/s per agent (derived)", "row wall s",
)  # fmt: skip


def _cells(row: Row) -> list[str]:
    """One table row's cells, in the order of ``COLUMNS``."""
    cpu = row.agent_cpu_per_mission_s
    outcome = row.outcome if row.ok or not row.reason else f"{row.outcome}: {row.reason}"
    return [
        str(row.robots), str(row.hosts), row.clock, LINKS[row.discovery], row.algorithm,
        f"{row.arena_m:g} m",
        outcome, _f(row.startup_s), _f(row.ticks_per_wall_s),
        _f(row.mission_s_per_wall_s, 2), _f(row.tick_timeouts, 0),
        f"{_f(cpu['mean'], 3)}, {_f(cpu['max'], 3)}" if cpu else "-",
        _f(row.decisions, 0),
        ", ".join(_f(v) for v in (row.decision_mean_ms, row.decision_p50_ms, row.decision_p95_ms)),
        _rate(row, "sent_msgs_per_mission_s"), _rate(row, "sent_bytes_per_mission_s", 1000, 2),
        _rate(row, "derived_recv_peer_msgs_per_mission_s"),
        _rate(row, "derived_recv_peer_bytes_per_mission_s", 1000, 2), f"{row.row_wall_s:.1f}",
    ]  # fmt: skip


def markdown(rows: list[Row], command: str, host: dict[str, Any]) -> str:
    """The table of every row, with the command line and the machine."""
    dirty = host["uncommitted_files"]
    lines = [
        "# Scaling: one swarm over several hosts",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {host['cores']} cores ({host['cpu']}), Python {host['python']}, "
        f"kernel {host['kernel']}, Zenoh {host['zenoh']}, commit `{host['commit']}`"
        + (f" with {dirty} uncommitted files" if dirty else "")
        + f"; 1-min load at the start {host['load_at_start']:.2f}.",
        "",
        "| " + " | ".join(COLUMNS) + " |",
        "|" + "---|" * len(COLUMNS),
    ]
    lines += ["| " + " | ".join(_cells(row)) + " |" for row in rows]
    lines += [
        "",
        "Per second means per mission second (multiply by mission s / wall s for wall-clock "
        "rates; the JSON has both). Sent: the agent's obs + plan + cmd + belief over the "
        "running window, counted in the recording. Received (derived, a model): every peer's "
        "obs and plan from the same recording; the JSON adds the agent's own pose and mic, "
        "the clock and the mission state. Bytes: MessagePack payloads, no Zenoh framing. "
        "Agent CPU: `/proc` over the running window. Decision ms: over every agent's "
        "`decision_times_s`. Discovery: spawning the first "
        "process to the mission running. Every host is a network namespace of this one "
        "machine: more hosts add network hops, not cores.",
        "",
    ]
    return "\n".join(lines)


def write_outputs(out: Path, rows: list[Row], command: str, host: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    document = {"benchmark": "scaling", "command": command, "machine": host,
                "rows": [asdict(r) for r in rows]}  # fmt: skip
    (out / "scaling.json").write_text(json.dumps(document, indent=2) + "\n")
    (out / "scaling.md").write_text(markdown(rows, command, host))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--robots", type=csv_ints, default=[4, 16, 32, 64], help="team sizes")
    parser.add_argument("--hosts", type=csv_ints, default=[1, 2, 4], help="host counts")
    parser.add_argument("--clocks", type=csv_words, default=["lockstep", "realtime"])
    parser.add_argument("--mission-s", type=float, default=10.0, help="mission seconds a row")
    parser.add_argument("--algorithm", default="bs-p")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--arena-m", type=float, help="arena side (default: 2 m, 4 m above 16)")
    parser.add_argument("--wall-limit-s", type=float, help="stop a run after this (wall s)")
    parser.add_argument(
        "--agent", action="append", default=[], metavar="KEY=VALUE",
        help="an [agent] setting of the mission, e.g. plan_rate_hz=1.0 (repeatable)",
    )  # fmt: skip
    parser.add_argument(
        "--discovery", choices=("connect", "router"), default="connect",
        help="connect: the agents in a full mesh (gossip); router: clients of one router",
    )  # fmt: skip
    parser.add_argument("--out", type=Path, default=ROOT / "bench-results")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    if bad := [c for c in args.clocks if c not in ("lockstep", "realtime")]:
        parser.error(f"--clocks: unknown clock {bad[0]!r} (lockstep, realtime)")
    if (why := probe()) is not None:
        parser.error(f"network namespaces are not available here: {why}")
    command = shlex.join(sys.orig_argv if argv is None else [sys.executable, __file__, *argv])
    host = machine()
    runs = args.out / "scaling-runs"
    rows: list[Row] = []
    try:
        for robots in args.robots:
            side = arena_side(robots, args.arena_m)
            mission = runs / f"mission-n{robots}.toml"
            mission.parent.mkdir(parents=True, exist_ok=True)
            # The sim gives up waiting just before the harness would (its wall-time limit,
            # 1.5 x mission + 60 s + 2 s per robot, counts from the first spawn).
            wait = 55.0 + 2.0 * robots
            text = mission_text(robots=robots, mission_s=args.mission_s,
                                algorithm=args.algorithm, side=side,
                                seed=args.seed, wait_s=wait)  # fmt: skip
            if args.agent:
                text += "\n[agent]\n" + "\n".join(args.agent) + "\n"
            mission.write_text(text)
            for hosts in args.hosts:
                for clock in args.clocks:
                    log.info("row: %d robots, %d hosts, %s", robots, hosts, clock)
                    row = measure_row(
                        runs, mission, robots=robots, hosts=hosts, clock=clock,
                        algorithm=args.algorithm, side=side, mission_s=args.mission_s,
                        seed=args.seed, wall_limit_s=args.wall_limit_s,
                        discovery=args.discovery,
                    )  # fmt: skip
                    rows.append(row)
                    log.info(
                        "row done in %.1f s: %s %s; startup %s s, %s mission s / wall s",
                        row.row_wall_s, row.outcome, row.reason, _f(row.startup_s),
                        _f(row.mission_s_per_wall_s, 2),
                    )  # fmt: skip
                    write_outputs(args.out, rows, command, host)
    except KeyboardInterrupt:
        log.warning("interrupted: %d rows written", len(rows))
        write_outputs(args.out, rows, command, host)
        return 130
    write_outputs(args.out, rows, command, host)
    print(markdown(rows, command, host))
    return 0 if all(r.ok for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
