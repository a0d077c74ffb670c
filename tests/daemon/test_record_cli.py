"""``swarm-record`` as a daemon (SIGINT finishes the file, exit 0) and ``swarm-mission
replay`` on what it wrote: the summary and the figures."""

from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import matplotlib.image
import numpy as np
import zenoh
from helpers import Processes, observer_config, run_script, script, wait_for_text

from sim.recording.reader import read_recording
from swarm_agent.protocol import Belief, Keys, MissionState, Pose, encode

POSES = 60
BELIEFS = 4


def _belief(robot: int, seq: int, t: float) -> Belief:
    n = 11
    grid = np.linspace(-1.0, 1.0, n)
    xs, ys = np.meshgrid(grid, grid)  # row-major, x fastest
    sharpness = 1.0 + seq
    mean = 60.0 - 10.0 * sharpness * ((xs - 0.8) ** 2 + (ys - 0.8) ** 2)
    return Belief(
        robot=robot, seq=seq, t=t, x_min=-1.0, x_max=1.0, y_min=-1.0, y_max=1.0, nx=n, ny=n,
        mean_db=mean.ravel().tolist(), std_db=[1.0] * n * n,
        expected_source=(0.8 - 0.3 / sharpness, 0.8), samples=20 * (seq + 1), algorithm="bs-p",
    )  # fmt: skip


def test_swarm_record_stops_on_sigint_with_a_complete_file_that_replay_draws(
    tmp_path: Path, namespace: str, port: int
) -> None:
    keys = Keys(namespace)
    out = tmp_path / "rec" / "run.mcap"
    with Processes(tmp_path / "logs") as procs:
        recorder = procs.spawn(
            "swarm-record",
            [
                script("swarm-record"), "--out", str(out), "--namespace", namespace,
                "--listen", f"tcp/127.0.0.1:{port}", "--no-multicast",
            ],
        )  # fmt: skip
        assert wait_for_text(recorder.log_path, f"recording swarm/{namespace}/** to", 30.0), (
            recorder.describe()
        )
        with zenoh.open(observer_config(port)) as session:
            token = session.liveliness().declare_token(keys.alive(1))
            pose_pub = session.declare_publisher(
                keys.pose(1), congestion_control=zenoh.CongestionControl.BLOCK
            )
            time.sleep(1.0)  # the recorder's subscription reaches this session
            for i in range(POSES):
                t = i * 0.1
                pose_pub.put(encode(Pose(t=t, x=0.1 * math.cos(t), y=0.012 * i, yaw=t)))
            for seq in range(BELIEFS):
                session.put(keys.belief(1), encode(_belief(1, seq, 1.5 * seq + 0.5)))
            session.put(keys.mission, encode(MissionState(phase="found", t=5.9, who=1)))
            session.put(keys.pose(1), b"\x00 not a pose")
            time.sleep(1.0)
            token.undeclare()
            time.sleep(0.5)
        recorder.signal(signal.SIGINT)
        code = recorder.wait(timeout=15.0)
        log = recorder.log()
    assert code == 0, log
    assert "SIGINT: finishing the recording" in log
    assert f"{POSES + BELIEFS + 1 + 2} messages on 4 channels, 1 malformed" in log

    recording = read_recording(out)
    assert recording.namespace == namespace
    assert len(recording.poses[1]) == POSES
    assert [b.seq for b in recording.beliefs[1]] == list(range(BELIEFS))
    assert [kind for _, _, kind in recording.liveliness] == ["put", "delete"]
    assert recording.final == MissionState(phase="found", t=5.9, who=1)

    figures = tmp_path / "figures"
    result = run_script(
        [script("swarm-mission"), "replay", str(out), "--out", str(figures), "--source", "0.8,0.8"],
        timeout=90.0,
    )
    assert result.returncode == 0, result.stderr
    stdout = result.stdout
    assert f"namespace: {namespace}" in stdout
    assert "mission:   found at 5.90 s by robot 1" in stdout
    assert "robots:    1" in stdout
    assert "/swarm/robot/1/pose" in stdout and f"  {POSES}\n" in stdout  # topics: no namespace
    assert f"{POSES + BELIEFS + 3} messages on 4 channels, {POSES + BELIEFS + 3} decoded" in stdout
    for name in ("run-trajectories", "run-belief-r1"):
        for suffix in ("png", "pdf"):
            path = figures / f"{name}.{suffix}"
            assert f"figure: {path}" in stdout
            assert path.stat().st_size > 5000, path
        pixels = matplotlib.image.imread(figures / f"{name}.png")
        assert pixels.shape[0] > 300 and pixels.shape[1] > 500
        assert float(pixels[..., :3].std()) > 0.05, f"{name}.png looks blank"
    assert (figures / "run-belief-r1.pdf").read_bytes()[:5] == b"%PDF-"

    # A robot without beliefs is a one-line error.
    missing = run_script(
        [script("swarm-mission"), "replay", str(out), "--out", str(figures / "m"), "--robot", "2"],
        timeout=60.0,
    )
    assert missing.returncode == 2
    assert "no belief of robot 2" in missing.stderr


def test_help_of_swarm_record_and_replay() -> None:
    record = run_script([script("swarm-record"), "--help"], timeout=60.0)
    assert record.returncode == 0 and record.stdout.startswith("usage: swarm-record")
    for option in ("--out", "--exit-on-end", "--namespace", "--connect", "--listen"):
        assert option in record.stdout
    replay = run_script([script("swarm-mission"), "replay", "--help"], timeout=60.0)
    assert replay.returncode == 0 and replay.stdout.startswith("usage: swarm-mission replay")
    for option in ("--out", "--source", "--config", "--case", "--robot", "--times"):
        assert option in replay.stdout
