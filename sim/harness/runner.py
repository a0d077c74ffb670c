"""One mission run: ``swarm-sim`` plus one ``swarm-agent`` process per robot, over Zenoh.

The processes meet on loopback: the simulator listens on a free port, every agent
connects to it and listens on a port of its own, and Zenoh's gossip links the agents to
each other directly, so robot-to-robot traffic does not pass through the simulator.
Multicast scouting is off, and each run has its own namespace, so runs never mix.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec

from sim.engine import run_inprocess
from sim.harness.faults import (
    FaultInjector,
    agent_fault_args,
    applied_process_faults,
    parse_run_faults,
    sim_fault_args,
)
from sim.harness.hosts import LOOPBACK, SSH_LOST, Host, Placement, load_hosts
from sim.harness.ports import free_tcp_port, unique_namespace
from sim.harness.processes import (
    Child,
    child_environment,
    console_script,
    send_signal,
    spawn,
    stop_all,
)
from sim.harness.results import RunResult
from sim.placement import placement_problem
from swarm_agent.config import (
    Case,
    MissionFile,
    ResolvedMission,
    load_mission,
    replace,
    write_resolved,
)
from swarm_agent.errors import ConfigError
from swarm_agent.faults import BRIDGE_TARGET, SIM_TARGET, Fault, ProcessFault
from swarm_agent.protocol import Keys
from swarm_agent.report import AgentReport, encode_report
from swarm_agent.summary import (
    AgentTotals,
    MissionSummary,
    read_summary,
    read_totals,
    write_summary,
)
from swarm_agent.transport import NETWORK_RUNTIME, zenoh_config

log = logging.getLogger("swarm_mission")

AGENT_EXIT_GRACE_S = 5.0
LOOPBACK_LISTEN = "tcp/127.0.0.1:0"  # every process of a run listens on loopback only
# Every agent gone but the judge still there (a stopped simulator): end the run after this.
JUDGE_ALONE_S = 3.0
RECORDER_READY_S = 10.0
RECORDING_FILE = "recording.mcap"
RESOLVED_FILE = "mission.json"  # the run's resolved mission, read by its every process
RECORDER_EXIT_S = 10.0
PROCESSES, INPROCESS, FAKE_EPUCK = "processes", "inprocess", "fake-epuck"
BACKENDS = (PROCESSES, INPROCESS, FAKE_EPUCK)
LEGACY_BACKENDS = {"sim": PROCESSES}  # results written before the in-process engine
SUMMARY_FILES = {PROCESSES: "sim.json", INPROCESS: "sim.json", FAKE_EPUCK: "supervisor.json"}


@dataclass(frozen=True)
class RunSpec:
    """Everything that makes one run what it is."""

    config: Path
    case: str
    run: int
    seed: int
    algorithm: str
    robots: int
    noise: str
    time_limit_s: float
    clock: str | None = None
    namespace: str | None = None
    lease_ms: int | None = None
    case_in_file: bool = True
    extra_agent_args: tuple[str, ...] = ()
    backend: str = "processes"
    record: bool = True
    faults: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()  # extra endpoints every process connects to, e.g. a router
    hosts: str | None = None  # a hosts file placing the processes (sim/harness/hosts.py)

    def __post_init__(self) -> None:
        # Specs written before the in-process engine name the process backend "sim".
        object.__setattr__(self, "backend", LEGACY_BACKENDS.get(self.backend, self.backend))

    @property
    def run_id(self) -> str:
        return f"{self.case}-{self.algorithm}-{self.noise}-r{self.run}"

    def to_dict(self) -> dict[str, Any]:
        """Everything needed to run it again (``swarm-mission rerun``), as JSON values."""
        spec = dataclasses.asdict(self)
        spec["config"] = str(self.config)
        spec["extra_agent_args"] = list(self.extra_agent_args)
        spec["faults"] = list(self.faults)
        spec["connect"] = list(self.connect)
        return spec

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunSpec:
        known = {f.name for f in dataclasses.fields(cls)}
        fields = {key: value for key, value in data.items() if key in known}
        fields["config"] = Path(fields["config"])
        fields["extra_agent_args"] = tuple(fields.get("extra_agent_args", ()))
        fields["faults"] = tuple(fields.get("faults", ()))
        fields["connect"] = tuple(fields.get("connect", ()))
        return cls(**fields)


@dataclass
class RunOutcome:
    """A run's results row, the judge's summary and every agent's report."""

    spec: RunSpec
    result: RunResult
    summary: MissionSummary | None = None
    # In-process runs: the agents' reports, for ``store_run`` to write.
    reports: list[AgentReport] = field(default_factory=list)


def lease_ms(spec: RunSpec) -> int:
    """The Zenoh lease: ``spec.lease_ms``, else 2 s, plus 0.25 s per robot beyond 8.

    Short, so that a dead agent is noticed fast; longer for big teams, because every
    process of a run starts on this host at once, and on 2 cores 17 Python processes
    importing numpy can starve a session's keep-alives past 2 s: peers then see an agent
    leave and come back during start-up.
    """
    if spec.lease_ms is not None:
        return spec.lease_ms
    return 2000 + 250 * max(0, spec.robots - 8)


def zenoh_args(spec: RunSpec, namespace: str, placement: Placement = LOOPBACK) -> list[str]:
    """The Zenoh options every process of a run gets, whatever its role and host."""
    connect = [arg for endpoint in spec.connect for arg in ("--connect", endpoint)]
    scouting = [] if placement.discovery == "multicast" else ["--no-multicast"]
    return ["--namespace", namespace, *scouting, "--lease-ms", str(lease_ms(spec)), *connect]


def endpoints(
    placement: Placement, host: Host, process: str, *, port: int = 0, connect: Sequence[str] = ()
) -> list[str]:
    """Where one process on ``host`` listens and what it connects to, by the placement's
    discovery: the world's endpoint (``connect``), none (``multicast``: found by scouting)
    or only its host's Zenoh file (``router``: a client of the lab's router)."""
    if placement.discovery == "router":
        return ["--zenoh-config", str(host.config_for(process))]
    listen = ["--listen", host.listen(port)]
    if placement.discovery == "multicast":
        return listen
    return [*listen, *(arg for endpoint in connect for arg in ("--connect", endpoint))]


def _wall_limit(spec: RunSpec) -> float:
    # Real time may be as slow as 1x; lockstep is much faster. Leave room for set-up,
    # which grows with the team: each agent takes about a CPU second to start.
    return spec.time_limit_s * 1.5 + 60.0 + 2.0 * spec.robots


@dataclass(frozen=True)
class RunNetwork:
    """Where a run's world listens, and the endpoints of the processes of its stack."""

    placement: Placement
    port: int
    judge_name: str = "sim"  # the judge's process name ("supervisor" on the fake lab)

    @property
    def endpoint(self) -> str:
        return self.placement.world.listen(self.port)

    @property
    def judge(self) -> list[str]:
        """The judge (simulator or supervisor) listens on the world's endpoint."""
        world = self.placement.world
        return endpoints(self.placement, world, self.judge_name, port=self.port)

    def stack(self, process: str) -> list[str]:
        """The rest of the world's stack (fake robots, e-puck bridge) on the world's host."""
        return endpoints(self.placement, self.placement.world, process, connect=[self.endpoint])

    def agent(self, robot: int, recorder: Sequence[str]) -> list[str]:
        host = self.placement.agent(robot)
        return endpoints(self.placement, host, f"agent-{robot}", connect=[self.endpoint, *recorder])


def _sim_commands(
    spec: RunSpec, run_dir: Path, world: RunNetwork, zenoh_common: list[str], faults: list[Fault]
) -> list[tuple[str, list[str]]]:
    """The headless world: ``swarm-sim`` judges the mission and plays every bridge."""
    sim_cmd = [
        *console_script("swarm-sim"),
        *sim_fault_args(faults),
        "--mission", str(run_dir / RESOLVED_FILE),
        "--summary", str(run_dir / SUMMARY_FILES[spec.backend]),
        *world.judge,
        *zenoh_common,
    ]  # fmt: skip
    if spec.record:
        sim_cmd += ["--wait-for", "recorder"]  # see _start_recorder
    return [("swarm-sim", sim_cmd)]


def _fake_lab_commands(
    spec: RunSpec, run_dir: Path, world: RunNetwork, zenoh_common: list[str], faults: list[Fault]
) -> list[tuple[str, list[str]]]:
    """The lab's own stack on fake robots: every byte to a robot is the e-puck2 protocol.

    ``swarm-supervisor`` judges (it is first: the run ends when it exits), the fake robots
    publish their poses as the mocap bridge would, and ``swarm-epuck-bridge`` talks TCP.
    """
    ports = {robot: free_tcp_port() for robot in range(spec.robots)}
    case = ["--case", spec.case] if spec.case_in_file else []
    supervisor = [
        *console_script("swarm-supervisor"),
        "--config", str(spec.config),
        *case,
        "--robots", ",".join(str(r) for r in ports),
        "--summary", str(run_dir / SUMMARY_FILES[spec.backend]),
        *world.judge,
        *zenoh_common,
    ]  # fmt: skip
    fake = [
        *console_script("swarm-fake-epuck"),
        "--config", str(spec.config),
        *case,
        "--robots", str(spec.robots),
        "--seed", str(spec.seed),
        "--noise", spec.noise,
        *(arg for robot, port in ports.items() for arg in ("--robot", f"{robot}={port}")),
        "--publish-poses",
        "--trace", str(run_dir / "fake-trace.csv"),
        *world.stack("fake-epuck"),
        *zenoh_common,
    ]  # fmt: skip
    bridge = [
        *console_script("swarm-epuck-bridge"),
        "--config", str(spec.config),
        *(arg for robot, port in ports.items() for arg in ("--robot", f"{robot}=127.0.0.1:{port}")),
        *world.stack("epuck-bridge"),
        *zenoh_common,
    ]  # fmt: skip
    return [
        ("swarm-supervisor", supervisor),
        ("swarm-fake-epuck", fake),
        ("swarm-epuck-bridge", bridge),
    ]


def run_mission(spec: RunSpec, out_dir: Path, stop: threading.Event) -> RunOutcome:
    """Run one mission to its end and clean up every process, whatever happens."""
    check_backend(spec)
    if spec.backend == INPROCESS:
        return store_run(simulate(spec, resolve_run(spec)), out_dir)
    return _run_processes(spec, out_dir, stop)


def check_backend(spec: RunSpec) -> None:
    """What a backend cannot run is one line naming ``--backend``, before any run."""
    if spec.backend not in BACKENDS:
        raise ConfigError(
            "--backend", f"unknown backend {spec.backend!r}; one of {', '.join(BACKENDS)}"
        )
    if spec.hosts and spec.backend == INPROCESS:
        raise ConfigError("--hosts", "the inprocess backend runs on this host; use processes")
    if spec.hosts and spec.faults:
        raise ConfigError("--hosts", f"{spec.run_id}: faults are injected on one host only")
    if spec.backend != INPROCESS:
        return
    if spec.faults:
        raise ConfigError("--backend", f"{spec.run_id}: inprocess runs no faults; use processes")
    if spec.clock == "realtime":
        raise ConfigError("--backend", "inprocess runs the lockstep clock only; use processes")
    if spec.extra_agent_args or spec.connect:
        raise ConfigError("--backend", "inprocess takes no agent arguments or endpoints")


def check_room(spec: RunSpec, mission: MissionFile, *, field: str | None = None) -> None:
    """Robots that cannot start apart are one line before any process starts, naming
    ``field`` (e.g. ``--robots``) or else the case's start."""
    if spec.case_in_file:
        index = next(i for i, case in enumerate(mission.cases) if case.name == spec.case)
        case, where = mission.cases[index], f"cases[{index}].start"
    else:
        case = Case(name=spec.case, start=(0.0, 0.0), source=mission.source.position)
        where = "mission.robots"
    problem = placement_problem(mission.arena, case, spec.robots, mission.sim.start_spacing_m)
    if problem is not None:
        source = None if field else str(spec.config)
        raise ConfigError(field or where, f"{spec.case}: {problem}", source=source)


def resolve_run(spec: RunSpec) -> ResolvedMission:
    """The mission of ``spec`` with its overrides applied, once for every process of it."""
    mission = load_mission(spec.config)
    mission = replace(mission, source=replace(mission.source, noise=spec.noise))
    if spec.clock:
        mission = replace(mission, sim=replace(mission.sim, clock=spec.clock))
    if spec.case_in_file:
        case = mission.case(spec.case)
    else:
        case = Case(name=spec.case, start=(0.0, 0.0), source=mission.source.position)
    if mission.sim.clock != "lockstep" and spec.backend == INPROCESS:
        raise ConfigError("sim.clock", "--backend inprocess runs the lockstep clock only")
    return ResolvedMission(
        mission=mission, case=case, robots=spec.robots, seed=spec.seed, algorithm=spec.algorithm
    )


def simulate(spec: RunSpec, resolved: ResolvedMission) -> RunOutcome:
    """One in-process run: a pure function of its inputs (bar the wall and CPU times), so
    it can run in a worker process or on a Dask cluster; ``store_run`` writes its files."""
    started = time.monotonic()
    try:
        run = run_inprocess(
            resolved.mission,
            resolved.case,
            robots=resolved.robots,
            seed=resolved.seed,
            algorithm=resolved.algorithm,
        )
    except Exception as error:  # one broken run must not end a study
        log.exception("run %s failed in the engine", spec.run_id)
        result = build_result(
            spec, None, [], wall=time.monotonic() - started, exit_codes={}, namespace="",
            run_dir=None, phase="aborted", reason=f"the engine failed: {error}",
        )  # fmt: skip
        return RunOutcome(spec, result)
    totals = [msgspec.convert(report, AgentTotals, from_attributes=True) for report in run.reports]
    result = build_result(
        spec,
        run.summary,
        totals,
        wall=time.monotonic() - started,
        exit_codes={},
        namespace="",
        run_dir=None,
    )
    return RunOutcome(spec, result, run.summary, run.reports)


def store_run(outcome: RunOutcome, out_dir: Path) -> RunOutcome:
    """Write an in-process run's summary and reports where the processes write theirs."""
    run_dir = out_dir / "runs" / outcome.spec.run_id
    clear_run_files(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    if outcome.summary is not None:
        write_summary(run_dir / SUMMARY_FILES[INPROCESS], outcome.summary)
    for robot, report in enumerate(outcome.reports):
        (run_dir / f"agent-{robot}.json").write_bytes(encode_report(report))
    outcome.result.dir = str(run_dir)
    return outcome


def clear_run_files(run_dir: Path) -> None:
    """Remove what an earlier run left in ``run_dir``: a summary that outlives its run
    would be read as this run's if this run's judge wrote none."""
    if not run_dir.is_dir():
        return
    for pattern in ("*.json", "*.log", "*.mcap", "*.png", "fake-trace.csv"):
        for path in run_dir.glob(pattern):
            path.unlink(missing_ok=True)


def _run_processes(spec: RunSpec, out_dir: Path, stop: threading.Event) -> RunOutcome:
    """The run as OS processes over Zenoh."""
    faults = parse_run_faults(spec.faults, spec.robots, spec.backend)
    run_id = spec.run_id
    run_dir = out_dir / "runs" / run_id
    namespace = spec.namespace or unique_namespace("m", spec.case, str(spec.run))
    placement = load_hosts(spec.hosts) if spec.hosts else LOOPBACK
    lab = spec.backend == FAKE_EPUCK
    world_net = RunNetwork(placement, free_tcp_port(), "supervisor" if lab else "sim")
    endpoint = world_net.endpoint
    zenoh_common = zenoh_args(spec, namespace, placement)
    env = child_environment()
    if not placement.on_loopback:
        env["ZENOH_RUNTIME"] = NETWORK_RUNTIME  # a host may go away (transport.py)

    def start(name: str, host: Host, command: list[str], log_name: str) -> Child:
        return spawn(name, host.command(command, env), run_dir / log_name, env=env)

    clear_run_files(run_dir)
    lockstep = False
    if not lab:
        resolved = resolve_run(spec)
        write_resolved(run_dir / RESOLVED_FILE, resolved)
        lockstep = resolved.mission.sim.clock == "lockstep"
    commands = _fake_lab_commands if lab else _sim_commands
    world = commands(spec, run_dir, world_net, zenoh_common, faults)
    children: list[Child] = []
    agents: list[Child] = []
    agent_commands: dict[int, list[str]] = {}
    started = time.monotonic()
    injector: FaultInjector | None = None
    interrupted: str | None = None
    try:
        for name, command in world:
            log_name = f"{name.removeprefix('swarm-')}.log"
            children.append(start(name, placement.world, command, log_name))
        recorder_connect: list[str] = []
        recorder: Child | None = None
        if spec.record:
            recorder, recorder_connect = _start_recorder(
                run_dir, world_net, zenoh_common, stop, spec.robots, start=start
            )
            children.append(recorder)
        for robot in range(spec.robots):
            mission_args = (
                ["--config", str(spec.config), "--algorithm", spec.algorithm,
                 "--seed", str(spec.seed), "--robots", str(spec.robots)]
                if lab
                else ["--mission", str(run_dir / RESOLVED_FILE)]
            )  # fmt: skip
            agent_cmd = [
                *console_script("swarm-agent"),
                "--id", str(robot),
                *mission_args,
                "--clock", "wall" if lab else "sim",
                "--exit-on-end",
                "--stats", str(run_dir / f"agent-{robot}.json"),
                *world_net.agent(robot, recorder_connect),
                *zenoh_common,
                *agent_fault_args(faults),
                *spec.extra_agent_args,
            ]  # fmt: skip
            agent_commands[robot] = agent_cmd
            host = placement.agent(robot)
            agent = start(f"swarm-agent {robot}", host, agent_cmd, f"agent-{robot}.log")
            children.append(agent)
            agents.append(agent)
        if faults:
            injector = FaultInjector(
                faults,
                Keys(namespace),
                _observer_config(endpoint, lease_ms(spec)),
                _fault_action(children, agents, agent_commands, run_dir),
                simulated_clock=not lab,
            )
            injector.start()
        frozen = injector.judge_stopped if injector is not None else None
        interrupted = _wait(children[0], agents, spec, stop, judge_stopped=frozen)
        judge_failed = children[0].returncode not in (0, None)
        if recorder is not None and not interrupted and not judge_failed:
            # It leaves by itself after the final state (--exit-on-end); a SIGINT while
            # it finishes the file and shuts down would only cut that short.
            _wait_exit(recorder, RECORDER_EXIT_S, stop)
    finally:
        if injector is not None and injector.judge_stopped():
            send_signal(children[0], signal.SIGKILL)  # frozen by the fault: nothing to save
        applied = injector.close() if injector is not None else []
        stop_all(children)
    wall = time.monotonic() - started
    recording = run_dir / RECORDING_FILE
    judge = children[0] if children else None
    # A summary counts only from a judge this run started that exited cleanly.
    summary = read_summary(run_dir / SUMMARY_FILES[spec.backend])
    if judge is None or judge.returncode != 0:
        summary = None
    totals = [read_totals(run_dir / f"agent-{r}.json") for r in range(spec.robots)]
    phase = summary.phase if summary is not None else "aborted"
    reason = summary.reason if summary is not None else ""
    if summary is None:
        if judge is not None and judge.returncode not in (0, None):
            reason = judge_failure(judge)
        reason = reason or "no summary"
        if judge is not None and not interrupted:
            log.error("%s gave no summary; last lines of its log:\n%s", judge.name, judge.tail())
    broken = broken_lockstep(summary, faults) if summary is not None and lockstep else None
    if broken is not None and phase != "aborted":
        phase, reason = "aborted", broken
    if interrupted:
        phase, reason = "aborted", interrupted
    hit = [f for f, _ in applied_process_faults(applied) if f.target == SIM_TARGET]
    if hit and phase != "found":
        reason = f"{reason} after fault {hit[0]}"
    result = build_result(
        spec,
        summary,
        totals,
        wall=wall,
        exit_codes={c.name: c.returncode for c in children},
        namespace=namespace,
        run_dir=run_dir,
        phase=phase,
        reason=reason,
        recording=recording if spec.record and recording.exists() else None,
        faults=applied,
    )
    running = summary.running_monotonic if summary is not None else None
    # From spawning the first process to the mission running (monotonic: one clock per host).
    result.startup_s = running - started if running is not None else None
    return RunOutcome(spec, result, summary)


def broken_lockstep(summary: MissionSummary, faults: Sequence[Fault]) -> str | None:
    """A lockstep run whose world went on without some agent that no fault of this run
    took away (a host cut off, a machine too loaded to answer in ``sim.tick_timeout_s``)
    is not the run its seed makes: the reason it is aborted, naming them; None if fine."""
    faulted = {f.target for f in faults if isinstance(f, ProcessFault)}
    lost = [robot for robot in summary.lost_agents if robot not in faulted]
    if not lost:
        return None
    outcome = f"{summary.phase} at {summary.mission_time_s:.1f} s"
    return f"lockstep broken: the world went on without agents {lost} ({outcome})"


def judge_failure(judge: Child) -> str:
    """Why the judge gave no summary, in its own words: our console scripts end with one
    ``NAME: error: ...`` line; a signal or a traceback is a crash."""
    code = judge.returncode
    command = judge.process.args
    if code == SSH_LOST and isinstance(command, list) and command[:1] == ["ssh"]:
        return f"{judge.name} lost its ssh session (host or link gone)"
    if code is not None and code < 0:
        return f"{judge.name} crashed ({signal.Signals(-code).name})"
    said = [line for line in judge.tail(20).splitlines() if ": error: " in line]
    if said:
        return f"{judge.name} failed: {said[-1].split(': error: ', 1)[1]}"
    return f"{judge.name} crashed (exit {code})"


def build_result(
    spec: RunSpec,
    summary: MissionSummary | None,
    totals: Sequence[AgentTotals | None],
    *,
    wall: float,
    exit_codes: dict[str, int | None],
    namespace: str,
    run_dir: Path | None,
    phase: str | None = None,
    reason: str | None = None,
    recording: Path | None = None,
    faults: list[dict[str, Any]] | None = None,
) -> RunResult:
    """The results row of one run, whichever backend ran it (no summary: aborted)."""
    if phase is None:
        phase = summary.phase if summary is not None else "aborted"
    if reason is None:
        reason = summary.reason if summary is not None else ""
    success = phase == "found" and summary is not None
    reported_time = summary.mission_time_s if success and summary else spec.time_limit_s
    ideal = summary.ideal_time_s if summary is not None else None
    ideal = math.nan if ideal is None else ideal
    agents = [t or AgentTotals() for t in totals]
    dropped = {"sim": summary.dropped_total if summary is not None else 0}
    dropped.update({f"agent-{robot}": t.dropped_total for robot, t in enumerate(agents)})
    return RunResult(
        run_id=spec.run_id,
        case=spec.case,
        algorithm=spec.algorithm,
        noise=spec.noise,
        run=spec.run,
        seed=spec.seed,
        robots=spec.robots,
        success=success,
        outcome=phase,
        reason=reason,
        found_by=summary.who if summary is not None else None,
        mission_time_s=reported_time,
        ideal_time_s=ideal,
        time_ratio=reported_time / ideal if ideal > 0 else None,
        collisions=summary.collisions if summary is not None else 0,
        wall_time_s=wall,
        sim_wall_time_s=summary.sim_wall_time_s if summary is not None else 0.0,
        tick_timeouts=summary.tick_timeouts if summary is not None else 0,
        decisions=sum(t.decisions for t in agents),
        samples=sum(t.samples for t in agents),
        dropped_messages=dropped,
        exit_codes=exit_codes,
        namespace=namespace,
        dir=str(run_dir) if run_dir is not None else None,
        recording=str(recording) if recording is not None else None,
        faults=faults or [],
        ended_wall=time.time(),
        spec=spec.to_dict(),
    )


def _observer_config(endpoint: str, lease: int) -> Any:
    """A Zenoh configuration for the harness's own session (fault timing)."""
    args = argparse.Namespace(
        zenoh_config=None,
        mode="peer",
        connect=[endpoint],
        listen=[LOOPBACK_LISTEN],  # the harness stays on loopback (docs/security.md)
        no_multicast=True,
        lease_ms=lease,
    )
    return zenoh_config(args)


def _fault_action(
    children: list[Child],
    agents: list[Child],
    agent_commands: dict[int, list[str]],
    run_dir: Path,
) -> Any:
    """What a process fault does to this run's processes (see ``FaultInjector``)."""
    judge = children[0]
    current = {robot: agent for robot, agent in enumerate(agents)}
    restarts = dict.fromkeys(agent_commands, 0)

    def act(fault: ProcessFault) -> str:
        if fault.target == SIM_TARGET:
            target = judge
        elif fault.target == BRIDGE_TARGET:
            [target] = [c for c in children if c.name == "swarm-epuck-bridge"]
        else:
            target = current[int(fault.target)]
        if fault.action == "kill":
            send_signal(target, signal.SIGKILL)
            return f"SIGKILL to {target.name} (pid {target.process.pid})"
        if fault.action == "stop":
            send_signal(target, signal.SIGSTOP)
            return f"SIGSTOP to {target.name} (pid {target.process.pid})"
        robot = int(fault.target)
        note = ""
        if target.returncode is None:
            send_signal(target, signal.SIGKILL)
            target.process.wait()
            note = "SIGKILL, then "
        restarts[robot] += 1
        name = f"swarm-agent {robot} (restart {restarts[robot]})"
        log_path = run_dir / f"agent-{robot}-restart{restarts[robot]}.log"
        agent = spawn(name, agent_commands[robot], log_path)
        children.append(agent)
        agents.append(agent)
        current[robot] = agent
        return f"{note}started again (pid {agent.process.pid})"

    return act


def _start_recorder(
    run_dir: Path,
    world: RunNetwork,
    zenoh_common: list[str],
    stop: threading.Event,
    robots: int,
    *,
    start: Callable[[str, Host, list[str], str], Child],
) -> tuple[Child, list[str]]:
    """``swarm-record`` on the run's namespace, subscribed before any agent starts.

    With ``--hold-start`` it declares ``ready/recorder`` once commands from every agent
    arrive, and ``swarm-sim --wait-for recorder`` starts the mission only then: every
    agent's link to the recorder is up before the first tick that counts.

    Returns the child and the ``--connect`` arguments that link an agent to it directly
    (peers do not route for each other, and a link found by gossip can come up only after
    the mission started: then the agent's first commands are missing); none if it is not
    ready, so that no agent waits for a recorder that is not there. Found by multicast
    scouting or through a router, the agents need no such link.
    """
    placement = world.placement
    port = free_tcp_port()
    listen = placement.recorder.listen(port)
    network = endpoints(placement, placement.recorder, "recorder", port=port,
                        connect=[world.endpoint])  # fmt: skip
    command = [
        *console_script("swarm-record"),
        "--out", str(run_dir / RECORDING_FILE),
        "--exit-on-end",
        "--hold-start", str(robots),
        *network,
        *zenoh_common,
    ]  # fmt: skip
    recorder = start("swarm-record", placement.recorder, command, "record.log")
    deadline = time.monotonic() + RECORDER_READY_S
    while "recording swarm/" not in recorder.tail(20):
        if recorder.returncode is not None or time.monotonic() > deadline:
            log.warning("swarm-record is not recording; the run goes on:\n%s", recorder.tail())
            return recorder, []
        if stop.wait(0.05):
            return recorder, []
    if placement.discovery != "connect":
        return recorder, []
    return recorder, [listen]


def _wait_exit(child: Child, timeout: float, stop: threading.Event) -> None:
    deadline = time.monotonic() + timeout
    while child.returncode is None and time.monotonic() < deadline and not stop.wait(0.05):
        pass


def _wait(
    judge: Child,
    agents: list[Child],
    spec: RunSpec,
    stop: threading.Event,
    *,
    judge_stopped: Callable[[], bool] | None = None,
) -> str | None:
    """Wait for the judge (simulator or supervisor) to end the mission.

    Returns why the run was cut short, or None if the judge ended it. A judge that is still
    there when every agent has left gets ``JUDGE_ALONE_S`` to end the mission, none if a
    fault stopped it.
    """
    sim = judge
    deadline = time.monotonic() + _wall_limit(spec)
    reported: set[str] = set()
    alone_since: float | None = None
    while sim.returncode is None:
        if stop.wait(0.05):
            return "interrupted"
        if time.monotonic() > deadline:
            log.error("run %s/%d exceeded its wall-time limit: stopping it", spec.case, spec.run)
            return "wall-time limit exceeded"
        if all(agent.returncode is not None for agent in agents):
            alone_since = alone_since or time.monotonic()
            frozen = judge_stopped is not None and judge_stopped()
            if frozen or time.monotonic() - alone_since > JUDGE_ALONE_S:
                log.error("every agent left and %s did not end the mission: stopping it", sim.name)
                return f"every agent left; {sim.name} did not end the mission"
        else:
            alone_since = None
        for agent in agents:
            code = agent.returncode
            if code is not None and code != 0 and agent.name not in reported:
                reported.add(agent.name)
                log.warning(
                    "%s exited with code %s; the swarm goes on:\n%s", agent.name, code, agent.tail()
                )
    # The simulator ended the mission; agents leave by themselves on the final state.
    agent_deadline = time.monotonic() + AGENT_EXIT_GRACE_S
    while any(a.returncode is None for a in agents) and time.monotonic() < agent_deadline:
        if stop.wait(0.05):
            return "interrupted"
    return None
