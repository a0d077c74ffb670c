"""A multi-host test bed of Linux network namespaces: each "host" is a namespace on a LAN.

Layout of one bed (prefix ``nb<pid>-<3 random chars>``, so a later bed can tell from a
namespace's name whether its creator is still alive and sweep it if not):

- ``<prefix>-sw``, the switch namespace, holds one Linux bridge per subnet (``br0``, ``br1``,
  ...). Nothing is ever made in the root namespace, so tearing down is deleting namespaces.
- ``<prefix>-<host>``, one namespace per host, with ``lo`` up and one veth per subnet
  (``eth0``, ``eth1``, ... in the order of its addresses); the peer end (``p<host#>s<subnet#>``)
  is created directly in the switch namespace and joined to that subnet's bridge.
- Hosts have no default route, so a multicast route ``224.0.0.0/4 dev eth0`` on the first
  subnet lets UDP multicast (Zenoh scouting, 224.0.0.224:7446) be sent and joined. Multicast
  snooping is off: the bridges flood multicast like a plain switch. IP forwarding is off, so a
  host with legs in two subnets (a router host) never joins them at the IP level.

``link_down``/``link_up`` set the switch end of a host's veth, like pulling its cable at the
switch: the host sees NO-CARRIER but keeps its addresses and routes. (Setting the host end
down would make the kernel flush the host's routes, the multicast route included, and
``link up`` would not bring that one back.)
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import re
import secrets
import shlex
import signal
import string
import subprocess
from dataclasses import dataclass, field
from types import TracebackType

MULTICAST = "224.0.0.0/4"
STALE = re.compile(r"^nb(\d+)-[a-z0-9]{3}-")
HOST_NAME = re.compile(r"^[A-Za-z0-9_]{1,20}$")

__all__ = ["Host", "NetBed", "NetBedError", "Subnet", "ip", "netns_list", "probe", "sweep_stale"]


class NetBedError(RuntimeError):
    """An ``ip`` command failed; the message holds the command and its stderr."""


def ip(*args: str) -> str:
    """Run ``ip ARGS`` and return its stdout; any failure raises with command and stderr."""
    cmd = ["ip", *args]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=30, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise NetBedError(f"{shlex.join(cmd)}: {exc}") from exc
    if proc.returncode != 0:
        stderr = " ".join(proc.stderr.split()) or "(no stderr)"
        raise NetBedError(f"{shlex.join(cmd)} failed (exit {proc.returncode}): {stderr}")
    return proc.stdout


def netns_list() -> list[str]:
    """Names of the named network namespaces (``ip netns list`` may append ``(id: N)``)."""
    return [line.split()[0] for line in ip("netns", "list").splitlines() if line.strip()]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale() -> list[str]:
    """Delete the namespaces of beds whose creating process is dead (e.g. SIGKILLed)."""
    removed = []
    for name in netns_list():
        match = STALE.match(name)
        if match and not _pid_alive(int(match[1])):
            with contextlib.suppress(NetBedError):  # another sweeper may have been first
                ip("netns", "delete", name)
            removed.append(name)
    return removed


def _token() -> str:
    return "".join(secrets.choice(string.ascii_lowercase + string.digits) for _ in range(3))


def probe() -> str | None:
    """Why beds cannot be made here (not root, no ``ip netns add``), or None if they can."""
    if os.geteuid() != 0:
        return "not root"
    name = f"nb{os.getpid()}-{_token()}-probe"
    try:
        ip("netns", "add", name)
        ip("netns", "delete", name)
    except NetBedError as exc:
        return str(exc)
    return None


@dataclass
class Subnet:
    """A LAN: one bridge in the switch namespace."""

    name: str
    network: ipaddress.IPv4Network
    bridge: str
    index: int


@dataclass
class Host:
    """One host: a namespace with one leg (veth) per subnet it is on."""

    name: str
    netns: str
    addresses: dict[str, str]
    ifaces: dict[str, str] = field(default_factory=dict)  # subnet -> host-side interface
    ports: dict[str, str] = field(default_factory=dict)  # subnet -> switch-side interface

    @property
    def address(self) -> str:
        """The address on its first subnet, the one most tests want."""
        return next(iter(self.addresses.values()))

    def command(self, argv: list[str]) -> list[str]:
        """ARGV run inside this host's namespace."""
        return ["ip", "netns", "exec", self.netns, *argv]


class NetBed:
    """One test's hosts and subnets; ``close()`` (or leaving ``with``) deletes them all."""

    def __init__(self) -> None:
        sweep_stale()
        self.prefix = f"nb{os.getpid()}-{_token()}"
        self.switch = f"{self.prefix}-sw"
        self.subnets: dict[str, Subnet] = {}
        self.hosts: dict[str, Host] = {}
        self.namespaces: list[str] = []
        self._add_netns(self.switch)

    def _add_netns(self, name: str) -> None:
        ip("netns", "add", name)
        self.namespaces.append(name)

    def subnet(self, name: str, cidr: str) -> Subnet:
        """A new LAN (a bridge that floods multicast) for hosts to join."""
        if name in self.subnets:
            raise ValueError(f"subnet {name!r} already exists")
        index = len(self.subnets)
        subnet = Subnet(name, ipaddress.IPv4Network(cidr), f"br{index}", index)
        ip("-n", self.switch, "link", "add", subnet.bridge, "type", "bridge", "mcast_snooping", "0")
        ip("-n", self.switch, "link", "set", subnet.bridge, "up")
        self.subnets[name] = subnet
        return subnet

    def host(self, name: str, addresses: dict[str, str]) -> Host:
        """A new host with one address on each given subnet (the first gets multicast)."""
        if not HOST_NAME.match(name) or name == "sw" or name in self.hosts:
            raise ValueError(f"bad or duplicate host name {name!r}")
        if not addresses:
            raise ValueError(f"host {name!r} needs at least one address")
        for subnet_name, addr in addresses.items():
            net, address = self._subnet(subnet_name).network, ipaddress.IPv4Address(addr)
            ends = (net.network_address, net.broadcast_address) if net.prefixlen < 31 else ()
            if address not in net or address in ends:
                raise ValueError(f"{addr} is not a host address of {subnet_name} ({net})")
        host = Host(name, f"{self.prefix}-{name}", dict(addresses))
        self._add_netns(host.netns)
        self.hosts[name] = host
        ip("-n", host.netns, "link", "set", "lo", "up")
        for leg, (subnet_name, addr) in enumerate(addresses.items()):
            subnet = self.subnets[subnet_name]
            iface, port = f"eth{leg}", f"p{len(self.hosts) - 1}s{subnet.index}"
            host.ifaces[subnet_name], host.ports[subnet_name] = iface, port
            # Both ends are made in their namespaces: no interface appears in the root one.
            ip(
                *f"link add {iface} netns {host.netns} type veth peer name {port}".split(),
                "netns",
                self.switch,
            )
            ip("-n", self.switch, "link", "set", port, "master", subnet.bridge, "up")
            ip("-n", host.netns, "addr", "add", f"{addr}/{subnet.network.prefixlen}", "dev", iface)
            ip("-n", host.netns, "link", "set", iface, "up")
        ip("-n", host.netns, "route", "add", MULTICAST, "dev", "eth0")
        if len(addresses) > 1:  # a new netns starts with forwarding off, unless inherited
            ip("netns", "exec", host.netns, "sh", "-c", "echo 0 > /proc/sys/net/ipv4/ip_forward")
        return host

    def _subnet(self, name: str) -> Subnet:
        if name not in self.subnets:
            raise ValueError(f"no subnet {name!r} (known: {', '.join(self.subnets)})")
        return self.subnets[name]

    def _ports(self, host: Host | str, subnet: str | None) -> list[str]:
        legs = self.hosts[host if isinstance(host, str) else host.name].ports
        if subnet is None:
            return list(legs.values())
        if subnet not in legs:
            raise ValueError(f"host {host} has no leg in subnet {subnet!r}")
        return [legs[subnet]]

    def link_down(self, host: Host | str, subnet: str | None = None) -> None:
        """Unplug the host from SUBNET (all its subnets if None): its frames are lost."""
        for port in self._ports(host, subnet):
            ip("-n", self.switch, "link", "set", "dev", port, "down")

    def link_up(self, host: Host | str, subnet: str | None = None) -> None:
        """Plug the host back in; its addresses and routes were kept, so traffic resumes."""
        for port in self._ports(host, subnet):
            ip("-n", self.switch, "link", "set", "dev", port, "up")

    def close(self) -> None:
        """Delete every namespace of the bed (idempotent), killing processes left in them.

        A process still inside a namespace would keep it, and its interfaces, alive after
        the name is gone; so the bed SIGKILLs what ``ip netns pids`` lists first.
        """
        errors = []
        for name in list(reversed(self.namespaces)):
            try:
                for pid in ip("netns", "pids", name).split():
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(int(pid), signal.SIGKILL)
                ip("netns", "delete", name)
            except NetBedError as exc:
                if name in netns_list():
                    errors.append(str(exc))
                    continue
            self.namespaces.remove(name)
        if errors:
            raise NetBedError("; ".join(errors))

    def __enter__(self) -> NetBed:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
