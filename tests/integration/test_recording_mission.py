"""``swarm-mission run`` records a lockstep mission completely; ``--no-record`` does not."""

from __future__ import annotations

import itertools
import json
import math
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import jsonschema
from helpers import Processes, read_json, write_mission
from mcap.reader import make_reader

from swarm_agent.protocol import MESSAGE_TYPES

ROBOTS = 4
ROBOT_LEAVES = ("pose", "mic", "cmd", "obs", "plan", "belief", "alive")


def _harness(config: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "sim.harness.cli", "run", str(config), "--out", str(out), *extra]


def _run(tmp_path: Path, config: Path, *extra: str) -> dict[str, Any]:
    out = tmp_path / "out"
    with Processes(tmp_path / "logs") as procs:
        harness = procs.spawn("swarm-mission", _harness(config, out, *extra))
        code = harness.wait(timeout=180.0)
    assert code == 0, harness.describe(60)
    results = read_json(out / "results.json")
    assert len(results) == 1
    return dict(results[0])


def test_a_lockstep_bs_p_mission_is_recorded_completely(tmp_path: Path) -> None:
    config = write_mission(
        tmp_path / "mission.toml",
        robots=ROBOTS,
        time_limit_s=60.0,
        algorithm="bs-p",
        seed=7,
        cases=(("C1", (0.0, 0.0), (0.85, 0.85)),),
        extra='[source]\nnoise = "noisy"\n\n[agent]\nbelief_period_s = 1.0\nbelief_grid = 11\n',
    )
    result = _run(tmp_path, config)
    assert result["outcome"] == "found", result["reason"]
    assert result["exit_codes"]["swarm-record"] == 0, result["exit_codes"]
    run_dir = Path(result["dir"])
    path = Path(result["recording"])
    assert path == run_dir / "recording.mcap"
    prefix = "/swarm"  # topics have no namespace (docs/recordings.md)

    # Every key of the mission has a channel with a JSON Schema named after its type.
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        topics = {
            c.topic: summary.schemas[c.schema_id]
            for c in summary.channels.values()
            if c.message_encoding == "json"
        }
        expected = {f"{prefix}/mission", f"{prefix}/clock"} | {
            f"{prefix}/robot/{robot}/{leaf}" for robot in range(ROBOTS) for leaf in ROBOT_LEAVES
        }
        assert set(topics) == expected, set(topics) ^ expected
        for topic, schema in topics.items():
            leaf = topic.rsplit("/", 1)[-1]
            name = "Liveliness" if leaf == "alive" else MESSAGE_TYPES[leaf].__name__
            assert (schema.name, schema.encoding) == (name, "jsonschema")
        validators = {
            sid: jsonschema.Draft202012Validator(json.loads(schema.data))
            for sid, schema in summary.schemas.items()
            if schema.encoding == "jsonschema"
        }
        # Every message validates against its channel's schema.
        by_topic: dict[str, list[Any]] = defaultdict(list)
        log_times = []
        running_ns: list[int] = []  # log times of the first running and final states
        tick0_ns: list[int] = []  # log times of every tick-0 clock (the start handshake)
        derived = 0  # the Foxglove channels' messages (test_recording_foxglove checks them)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None
            if channel.message_encoding == "protobuf":
                derived += 1
                continue
            assert channel.message_encoding == "json"
            document = json.loads(message.data)
            if channel.topic.endswith("/clock") and document["tick"] == 0:
                tick0_ns.append(message.log_time)
            validators[schema.id].validate(document)
            by_topic[channel.topic].append(document)
            log_times.append(message.log_time)
            running = document.get("phase") == "running"
            if (
                channel.topic.endswith("/mission")
                and len(running_ns) < 2
                and running != bool(running_ns)
            ):
                running_ns.append(message.log_time)
    total = sum(len(m) for m in by_topic.values())
    assert summary.statistics is not None
    assert summary.statistics.message_count == total + derived

    # Nothing published was lost: the simulator's every tick, each robot's pose and
    # microphone packet of every tick, each agent's every command, obs batch and plan.
    sim = read_json(run_dir / "sim.json")
    ticks = {m["tick"] for m in by_topic[f"{prefix}/clock"]}
    assert ticks == set(range(sim["ticks"] + 1)) or ticks == set(range(sim["ticks"])), (
        f"clock ticks {min(ticks)}..{max(ticks)}, {len(ticks)} distinct; sim {sim['ticks']}"
    )
    clock_times = {round(m["t"], 6) for m in by_topic[f"{prefix}/clock"]}
    for robot in range(ROBOTS):
        stats = read_json(run_dir / f"agent-{robot}.json")
        robot_key = f"{prefix}/robot/{robot}"
        poses = {round(m["t"], 6) for m in by_topic[f"{robot_key}/pose"]}
        mics = {round(m["t"], 6) for m in by_topic[f"{robot_key}/mic"]}
        assert poses == clock_times and mics == clock_times, f"robot {robot}"
        cmd_ticks = {m["lockstep"]["tick"] for m in by_topic[f"{robot_key}/cmd"]}
        assert cmd_ticks == set(range(max(cmd_ticks) + 1)), f"robot {robot}: a command is missing"
        assert max(cmd_ticks) >= sim["ticks"] - 3
        obs = [m["seq"] for m in by_topic[f"{robot_key}/obs"]]
        assert sorted(obs) == list(range(stats["obs_batches_sent"])), f"robot {robot}"
        plans = [m["seq"] for m in by_topic[f"{robot_key}/plan"]]
        assert len(plans) == stats["plans_sent"] and len(set(plans)) == len(plans)
        beliefs = [m["seq"] for m in by_topic[f"{robot_key}/belief"]]
        assert beliefs and sorted(beliefs) == list(range(1, len(beliefs) + 1))  # seq from 1
        assert all(m["robot"] == robot for m in by_topic[f"{robot_key}/belief"])
        kinds = [m["kind"] for m in by_topic[f"{robot_key}/alive"]]
        # Up first, gone last. Zenoh may report a spurious leave and return while links
        # settle (see transport.LeaveCheck); the recording keeps what was reported.
        assert kinds[0] == "put" and kinds[-1] == "delete", kinds
        assert all(a != b for a, b in itertools.pairwise(kinds)), kinds
    finals = [m for m in by_topic[f"{prefix}/mission"] if m["phase"] == "found"]
    assert finals and finals[0]["who"] == sim["who"]
    assert math.isclose(finals[0]["t"], sim["mission_time_s"], abs_tol=1e-6)

    # While it waits for its agents the simulator repeats tick 0 every 50 ms, no faster
    # (docs/protocol.md): answers must not make it re-send (a load makes fewer, not more).
    waited_s = (max(tick0_ns) - min(tick0_ns)) / 1e9
    assert len(tick0_ns) <= waited_s / 0.05 + 2, (len(tick0_ns), waited_s)

    record_log = (run_dir / "record.log").read_text()
    assert f"{total} messages on {len(expected)} channels, 0 malformed" in record_log
    # Throughput while the mission ran (the waiting phase is slow and mostly repeats).
    start_ns, end_ns = running_ns
    during = sum(1 for t in log_times if start_ns <= t <= end_ns)
    span_s = (end_ns - start_ns) / 1e9
    print(
        f"\nrecorded {total} messages, {during} in the {span_s:.1f} s the mission ran "
        f"({during / span_s:,.0f} messages/s); " + record_log.strip().splitlines()[-1]
    )
