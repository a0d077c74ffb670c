"""Samples say how fast the wheels turned while they were heard (``ObsBatch.drive``)."""

from __future__ import annotations

from pathlib import Path

from sim.engine import InProcessMission
from swarm_agent.config import load_mission, replace

ROOT = Path(__file__).resolve().parents[2]


def test_samples_heard_driving_and_standing_still_say_so_and_peers_hold_the_same() -> None:
    paper = load_mission(ROOT / "examples" / "paper.toml")
    mission = replace(paper, source=replace(paper.source, noise="lab-like"))
    engine = InProcessMission(mission, mission.case("C1"), robots=4, seed=2, algorithm="bs-r")
    assert engine.run() == "found"
    own = engine.cores[0].archive.batches[0]
    drive = [d for batch in own.values() for d in batch.drive]
    assert all(len(b.drive) == len(b.t) for b in own.values())
    assert sum(d == 0.0 for d in drive) >= 10  # the start, and listening at each arrival
    assert sum(d > 0.5 for d in drive) >= 10  # legs at nominal speed (0.12 of 0.14 m/s)
    # A peer holds each batch as sent, every one but those of the last lag_ticks ticks:
    # still in flight when the world judged the mission (sim/engine.py).
    held = engine.cores[1].archive.batches[0]
    assert held == {seq: batch for seq, batch in own.items() if seq in held}
    in_flight = mission.sim.lag_ticks / mission.sim.rate_hz
    late = [batch.stamp for seq, batch in own.items() if seq not in held]
    assert all(stamp >= engine.world.t - in_flight - 1e-9 for stamp in late), late
