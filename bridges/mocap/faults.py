"""Injected faults: bodies taken out of the frames on purpose, so a dry run on the mock
backend (or a test) can exercise tracking loss and recovery without a real occlusion."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from bridges.mocap.tracking import BodyFrame
from swarm_agent.faults import FaultSyntaxError, split_fault


@dataclass(frozen=True)
class Occlusion:
    """Body ``name`` is missing from every frame from ``start_s`` for ``duration_s`` (None:
    for good), counted in seconds after the first frame."""

    name: str
    start_s: float
    duration_s: float | None = None

    def active(self, elapsed_s: float) -> bool:
        if elapsed_s < self.start_s:
            return False
        return self.duration_s is None or elapsed_s < self.start_s + self.duration_s


def parse_fault(text: str) -> Occlusion:
    """``occlude:BODY@START[+DURATION]`` (seconds; the grammar of
    ``swarm_agent.faults.split_fault``); ``FaultSyntaxError`` names the problem."""
    usage = "expected occlude:BODY@START[+DURATION]"
    parts = split_fault(text, usage)
    if parts.kind != "occlude":
        raise FaultSyntaxError(f"{parts.text!r}: unknown fault {parts.kind!r}; {usage}")
    parts.refuse("=VALUE", "a body is hidden, it takes no value")
    return Occlusion(parts.target, parts.start_s("time since the first frame"), parts.duration_s())


class FaultFilter:
    """Removes occluded bodies from frames; time runs from the first frame it sees."""

    def __init__(self, occlusions: Iterable[Occlusion]) -> None:
        self.occlusions = list(occlusions)
        self.first_frame: float | None = None

    def apply(self, frames: list[BodyFrame], now: float) -> list[BodyFrame]:
        if not self.occlusions:
            return frames
        if self.first_frame is None:
            self.first_frame = now
        elapsed = now - self.first_frame
        hidden = {o.name for o in self.occlusions if o.active(elapsed)}
        return [frame for frame in frames if frame.name not in hidden] if hidden else frames
