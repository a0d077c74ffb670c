"""Per-robot rights, one namespace, and a lab closed by default (issue 14, item 6).

The router is the shipped ``deploy/zenoh-tls-router.json5`` (what
``deploy/make-router-config.py`` makes), its namespace moved to the test's own, started in
this process on a free port with throwaway certificates (``certs.py``). Every refusal is
judged after something the same session was allowed to send has arrived, plus a grace
period, since Zenoh never reports what it dropped.
"""

from __future__ import annotations

import configparser
import json
import shlex
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh
from certs import ARRIVE_S, DEPLOY, GRACE_S, Lab, subscribe, until_heard
from helpers import Processes, read_json, read_trace, script, write_mission

from swarm_agent.protocol import Cmd, Keys, encode

GENERATOR = DEPLOY / "make-router-config.py"


class Tokens:
    """The liveliness tokens a subscriber sees alive now, and every one it ever saw."""

    def __init__(self) -> None:
        self.alive: set[str] = set()
        self.seen: set[str] = set()
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self.lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self.alive.discard(key)
            else:
                self.alive.add(key)
                self.seen.add(key)

    def now(self) -> set[str]:
        with self.lock:
            return set(self.alive)

    def ever(self) -> set[str]:
        with self.lock:
            return set(self.seen)


def follow_tokens(session: zenoh.Session, key: str) -> Tokens:
    tokens = Tokens()
    session.liveliness().declare_subscriber(key, tokens, history=True)
    return tokens


# -- each certificate publishes for its own robots only ------------------------------------------

# role: (keys it may put, keys it may not, tokens it may declare, tokens it may not), as key
# suffixes under swarm/NS/. The shipped rules: agents 0-3, both bridges and the simulator for
# robots 0-3.
RIGHTS: dict[str, tuple[set[str], set[str], set[str], set[str]]] = {
    "agent-0": (
        {"robot/0/cmd", "robot/0/obs", "robot/0/plan", "robot/0/belief"},
        {"robot/3/cmd", "robot/3/obs", "robot/3/plan", "robot/3/belief", "robot/0/pose"},
        {"robot/0/alive"},
        {"robot/3/alive", "supervisor", "bridge/epuck"},
    ),
    "agent-3": (
        {"robot/3/cmd", "robot/3/obs", "robot/3/plan", "robot/3/belief"},
        {"robot/0/cmd", "robot/0/obs", "robot/0/plan", "robot/0/belief"},
        {"robot/3/alive"},
        {"robot/0/alive"},
    ),
    "epuck-bridge": (
        {"robot/0/mic", "robot/0/wheels", "robot/3/battery", "robot/3/proximity", "robot/3/link"},
        {"robot/0/pose", "robot/0/tracking", "robot/0/cmd", "robot/4/mic", "mission"},
        {"bridge/epuck"},
        {"bridge/mocap", "robot/0/alive", "supervisor"},
    ),
    "mocap-bridge": (
        {"robot/0/pose", "robot/3/tracking"},
        {"robot/0/cmd", "robot/0/mic", "robot/0/wheels", "robot/4/pose", "mission"},
        {"bridge/mocap"},
        {"bridge/epuck", "supervisor", "robot/1/alive"},
    ),
    "supervisor": (
        {"mission"},
        {"clock", "robot/0/cmd", "robot/0/pose"},
        {"supervisor"},
        {"bridge/epuck", "robot/0/alive"},
    ),
    "sim": (
        {"robot/3/pose", "robot/3/mic", "mission", "clock"},
        {"robot/4/pose", "robot/0/cmd", "robot/0/wheels"},
        {"supervisor"},
        {"bridge/mocap", "robot/0/alive"},
    ),
}


@pytest.mark.parametrize("role", sorted(RIGHTS))
def test_each_certificate_publishes_only_its_own_robots_keys(lab: Lab, role: str) -> None:
    """agent-0 cannot command, publish obs or plans for, or declare the token of robot 3
    (agent-3 can); the mocap bridge declares neither the e-puck bridge's token nor the
    judge's, nor publishes cmd; the e-puck bridge publishes no pose; neither bridge speaks
    for a robot outside its list (robot 4)."""
    allowed_puts, denied_puts, allowed_tokens, denied_tokens = RIGHTS[role]
    prefix = Keys(lab.namespace).prefix
    observer = lab.open("observer")
    heard = subscribe(observer, f"{prefix}/**")
    tokens = follow_tokens(observer, f"{prefix}/**")
    session = lab.open(role)
    kept = [
        session.liveliness().declare_token(f"{prefix}/{suffix}")
        for suffix in sorted(allowed_tokens | denied_tokens)
    ]

    def put_everything() -> None:
        for suffix in sorted(allowed_puts | denied_puts):
            session.put(f"{prefix}/{suffix}", role.encode())

    def published() -> set[str]:
        return {
            key.removeprefix(f"{prefix}/")
            for key in heard.topics()
            if role.encode() in heard.payloads(key)
        }

    def declared() -> set[str]:
        return {key.removeprefix(f"{prefix}/") for key in tokens.ever()}

    deadline = time.monotonic() + ARRIVE_S
    while time.monotonic() < deadline:
        put_everything()
        if allowed_puts <= published() and allowed_tokens <= declared():
            break
        time.sleep(0.1)
    put_everything()  # once more, now that the link is known to deliver
    time.sleep(GRACE_S)
    assert (published(), declared()) == (allowed_puts, allowed_tokens)
    assert kept


def test_agent_0_cannot_keep_robot_3_alive_for_the_epuck_bridge(lab: Lab) -> None:
    """The bridge stops a robot when its agent's token goes: a token for robot 3 from
    agent-0 would keep robot 3 driving after its agent died. The router never forwards it;
    the bridge sees robot 3 alive exactly while agent-3 is."""
    keys = Keys(lab.namespace)
    bridge = lab.open("epuck-bridge")
    tokens = follow_tokens(bridge, keys.alive("*"))
    agent_0 = lab.open("agent-0")
    spoofed = agent_0.liveliness().declare_token(keys.alive(3))
    own = agent_0.liveliness().declare_token(keys.alive(0))
    assert wait_for_tokens(tokens, {keys.alive(0)})
    time.sleep(GRACE_S)
    assert tokens.now() == {keys.alive(0)}
    # What the bridge would get by asking (LeaveCheck does), rather than by following:
    assert ask_tokens(bridge, keys.alive("*"), until=keys.alive(0)) == [keys.alive(0)]

    agent_3 = lab.open("agent-3")
    real = agent_3.liveliness().declare_token(keys.alive(3))
    assert wait_for_tokens(tokens, {keys.alive(0), keys.alive(3)})
    real.undeclare()  # robot 3's agent dies: robot 3 is not alive any more
    assert wait_for_tokens(tokens, {keys.alive(0)})
    time.sleep(GRACE_S)
    assert tokens.now() == {keys.alive(0)}
    assert spoofed and own


def ask_tokens(session: zenoh.Session, key: str, *, until: str) -> list[str]:
    """Every token liveliness queries for ``key`` returned, asked again while ``until`` is
    not among them (with four busy processes one query once came back empty, though the
    subscriber had the token). All answers count: a spoofed token in any of them shows."""
    deadline = time.monotonic() + ARRIVE_S
    answered: set[str] = set()
    while until not in answered and time.monotonic() < deadline:
        replies = session.liveliness().get(key, timeout=5.0)
        answered |= {str(r.ok.key_expr) for r in replies if r.ok is not None}
        time.sleep(0.0 if until in answered else 0.2)
    return sorted(answered)


def wait_for_tokens(tokens: Tokens, expected: set[str]) -> bool:
    deadline = time.monotonic() + ARRIVE_S
    while time.monotonic() < deadline:
        if tokens.now() == expected:
            return True
        time.sleep(0.05)
    return False


def test_only_robot_3s_agent_answers_for_its_plans(lab: Lab) -> None:
    """A plan from the history is taken as robot 3's plan: agent-0 may not give one. Obs
    batches of any robot are answered by every agent that holds them, by design (a
    restarted agent gets its own back from its peers; docs/security.md)."""
    keys = Keys(lab.namespace)
    fake_plan = keys.history(3, "plan")

    def answer(query: zenoh.Query) -> None:
        for key in (fake_plan, keys.history(0, "plan"), keys.history(3, "obs")):
            if zenoh.KeyExpr(key).intersects(query.key_expr):
                query.reply(key, b"agent-0")

    queryable = lab.open("agent-0").declare_queryable(keys.history("*", "*"), answer)
    asker = lab.open("agent-1")
    got: set[str] = set()
    deadline = time.monotonic() + ARRIVE_S
    while len(got) < 2 and time.monotonic() < deadline:
        replies = asker.get(f"{keys.history('*', '*')}?from=0", timeout=1.0)
        got |= {str(r.ok.key_expr) for r in replies if r.ok is not None}
    asked = asker.get(f"{fake_plan}?from=0", timeout=1.0)
    assert [r.ok for r in asked if r.ok is not None] == []
    assert got == {keys.history(0, "plan"), keys.history(3, "obs")}
    assert queryable


# -- the lab's own daemons ------------------------------------------------------------------------


@pytest.mark.slow
def test_the_lab_stack_runs_under_per_robot_rights_and_agent_1_cannot_drive_robot_0(
    lab: Lab, tmp_path: Path, free_port: Callable[[], int]
) -> None:
    """swarm-supervisor, swarm-epuck-bridge, fake robots publishing poses with the mocap
    bridge's certificate, and two agents with their own: everything they legitimately send
    passes the rules (the mission is judged, the robots drive on their agents' commands),
    while agent-1's certificate publishes fast commands for robot 0 all along."""
    robots = 2
    keys = Keys(lab.namespace)
    config = write_mission(
        tmp_path / "mission.toml",
        robots=robots,
        time_limit_s=15.0,
        cases=(("near", (0.0, 0.0), (0.5, 0.5)),),
    )
    ports = [free_port() for _ in range(robots)]
    trace = tmp_path / "fake-trace.csv"
    summary = tmp_path / "supervisor.json"

    def zenoh_args(cn: str) -> list[str]:
        return ["--zenoh-config", str(lab.client_file(cn)), "--namespace", lab.namespace]

    observer = lab.open("observer")
    heard = subscribe(observer, keys.everything)
    spoofer = lab.open("agent-1")
    spoof = encode(Cmd(t=0.0, v=9.5, omega=0.0))
    with Processes(tmp_path / "logs") as procs:
        supervisor = procs.spawn(
            "swarm-supervisor",
            [
                script("swarm-supervisor"), "--config", str(config),
                "--robots", ",".join(str(r) for r in range(robots)),
                "--summary", str(summary), *zenoh_args("supervisor"),
            ],
        )  # fmt: skip
        procs.spawn(
            "swarm-fake-epuck",
            [
                script("swarm-fake-epuck"), "--config", str(config), "--robots", str(robots),
                *(arg for r, p in enumerate(ports) for arg in ("--robot", f"{r}={p}")),
                "--publish-poses", "--trace", str(trace), *zenoh_args("mocap-bridge"),
            ],
        )  # fmt: skip
        procs.spawn(
            "swarm-epuck-bridge",
            [
                script("swarm-epuck-bridge"), "--config", str(config),
                *(arg for r, p in enumerate(ports) for arg in ("--robot", f"{r}=127.0.0.1:{p}")),
                *zenoh_args("epuck-bridge"),
            ],
        )  # fmt: skip
        agents = []
        for robot in range(robots):
            agent = [
                script("swarm-agent"), "--id", str(robot), "--config", str(config),
                "--algorithm", "random-walk", "--robots", str(robots), "--clock", "wall",
                "--exit-on-end", *zenoh_args(f"agent-{robot}"),
            ]  # fmt: skip
            agents.append(procs.spawn(f"swarm-agent {robot}", agent))
        spoofs = 0
        while supervisor.returncode is None and spoofs < 1200:
            spoofer.put(keys.cmd(0), spoof)
            spoofs += 1
            time.sleep(0.05)
        assert supervisor.wait(timeout=60.0) == 0, procs.describe()
        for agent in agents:
            assert agent.wait(timeout=20.0) == 0, procs.describe()

    result = read_json(summary)
    assert result["phase"] in ("found", "timeout"), result.get("reason")
    assert all(len(track) > 10 for track in result["trajectories"])  # poses were tracked
    driven = {robot for _, robot, _, left, right in read_trace(trace) if left or right}
    assert driven == set(range(robots)), f"robots driven: {driven}"
    leaves = {key.rsplit("/", 1)[-1] for key in heard.topics()}
    assert {"cmd", "obs", "plan", "pose", "mic", "wheels", "link", "mission"} <= leaves, leaves
    commands = heard.payloads(keys.cmd(0))
    assert commands, "robot 0's agent sent no command that arrived"
    assert commands.count(spoof) == 0, f"{commands.count(spoof)} spoofed commands got through"
    assert spoofs > 20, "the mission ended before agent-1's certificate could try anything"


# -- one namespace --------------------------------------------------------------------------------


def test_a_key_in_another_namespace_is_refused(lab: Lab) -> None:
    """The rules name the lab's namespace: agent-0's own keys elsewhere go nowhere, and a
    subscription wider than the namespace (swarm/**) or in another one hears nothing."""
    keys, elsewhere = Keys(lab.namespace), Keys(f"{lab.namespace}-other")
    # The router's own session hears what the rules let into the router, and nothing else.
    router_heard = subscribe(lab.router, "swarm/**")
    observer = lab.open("observer")
    in_namespace = subscribe(observer, keys.everything)
    wide = subscribe(lab.open("observer"), "swarm/**")
    other = subscribe(lab.open("agent-1"), elsewhere.everything)
    other_tokens = follow_tokens(lab.open("agent-1"), "swarm/**")
    agent = lab.open("agent-0")
    token = agent.liveliness().declare_token(elsewhere.alive(0))

    def send() -> None:
        agent.put(elsewhere.cmd(0), b"elsewhere")
        agent.put(keys.cmd(0), b"here")

    assert until_heard(in_namespace, send, keys.cmd(0))
    assert router_heard.wait_for(keys.cmd(0))
    send()
    agent.put(keys.cmd(0), b"after")
    assert in_namespace.wait_for(keys.cmd(0), b"after")
    time.sleep(GRACE_S)
    assert router_heard.topics() == {keys.cmd(0)}
    assert wide.topics() == set() and other.topics() == set()
    assert other_tokens.ever() == set()
    assert token


# -- the generator and the shipped file ----------------------------------------------------------


def _generate(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(GENERATOR), *args],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip


def test_the_shipped_router_file_is_what_the_generator_makes() -> None:
    """The file names the command that made it; that command makes it again, byte for byte
    (so the rules the tests above run are the generator's)."""
    text = (DEPLOY / "zenoh-tls-router.json5").read_text()
    line = next(line for line in text.splitlines() if "//     deploy/make-router-config.py" in line)
    made = _generate(*shlex.split(line.split("make-router-config.py", 1)[1]))
    assert made.returncode == 0, made.stderr
    assert made.stdout == text


def _acl(text: str) -> dict[str, Any]:
    acl: dict[str, Any] = json.loads(zenoh.Config.from_json5(text).get_json("access_control"))
    return acl


def test_the_generator_gives_each_certificate_of_a_folder_its_own_rules(tmp_path: Path) -> None:
    """What make-lab-certs.sh issued (one folder per CN) becomes one subject per CN; unknown
    CNs get nothing, and say so."""
    for name in ("router", "agent-5", "agent-12", "epuck-bridge", "observer-laptop", "stranger"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "host.pem").write_text("")
    made = _generate("--certs", str(tmp_path), "--namespace", "lab2", "--epuck-robots", "5")
    assert made.returncode == 0, made.stderr
    assert "stranger gets no rights" in made.stderr
    acl = _acl(made.stdout)
    assert acl["default_permission"] == "deny"
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {
        "agent-5": ["agent-5"],
        "agent-12": ["agent-12"],
        "epuck-bridge": ["epuck-bridge"],
        "observers": ["observer-laptop"],
    }
    rules = {rule["id"]: rule for rule in acl["rules"]}
    policy = {p["id"]: [rules[r] for r in p["rules"]] for p in acl["policies"]}
    puts = {
        subject: {
            key
            for rule in granted
            if rule["permission"] == "allow" and "ingress" in rule["flows"]
            for key in rule["key_exprs"]
            if {"put", "liveliness_token"} & set(rule["messages"])
        }
        for subject, granted in policy.items()
    }
    assert puts["agent-12"] == {
        *(f"swarm/lab2/robot/12/{leaf}" for leaf in ("cmd", "obs", "plan", "belief", "alive"))
    }
    assert puts["epuck-bridge"] == {
        *(f"swarm/lab2/robot/5/{leaf}" for leaf in ("mic", "wheels", "battery", "proximity")),
        "swarm/lab2/robot/5/link",
        "swarm/lab2/bridge/epuck",
    }
    assert puts["observers"] == set()
    every_key = {key for rule in acl["rules"] for key in rule["key_exprs"]}
    assert every_key - {"**"} and all(k.startswith("swarm/lab2/") for k in every_key - {"**"})


def test_the_generator_refuses_a_namespace_that_is_not_one_key_chunk() -> None:
    made = _generate("--namespace", "lab/*", "agent-0")
    assert made.returncode == 2 and "namespace" in made.stderr


# -- closed by default ----------------------------------------------------------------------------


def _service(name: str) -> configparser.SectionProxy:
    parser = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    parser.read_string((DEPLOY / "systemd" / name).read_text())
    return parser["Service"]


def test_the_units_default_to_mutual_tls() -> None:
    env = dict(
        line.split("=", 1)
        for line in (DEPLOY / "swarm.env").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    )
    assert env["ZENOH_CONFIG"] == "/etc/swarm-search/zenoh-tls-client.json5"
    assert shlex.split(_service("swarm-router.service")["ExecStart"])[1:] == [
        "-c", "/etc/swarm-search/zenoh-tls-router.json5",
    ]  # fmt: skip


@pytest.mark.parametrize("path", sorted(DEPLOY.glob("*.json5")), ids=lambda p: p.name)
def test_no_deploy_file_scouts_or_listens_on_every_interface(path: Path) -> None:
    """Multicast scouting is off everywhere (the LAN peer file: until asked), and whatever
    listens does so on the lab address a lab fills in (LAB_ADDRESS), not 0.0.0.0 or [::]."""
    conf = zenoh.Config.from_file(str(path))
    assert conf.get_json("scouting/multicast/enabled") == "false"
    mode = json.loads(conf.get_json("mode"))
    listen = json.loads(conf.get_json("listen/endpoints"))
    if mode == "client":
        # Zenoh's default, which has no endpoint for a client: a client does not listen.
        assert isinstance(listen, dict) and "client" not in listen, listen
    else:
        assert listen and all(e.split("/", 1)[1].startswith("LAB_ADDRESS:") for e in listen)


def test_the_lan_peer_file_opens_only_once_its_address_is_filled_in(tmp_path: Path) -> None:
    """The placeholder fails closed (the process exits at start); filled in, the peer runs."""
    with pytest.raises(Exception, match="lookup address"):
        zenoh.open(zenoh.Config.from_file(str(DEPLOY / "zenoh-peer-lan.json5")))
    edited = tmp_path / "peer.json5"
    edited.write_text(
        (DEPLOY / "zenoh-peer-lan.json5").read_text().replace("LAB_ADDRESS", "127.0.0.1")
    )
    with zenoh.open(zenoh.Config.from_file(str(edited))) as session:
        assert session.info.zid()
