"""Mutual TLS and access control with the shipped deploy files, on loopback.

Every test makes its own CA and host certificates (``certs.py``), starts the router of
``deploy/zenoh-tls-router.json5`` in this process on a free port, its rules moved to the
test's own namespace, and gives each host a ``deploy/zenoh-tls-client.json5`` with only
its paths and endpoint changed. Negative results
(a message that must not arrive) are judged after positive ones sent later have arrived,
plus a short grace period, since Zenoh never reports a message it dropped.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh
from certs import (
    ARRIVE_S,
    DEPLOY,
    GRACE_S,
    CertificateAuthority,
    Lab,
    deploy_config,
    subscribe,
    until_heard,
)
from helpers import Processes, script, wait_for, write_mission
from mcap.reader import make_reader

from sim.recording.schemas import topic_of
from swarm_agent.protocol import Cmd, Keys, MissionState, ObsBatch, encode
from swarm_agent.transport import add_zenoh_arguments, use_small_runtime, zenoh_config

# What each role's certificate lets it publish under the shipped access rules, on the
# robot of ROBOT_OF: all within robots 0-3, which the bridges and the simulator serve, and
# only agent-0's is robot 0, the one robot agent-0 may publish for (test_security_per_robot
# tries the others).
ALLOWED = {
    "agent-0": {"cmd", "obs", "plan", "belief", "alive"},
    "epuck-bridge": {"mic", "wheels", "battery", "proximity", "link"},
    "mocap-bridge": {"pose", "tracking"},
    "supervisor": {"mission"},
    "sim": {"pose", "mic", "mission", "clock"},
    "observer": set(),
}
ROBOT_OF = {
    "agent-0": 0,
    "epuck-bridge": 1,
    "mocap-bridge": 2,
    "supervisor": 3,
    "sim": 3,
    "observer": 1,
}
ROBOT_LEAVES = (
    "pose", "mic", "cmd", "obs", "plan", "belief", "wheels", "battery", "proximity", "link",
    "tracking",
)  # fmt: skip


# -- who may connect -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "credentials", ["no certificate", "certificate of another CA", "plain tcp"]
)
def test_a_client_without_a_lab_certificate_cannot_connect(lab: Lab, credentials: str) -> None:
    if credentials == "no certificate":
        conf = lab.client_config("agent-0")
        conf.insert_json5("transport/link/tls/connect_certificate", "null")
        conf.insert_json5("transport/link/tls/connect_private_key", "null")
    elif credentials == "certificate of another CA":
        conf = lab.client_config("agent-0", ca=CertificateAuthority.create("other CA"))
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{lab.port}"]))
        conf.insert_json5("connect/timeout_ms", "2000")
        conf.insert_json5("scouting/multicast/enabled", "false")
    with pytest.raises(Exception, match="Unable to connect"):
        zenoh.open(conf)
    # The control: the same router lets a lab certificate in at once.
    assert lab.open("agent-0").info.routers_zid() == [lab.router.info.zid()]


def test_the_client_file_refuses_plain_tcp_even_when_asked_for_it(
    lab: Lab, free_port: Callable[[], int]
) -> None:
    """``--connect tcp/...`` on top of the TLS client file: no plain link to anybody."""
    port = free_port()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    plain = zenoh.open(conf)
    lab.sessions.append(plain)
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser)
    args = parser.parse_args(
        ["--zenoh-config", str(lab.client_file("agent-0")), "--connect", f"tcp/127.0.0.1:{port}"]
    )
    client = zenoh_config(args)
    client.insert_json5("connect/timeout_ms", "1000")
    with pytest.raises(Exception, match="Unable to connect"):
        zenoh.open(client)


def test_a_peer_with_a_foreign_certificate_hears_nothing_and_is_not_heard(lab: Lab) -> None:
    """A peer does not give up when its link fails: it runs on, cut off."""
    namespace = lab.namespace
    keys = Keys(namespace)
    conf = lab.client_config("agent-0", ca=CertificateAuthority.create("other CA"))
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/exit_on_failure", "false")
    conf.insert_json5("connect/timeout_ms", "0")
    conf.insert_json5("listen/endpoints", "[]")
    outsider = zenoh.open(conf)
    lab.sessions.append(outsider)
    outsider_heard = subscribe(outsider, f"swarm/{namespace}/**")
    observer_heard = subscribe(lab.open("observer"), f"swarm/{namespace}/**")
    agent = lab.open("agent-1")

    outsider.put(keys.cmd(0), b"outsider")
    assert until_heard(observer_heard, lambda: agent.put(keys.cmd(1), b"agent"), keys.cmd(1))
    outsider.put(keys.cmd(0), b"outsider")
    time.sleep(GRACE_S)
    assert keys.cmd(0) not in observer_heard.topics()
    assert outsider_heard.payloads(keys.cmd(1)) == []
    assert outsider.info.routers_zid() == [] and outsider.info.peers_zid() == []


def test_a_lab_certificate_the_rules_do_not_name_gets_nothing_through(lab: Lab) -> None:
    """Signed by the lab's CA but not in any subject: the link opens, default deny does the rest."""
    keys = Keys(lab.namespace)
    stranger = lab.open("stranger")
    assert stranger.info.routers_zid() == [lab.router.info.zid()]
    stranger_heard = subscribe(stranger, keys.everything)
    observer_heard = subscribe(lab.open("observer"), keys.everything)
    agent = lab.open("agent-0")

    stranger.put(keys.cmd(3), b"stranger")
    assert until_heard(observer_heard, lambda: agent.put(keys.cmd(0), b"agent"), keys.cmd(0))
    stranger.put(keys.cmd(3), b"stranger")
    time.sleep(GRACE_S)
    assert keys.cmd(3) not in observer_heard.topics()
    assert stranger_heard.payloads(keys.cmd(0)) == []


# -- who may publish what ------------------------------------------------------------------------


def test_an_observer_cannot_command_a_robot_but_an_agent_can(lab: Lab, namespace: str) -> None:
    keys = Keys(namespace)
    bridge_heard = subscribe(lab.open("epuck-bridge"), keys.cmd("*"))
    observer = lab.open("observer")
    observer_heard = subscribe(observer, keys.cmd("*"))
    agent = lab.open("agent-0")
    spoof = encode(Cmd(t=0.0, v=0.5, omega=0.0))

    observer.put(keys.cmd(1), spoof)
    # The agent's command reaches the bridge, and the observer's link is up and routed:
    assert until_heard(bridge_heard, lambda: agent.put(keys.cmd(0), b"agent"), keys.cmd(0))
    assert observer_heard.wait_for(keys.cmd(0))
    for _ in range(5):
        observer.put(keys.cmd(1), spoof)
        observer.put(keys.cmd(0), spoof)
    agent.put(keys.cmd(0), b"after")
    assert bridge_heard.wait_for(keys.cmd(0), b"after")
    time.sleep(GRACE_S)
    assert keys.cmd(1) not in bridge_heard.topics()
    assert spoof not in bridge_heard.payloads(keys.cmd(0))
    # The observer did publish: its own subscriber hears it, inside its own session, where
    # no access rule applies (they filter links, not sessions).
    assert observer_heard.payloads(keys.cmd(1)) == [spoof] * 6


def test_every_role_publishes_exactly_its_own_keys(lab: Lab, namespace: str) -> None:
    """Each role puts on every key of a mission; an observer hears what the rules allow."""
    keys = Keys(namespace)
    observer = lab.open("observer")
    heard = subscribe(observer, f"swarm/{namespace}/**")
    tokens: set[str] = set()
    tokens_lock = threading.Lock()

    def on_token(sample: zenoh.Sample) -> None:
        with tokens_lock:
            tokens.add(str(sample.key_expr))

    observer.liveliness().declare_subscriber(keys.alive("*"), on_token)
    robot = ROBOT_OF
    publishers = {role: lab.open(role) for role in ALLOWED}
    kept: list[Any] = []
    for role, session in publishers.items():
        kept.append(session.liveliness().declare_token(keys.alive(robot[role])))

    def everything(role: str) -> None:
        session = publishers[role]
        for leaf in ROBOT_LEAVES:
            session.put(keys.robot(robot[role], leaf), role.encode())
        session.put(keys.mission, role.encode())
        session.put(keys.clock, role.encode())

    def leaf_of(key: str) -> str:
        return key.rsplit("/", 1)[-1]

    def heard_from(role: str) -> set[str]:
        published = {leaf_of(key) for key, payload in list(heard.items) if payload == role.encode()}
        with tokens_lock:
            alive = {leaf_of(key) for key in tokens if key == keys.alive(robot[role])}
        return published | alive

    expected = {role: allowed for role, allowed in ALLOWED.items()}
    deadline = time.monotonic() + ARRIVE_S
    while time.monotonic() < deadline:
        for role in publishers:
            everything(role)
        if all(expected[role] <= heard_from(role) for role in publishers):
            break
        time.sleep(0.1)
    for role in publishers:
        everything(role)  # once more, after every allowed key is known to arrive
    time.sleep(GRACE_S)
    got = {role: heard_from(role) for role in publishers}
    assert got == expected


def test_an_observer_hears_the_whole_mission_and_the_agents_liveliness(
    lab: Lab, namespace: str
) -> None:
    keys = Keys(namespace)
    observer = lab.open("observer")
    heard = subscribe(observer, f"swarm/{namespace}/**")
    agent = lab.open("agent-0")
    token = agent.liveliness().declare_token(keys.alive(0))
    sends = {
        keys.cmd(0): (agent, b"cmd"),
        keys.obs(0): (agent, b"obs"),
        keys.mic(0): (lab.open("epuck-bridge"), b"mic"),
        keys.pose(0): (lab.open("mocap-bridge"), b"pose"),
        keys.mission: (lab.open("supervisor"), b"mission"),
    }

    def send_all() -> None:
        for key, (session, payload) in sends.items():
            session.put(key, payload)

    assert until_heard(heard, send_all, keys.mission)
    assert wait_for(lambda: set(sends) <= heard.topics(), ARRIVE_S), heard.topics()
    # A liveliness query, as LeaveCheck asks whether an agent is still there:
    replies = observer.liveliness().get(keys.alive("*"), timeout=5.0)
    alive = [str(reply.ok.key_expr) for reply in replies if reply.ok is not None]
    assert alive == [keys.alive(0)]
    token.undeclare()


# -- the real console scripts -----------------------------------------------------------------


def _recorded_cmds(path: Path) -> dict[str, list[dict[str, Any]]]:
    cmds: dict[str, list[dict[str, Any]]] = {}
    with path.open("rb") as stream:
        for _schema, channel, message in make_reader(stream).iter_messages():
            if channel.topic.endswith("/cmd"):
                cmds.setdefault(channel.topic, []).append(json.loads(message.data))
    return cmds


def test_a_mission_runs_over_mutual_tls_and_an_observer_cannot_disturb_it(
    lab: Lab, tmp_path: Path, namespace: str
) -> None:
    """swarm-sim, two swarm-agent and swarm-record, each with its own certificate and the
    deploy client file; an observer tries to abort the mission and to drive robot 0."""
    robots = 2
    keys = Keys(namespace)
    config = write_mission(
        tmp_path / "mission.toml",
        robots=robots,
        time_limit_s=20.0,
        cases=(("near", (0.0, 0.0), (0.3, 0.3)),),
    )
    recording = tmp_path / "recording.mcap"
    zenoh_args = ["--namespace", namespace]
    with Processes(tmp_path / "logs") as procs:
        recorder = procs.spawn(
            "swarm-record",
            [
                script("swarm-record"), "--out", str(recording), "--exit-on-end",
                "--zenoh-config", str(lab.client_file("observer")), *zenoh_args,
            ],
        )  # fmt: skip
        assert wait_for(lambda: "recording swarm/" in recorder.log(), 20.0), recorder.describe()
        sim = procs.spawn(
            "swarm-sim",
            [
                script("swarm-sim"), "--config", str(config),
                "--summary", str(tmp_path / "sim.json"),
                "--zenoh-config", str(lab.client_file("sim")), *zenoh_args,
            ],
        )  # fmt: skip
        for robot in range(robots):
            procs.spawn(
                f"swarm-agent {robot}",
                [
                    script("swarm-agent"), "--id", str(robot), "--config", str(config),
                    "--exit-on-end", "--stats", str(tmp_path / f"agent-{robot}.json"),
                    "--zenoh-config", str(lab.client_file(f"agent-{robot}")), *zenoh_args,
                ],
            )  # fmt: skip
        observer = lab.open("observer")
        spoofs = 0
        while sim.returncode is None and spoofs < 400:
            observer.put(keys.mission, encode(MissionState(phase="aborted", t=0.0, reason="spoof")))
            observer.put(keys.cmd(0), encode(Cmd(t=0.0, v=9.5, omega=0.0)))
            spoofs += 1
            time.sleep(0.05)
        codes = procs.wait_all(60.0)
        assert all(code == 0 for code in codes.values()), f"{codes}\n{procs.describe()}"

    summary = json.loads((tmp_path / "sim.json").read_text())
    assert summary["phase"] in ("found", "timeout"), summary.get("reason")
    assert summary["ticks"] > 10
    for robot in range(robots):
        stats = json.loads((tmp_path / f"agent-{robot}.json").read_text())
        assert stats["phase"] == summary["phase"]
        assert stats["decisions"] > 0
    cmds = _recorded_cmds(recording)
    assert set(cmds) == {topic_of(keys.cmd(robot)) for robot in range(robots)}
    assert all(cmd["v"] != 9.5 for cmd in cmds[topic_of(keys.cmd(0))])
    assert spoofs > 5, "the mission ended before the observer could try anything"


@pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl")
def test_the_lab_certificate_script_makes_certificates_and_rules_the_router_accepts(
    tmp_path: Path, free_port: Callable[[], int], namespace: str
) -> None:
    """make-lab-certs.sh also writes the router's rules, for the CNs it issued and the
    namespace asked for: they let agent-0 command robot 0 and no other robot."""
    out = tmp_path / "lab-certs"
    made = subprocess.run(
        [str(DEPLOY / "make-lab-certs.sh"), str(out), "localhost,127.0.0.1", "agent-0", "observer"],
        capture_output=True, text=True, timeout=60, check=False,
        env={**os.environ, "SWARM_NAMESPACE": namespace},
    )  # fmt: skip
    assert made.returncode == 0, made.stderr
    assert (out / "router" / "host.pem").exists() and (out / "observer" / "host.key").exists()
    assert oct((out / "agent-0" / "host.key").stat().st_mode & 0o777) == "0o600"
    rules = out / "router" / "zenoh-tls-router.json5"
    assert '"tls/127.0.0.1:7447"' in rules.read_text()  # the router's address, not 0.0.0.0
    use_small_runtime()
    port = free_port()
    router_file = deploy_config(
        rules, tmp_path / "router.json5", tls_dir=out / "router", endpoint=f"127.0.0.1:{port}"
    )

    def client(name: str) -> zenoh.Session:
        path = deploy_config(
            "zenoh-tls-client.json5",
            tmp_path / f"{name}.json5",
            tls_dir=out / name,
            endpoint=f"localhost:{port}",
        )
        return zenoh.open(zenoh.Config.from_file(str(path)))

    keys = Keys(namespace)
    with zenoh.open(zenoh.Config.from_file(str(router_file))), client("observer") as observer:
        heard = subscribe(observer, keys.cmd("*"))
        with client("agent-0") as agent:
            agent.put(keys.cmd(1), b"not mine")
            assert until_heard(heard, lambda: agent.put(keys.cmd(0), b"go"), keys.cmd(0))
            agent.put(keys.cmd(1), b"not mine")
            agent.put(keys.cmd(0), b"after")
            assert heard.wait_for(keys.cmd(0), b"after")
            time.sleep(GRACE_S)
            assert keys.cmd(1) not in heard.topics()


def test_only_agents_answer_history_queries(lab: Lab, namespace: str) -> None:
    """A history reply becomes an observation: an observer must not be able to give one."""
    keys = Keys(namespace)
    key = keys.history(1, "obs")
    batch = encode(ObsBatch(robot=1, seq=0, stamp=0.0, t=[0.0], x=[0.0], y=[0.0], spl=[60.0]))
    fake = encode(ObsBatch(robot=1, seq=0, stamp=0.0, t=[0.0], x=[0.5], y=[0.5], spl=[99.0]))
    answered: list[str] = []

    def answer(payload: bytes, who: str) -> Callable[[zenoh.Query], None]:
        def reply(query: zenoh.Query) -> None:
            answered.append(who)
            query.reply(key, payload)

        return reply

    kept = [
        lab.open("agent-1").declare_queryable(keys.history("*", "*"), answer(batch, "agent")),
        lab.open("observer").declare_queryable(keys.history("*", "*"), answer(fake, "observer")),
    ]
    asker = lab.open("agent-0")
    deadline = time.monotonic() + ARRIVE_S
    replies: list[bytes] = []
    while not replies and time.monotonic() < deadline:
        replies = [
            r.ok.payload.to_bytes()
            for r in asker.get(f"{key}?from=0", timeout=1.0)
            if r.ok is not None
        ]
    assert replies == [batch]  # the agent's answer, never the observer's
    # An observer may read the history (it may subscribe to everything anyway).
    read = lab.open("observer").get(f"{key}?from=0", timeout=1.0)
    assert [r.ok.payload.to_bytes() for r in read if r.ok is not None] == [batch]
    assert "observer" not in answered
    assert kept
