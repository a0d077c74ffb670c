"""``swarm-mocap-bridge`` as the lab meets it: poses at the frame rate, tracking loss and
recovery, a motion-capture host that never answers, one-line errors, and SIGINT."""

from __future__ import annotations

import itertools
import math
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import pytest
import zenoh
from helpers import (
    Processes,
    child_env,
    observer_config,
    run_script,
    script,
    wait_for,
    wait_for_text,
)

from swarm_agent.protocol import Keys, Pose, Tracking


def bridge_command(port: int, namespace: str, *extra: str) -> list[str]:
    return [
        script("swarm-mocap-bridge"),
        "--no-multicast",
        "--listen", f"tcp/127.0.0.1:{port}",
        "--namespace", namespace,
        *extra,
    ]  # fmt: skip


@dataclass
class Received:
    """Every pose and tracking message, with the monotonic time it arrived here."""

    poses: dict[int, list[tuple[float, Pose]]] = field(default_factory=dict)
    tracking: dict[int, list[tuple[float, Tracking]]] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)


@contextmanager
def observe(port: int, keys: Keys) -> Iterator[Received]:
    received = Received()
    pose_decoder = msgspec.msgpack.Decoder(Pose)
    tracking_decoder = msgspec.msgpack.Decoder(Tracking)

    def on_sample(sample: zenoh.Sample) -> None:
        now = time.monotonic()
        key = str(sample.key_expr)
        robot = keys.robot_id_of(key)
        assert robot is not None
        payload = sample.payload.to_bytes()
        with received.lock:
            if key.endswith("/pose"):
                received.poses.setdefault(robot, []).append((now, pose_decoder.decode(payload)))
            else:
                message = tracking_decoder.decode(payload)
                received.tracking.setdefault(robot, []).append((now, message))

    with zenoh.open(observer_config(port)) as session:
        subscribers = [
            session.declare_subscriber(keys.pose("*"), on_sample),
            session.declare_subscriber(keys.tracking("*"), on_sample),
        ]
        try:
            yield received
        finally:
            for subscriber in subscribers:
                subscriber.undeclare()


def test_mock_poses_in_every_frame_and_an_occlusion_is_lost_and_recovered(
    tmp_path: Path, namespace: str, port: int
) -> None:
    keys = Keys(namespace)
    mock = "epuck0(0.1,0.2,0,1,0,0,0);epuck1(0.5,-0.4,0,0.7071068,0,0,0.7071068)"
    argv = bridge_command(
        port, namespace, "--system", "mock", "--body", "epuck0=0", "--body", "epuck1=1",
        "--mock-bodies", mock, "--fault", "occlude:epuck1@1.0+1.0",
    )  # fmt: skip
    with Processes(tmp_path / "logs") as procs:
        bridge = procs.spawn("swarm-mocap-bridge", argv)
        assert wait_for_text(bridge.log_path, "mocap bridge up", 30.0), bridge.describe()
        with observe(port, keys) as received:

            def lost_and_back_for_a_while() -> bool:
                """Robot 1 was lost, then tracked again and published for 1.6 s more."""
                with received.lock:
                    tracking = [m for _, m in received.tracking.get(1, []) if m.last_seen > 0]
                    poses = received.poses.get(1, [])
                lost = next((m for m in tracking if not m.tracked), None)
                return bool(lost and poses and poses[-1][1].t > lost.last_seen + 2.6)

            assert wait_for(lost_and_back_for_a_while, 30.0), bridge.describe()
        bridge.signal(signal.SIGINT)
        start = time.monotonic()
        assert bridge.wait(timeout=5.0) == 0, bridge.describe()
        assert time.monotonic() - start < 2.0
    poses0, poses1 = received.poses[0], received.poses[1]
    # The occlusion is robot 1's one long gap: one second, by the frame stamps.
    stamps1 = [pose.t for _, pose in poses1]
    gaps = [(b - a, i) for i, (a, b) in enumerate(itertools.pairwise(stamps1))]
    gap, index = max(gaps)
    assert 0.9 <= gap <= 1.2, gap
    gap_start, gap_end = stamps1[index], stamps1[index + 1]
    assert max(g for g, i in gaps if i != index) < gap / 2  # the one long gap
    # Every frame gives a pose of every body in it: after the occlusion robot 1 is in
    # exactly the frames robot 0 is in (a rate would depend on the machine's load).
    after = stamps1[index + 1 :]
    assert after[-1] - after[0] > 1.5
    stamps0 = [pose.t for _, pose in poses0]
    assert [t for t in stamps0 if after[0] <= t <= after[-1]] == after
    # Robot 0 went on while robot 1 was occluded: its frames span the gap.
    during = [gap_start, *(t for t in stamps0 if gap_start < t < gap_end), gap_end]
    assert max(b - a for a, b in itertools.pairwise(during)) < gap / 4, "robot 0 stopped"
    # Poses decode to the mock's bodies; yaw follows the quaternion.
    first0, first1 = poses0[0][1], poses1[0][1]
    assert (first0.x, first0.y, first0.yaw) == pytest.approx((0.1, 0.2, 0.0), abs=1e-6)
    assert (first1.x, first1.y) == pytest.approx((0.5, -0.4), abs=1e-6)
    assert first1.yaw == pytest.approx(math.pi / 2, abs=1e-5)
    # Lost within 0.5 s of the last pose before the gap, tracked again after it.
    last_before = next(arrival for arrival, pose in poses1 if pose.t == gap_start)
    tracking1 = received.tracking[1]
    (lost_at, lost) = next((a, m) for a, m in tracking1 if not m.tracked and m.last_seen > 0)
    assert 0.0 < lost_at - last_before <= 0.5, lost_at - last_before
    assert lost.last_seen == pytest.approx(gap_start) and "not in the frames" in lost.reason
    back = [m for a, m in tracking1 if a > lost_at and m.tracked]
    assert back and back[0].last_seen >= gap_end
    assert all(m.tracked for a, m in received.tracking[0] if m.last_seen > 0)


def test_vicon_that_never_answers_is_retried_and_sigint_still_exits_0(
    tmp_path: Path, namespace: str, port: int
) -> None:
    keys = Keys(namespace)
    argv = bridge_command(
        port, namespace, "--system", "vicon", "--host", "127.0.0.1", "--body", "epuck0=0",
        "--connect-timeout", "0.5", "--backoff-max", "0.5",
    )  # fmt: skip
    with Processes(tmp_path / "logs") as procs:
        bridge = procs.spawn("swarm-mocap-bridge", argv)
        assert wait_for_text(bridge.log_path, "mocap bridge up", 30.0), bridge.describe()
        with observe(port, keys) as received:
            line = "vicon at 127.0.0.1: no answer within 0.5 s; retrying in 0.5 s"
            assert wait_for_text(bridge.log_path, line, 20.0), bridge.describe()
            # The 1 Hz reports go on while the client is blocked in its child.
            assert wait_for(lambda: len(received.tracking.get(0, [])) >= 2, 5.0)
        assert bridge.returncode is None
        report = received.tracking[0][-1][1]
        assert (report.tracked, report.body, report.reason) == (False, "epuck0", "not seen yet")
        assert 0 not in received.poses
        bridge.signal(signal.SIGINT)
        start = time.monotonic()
        assert bridge.wait(timeout=5.0) == 0, bridge.describe()
        assert time.monotonic() - start < 2.0, time.monotonic() - start
    assert "Traceback" not in bridge.log()


@pytest.mark.parametrize(
    ("extra", "option"),
    [
        (["--system", "vicon", "--body", "epuck0=0"], "--host"),
        (["--system", "mock"], "--body"),
        (["--system", "mock", "--body", "epuck0"], "--body"),
        (["--system", "mock", "--body", "epuck0=0", "--fault", "occlude:epuck9@1"], "--fault"),
        (["--system", "mock", "--body", "epuck0=0", "--lost-after", "0"], "--lost-after"),
        (["--system", "nokov", "--host", "127.0.0.1", "--body", "epuck0=0"], "--system: nokov"),
    ],
    ids=["no-host", "no-body", "bad-body", "unknown-fault-body", "lost-after-0", "nokov"],
)
def test_bad_options_exit_2_with_one_line_naming_the_option(
    extra: list[str], option: str, port: int, namespace: str
) -> None:
    result = run_script(bridge_command(port, namespace, *extra), timeout=30)
    assert result.returncode == 2, result.stdout + result.stderr
    errors = [line for line in result.stderr.splitlines() if "error" in line]
    assert len(errors) == 1, result.stderr
    assert errors[0].startswith("swarm-mocap-bridge: error: ") and option in errors[0]
    assert "Traceback" not in result.stdout + result.stderr


def test_without_the_mocap_extra_the_bridge_names_it_in_one_line(
    tmp_path: Path, port: int, namespace: str
) -> None:
    """The installed script in an interpreter where ``motioncapture`` cannot be imported
    (a ``sitecustomize`` hides it, as on a host installed without ``[mocap]``)."""
    (tmp_path / "sitecustomize.py").write_text(
        "import sys\nsys.modules['motioncapture'] = None\n", encoding="utf-8"
    )
    argv = bridge_command(port, namespace, "--system", "vicon", "--host", "127.0.0.1",
                          "--body", "epuck0=0")  # fmt: skip
    result = subprocess.run(argv, capture_output=True, text=True, timeout=30, check=False,
                            stdin=subprocess.DEVNULL,
                            env=child_env(PYTHONPATH=str(tmp_path)))  # fmt: skip
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stderr == (
        "swarm-mocap-bridge: error: --system vicon: needs the mocap extra: "
        "pip install 'swarm-search[mocap]'\n"
    )
