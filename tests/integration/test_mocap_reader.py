"""The reader child and its supervisor: blocked connects are killed and retried with
backoff while the parent stays responsive; silent links reconnect; hopeless ones end."""

from __future__ import annotations

import ctypes
import itertools
import logging
import os
import time
from collections.abc import Callable

import pytest

from bridges.mocap.reader import FatalReaderError, FrameSource, ReaderSpec, ReaderSupervisor

# -- fake clients, run in the child (module level, so they pickle by name) ---------------------


def connect_blocking(spec: ReaderSpec) -> FrameSource:
    """Block in C *holding the GIL*, as libmotioncapture's Vicon connect does."""
    ctypes.PyDLL(None).sleep(3600)
    raise AssertionError("unreachable")


class _Silent:
    def next_frame(self) -> list[tuple[str, float, float, float, float, float, float, float]]:
        time.sleep(3600)
        return []


def connect_silent(spec: ReaderSpec) -> FrameSource:
    """Connects, then never delivers a frame (VRPN without a server)."""
    return _Silent()


def connect_unknown(spec: ReaderSpec) -> FrameSource:
    raise RuntimeError("Unknown motion capture type!")


# -- helpers ---------------------------------------------------------------------------------


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def poll_until(
    supervisor: ReaderSupervisor, done: Callable[[], bool], timeout: float
) -> list[float]:
    """Poll in 50 ms steps until ``done``; returns how long each poll call took."""
    durations = []
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        start = time.monotonic()
        supervisor.poll(0.05)
        durations.append(time.monotonic() - start)
    assert done(), f"not done after {timeout} s: state {supervisor.state}, {supervisor.retries}"
    return durations


def supervisor_for(connect: Callable[[ReaderSpec], FrameSource], **kw: float) -> ReaderSupervisor:
    spec = ReaderSpec("vicon", {"hostname": "127.0.0.1"}, connect=connect)
    return ReaderSupervisor(spec, where="vicon at 127.0.0.1", **kw)


# -- tests -----------------------------------------------------------------------------------


def test_blocked_connect_is_killed_after_the_timeout_and_retried_with_backoff(
    caplog: pytest.LogCaptureFixture,
) -> None:
    supervisor = supervisor_for(
        connect_blocking, connect_timeout_s=0.3, backoff_min_s=0.1, backoff_max_s=0.25
    )
    durations: list[float] = []
    killed: list[int] = []
    try:
        with caplog.at_level(logging.WARNING, logger="mocap"):
            for attempt in range(3):
                durations += poll_until(supervisor, lambda: supervisor.state == "connecting", 20)
                pid = supervisor.child_pid
                assert pid is not None and alive(pid)
                connecting_at = time.monotonic()
                durations += poll_until(supervisor, lambda: supervisor.state == "waiting", 5)
                blocked_for = time.monotonic() - connecting_at
                assert 0.3 - 0.06 <= blocked_for <= 0.3 + 0.3, (attempt, blocked_for)
                assert not alive(pid), "the blocked child was not killed"
                killed.append(pid)
    finally:
        supervisor.close()
    assert len(set(killed)) == 3
    assert [delay for _, delay in supervisor.retries] == [0.1, 0.2, 0.25]
    assert all(why == "no answer within 0.3 s" for why, _ in supervisor.retries)
    # Killing a child that holds its GIL never holds up the parent.
    assert max(durations) < 0.4, max(durations)
    assert "vicon at 127.0.0.1: no answer within 0.3 s; retrying in 0.1 s" in caplog.messages


def test_a_connected_reader_without_frames_is_replaced() -> None:
    supervisor = supervisor_for(
        connect_silent, connect_timeout_s=5.0, frame_timeout_s=0.3, backoff_min_s=0.1
    )
    try:
        poll_until(supervisor, lambda: supervisor.state == "streaming", 20)
        pid = supervisor.child_pid
        assert pid is not None
        poll_until(supervisor, lambda: bool(supervisor.retries), 3)
        assert supervisor.retries[0] == ("no frame for 0.3 s", 0.1)
        assert not alive(pid)
        poll_until(supervisor, lambda: supervisor.attempts == 2, 3)
    finally:
        supervisor.close()
    assert supervisor.connects >= 1


def test_a_system_this_build_lacks_is_fatal() -> None:
    supervisor = supervisor_for(connect_unknown)
    deadline = time.monotonic() + 20
    try:
        with pytest.raises(FatalReaderError, match="has no VICON support"):
            while time.monotonic() < deadline:
                supervisor.poll(0.05)
    finally:
        supervisor.close()
    assert supervisor.retries == type(supervisor.retries)()


def test_the_mock_backend_streams_both_bodies_at_about_100_hz() -> None:
    spec = ReaderSpec(
        "mock", {"rigid_bodies": "a(0.1,0.2,0,1,0,0,0);b(0.5,0.5,0,0.7071,0,0,0.7071)"}
    )
    supervisor = ReaderSupervisor(spec, where="mock")
    frames = []
    try:
        poll_until(supervisor, lambda: supervisor.state == "streaming", 20)
        supervisor.poll(1.0)  # the first frames take a while
        start = time.monotonic()
        while time.monotonic() - start < 1.0:
            frames += supervisor.poll(0.05)
        elapsed = time.monotonic() - start
    finally:
        supervisor.close()
    # About 100 Hz by the frames' own stamps: a loaded machine delivers them late and in
    # bursts, so a count over the window measures the machine (make bench has speeds).
    gaps = sorted(b.wall - a.wall for a, b in itertools.pairwise(frames))
    assert len(frames) > 10 and 0.005 <= gaps[len(gaps) // 2] <= 0.02, (len(frames), elapsed)
    bodies = {body.name: body for body in frames[-1].bodies}
    assert set(bodies) == {"a", "b"}
    assert bodies["b"].qz == pytest.approx(0.7071, abs=1e-6)
    assert bodies["a"].x == pytest.approx(0.1, abs=1e-6)
    assert abs(frames[-1].wall - time.time()) < 1.0
