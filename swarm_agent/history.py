"""What the swarm observed, kept so that nothing is lost for good.

Every agent keeps every observation batch it holds (its own and its peers') in an
``ObsArchive`` and answers history queries from it, so a peer that missed a batch (a
lost message, a gap in the sequence numbers) or an agent that restarts after a crash
can ask the swarm instead of the batch's author, which may be the one that died.
``SeqWindow`` tracks which sequence numbers of one sender are in, and which are not.
Sans-IO: the runtime turns ``missing`` ranges into queries and replies into batches.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field

from swarm_agent.protocol import ObsBatch, Plan


def runs_missing(present: Iterable[int], first: int, stop: int) -> list[tuple[int, int]]:
    """The runs [a, b) of numbers within [first, stop) not in ``present``, in order (linear
    in what is present, not in the width of the range)."""
    runs: list[tuple[int, int]] = []
    for seq in sorted(s for s in present if first <= s < stop):
        if seq > first:
            runs.append((first, seq))
        first = seq + 1
    if first < stop:
        runs.append((first, stop))
    return runs


class SeqWindow:
    """The sequence numbers received from one sender: a contiguous run from 0, plus any
    received beyond a gap, so that a late fill is recognised as new."""

    def __init__(self) -> None:
        self.contiguous = 0  # every seq below this is in
        self._beyond: set[int] = set()

    def __contains__(self, seq: int) -> bool:
        return seq < self.contiguous or seq in self._beyond

    @property
    def highest(self) -> int:
        """The highest seq received, -1 if none."""
        return max(self._beyond) if self._beyond else self.contiguous - 1

    def add(self, seq: int) -> bool:
        """Record ``seq``; False if it was already in (a duplicate)."""
        if seq < 0 or seq in self:
            return False
        if seq == self.contiguous:
            self.contiguous += 1
            while self.contiguous in self._beyond:
                self._beyond.discard(self.contiguous)
                self.contiguous += 1
        else:
            self._beyond.add(seq)
        return True

    def missing(self, end: int) -> list[tuple[int, int]]:
        """The ranges [first, stop) of seqs below ``end`` not received, in order."""
        return runs_missing(self._beyond, self.contiguous, end)

    def count_missing(self, end: int, held: Mapping[int, object] | None = None) -> int:
        """How many seqs below ``end`` are neither received nor in ``held``."""
        if end <= self.contiguous:
            return 0
        held = held or {}
        return sum(
            1 for first, stop in self.missing(end) for seq in range(first, stop) if seq not in held
        )


@dataclass
class ObsArchive:
    """Every observation batch held, by robot and sequence number."""

    batches: dict[int, dict[int, ObsBatch]] = field(default_factory=dict)
    samples: int = 0

    def add(self, batch: ObsBatch) -> bool:
        """Keep ``batch``; False if it was already kept."""
        held = self.batches.setdefault(batch.robot, {})
        if batch.seq in held:
            return False
        held[batch.seq] = batch
        self.samples += len(batch.t)
        return True

    def held_runs(self) -> dict[int, list[tuple[int, int]]]:
        """Per robot, the runs [a, b) of seqs held: what an agent's report shows."""
        runs: dict[int, list[tuple[int, int]]] = {}
        for robot, held in sorted(self.batches.items()):
            spans: list[tuple[int, int]] = []
            for seq in sorted(held):
                if spans and spans[-1][1] == seq:
                    spans[-1] = (spans[-1][0], seq + 1)
                else:
                    spans.append((seq, seq + 1))
            runs[robot] = spans
        return runs

    def select(
        self, robot: int | None, first: int = 0, stop: int | None = None
    ) -> Iterator[ObsBatch]:
        """Batches of ``robot`` (None: every robot) with ``first <= seq < stop``."""
        robots = self.batches if robot is None else {robot: self.batches.get(robot, {})}
        for held in robots.values():
            for seq, batch in list(held.items()):
                if seq >= first and (stop is None or seq < stop):
                    yield batch


@dataclass
class PlanHistory:
    """An agent's own most recent plans: a peer whose barrier names a lost plan asks here."""

    size: int = 32
    plans: dict[int, Plan] = field(default_factory=dict)

    def add(self, plan: Plan) -> None:
        self.plans[plan.seq] = plan
        while len(self.plans) > self.size:
            del self.plans[min(self.plans)]

    def select(self, first: int = 0, stop: int | None = None) -> list[Plan]:
        return [
            plan
            for seq, plan in sorted(self.plans.items())
            if seq >= first and (stop is None or seq < stop)
        ]


def range_parameters(first: int, stop: int | None) -> str:
    """Query parameters for seqs [first, stop)."""
    return f"from={first}" if stop is None else f"from={first};to={stop}"


def parse_range(first: str | None, stop: str | None) -> tuple[int, int | None] | None:
    """The seq range of a query's ``from`` and ``to`` parameters; None if malformed."""
    try:
        low = int(first) if first else 0
        high = int(stop) if stop else None
    except ValueError:
        return None
    if low < 0 or (high is not None and high < low):
        return None
    return low, high
