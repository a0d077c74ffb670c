"""Two subnets joined only by the lab's TLS router from deploy/ (mutual TLS, access control)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from certs import CertificateAuthority, deploy_config
from helpers import wait_for_text
from netbed import NetBed
from test_placed_missions import demo_spec, run

from sim.harness.processes import console_script

ROUTER_SCRIPT = """
import signal, sys, threading, zenoh
from swarm_agent.transport import use_small_runtime
use_small_runtime()
session = zenoh.open(zenoh.Config.from_file(sys.argv[1]))
print("router up", flush=True)
stop = threading.Event()
signal.signal(signal.SIGINT, lambda *_: stop.set())
stop.wait()
session.close()
"""
ROBOTS = 4  # deploy's router file grants agent-0 to agent-3


def test_a_mission_runs_across_two_subnets_through_the_tls_router_and_an_outsider_cannot_join(
    netbed: NetBed, tmp_path: Path, namespace: str
) -> None:
    netbed.subnet("a", "10.78.1.0/24")
    netbed.subnet("b", "10.78.2.0/24")
    router = netbed.host("router", {"a": "10.78.1.254", "b": "10.78.2.254"})
    world = netbed.host("world", {"a": "10.78.1.1"})
    agents = [netbed.host(f"pc{i}", {"b": f"10.78.2.{i}"}) for i in (1, 2)]
    outsider = netbed.host("outsider", {"b": "10.78.2.66"})

    ca = CertificateAuthority.create()
    tls = tmp_path / "tls"
    router_dir = ca.host(tls / "router", "router", ip_addresses=(router.addresses["a"],
                                                              router.addresses["b"]))  # fmt: skip
    router_file = deploy_config(
        "zenoh-tls-router.json5", router_dir / "zenoh.json5", tls_dir=router_dir,
        endpoint=f"{router.addresses['a']}:7447", namespace=namespace,
    )  # fmt: skip
    # One listening endpoint per subnet, as the router file says a lab gives it.
    text = router_file.read_text()
    one = f'["tls/{router.addresses["a"]}:7447"]'
    assert one in text
    both = f'["tls/{router.addresses["a"]}:7447", "tls/{router.addresses["b"]}:7447"]'
    router_file.write_text(text.replace(one, both))

    def client_files(
        subnet: str, names: list[str], authority: CertificateAuthority = ca, folder: str = ""
    ) -> str:
        """The deploy client file of each process, for the router's leg on ``subnet``."""
        where = tls / (folder or subnet)
        for name in names:
            certificate = authority.host(where / name, name)
            if authority is not ca:  # an outsider still trusts the lab's CA for the router
                (certificate / "ca.pem").write_bytes((router_dir / "ca.pem").read_bytes())
            deploy_config(
                "zenoh-tls-client.json5", where / f"{name}.json5", tls_dir=certificate,
                endpoint=f"{router.addresses[subnet]}:7447",
            )  # fmt: skip
        return str(where / "{process}.json5")

    files_a = client_files("a", ["sim"])
    files_b = client_files("b", [f"agent-{r}" for r in range(ROBOTS)])
    other_ca = CertificateAuthority.create("other CA")
    stranger = client_files("b", ["agent-0"], other_ca, "outsider").replace("{process}", "agent-0")

    hosts = tmp_path / "hosts.toml"
    lines = ['discovery = "router"']
    for host, files in [(world, files_a), *((h, files_b) for h in agents)]:
        lines += [f"[hosts.{host.name}]", f'launch = "netns {host.netns}"',
                  f'address = "{host.address}"', f'zenoh_config = "{files}"']  # fmt: skip
    lines += ["[place]", 'world = "world"', 'agents = ["pc1", "pc2"]', ""]
    hosts.write_text("\n".join(lines))

    logs = tmp_path / "logs"
    logs.mkdir()
    with (logs / "router.log").open("wb") as router_log:
        router_proc = subprocess.Popen(
            router.command([sys.executable, "-c", ROUTER_SCRIPT, str(router_file)]),
            stdout=router_log, stderr=subprocess.STDOUT,
        )  # fmt: skip
    try:
        assert wait_for_text(logs / "router.log", "router up", 20.0), (
            logs / "router.log"
        ).read_text()
        # An agent host with a certificate of another CA: the router refuses its link.
        intruder = subprocess.run(
            outsider.command([
                *console_script("swarm-agent"), "--id", "0", "--config", str(demo_spec(1).config),
                "--namespace", namespace, "--zenoh-config", stranger, "--exit-on-end",
            ]),
            check=False, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        spec = demo_spec(ROBOTS, hosts=str(hosts), namespace=namespace, record=False)
        outcome = run(spec, tmp_path / "out")
    finally:
        router_proc.send_signal(2)
        router_proc.wait(timeout=20)

    assert intruder.returncode != 0, intruder.stdout + intruder.stderr
    said = (intruder.stdout + intruder.stderr).strip().splitlines()
    assert said and said[-1].startswith("swarm-agent: error:"), said[-3:]
    assert outcome.result.success, outcome.result.reason
    assert outcome.summary is not None and outcome.summary.tick_timeouts == 0
