#!/usr/bin/env python3
"""Write the lab's TLS router configuration, with one access rule set per certificate.

    deploy/make-router-config.py [--namespace NS] [--listen ADDRESS ...] [--certs DIR]
                                 [--robots LIST] [--epuck-robots LIST] [--mocap-robots LIST]
                                 [--out FILE] [CN ...]

The router's access control decides by the common name (CN) of the certificate at the
other end of a link (docs/security.md). This writes a complete zenoh-tls-router.json5
whose rules give each CN exactly its role's keys, all under swarm/NS/ only:

  agent-N       put robot/N/cmd, obs, plan, belief; the token robot/N/alive; answer the
                swarm's history (robot/N/plan/history, robot/*/obs/history, see below)
  epuck-bridge  put robot/R/mic, wheels, battery, proximity, link for R in --epuck-robots;
                the token bridge/epuck
  mocap-bridge  put robot/R/pose, tracking for R in --mocap-robots; the token bridge/mocap
  supervisor    put mission; the token supervisor
  sim           put robot/R/pose, mic for R in --robots, mission, clock; the token supervisor
  observer, observer-*   nothing at all (an explicit deny)

Every listed CN may subscribe to, follow the liveliness of and query swarm/NS/**. A CN of
any other form gets no rights (a warning says so), and so does every CN not listed.
LIST is robot ids such as 0-3 or 0,1,5; --robots defaults to the N of the agent-N CNs, the
bridges' lists to --robots. --certs DIR adds the CN of every DIR/NAME/host.pem that
deploy/make-lab-certs.sh made (NAME is the CN; DIR/router is the router itself), so that
running this again after issuing a certificate regenerates the rules. Only the Python
standard library is needed, so it runs on the router host as well as anywhere else.

Why obs/history answers are not per robot: every agent keeps its peers' observation batches
and answers for them (docs/protocol.md, History), so that an agent restarted mid-mission
gets its own earlier batches back and numbers its next ones after them. An agent that may
put any sample on its own robot/N/obs gains nothing by answering for another robot but the
robot id it is filed under; plans, commands and tokens stay strictly per robot.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

TLS_DIR = "/etc/swarm-search/tls"
PORT = 7447
NAMESPACE_RE = re.compile(r"^[A-Za-z0-9_.-]+$")  # swarm_agent.protocol.check_namespace
AGENT_RE = re.compile(r"^agent-(0|[1-9][0-9]*)$")
OBSERVER_RE = re.compile(r"^observer(-[A-Za-z0-9_.-]+)?$")
ROLES = ("epuck-bridge", "mocap-bridge", "supervisor", "sim")
AGENT_LEAVES = ("cmd", "obs", "plan", "belief")
EPUCK_LEAVES = ("mic", "wheels", "battery", "proximity", "link")
MOCAP_LEAVES = ("pose", "tracking")
SIM_LEAVES = ("pose", "mic")


def robot_list(text: str) -> list[int]:
    """``0-3,7`` -> [0, 1, 2, 3, 7]; argparse's type for the robot options."""
    robots: set[int] = set()
    for part in filter(None, (p.strip() for p in text.split(","))):
        first, _, last = part.partition("-")
        if not first.isdigit() or (last and not last.isdigit()):
            raise argparse.ArgumentTypeError(f"{part!r} is not a robot id or a range like 0-3")
        stop = int(last or first)
        if stop < int(first):
            raise argparse.ArgumentTypeError(f"{part!r} is an empty range")
        robots.update(range(int(first), stop + 1))
    return sorted(robots)


def certificate_names(directory: Path) -> list[str]:
    """The CNs make-lab-certs.sh issued into ``directory`` (one folder per CN)."""
    if not directory.is_dir():
        raise SystemExit(f"make-router-config.py: {directory} is not a directory")
    return sorted(p.parent.name for p in directory.glob("*/host.pem") if p.parent.name != "router")


class Acl:
    """Rules, subjects and policies, written out in the order they were added."""

    def __init__(self, namespace: str) -> None:
        self.prefix = f"swarm/{namespace}"
        self.rules: list[tuple[str, str]] = []  # (comment, JSON5 text)
        self.subjects: list[str] = []
        self.policies: list[str] = []

    def key(self, suffix: str) -> str:
        return f"{self.prefix}/{suffix}"

    def rule(
        self,
        rule_id: str,
        comment: str,
        messages: Sequence[str],
        keys: Sequence[str],
        *,
        flows: Sequence[str] = ("ingress",),
        permission: str = "allow",
    ) -> str:
        key_lines = "".join(f"\n          {json.dumps(k)}," for k in keys)
        self.rules.append(
            (
                comment,
                "      {\n"
                f"        id: {json.dumps(rule_id)},\n"
                f"        permission: {json.dumps(permission)},\n"
                f"        flows: {json.dumps(list(flows))},\n"
                f"        messages: {json.dumps(list(messages))},\n"
                f"        key_exprs: [{key_lines}\n        ],\n"
                "      },\n",
            )
        )
        return rule_id

    def policy(self, subject_id: str, common_names: Sequence[str], rules: Sequence[str]) -> None:
        self.subjects.append(
            f"      {{ id: {json.dumps(subject_id)}, "
            f"cert_common_names: {json.dumps(list(common_names))} }},\n"
        )
        self.policies.append(
            f"      {{ id: {json.dumps(subject_id)}, subjects: {json.dumps([subject_id])}, "
            f"rules: {json.dumps(list(rules))} }},\n"
        )

    def text(self) -> str:
        rules = "".join(
            "".join(f"      // {line}\n" for line in comment.splitlines()) + body
            for comment, body in self.rules
        )
        return (
            "    rules: [\n"
            f"{rules}"
            "    ],\n\n"
            "    // One subject per certificate CN (all observers share one), each with its own\n"
            "    // policy: what one CN may do never leaks to another.\n"
            "    subjects: [\n"
            f"{''.join(self.subjects)}"
            "    ],\n\n"
            "    policies: [\n"
            f"{''.join(self.policies)}"
            "    ],\n"
        )


def robot_keys(acl: Acl, robots: Iterable[int], leaves: Sequence[str]) -> list[str]:
    return [acl.key(f"robot/{robot}/{leaf}") for robot in robots for leaf in leaves]


def build_acl(
    namespace: str,
    names: Sequence[str],
    *,
    robots: Sequence[int],
    epuck_robots: Sequence[int],
    mocap_robots: Sequence[int],
) -> Acl:
    """The access control for ``names``: shared reading rules, then one rule set per CN."""
    acl = Acl(namespace)
    agents = sorted({int(m.group(1)) for n in names if (m := AGENT_RE.match(n))})
    observers = [n for n in names if OBSERVER_RE.match(n)]
    base = [
        acl.rule(
            "read",
            "Everybody certified may subscribe to the mission, follow the liveliness tokens\n"
            "and ask for them, and read the swarm's history (query; only agents answer). In\n"
            "this namespace only: a subscription to swarm/** or another namespace is refused.",
            ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"],
            [acl.key("**")],
            flows=("ingress", "egress"),
        ),
        acl.rule(
            "deliver",
            "The router may hand everybody certified what was published (and allowed).",
            ["put", "delete", "liveliness_token", "reply"],
            [acl.key("**")],
            flows=("egress",),
        ),
    ]
    if agents:
        agent_history = [
            acl.rule(
                "agent-queryable",
                "Agents keep the swarm's history (docs/protocol.md): each declares one queryable\n"
                "on robot/*/*/history. Nobody else may: an answer is taken as an observation.",
                ["declare_queryable"],
                [acl.key("robot/*/*/history")],
            ),
            acl.rule(
                "agent-obs-history",
                "Every agent answers with the obs batches it holds, of any robot: a restarted\n"
                "agent gets its own earlier ones back from its peers. Plans: only the owner.",
                ["reply"],
                [acl.key("robot/*/obs/history")],
            ),
        ]
    for robot in agents:
        own = [
            acl.rule(
                f"agent-{robot}-output",
                f"agent-{robot}: robot {robot}'s wheel commands, shared samples, plans, belief.",
                ["put"],
                robot_keys(acl, [robot], AGENT_LEAVES),
            ),
            acl.rule(
                f"agent-{robot}-alive",
                f"agent-{robot}: robot {robot}'s liveliness token, which the bridges stop it on.",
                ["liveliness_token"],
                [acl.key(f"robot/{robot}/alive")],
            ),
            acl.rule(
                f"agent-{robot}-plan-history",
                f"agent-{robot}: only the owner answers for its plans.",
                ["reply"],
                [acl.key(f"robot/{robot}/plan/history")],
            ),
        ]
        acl.policy(f"agent-{robot}", [f"agent-{robot}"], [*base, *agent_history, *own])
    bridges = (
        ("epuck", epuck_robots, EPUCK_LEAVES, "swarm-epuck-bridge: what {} measure and report"),
        ("mocap", mocap_robots, MOCAP_LEAVES, "swarm-mocap-bridge: poses and tracking of {}"),
    )
    for bridge, bridge_robots, leaves, comment in bridges:
        if f"{bridge}-bridge" not in names:
            continue
        rules = []
        if bridge_robots:
            rules.append(
                acl.rule(
                    f"{bridge}-bridge-output",
                    comment.format(f"robots {_ids(bridge_robots)}") + ".",
                    ["put"],
                    robot_keys(acl, bridge_robots, leaves),
                )
            )
        rules.append(
            acl.rule(
                f"{bridge}-bridge-alive",
                f"The {bridge} bridge's own liveliness token, no other: the supervisor aborts\n"
                "the mission when it goes.",
                ["liveliness_token"],
                [acl.key(f"bridge/{bridge}")],
            )
        )
        acl.policy(f"{bridge}-bridge", [f"{bridge}-bridge"], [*base, *rules])
    judges = [name for name in ("supervisor", "sim") if name in names]
    if judges:
        judge_alive = acl.rule(
            "judge-alive",
            "The judge's liveliness token (swarm-supervisor, swarm-sim): agents stop their\n"
            "robots when it goes.",
            ["liveliness_token"],
            [acl.key("supervisor")],
        )
    if "supervisor" in judges:
        output = acl.rule(
            "supervisor-output",
            "swarm-supervisor: the mission state (start, end, abort).",
            ["put"],
            [acl.key("mission")],
        )
        acl.policy("supervisor", ["supervisor"], [*base, output, judge_alive])
    if "sim" in judges:
        output = acl.rule(
            "sim-output",
            "swarm-sim on the lab network (a dry run without robots): it plays both bridges\n"
            f"for robots {_ids(robots)} and the supervisor, and sends the simulated clock.",
            ["put"],
            [*robot_keys(acl, robots, SIM_LEAVES), acl.key("mission"), acl.key("clock")],
        )
        acl.policy("sim", ["sim"], [*base, output, judge_alive])
    if observers:
        deny = acl.rule(
            "observer-deny",
            "Observers publish nothing, anywhere: an explicit deny, so that no allow rule\n"
            "added later (or a CN listed twice) can let one through.",
            ["put", "delete", "liveliness_token", "declare_queryable", "reply"],
            ["**"],
            permission="deny",
        )
        acl.policy("observers", observers, [*base, deny])
    return acl


def _ids(robots: Sequence[int]) -> str:
    return ", ".join(str(r) for r in robots) or "(none)"


def router_file(acl: Acl, namespace: str, listen: Sequence[str], command: str) -> str:
    """The whole router configuration: TLS only, no scouting, ``acl`` as access control."""
    return f"""\
// The lab's Zenoh router with mutual TLS and access control: the one process every other
// host connects to (with zenoh-tls-client.json5) and the one place where the access rules
// below are enforced. docs/security.md explains the trust model and how to check it.
//
// GENERATED by deploy/make-router-config.py for namespace "{namespace}"; make it again
// rather than edit the rules by hand (deploy/make-lab-certs.sh does, for the CNs it issued):
//     {command}
//
// Run it with zenohd (deploy/systemd/swarm-router.service). Its TLS files are
// {TLS_DIR}/{{ca.pem,host.pem,host.key}} as made by deploy/make-lab-certs.sh:
// host.pem is the router's own certificate (CN router), whose subjectAltName must hold the
// name the clients connect to (ROUTER_HOST in zenoh-tls-client.json5).
{{
  mode: "router",

  // TLS only (a plain tcp/ endpoint here would be a way around the certificates), and
  // only on the router's address on the lab network, not on every interface of the host.
  // LAB_ADDRESS is a placeholder (make it again with --listen ADDRESS, or edit it): until
  // then zenohd exits at start. One endpoint per lab subnet the router serves.
  listen: {{ endpoints: {json.dumps([f"tls/{address}:{PORT}" for address in listen])} }},

  scouting: {{
    // Every host connects by address; nothing is found by multicast or gossip.
    multicast: {{ enabled: false }},
    gossip: {{ enabled: false }},
  }},

  transport: {{
    link: {{
      // Accept and open TLS links only, whatever else is configured.
      protocols: ["tls"],
      tls: {{
        // The lab's own CA: only certificates it signed can open a link.
        root_ca_certificate: "{TLS_DIR}/ca.pem",
        listen_certificate: "{TLS_DIR}/host.pem",
        listen_private_key: "{TLS_DIR}/host.key",
        // Mutual TLS: every client must present a certificate of the lab's CA. Its common
        // name (CN) is the subject the access rules below match.
        enable_mtls: true,
        // A link whose certificate expires is closed, instead of living on until it drops.
        close_link_on_expiration: true,
      }},
      // A silent client is gone after 1 s (keep-alive every 250 ms), as --lease-ms 1000.
      tx: {{ lease: 1000, keep_alive: 4 }},
    }},
  }},

  // Who may do what, by the CN of the certificate at the other end of a link. Zenoh checks
  // every message a client sends to this router (ingress) and every message the router
  // forwards to a client (egress). Anything not allowed below is denied, and a deny rule
  // wins over any allow rule. It cannot see who a message came from beyond that link, so
  // it belongs in the router, which every message crosses (docs/security.md). Every key
  // is in the namespace "{namespace}" (swarm/{namespace}/...): a mission in another
  // namespace goes nowhere through this router.
  access_control: {{
    enabled: true,
    default_permission: "deny",

{acl.text()}  }},
}}
"""


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="make-router-config.py",
        description="Write zenoh-tls-router.json5 with per-certificate access rules.",
    )
    parser.add_argument("names", nargs="*", metavar="CN", help="certificate common names")
    parser.add_argument("--namespace", default="lab", help="the lab's mission namespace")
    parser.add_argument(
        "--listen",
        action="append",
        metavar="ADDRESS",
        help="the router's address on the lab network (repeatable; default: LAB_ADDRESS)",
    )
    parser.add_argument("--certs", type=Path, help="add the CNs make-lab-certs.sh issued here")
    parser.add_argument("--robots", type=robot_list, help="robots of the simulator (sim)")
    parser.add_argument("--epuck-robots", type=robot_list, help="robots of the e-puck bridge")
    parser.add_argument("--mocap-robots", type=robot_list, help="robots of the mocap bridge")
    parser.add_argument("--out", type=Path, help="write here instead of standard output")
    args = parser.parse_args(argv)
    if not NAMESPACE_RE.match(args.namespace):
        parser.error(f"namespace {args.namespace!r}: letters, digits, '_', '-' or '.' only")
    listen = args.listen or ["LAB_ADDRESS"]
    for address in listen:
        if not re.match(r"^[A-Za-z0-9_.:\[\]-]+$", address):
            parser.error(f"--listen {address!r} is not a host name or address")
    names = sorted({*args.names, *(certificate_names(args.certs) if args.certs else [])})
    for name in names:
        if not (AGENT_RE.match(name) or OBSERVER_RE.match(name) or name in ROLES):
            print(f"make-router-config.py: {name} gets no rights (no known role)", file=sys.stderr)
    agents = [int(m.group(1)) for n in names if (m := AGENT_RE.match(n))]
    robots = args.robots if args.robots is not None else sorted(agents)
    acl = build_acl(
        args.namespace,
        names,
        robots=robots,
        epuck_robots=robots if args.epuck_robots is None else args.epuck_robots,
        mocap_robots=robots if args.mocap_robots is None else args.mocap_robots,
    )
    if not acl.policies:
        parser.error("no CN of a known role: nobody could do anything")
    command = " ".join(
        ["deploy/make-router-config.py", f"--namespace {args.namespace}"]
        + [f"--listen {address}" for address in listen]
        + [
            f"--{o.replace('_', '-')} {_range(getattr(args, o))}"
            for o in ("robots", "epuck_robots", "mocap_robots")
            if getattr(args, o) is not None
        ]
        + names
    )
    text = router_file(acl, args.namespace, listen, command)
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text)
    return 0


def _range(robots: Sequence[int]) -> str:
    return ",".join(str(r) for r in robots)


if __name__ == "__main__":
    sys.exit(main())
