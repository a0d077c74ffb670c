"""Placing a run's processes on several hosts (``swarm-mission run --hosts HOSTS.toml``).

A hosts file names hosts, says how to start a process on each (``local``, ``netns NAME``
or ``ssh [USER@]HOST``) and the address its processes listen on, and places the world
(simulator or lab stack), the recorder and the agents. The processes are the same as on one
host; only where they start and which addresses they listen on and connect to change, so a
lockstep run is identical wherever it runs. docs/scaling.md shows a file.

Every host must see the run folder at the same path (a shared or network file system; a
network namespace shares this host's): the processes read ``mission.json`` from it and
write their logs, reports and recording into it.
"""

from __future__ import annotations

import ipaddress
import shlex
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import msgspec

from swarm_agent.config import explain
from swarm_agent.errors import ConfigError

Discovery = Literal["connect", "multicast", "router"]
LOCAL = "local"
# A lost SSH session ends the process on the other side (its pty hangs up: SIGHUP) and,
# on this side, the client within about 3 s (a keep-alive a second, three missed).
SSH_OPTIONS = ("-tt", "-o", "BatchMode=yes", "-o", "ServerAliveInterval=1",
               "-o", "ServerAliveCountMax=3")  # fmt: skip
SSH_LOST = 255  # the exit code of an ssh client whose session or host was lost
# Handed over explicitly to a remote shell, which does not inherit this environment.
REMOTE_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "PYTHONUNBUFFERED",
              "ZENOH_RUNTIME")  # fmt: skip


class _Table(msgspec.Struct, forbid_unknown_fields=True, kw_only=True, frozen=True):
    pass


class HostEntry(_Table, frozen=True):
    """One ``[hosts.NAME]`` table."""

    launch: str = LOCAL
    address: str = "127.0.0.1"
    zenoh_config: str | None = None
    bin: str | None = None


class PlaceEntry(_Table, frozen=True):
    """The ``[place]`` table: the world, the recorder and the agents, by host name."""

    world: str | None = None
    recorder: str | None = None
    agents: list[str] | None = None


class HostsFile(_Table, frozen=True):
    discovery: Discovery = "connect"
    hosts: dict[str, HostEntry] = msgspec.field(default_factory=dict)
    place: PlaceEntry = msgspec.field(default_factory=PlaceEntry)


@dataclass(frozen=True)
class Host:
    """Where processes run, and how they are started there."""

    name: str
    launch: str  # "local", "netns NAME" or "ssh TARGET"
    address: str
    zenoh_config: str | None = None  # may hold "{process}": sim, recorder, agent-N
    bin: str | None = None

    @property
    def kind(self) -> str:
        return self.launch.split()[0]

    @property
    def local(self) -> bool:
        return self.kind == LOCAL

    def listen(self, port: int = 0) -> str:
        host = f"[{self.address}]" if ":" in self.address else self.address
        return f"tcp/{host}:{port}"

    def config_for(self, process: str) -> str | None:
        return self.zenoh_config.replace("{process}", process) if self.zenoh_config else None

    def command(self, command: list[str], env: dict[str, str]) -> list[str]:
        """``command`` as started on this host (from here)."""
        kind, _, target = self.launch.partition(" ")
        if kind == LOCAL:
            return command
        if kind == "netns":
            return ["ip", "netns", "exec", target, *command]
        remote = self._remote(command)
        assignments = [f"{key}={env[key]}" for key in REMOTE_ENV if key in env]
        return ["ssh", *SSH_OPTIONS, target, shlex.join(["env", *assignments, *remote])]

    def _remote(self, command: list[str]) -> list[str]:
        """Our console scripts from ``bin`` on the remote host (default: the same path)."""
        if self.bin is None:
            return command
        program = Path(command[0])
        if program.parent == Path(sys.executable).parent:
            return [str(Path(self.bin) / program.name), *command[1:]]
        return command


@dataclass(frozen=True)
class Placement:
    """The hosts of one run: the world's, the recorder's and each robot's."""

    world: Host
    recorder: Host
    agents: tuple[Host, ...]
    discovery: str = "connect"

    def agent(self, robot: int) -> Host:
        return self.agents[robot % len(self.agents)]

    @property
    def hosts(self) -> tuple[Host, ...]:
        named = {h.name: h for h in (self.world, self.recorder, *self.agents)}
        return tuple(named.values())

    @property
    def on_loopback(self) -> bool:
        """One local host on loopback: the run is what it is without a hosts file."""
        return all(h.local and h.address == "127.0.0.1" for h in self.hosts)


LOOPBACK = Placement(world=Host("local", LOCAL, "127.0.0.1"),
                     recorder=Host("local", LOCAL, "127.0.0.1"),
                     agents=(Host("local", LOCAL, "127.0.0.1"),))  # fmt: skip


def load_hosts(path: str | Path) -> Placement:
    """Read a hosts file; every problem is one line naming the field (or ``--hosts``)."""
    path = Path(path)
    source = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ConfigError("--hosts", f"cannot read {path}: {error.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise ConfigError("--hosts", f"not valid TOML: {error}", source=source) from None
    tables = data.get("hosts")
    for name, entry in tables.items() if isinstance(tables, dict) else ():
        try:  # host by host, so that an error names the host (msgspec says hosts[...])
            msgspec.convert(entry, HostEntry, strict=True)
        except msgspec.ValidationError as error:
            problem = explain(error, root=HostEntry)
            field = f"hosts.{name}.{problem.field}"
            raise ConfigError(field, problem.problem, source=source) from None
    try:
        file = msgspec.convert(data, HostsFile, strict=True)
    except msgspec.ValidationError as error:
        raise explain(error, source=source, root=HostsFile) from None
    if not file.hosts:
        raise ConfigError("hosts", "no host: add a [hosts.NAME] table", source=source)
    hosts = {name: _host(name, entry, path.parent, source) for name, entry in file.hosts.items()}
    first = next(iter(hosts))

    def named(field: str, name: str | None) -> Host:
        if name is None:
            return hosts[first]
        if name not in hosts:
            known = ", ".join(hosts)
            raise ConfigError(field, f"no host {name!r} (hosts: {known})", source=source)
        return hosts[name]

    world = named("place.world", file.place.world)
    recorder = named("place.recorder", file.place.recorder or file.place.world)
    names = file.place.agents if file.place.agents is not None else list(hosts)
    if not names:
        raise ConfigError("place.agents", "names no host", source=source)
    agents = tuple(named(f"place.agents[{i}]", name) for i, name in enumerate(names))
    placement = Placement(world, recorder, agents, file.discovery)
    if file.discovery == "router":
        for host in placement.hosts:
            if host.zenoh_config is None:
                raise ConfigError(
                    f"hosts.{host.name}.zenoh_config",
                    "discovery 'router' needs a Zenoh client file for every host",
                    source=source,
                )
    return placement


def _host(name: str, entry: HostEntry, base: Path, source: str) -> Host:
    field = f"hosts.{name}"
    kind, _, target = entry.launch.partition(" ")
    target = target.strip()
    if kind not in ("local", "netns", "ssh") or (kind == LOCAL) != (not target):
        raise ConfigError(
            f"{field}.launch",
            f"{entry.launch!r} is not 'local', 'netns NAME' or 'ssh [USER@]HOST'",
            source=source,
        )
    _check_address(entry.address, f"{field}.address", source)
    config = entry.zenoh_config
    if config is not None and not Path(config).is_absolute():
        config = str(base / config)
    launch = f"{kind} {target}" if target else kind
    return Host(name, launch, entry.address, config, entry.bin)


def _check_address(address: str, field: str, source: str) -> None:
    try:
        ipaddress.ip_address(address)
    except ValueError:
        raise ConfigError(field, f"{address!r} is not an IP address", source=source) from None
