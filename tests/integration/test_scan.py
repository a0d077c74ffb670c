"""``swarm-mission scan`` end to end on a small arena, and ``swarm-map`` on its CSV."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from helpers import run_script, script, write_mission

from sim.maps.field_map import load_samples

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ARENA = "[arena]\nx_min = -0.4\nx_max = 0.4\ny_min = -0.4\ny_max = 0.4\n"


def test_scan_writes_the_samples_of_a_lawnmower_path(tmp_path: Path) -> None:
    config = write_mission(
        tmp_path / "small.toml",
        robots=4,
        algorithm="bs-p",
        cases=(("S", (0.0, 0.0), (0.3, 0.3)),),
        extra=ARENA,
    )
    out = tmp_path / "scan.csv"
    argv = [sys.executable, "-m", "sim.harness.cli", "scan", str(config), "--out", str(out),
            "--spacing", "0.35", "--dir", str(tmp_path / "work")]  # fmt: skip
    done = run_script(argv, timeout=90.0)
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"csv:  {out}" in done.stdout
    assert out.read_text().splitlines()[0] == "x,y,spl"
    samples = load_samples(out)
    # About 3.3 m at 0.12 m/s and 10 samples/s: a few hundred samples.
    assert 150 <= len(samples) <= 600
    # The path covers the arena minus the 5 cm margin, and stays inside it.
    assert samples.x.min() < -0.3 and samples.x.max() > 0.3
    assert samples.y.min() < -0.3 and samples.y.max() > 0.3
    assert np.abs(samples.x).max() <= 0.36 and np.abs(samples.y).max() <= 0.36
    # Three rows 0.35 m apart: y = -0.35, 0.0, 0.35 hold most samples.
    for row in (-0.35, 0.0, 0.35):
        assert np.sum(np.abs(samples.y - row) < 0.02) > 30
    # Levels of the default point source 0.05 to 1 m away: about 45 to 71 dB.
    assert 40.0 < samples.spl.min() < samples.spl.max() < 75.0
    assert samples.spl[np.argmax(samples.x + samples.y)] > samples.spl.mean()
    # The derived mission: one robot, lawnmower, the mission was not ended by the source.
    derived = (tmp_path / "work" / "scan.toml").read_text()
    assert '"algorithm" = "lawnmower"' in derived and '"robots" = 1' in derived
    summary = json.loads(
        (tmp_path / "work" / "runs" / "S-lawnmower-clean-r0" / "sim.json").read_text()
    )
    assert summary["phase"] == "timeout"

    # swarm-map draws it.
    png = tmp_path / "map.png"
    drawn = run_script([script("swarm-map"), str(out), "--out", str(png), "--source", "0.3,0.3"])
    assert drawn.returncode == 0, drawn.stderr
    assert png.read_bytes()[:8] == PNG_MAGIC and png.with_suffix(".pdf").exists()


def test_scan_rejects_a_random_start(tmp_path: Path) -> None:
    config = write_mission(tmp_path / "m.toml", cases=(("R", "random", (0.3, 0.3)),))
    done = run_script([script("swarm-mission"), "scan", str(config)])
    assert done.returncode == 2
    assert done.stderr.strip() == (
        "swarm-mission: error: --case: case 'R' starts at random; a scan needs a start"
    )
