"""Everything shipped in deploy/ parses and says what it should, so none of it goes stale."""

from __future__ import annotations

import argparse
import configparser
import json
import shlex
import shutil
import subprocess
import tomllib
from pathlib import Path
from typing import Any

import pytest
import zenoh

from swarm_agent.transport import NETWORK_RUNTIME, add_zenoh_arguments, zenoh_config

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
CONFIGS = sorted(DEPLOY.glob("*.json5"))
UNITS = sorted((DEPLOY / "systemd").glob("*.service"))
SCRIPTS: dict[str, str] = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
VENV_BIN = "/opt/swarm-search/.venv/bin/"
EXPECTED_MODE = {
    "zenoh-peer-lan.json5": "peer",
    "zenoh-router.json5": "router",
    "zenoh-client.json5": "client",
    "zenoh-tls-router.json5": "router",
    "zenoh-tls-client.json5": "client",
}
TLS_FILES = ("zenoh-tls-router.json5", "zenoh-tls-client.json5")
BRIDGE_UNITS = ("swarm-epuck-bridge.service", "swarm-mocap-bridge.service")


# -- Zenoh configurations -----------------------------------------------------------------------


def test_every_configuration_has_an_expected_mode() -> None:
    assert sorted(p.name for p in CONFIGS) == sorted(EXPECTED_MODE)


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_zenoh_configuration_parses_with_its_mode(path: Path) -> None:
    conf = zenoh.Config.from_file(str(path))
    assert conf.get_json("mode") == f'"{EXPECTED_MODE[path.name]}"'


@pytest.mark.parametrize("name", ["zenoh-router.json5", "zenoh-client.json5", *TLS_FILES])
def test_router_and_client_use_the_fast_lease(name: str) -> None:
    conf = zenoh.Config.from_file(str(DEPLOY / name))
    assert conf.get_json("transport/link/tx/lease") == "1000"
    assert conf.get_json("transport/link/tx/keep_alive") == "4"


def test_client_connects_to_the_routers_port() -> None:
    router = zenoh.Config.from_file(str(DEPLOY / "zenoh-router.json5"))
    client = zenoh.Config.from_file(str(DEPLOY / "zenoh-client.json5"))
    assert router.get_json("listen/endpoints") == '["tcp/LAB_ADDRESS:7447"]'
    assert client.get_json("connect/endpoints") == '["tcp/ROUTER_HOST:7447"]'


@pytest.mark.parametrize("name", TLS_FILES)
def test_tls_files_use_mutual_tls_and_nothing_else(name: str) -> None:
    conf = zenoh.Config.from_file(str(DEPLOY / name))
    assert json.loads(conf.get_json("transport/link/protocols")) == ["tls"]
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True
    assert tls["root_ca_certificate"] == "/etc/swarm-search/tls/ca.pem"
    side = "listen" if name == "zenoh-tls-router.json5" else "connect"
    assert tls[f"{side}_certificate"] == "/etc/swarm-search/tls/host.pem"
    assert tls[f"{side}_private_key"] == "/etc/swarm-search/tls/host.key"
    endpoints = json.loads(conf.get_json(f"{side}/endpoints"))
    assert endpoints == (["tls/LAB_ADDRESS:7447"] if side == "listen" else ["tls/ROUTER_HOST:7447"])
    if side == "connect":
        assert tls["verify_name_on_connect"] is True
    assert conf.get_json("scouting/multicast/enabled") == "false"


def _acl() -> dict[str, Any]:
    conf = zenoh.Config.from_file(str(DEPLOY / "zenoh-tls-router.json5"))
    acl: dict[str, Any] = json.loads(conf.get_json("access_control"))
    return acl


def test_the_acl_denies_by_default_and_every_policy_names_what_exists() -> None:
    acl = _acl()
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {rule["id"] for rule in acl["rules"]}
    subjects = {subject["id"] for subject in acl["subjects"]}
    assert len(rules) == len(acl["rules"]) and len(subjects) == len(acl["subjects"])
    for policy in acl["policies"]:
        assert set(policy["rules"]) <= rules, policy
        assert set(policy["subjects"]) <= subjects, policy
    common_names = [cn for subject in acl["subjects"] for cn in subject["cert_common_names"]]
    assert len(common_names) == len(set(common_names)), "a CN in two subjects"
    assert "router" not in common_names


def _granted(subject: str) -> list[dict[str, Any]]:
    acl = _acl()
    rules = {rule["id"]: rule for rule in acl["rules"]}
    return [
        rules[name]
        for policy in acl["policies"]
        if subject in policy["subjects"]
        for name in policy["rules"]
    ]


def test_only_the_agents_may_send_commands() -> None:
    for subject in (s["id"] for s in _acl()["subjects"]):
        puts_cmd = any(
            rule["permission"] == "allow"
            and "ingress" in rule["flows"]
            and "put" in rule["messages"]
            and any(key.endswith("/cmd") or key.endswith("**") for key in rule["key_exprs"])
            for rule in _granted(subject)
        )
        assert puts_cmd == subject.startswith("agent-"), subject


def test_observers_are_denied_every_publication() -> None:
    denied = [rule for rule in _granted("observers") if rule["permission"] == "deny"]
    assert any(
        rule["key_exprs"] == ["**"]
        and "ingress" in rule["flows"]
        and {"put", "delete", "liveliness_token"} <= set(rule["messages"])
        for rule in denied
    )
    allowed = [rule for rule in _granted("observers") if rule["permission"] == "allow"]
    assert all(
        "ingress" not in rule["flows"] or set(rule["messages"]) <= SUBSCRIBING for rule in allowed
    )


# What only reads: subscribing, liveliness, and queries (only agents may answer them).
SUBSCRIBING = {"declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"}


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.mark.parametrize("name", sorted(EXPECTED_MODE))
def test_a_files_mode_stands_unless_mode_is_given(name: str) -> None:
    """The units pass only --zenoh-config, so the file's mode must survive the options."""
    path = str(DEPLOY / name)
    assert zenoh_config(_args("--zenoh-config", path)).get_json("mode") == (
        f'"{EXPECTED_MODE[name]}"'
    )
    overridden = zenoh_config(_args("--zenoh-config", path, "--mode", "peer"))
    assert overridden.get_json("mode") == '"peer"'
    assert zenoh_config(_args()).get_json("mode") == '"peer"'


# -- systemd units ------------------------------------------------------------------------------


def _unit(path: Path) -> configparser.ConfigParser:
    parser = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    parser.optionxform = str  # type: ignore[assignment,method-assign]  # keys are case-sensitive
    parser.read_string(path.read_text())
    return parser


def test_there_are_units_for_the_bridges_the_router_and_the_agents() -> None:
    names = {p.name for p in UNITS}
    assert {*BRIDGE_UNITS, "swarm-router.service", "swarm-agent@.service"} <= names


@pytest.mark.parametrize("path", UNITS, ids=lambda p: p.name)
def test_unit_has_the_sections_and_a_known_command(path: Path) -> None:
    unit = _unit(path)
    assert {"Unit", "Service", "Install"} <= set(unit.sections())
    service = unit["Service"]
    assert "network-online.target" in unit["Unit"]["After"]
    assert service["User"] == "swarm"
    assert service["KillSignal"] == "SIGTERM"
    assert service["TimeoutStopSec"] == "5"
    assert service["Restart"] == "on-failure"
    assert service["NoNewPrivileges"] == "yes"
    assert service["ProtectSystem"] == "strict"
    assert "AF_INET" in service["RestrictAddressFamilies"].split()
    assert unit["Install"]["WantedBy"] == "multi-user.target"
    command = shlex.split(service["ExecStart"])
    if path.name == "swarm-router.service":
        assert command[0].endswith("/zenohd")
        assert command[1:] == ["-c", "/etc/swarm-search/zenoh-tls-router.json5"]
        return
    assert command[0].startswith(VENV_BIN)
    assert command[0].removeprefix(VENV_BIN) in SCRIPTS
    assert service["EnvironmentFile"] == "/etc/swarm-search/swarm.env"
    options = dict(zip(command[1::2], command[2::2], strict=False))
    assert options["--config"] == "/etc/swarm-search/lab.toml"
    assert options["--namespace"] == "${SWARM_NAMESPACE}"
    assert options["--zenoh-config"] == "${ZENOH_CONFIG}"


@pytest.mark.parametrize("name", BRIDGE_UNITS)
def test_bridge_units_stop_with_sigterm_and_restart_on_failure(name: str) -> None:
    service = _unit(DEPLOY / "systemd" / name)["Service"]
    assert service["KillSignal"] == "SIGTERM"
    assert service["Restart"] == "on-failure"
    assert service["RestartSec"] == "1"


def test_agent_template_takes_the_robot_id_from_the_instance() -> None:
    command = shlex.split(
        _unit(DEPLOY / "systemd" / "swarm-agent@.service")["Service"]["ExecStart"]
    )
    assert command[0] == VENV_BIN + "swarm-agent"
    assert command[command.index("--id") + 1] == "%i"
    assert command[command.index("--clock") + 1] == "wall"


def test_environment_file_sets_namespace_and_zenoh_config() -> None:
    lines = [
        line
        for line in (DEPLOY / "swarm.env").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    values = dict(line.split("=", 1) for line in lines)
    assert values["SWARM_NAMESPACE"] == "lab"
    assert (DEPLOY / Path(values["ZENOH_CONFIG"]).name) in CONFIGS
    # Lab hosts may go away: Zenoh's own thread pools, not the one-thread runtime.
    assert values["ZENOH_RUNTIME"] == NETWORK_RUNTIME


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
def test_systemd_analyze_verifies_the_units(tmp_path: Path) -> None:
    """Bonus where systemd is installed: the units, with their programs pointed at ones that
    exist here, verify without a single complaint."""
    names = []
    for path in UNITS:
        text = path.read_text().replace(VENV_BIN, "/bin/true ")  # a program that exists
        text = text.replace("/usr/bin/zenohd", "/bin/true")
        text = text.replace("/etc/swarm-search/swarm.env", str(tmp_path / "swarm.env"))
        name = path.name.replace("@.", "@3.")
        (tmp_path / name).write_text(text)
        names.append(name)
    (tmp_path / "swarm.env").write_text((DEPLOY / "swarm.env").read_text())
    result = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", *(f"./{n}" for n in names)],
        cwd=tmp_path, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    complaints = [
        line for line in (result.stdout + result.stderr).splitlines()
        if any(n in line for n in names)
    ]  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert complaints == []
