"""``swarm-mission scan``: map a signal field with one robot driving a lawnmower path.

One robot runs the ``lawnmower`` algorithm (``swarm_agent.algorithms.lawnmower``) from
the case's start over the arena minus ``agent.arena_margin_m``, rows ``--spacing`` apart,
and the filtered samples it takes (exactly what it shares with its peers) are written as
an ``x,y,spl`` CSV for ``swarm-map`` and for the simulator's ``measured`` source.

How the scan runs and ends. It is an ordinary one-robot mission of the existing runner
(``sim.harness.runner.run_mission``), on a mission file derived from CONFIG and written
next to the logs (``scan.toml``): one robot, ``lawnmower`` with the chosen spacing, the
chosen case only, a success radius of 0.1 mm (so the mission is not "found" on the way:
the judge needs the source's position, and a row may pass near it), and a time limit
computed from the path: its length at the nominal speed, plus a share for the turns at
the row ends and a fixed margin (``scan_time_limit``). The mission therefore ends as a
``timeout`` a little after the robot has finished; once done, the lawnmower keeps the
robot where it is, and the samples it takes while it stands there at the end are
dropped from the CSV (one is kept). The runner stays untouched.

How the samples are collected. The scan command opens its own Zenoh session, listening
on a free loopback port, and subscribes to the robot's ``obs`` key in the run's
namespace (``ObsBatch``: the samples after the agent's outlier filter and smoothing,
with positions from the pose the agent had). The agent is told to connect to it as
well (``RunSpec.extra_agent_args``), because the runner chooses the simulator's port
itself. Batches carry sequence numbers, so a missing batch is detected and reported.
This needs no recording and no change to the agent, and it is what any peer sees, so it
works the same with ``--backend fake-epuck`` (the lab's own stack) and in the lab.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
import threading
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from sim.examples import resolve_mission_path
from sim.harness.ports import free_tcp_port, unique_namespace
from sim.harness.runner import BACKENDS, PROCESSES, RunSpec, run_mission
from sim.maps.field_map import FieldSamples, write_samples
from swarm_agent.algorithms import registry
from swarm_agent.algorithms.lawnmower import Lawnmower, LawnmowerParams, path_length
from swarm_agent.config import NOISE_VARIANTS, Case, MissionFile, load_mission, parse_mission
from swarm_agent.console import LEVELS, stop_on_signals
from swarm_agent.errors import ConfigError
from swarm_agent.protocol import DropCounter, EdgeDecoder, Keys, ObsBatch
from swarm_agent.transport import opened_session, payload_handler

log = logging.getLogger("swarm_mission")

ALGORITHM = "lawnmower"
SCAN_RADIUS_M = 1e-4
"""The derived mission's success radius: small enough that no row ends the scan."""
TURN_ALLOWANCE_S = 1.5
"""Time per turn of the path (turning in place, slowing down), on top of the path at V."""
TIME_MARGIN_S = 10.0
STILL_M = 0.002
"""A trailing sample closer than this to the last one was taken standing still."""


def add_scan_parser(commands: Any) -> None:
    scan = commands.add_parser(
        "scan",
        help="map the signal field: one robot drives a lawnmower path, samples go to a CSV",
        description=(
            "Drive one robot along a lawnmower (boustrophedon) path over the arena minus "
            "agent.arena_margin_m, rows --spacing apart, and write the filtered samples it "
            "takes as CSV (header x,y,spl; metres, dB). Draw it with swarm-map; use it as "
            "source.kind = 'measured'."
        ),
    )
    scan.set_defaults(func=scan_command)
    scan.add_argument("config", type=Path, help="mission file (TOML)")
    scan.add_argument("--case", help="case whose start and source to use (default: the first)")
    scan.add_argument("--out", type=Path, help="CSV to write (default: DIR/scan-CASE.csv)")
    scan.add_argument(
        "--spacing",
        type=float,
        help="largest distance between rows in m (default: algorithms.lawnmower.spacing_m, 0.2)",
    )
    scan.add_argument("--noise", choices=NOISE_VARIANTS, help="noise variant (default: the file's)")
    scan.add_argument("--seed", type=int, help="seed of the world and the robot (default: file's)")
    scan.add_argument(
        "--backend",
        choices=BACKENDS,
        default=PROCESSES,
        help=(
            "processes (default), inprocess (lockstep, one Python process) or fake-epuck: "
            "the lab's stack on a fake robot, in real time"
        ),
    )
    scan.add_argument("--dir", type=Path, help="logs and derived mission (default: runs/scan-...)")
    scan.add_argument("--log-level", choices=LEVELS, default="info")


# -- the derived mission ---------------------------------------------------------------------


def _toml_key(key: str) -> str:
    return json.dumps(key)


def _toml_value(value: Any) -> str:
    """One TOML value, tables inline. JSON strings are valid TOML basic strings."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        items = ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{" + items + "}"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def toml_document(data: dict[str, Any]) -> str:
    """``data`` (a parsed TOML document) as TOML text, one top-level key per line."""
    return "".join(f"{_toml_key(k)} = {_toml_value(v)}\n" for k, v in data.items())


def scan_case(mission: MissionFile, name: str | None) -> Case:
    if name:
        case = mission.case(name)
    elif mission.cases:
        case = mission.cases[0]
    else:
        case = Case(name="default", start=(0.0, 0.0), source=mission.source.position)
    if case.start == "random":
        raise ConfigError("--case", f"case {case.name!r} starts at random; a scan needs a start")
    return case


def turns(path: list[tuple[float, float]]) -> int:
    """How many times a polyline changes direction (by more than a degree)."""
    headings = [math.atan2(b[1] - a[1], b[0] - a[0]) for a, b in itertools.pairwise(path) if a != b]
    return sum(
        1
        for h0, h1 in itertools.pairwise(headings)
        if abs((h1 - h0 + math.pi) % (2 * math.pi) - math.pi) > math.radians(1.0)
    )


def scan_time_limit(
    mission: MissionFile, waypoints: list[tuple[float, float]], start: tuple[float, float]
) -> float:
    """Mission seconds for the whole path: its length at V, each turn, and a margin.

    Measured on the default arena with 0.5 m rows: the robot finished after 111 s of an
    estimate of 106 s at V alone (turning in place and slowing at the corners)."""
    path = [start, *waypoints]
    speed = mission.agent.nominal_speed_mps
    return path_length(path) / speed + TURN_ALLOWANCE_S * (turns(path) + 1) + TIME_MARGIN_S


def derive_mission(
    config: Path, case: Case, spacing: float | None
) -> tuple[dict[str, Any], MissionFile, list[tuple[float, float]]]:
    """The scan's mission document, its validated form, and the robot's waypoints."""
    data = tomllib.loads(config.read_text(encoding="utf-8"))
    mission = load_mission(config)
    tables = data.setdefault("algorithms", {})
    table = dict(tables.get(ALGORITHM, {}))
    if spacing is not None:
        if not spacing > 0:
            raise ConfigError("--spacing", "must be positive")
        table["spacing_m"] = float(spacing)
    tables[ALGORITHM] = table
    params = registry.parse_params(ALGORITHM, Lawnmower, table)
    assert isinstance(params, LawnmowerParams)
    section = data.setdefault("mission", {})
    section.update(robots=1, algorithm=ALGORITHM, success_radius_m=SCAN_RADIUS_M, runs=1)
    source = data.setdefault("source", {})
    if mission.source.measured_csv is not None:
        source["measured_csv"] = mission.source.measured_csv  # absolute after load_mission
    calibration = data.get("agent", {}).get("calibration", {})
    if isinstance(calibration.get("file"), str):
        calibration["file"] = str(Path(calibration["file"]).expanduser().resolve())
    if data.get("cases"):
        data["cases"] = [
            {k: v for k, v in entry.items() if k != "robots"}
            for entry in data["cases"]
            if entry.get("name") == case.name
        ]
    lawnmower = registry.create_for_mission(ALGORITHM, parse_mission(data), 0, 0, robots=1)
    assert isinstance(lawnmower, Lawnmower)
    start = mission.arena.clamp(float(case.start[0]), float(case.start[1]), 0.05)
    waypoints = lawnmower.plan(start)
    section["time_limit_s"] = round(scan_time_limit(mission, waypoints, start), 1)
    return data, parse_mission(data, source=str(config)), waypoints


# -- collecting the samples -------------------------------------------------------------------


class ObsCollector:
    """Every ``ObsBatch`` of one robot, by sequence number (Zenoh callback thread)."""

    def __init__(self, robot: int) -> None:
        self.robot = robot
        self.batches: dict[int, ObsBatch] = {}
        self.lock = threading.Lock()
        self.drops = DropCounter(log)

    def on_obs(self, key: str, batch: ObsBatch) -> None:
        if batch.robot != self.robot:
            return
        with self.lock:
            self.batches.setdefault(batch.seq, batch)

    def samples(self) -> tuple[FieldSamples, list[int]]:
        """All samples in order, and the sequence numbers missing before the last batch."""
        with self.lock:
            batches = dict(self.batches)
        if not batches:
            return FieldSamples(x=np.empty(0), y=np.empty(0), spl=np.empty(0)), []
        missing = [s for s in range(max(batches) + 1) if s not in batches]
        ordered = [batches[s] for s in sorted(batches)]
        x = np.concatenate([np.asarray(b.x, dtype=np.float64) for b in ordered])
        y = np.concatenate([np.asarray(b.y, dtype=np.float64) for b in ordered])
        spl = np.concatenate([np.asarray(b.spl, dtype=np.float64) for b in ordered])
        return FieldSamples(x=x, y=y, spl=spl), missing


def drop_still_tail(samples: FieldSamples, still_m: float = STILL_M) -> FieldSamples:
    """Without the samples taken standing at the final position (the first one is kept)."""
    n = len(samples)
    if n < 2:
        return samples
    last_x, last_y = samples.x[-1], samples.y[-1]
    moved = np.hypot(samples.x - last_x, samples.y - last_y) > still_m
    if not moved.any():
        return FieldSamples(x=samples.x[:1], y=samples.y[:1], spl=samples.spl[:1])
    keep = int(np.flatnonzero(moved)[-1]) + 2
    return FieldSamples(x=samples.x[:keep], y=samples.y[:keep], spl=samples.spl[:keep])


def _observer_config(port: int) -> Any:
    import zenoh  # noqa: PLC0415 - after swarm_agent.transport set the runtime up

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


# -- the command -------------------------------------------------------------------------------


def scan_command(args: argparse.Namespace) -> int:
    args.config = resolve_mission_path(args.config)
    mission = load_mission(args.config)
    case = scan_case(mission, args.case)
    noise = args.noise or mission.source.noise
    seed = mission.mission.seed if args.seed is None else args.seed
    if seed < 0:
        raise ConfigError("--seed", "must be 0 or more")
    data, derived, waypoints = derive_mission(args.config, case, args.spacing)
    work = args.dir or Path("runs") / f"scan-{case.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    work.mkdir(parents=True, exist_ok=True)
    config = work / "scan.toml"
    config.write_text(
        f"# swarm-mission scan of {args.config}, case {case.name}\n" + toml_document(data)
    )
    out = args.out or work / f"scan-{case.name}.csv"
    limit = derived.mission.time_limit_s
    spacing = registry.parse_params(ALGORITHM, Lawnmower, data["algorithms"][ALGORITHM])
    log.info(
        "scan of case %s: %d waypoints, rows %.3g m apart, time limit %.0f s, noise %s -> %s",
        case.name, len(waypoints), spacing.spacing_m, limit, noise, out,
    )  # fmt: skip
    namespace = unique_namespace("scan", case.name)
    port = free_tcp_port()
    collector = ObsCollector(robot=0)
    stop = threading.Event()
    stop_on_signals(stop, log, "stopping the scan")
    keys = Keys(namespace)
    with opened_session(_observer_config(port)) as session:
        decoder = EdgeDecoder(ObsBatch, collector.drops)
        subscriber = session.declare_subscriber(
            keys.obs(0), payload_handler(decoder.handler(collector.on_obs))
        )
        spec = RunSpec(
            config=config.resolve(),
            case=case.name,
            run=0,
            seed=seed,
            algorithm=ALGORITHM,
            robots=1,
            noise=noise,
            time_limit_s=limit,
            namespace=namespace,
            case_in_file=bool(derived.cases),
            extra_agent_args=("--connect", f"tcp/127.0.0.1:{port}"),
            backend=args.backend,
        )
        outcome = run_mission(spec, work, stop)
        time.sleep(0.2)  # the last batch may still be on its way
        subscriber.undeclare()
    result = outcome.result
    if stop.is_set():
        return 130
    samples, missing = collector.samples()
    if result.outcome == "aborted" or len(samples) == 0:
        log.error("scan failed (%s, %d samples): see %s", result.reason or result.outcome,
                  len(samples), result.dir)  # fmt: skip
        return 1
    if result.outcome == "found":
        log.warning("the robot came within %g m of the source: scan ended early", SCAN_RADIUS_M)
    if missing:
        log.warning("%d sample batches did not arrive (seq %s)", len(missing), missing[:10])
    taken = len(samples)
    samples = drop_still_tail(samples)
    last = waypoints[-1] if waypoints else (samples.x[-1], samples.y[-1])
    gap = math.hypot(samples.x[-1] - last[0], samples.y[-1] - last[1])
    complete = gap <= 0.1
    if not complete:
        log.warning("the scan did not finish: the last sample is %.2f m from the path's end", gap)
    write_samples(out, samples)
    x0, x1, y0, y1 = samples.bounds
    print(f"samples: {len(samples)} ({taken - len(samples)} taken standing at the end dropped)")
    print(f"x: {x0:.2f} .. {x1:.2f} m, y: {y0:.2f} .. {y1:.2f} m, "
          f"spl: {samples.spl.min():.1f} .. {samples.spl.max():.1f} dB")  # fmt: skip
    print(f"scan time: {result.mission_time_s:.1f} s (limit {limit:.0f} s), "
          f"wall {result.wall_time_s:.1f} s")  # fmt: skip
    print(f"csv:  {out}")
    print(f"logs: {result.dir}")
    return 0 if complete and result.outcome != "found" else 1
