"""Recorder speed: the callback must keep up with Zenoh's thread, the writer with a lockstep
mission (about 2,000 to 8,000 messages per wall second on 2 cores). Targets: under 20 us a
callback, over 10,000 messages a second written. Writes ``bench-results/recorder.json``.
A speed, so a benchmark (``make bench``), not a test: on a loaded machine it fails."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from helpers import lockstep_payloads

from sim.recording.recorder import Recorder
from sim.recording.writer import RecordingWriter
from swarm_agent.protocol import Keys

RESULTS = Path(__file__).resolve().parents[2] / "bench-results"
CALLBACK_TARGET_US = 20.0
WRITER_TARGET_PER_S = 10_000


@pytest.mark.bench
def test_recorder_speed(tmp_path: Path) -> None:
    payloads = lockstep_payloads(4000)
    with (tmp_path / "speed.mcap").open("wb") as stream:
        recorder = Recorder(Keys("speed"), RecordingWriter(stream))
        started = time.perf_counter()
        for key, payload in payloads:
            recorder.on_payload(key, payload)
        callback_s = time.perf_counter() - started
        started = time.perf_counter()
        recorder.start()
        recorder.close()
        writer_s = time.perf_counter() - started
    count = len(payloads)
    per_callback_us = callback_s / count * 1e6
    written_per_s = count / writer_s
    report = {
        "benchmark": "recorder-speed", "messages": count,
        "callback_us": per_callback_us, "callback_target_us": CALLBACK_TARGET_US,
        "written_per_s": written_per_s, "written_target_per_s": WRITER_TARGET_PER_S,
    }  # fmt: skip
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "recorder.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"\nrecorder: {count} messages, callback {per_callback_us:.2f} us each, "
          f"writer {written_per_s:,.0f} messages/s -> {RESULTS / 'recorder.json'}")  # fmt: skip
    assert recorder.writer.messages == count
    assert per_callback_us < CALLBACK_TARGET_US
    assert written_per_s > WRITER_TARGET_PER_S
