"""Everything Zenoh-specific that several console scripts share.

Like zenoh-python's examples, each program adds the same ``--mode``, ``--connect``,
``--listen``, ``--zenoh-config`` and ``--no-multicast`` options from one helper and turns
them into a ``zenoh.Config`` here. The cores never import Zenoh; the runtimes do, through
this module.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import ipaddress
import json
import logging
import os
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

# One thread for all of Zenoh's runtimes. Missions run 5-17 processes on 2 cores, and
# lockstep is bound by context switches: the default (a pool per runtime and per core)
# wakes several threads per message. Measured on the lockstep benchmark, 2 cores:
# 8.4 simulated s per wall s by default, 11.7 with everything handed over to one thread.
SMALL_RUNTIME = (
    "(rx: (handover: app), acc: (handover: app), tx: (handover: app), "
    "net: (handover: app), app: (worker_threads: 1))"
)
os.environ.setdefault("ZENOH_RUNTIME", SMALL_RUNTIME)
# Zenoh's own thread pools, for processes whose peers are on other hosts. Closing a TCP
# link to a host that went away blocks the thread that closes it for up to 10 s (Zenoh
# lingers on unsent data; a constant of its build). With the one thread above, that froze
# the whole process: its other peers' leases ran out and they saw it leave (measured in
# tests/multihost/test_partitions.py: agents on hosts that kept their link lost the
# simulator for 3 s). Lockstep throughput on one host: 16-17 simulated s a wall s with
# the small runtime, 12 with this one.
NETWORK_RUNTIME = "()"

import zenoh  # noqa: E402 - reads ZENOH_RUNTIME when first used

from swarm_agent.errors import ConfigError  # noqa: E402

log = logging.getLogger(__name__)

DEFAULT_NAMESPACE = "lab"
IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """The Zenoh options every swarm-search daemon accepts."""
    group = parser.add_argument_group("network (Zenoh)")
    group.add_argument(
        "--namespace",
        default=None,
        help=f"mission namespace: keys are swarm/NS/... (default: {DEFAULT_NAMESPACE!r})",
    )
    group.add_argument(
        "--mode",
        choices=("peer", "client", "router"),
        default=None,
        help=(
            "Zenoh session mode (router: this process also routes for other hosts); "
            "default: the --zenoh-config file's mode, else peer"
        ),
    )
    group.add_argument(
        "--connect",
        "-e",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable)",
    )
    group.add_argument(
        "--listen",
        "-l",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/192.168.10.5:7447 (repeatable; default: any address)",
    )
    group.add_argument(
        "--zenoh-config", metavar="FILE", help="a Zenoh JSON5 configuration file to start from"
    )
    group.add_argument(
        "--no-multicast",
        action="store_true",
        help="disable multicast scouting (peers are then found through --connect and gossip)",
    )
    group.add_argument(
        "--lease-ms",
        type=int,
        default=None,
        help="transport lease: how fast a hung peer is declared gone (Zenoh default 10000)",
    )


def _check_endpoint(endpoint: str, flag: str) -> str:
    """An endpoint whose host cannot be found is one line naming the flag, at start: Zenoh
    would only log it (``--connect``, retrying for ever) or fail with its own trace."""
    protocol, slash, address = endpoint.partition("/")
    if not slash:
        raise ConfigError(flag, f"{endpoint!r} is not an endpoint like tcp/HOST:PORT")
    host, colon, port = address.split("#", 1)[0].rpartition(":")
    if protocol in IP_PROTOCOLS and colon:
        host = host.strip("[]")
        try:
            ipaddress.ip_address(host)
        except ValueError:
            try:
                socket.getaddrinfo(host, None)
            except (socket.gaierror, UnicodeError):
                raise ConfigError(flag, f"{endpoint}: unknown host {host!r}") from None
        if not (port.isdigit() and int(port) <= 65535):
            raise ConfigError(flag, f"{endpoint}: {port!r} is not a port")
    return endpoint


def zenoh_config(args: argparse.Namespace) -> zenoh.Config:
    """Build the session configuration from the shared options."""
    if args.zenoh_config:
        try:
            conf = zenoh.Config.from_file(args.zenoh_config)
        except Exception as error:  # zenoh raises its own ZError type
            raise ConfigError("--zenoh-config", f"{args.zenoh_config}: {error}") from None
    else:
        conf = zenoh.Config()
    if args.mode is not None or not args.zenoh_config:
        # A configuration file's own mode (client, router) stands unless --mode is given.
        conf.insert_json5("mode", json.dumps(args.mode or "peer"))
    if args.connect:
        endpoints = [_check_endpoint(e, "--connect") for e in args.connect]
        conf.insert_json5("connect/endpoints", json.dumps(endpoints))
    if args.listen:
        endpoints = [_check_endpoint(e, "--listen") for e in args.listen]
        conf.insert_json5("listen/endpoints", json.dumps(endpoints))
    if args.no_multicast:
        conf.insert_json5("scouting/multicast/enabled", "false")
    if args.lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", str(args.lease_ms))
        conf.insert_json5("transport/link/tx/keep_alive", "4")
        # A hung peer's port still accepts TCP: a reconnection to it would wait the whole
        # open timeout (10 s by default), and so would closing the session meanwhile.
        conf.insert_json5("transport/unicast/open_timeout", str(args.lease_ms))
    return conf


# zenoh-python runs a callback given as a plain function (a queryable's, a get's replies)
# on a Python thread of its own, named "Thread-N (pyo3-closure)".
HANDLER_THREAD_SUFFIX = "(pyo3-closure)"


def join_handler_threads(timeout_s: float = 0.5) -> None:
    """After the session closed, let zenoh-python's handler threads end before Python's
    exit: one still waiting in Zenoh's code when the interpreter finalises is ended with
    ``pthread_exit``, and that unwind through Rust aborts the process ("FATAL: exception
    not rethrown", exit -6, after the agent had done and written everything; 1 agent of
    64 in the scaling benchmark)."""
    deadline = time.monotonic() + timeout_s
    for thread in threading.enumerate():
        if thread.name.endswith(HANDLER_THREAD_SUFFIX) and thread is not threading.current_thread():
            thread.join(max(0.0, deadline - time.monotonic()))


def use_small_runtime() -> None:
    """Ask Zenoh for small thread pools unless the user chose otherwise (ZENOH_RUNTIME)."""
    os.environ.setdefault("ZENOH_RUNTIME", SMALL_RUNTIME)


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """Open a session, turning Zenoh's errors into one readable line."""
    use_small_runtime()
    try:
        return zenoh.open(conf)
    except Exception as error:  # zenoh raises its own ZError type
        raise ConfigError("zenoh", f"cannot open a session: {_without_sources(error)}") from None


@contextlib.contextmanager
def opened_session(conf: zenoh.Config) -> Iterator[zenoh.Session]:
    """``open_session`` for a ``with`` block; the session is closed with ``close()`` at
    its end.

    Not ``with zenoh.open(...)``: the session's own ``__exit__`` needs the Python object
    to itself, and raises ``RuntimeError: Already borrowed`` while another thread is inside
    one of its methods (a history query, a liveliness check); the process then aborted at
    exit (64 agents in the scaling benchmark). ``close()`` shares the object.
    """
    session = open_session(conf)
    try:
        yield session
    finally:
        session.close()


def _without_sources(error: Exception) -> str:
    """Zenoh's message without the Rust source locations it appends (`` at .../x.rs:61.``)."""
    return re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(error)).strip()


_thread_state = threading.local()


def _pin_thread_state() -> None:
    """Keep the Python thread state of the calling (Zenoh) thread alive between callbacks.

    Zenoh's threads are not Python threads: for every callback pyo3 calls
    ``PyGILState_Ensure``, which creates a fresh thread state, and ``PyGILState_Release``,
    which destroys it again. On CPython 3.11 each new thread state maps (and then unmaps)
    its frame stack, so every message cost an ``mmap``, a page fault and an ``munmap``
    with a TLB shoot-down across cores. One extra ``PyGILState_Ensure``, never released,
    keeps the thread state for the thread's lifetime, as the C-API documentation advises
    for foreign threads that call into Python often.
    """
    if not getattr(_thread_state, "pinned", False):
        ctypes.pythonapi.PyGILState_Ensure()
        _thread_state.pinned = True


def payload_handler(
    handle: Callable[[str, bytes], None], *, on_error: Callable[[BaseException], None] | None = None
) -> zenoh.handlers.Callback[zenoh.Sample]:
    """Adapt a (key, payload) handler to a Zenoh subscriber callback.

    The handler runs on Zenoh's network thread (``indirect=False``): zenoh-python's
    default hands every sample to a Python thread of its own per subscriber, which costs
    a thread switch per message and loses the order between subscribers. Handlers must
    therefore be short and never wait for other messages.

    An exception escaping a handler would be printed by Zenoh and lost; here it is logged
    with its key, and the subscriber keeps running.
    """

    def callback(sample: zenoh.Sample) -> None:
        _pin_thread_state()
        key = str(sample.key_expr)
        try:
            handle(key, sample.payload.to_bytes())
        except Exception as error:
            log.exception("handler for %s failed", key)
            if on_error is not None:
                on_error(error)

    return zenoh.handlers.Callback(callback, indirect=False)


def liveliness_handler(
    on_join: Callable[[str], None],
    on_leave: Callable[[str], None],
    *,
    after_leave: Callable[[str], None] | None = None,
) -> zenoh.handlers.Callback[zenoh.Sample]:
    """Adapt join/leave handlers to a liveliness subscriber callback; ``after_leave`` (e.g.
    ``LeaveCheck``) runs after ``on_leave``."""

    def callback(sample: zenoh.Sample) -> None:
        _pin_thread_state()
        key = str(sample.key_expr)
        try:
            if sample.kind == zenoh.SampleKind.DELETE:
                on_leave(key)
                if after_leave is not None:
                    after_leave(key)
            else:
                on_join(key)
        except Exception:
            log.exception("liveliness handler for %s failed", key)

    return zenoh.handlers.Callback(callback, indirect=False)


class LeaveCheck:
    """Asks again whether a token that was reported gone is really gone.

    When many peers start at once, Zenoh replaces duplicate links between them and can
    report a token as deleted while its owner lives on, without a new put when the route
    comes back: peers then count one agent fewer for good (seen with 16 agents on 2 cores).
    The leave is acted on at once (the robot stops: safety first); ``delay_s`` later this
    queries the token, on a thread of its own, and calls ``on_join`` if it still answers.
    """

    def __init__(
        self,
        session: zenoh.Session,
        on_join: Callable[[str], None],
        *,
        delay_s: float = 0.5,
        timeout_s: float = 1.0,
    ) -> None:
        self.session = session
        self.on_join = on_join
        self.delay_s = delay_s
        self.timeout_s = timeout_s
        self.stop = threading.Event()

    def __call__(self, key: str) -> None:
        threading.Thread(target=self._check, args=(key,), daemon=True).start()

    def _check(self, key: str) -> None:
        if self.stop.wait(self.delay_s):
            return
        try:
            replies = self.session.liveliness().get(key, timeout=self.timeout_s)
            alive = any(getattr(reply, "ok", None) is not None for reply in replies)
        except Exception:  # a closing session: nothing left to check
            return
        if alive and not self.stop.is_set():
            log.info("%s is still alive after a reported leave", key)
            self.on_join(key)


def fast_publisher(session: zenoh.Session, key: str) -> Any:
    """A publisher for control-loop traffic (pose, mic, clock, cmd).

    Congestion control DROP: a full queue drops the message instead of blocking, which
    matters because callbacks run on Zenoh's only thread and a blocked put there could
    never drain. Lockstep recovers a lost message: the simulator re-sends the tick's
    sensors and clock after 0.2 s without an answer, and agents answer repeats.
    """
    return session.declare_publisher(
        key, congestion_control=zenoh.CongestionControl.DROP, express=False
    )
