"""The namespace test bed behaves like hosts on LANs: unicast and multicast cross a subnet's
bridge, nothing crosses between subnets, a pulled link cuts and restores traffic, and
nothing is left behind (namespaces or root-namespace interfaces) however a bed ends."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import netbed
import pytest
from netbed import Host, NetBed, NetBedError, ip, netns_list

PORT = 9000
GROUP, MCAST_PORT = "224.0.0.224", 7446  # Zenoh's scouting group and port

# Echoes UDP datagrams and one TCP message per connection, on every address of the host.
SERVER = """
import socket, sys, threading
port = int(sys.argv[1])
udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
udp.bind(("0.0.0.0", port))
tcp = socket.create_server(("0.0.0.0", port))
def echo_udp():
    while True:
        data, peer = udp.recvfrom(2048)
        udp.sendto(data, peer)
threading.Thread(target=echo_udp, daemon=True).start()
print("ready", flush=True)
while True:
    conn, _ = tcp.accept()
    with conn:
        conn.sendall(conn.recv(2048))
"""

# Prints "ok" if the echo came back, else "timeout" or the errno name (e.g. ENETUNREACH).
CLIENT = """
import errno, socket, sys
proto, addr, port, timeout = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
try:
    if proto == "tcp":
        with socket.create_connection((addr, port), timeout=timeout) as s:
            s.sendall(b"hello")
            reply = s.recv(2048)
    else:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(timeout)
            s.sendto(b"hello", (addr, port))
            reply = s.recv(2048)
    print("ok" if reply == b"hello" else f"bad reply {reply!r}")
except TimeoutError:
    print("timeout")
except OSError as exc:
    print(errno.errorcode.get(exc.errno or 0, str(exc)))
"""

# Joins the group on the interface the multicast route names, prints who sent the first datagram.
RECEIVER = """
import socket, struct, sys
group, port, timeout = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("", port))
mreq = struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton("0.0.0.0"))
s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
s.settimeout(timeout)
print("ready", flush=True)
try:
    data, (sender, _) = s.recvfrom(2048)
    print(sender, data.decode(), flush=True)
except TimeoutError:
    print("timeout", flush=True)
"""

KILLED = """
import netbed, time
bed = netbed.NetBed()
bed.subnet("lan", "10.40.0.0/24")
bed.host("a", {"lan": "10.40.0.1"})
print(" ".join(bed.namespaces), flush=True)
time.sleep(60)
"""

SENDER = """
import socket, sys, time
group, port = sys.argv[1], int(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
for _ in range(10):
    s.sendto(b"scout", (group, port))
    time.sleep(0.05)
"""


def python(host: Host, code: str, *args: object) -> subprocess.Popen[str]:
    """Python CODE run inside HOST's namespace, its stdout piped."""
    argv = [sys.executable, "-c", code, *map(str, args)]
    return subprocess.Popen(host.command(argv), stdout=subprocess.PIPE, text=True)


@contextmanager
def started(host: Host, code: str, *args: object) -> Iterator[subprocess.Popen[str]]:
    """A server or receiver on HOST, once it says it is ready; killed at the end."""
    proc = python(host, code, *args)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        yield proc
    finally:
        proc.kill()
        proc.wait()


# What is expected to arrive may take a loaded machine seconds (another Python process
# starts first): it returns as soon as it does. What must not arrive is given 0.5 s.
ARRIVE_S = 10.0


def reach(src: Host, addr: str, proto: str = "tcp", timeout: float = ARRIVE_S) -> str:
    """What SRC gets when it sends to the echo server at ADDR: "ok", "timeout" or an errno."""
    out, _ = python(src, CLIENT, proto, addr, PORT, timeout).communicate(timeout=timeout + 10)
    return out.strip()


def multicast(sender: Host, receiver: Host, timeout: float = ARRIVE_S) -> str:
    """What RECEIVER heard on Zenoh's scouting group when SENDER sent to it."""
    with started(receiver, RECEIVER, GROUP, MCAST_PORT, timeout) as proc:
        python(sender, SENDER, GROUP, MCAST_PORT).wait(timeout=10)
        out, _ = proc.communicate(timeout=timeout + 10)
    return out.strip()


def root_links() -> set[str]:
    return {line.split(":")[1].strip() for line in ip("-o", "link", "show").splitlines()}


def lan(bed: NetBed) -> tuple[Host, Host]:
    bed.subnet("lan", "10.20.0.0/24")
    return bed.host("a", {"lan": "10.20.0.1"}), bed.host("b", {"lan": "10.20.0.2"})


def test_two_hosts_on_a_subnet_talk_tcp(netbed: NetBed) -> None:
    a, b = lan(netbed)
    assert (a.netns, a.address, a.addresses) == (
        f"{netbed.prefix}-a",
        "10.20.0.1",
        {"lan": a.address},
    )
    with started(b, SERVER, PORT):
        assert reach(a, b.address, "tcp") == "ok"
        assert reach(b, a.address, "tcp") == "ECONNREFUSED"  # a serves nothing, but is there


def test_multicast_on_zenoh_scouting_group_crosses_the_bridge(netbed: NetBed) -> None:
    a, b = lan(netbed)
    # Flows although bridge-nf-call-iptables is 1 (in the switch namespace too): the bridged
    # frames meet that namespace's iptables, which has no rules.
    assert multicast(a, b) == f"{a.address} scout"


def test_subnets_are_apart_and_a_host_with_two_legs_reaches_both(netbed: NetBed) -> None:
    netbed.subnet("left", "10.31.0.0/24")
    netbed.subnet("right", "10.32.0.0/24")
    a = netbed.host("a", {"left": "10.31.0.1"})
    b = netbed.host("b", {"right": "10.32.0.1"})
    r = netbed.host("router", {"left": "10.31.0.254", "right": "10.32.0.254"})
    with started(a, SERVER, PORT), started(b, SERVER, PORT), started(r, SERVER, PORT):
        assert reach(r, a.address) == "ok"
        assert reach(r, b.address) == "ok"
        assert reach(a, b.address) == "ENETUNREACH"
        assert reach(a, r.addresses["right"]) == "ENETUNREACH"
        # Even with a route through the router host, it does not forward between its legs.
        ip("-n", a.netns, "route", "add", "10.32.0.0/24", "via", r.addresses["left"])
        assert reach(a, b.address, "tcp", timeout=0.5) == "timeout"
    assert multicast(a, b, timeout=0.5) == "timeout"


def test_link_down_cuts_a_host_off_and_link_up_restores_it(netbed: NetBed) -> None:
    a, b = lan(netbed)
    with started(b, SERVER, PORT):
        assert reach(a, b.address, "udp") == "ok"
        netbed.link_down(b)
        assert reach(a, b.address, "udp", timeout=0.5) == "timeout"
        assert reach(b, a.address, "udp", timeout=0.5) == "timeout"
        netbed.link_up(b)
        assert reach(a, b.address, "udp") == "ok"
        assert reach(a, b.address, "tcp") == "ok"
    assert multicast(a, b) == f"{a.address} scout"  # the multicast route survived
    with pytest.raises(ValueError, match="no leg"):
        netbed.link_down(b, "elsewhere")


def test_close_leaves_no_namespace_and_no_root_interface(netns_required: None) -> None:
    before = root_links()
    bed = NetBed()
    a, _ = lan(bed)
    names = list(bed.namespaces)
    assert set(names) <= set(netns_list()) and len(names) == 3
    assert root_links() == before  # nothing ever appears in the root namespace
    stray = subprocess.Popen(a.command(["sleep", "60"]))  # a test forgot to stop it
    bed.close()
    bed.close()  # idempotent
    assert stray.wait(timeout=5) != 0
    assert not set(names) & set(netns_list())
    assert root_links() == before


def test_close_runs_after_an_exception_in_with(netns_required: None) -> None:
    before = root_links()
    names: list[str] = []
    with pytest.raises(KeyError), NetBed() as bed:
        lan(bed)
        names = list(bed.namespaces)
        raise KeyError("the test failed")
    assert len(names) == 3 and not set(names) & set(netns_list())
    assert root_links() == before


def test_a_new_bed_sweeps_namespaces_of_dead_processes(netns_required: None) -> None:
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale, alive = f"nb{dead.pid}-zzz-sw", "nb1-zzz-sw"  # pid 1 never dies
    for name in (stale, alive):
        ip("netns", "add", name)
    # And a bed whose test process was SIGKILLed, so it never closed.
    code = f"import sys; sys.path.insert(0, {str(Path(netbed.__file__).parent)!r}); {KILLED}"
    killed = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert killed.stdout is not None
    orphans = killed.stdout.readline().split()
    killed.kill()
    killed.wait()
    assert len(orphans) == 2 and set(orphans) <= set(netns_list())
    try:
        with NetBed():
            names = netns_list()
            assert stale not in names and not set(orphans) & set(names)
            assert alive in names
    finally:
        for name in (stale, alive):
            if name in netns_list():
                ip("netns", "delete", name)


def test_a_failing_ip_command_says_what_and_why(netbed: NetBed) -> None:
    netbed.subnet("lan", "10.20.0.0/24")
    with pytest.raises(NetBedError, match=r"ip -n nb.*-sw link add br0 type bridge.*File exists"):
        ip("-n", netbed.switch, "link", "add", "br0", "type", "bridge")
