"""``RunSpec.connect``: extra endpoints that every process of a run connects to."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sim.harness.runner import RunSpec, lease_ms, zenoh_args
from swarm_agent.transport import add_zenoh_arguments, zenoh_config


def _spec(**overrides: object) -> RunSpec:
    fields: dict[str, object] = {
        "config": Path("mission.toml"), "case": "C1", "run": 0, "seed": 1,
        "algorithm": "random-walk", "robots": 4, "noise": "clean", "time_limit_s": 30.0,
    }  # fmt: skip
    fields.update(overrides)
    return RunSpec(**fields)  # type: ignore[arg-type]


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser)
    return parser.parse_args(argv)


def test_without_connect_a_run_links_only_its_own_processes() -> None:
    args = zenoh_args(_spec(), "ns1")
    assert args == ["--namespace", "ns1", "--no-multicast", "--lease-ms", str(lease_ms(_spec()))]
    assert "--connect" not in args


def test_every_connect_endpoint_reaches_the_session_configuration() -> None:
    routers = ("tcp/127.0.0.1:7447", "tcp/10.0.0.2:7447")
    args = zenoh_args(_spec(connect=routers), "ns1")
    # A process's own --connect (an agent's to the simulator) comes first and is kept.
    parsed = _parse(["--connect", "tcp/127.0.0.1:9000", *args])
    assert parsed.connect == ["tcp/127.0.0.1:9000", *routers]
    endpoints = json.loads(zenoh_config(parsed).get_json("connect/endpoints"))
    assert endpoints == ["tcp/127.0.0.1:9000", *routers]


def test_connect_survives_a_rerun_from_the_results_file() -> None:
    spec = _spec(connect=("tcp/127.0.0.1:7447",))
    again = RunSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert again == spec
    # results.json written before the option existed still reads.
    old = spec.to_dict()
    del old["connect"]
    assert RunSpec.from_dict(old).connect == ()
