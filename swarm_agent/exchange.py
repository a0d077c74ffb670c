"""What one agent exchanges with its peers: their observation batches and plans.

Sans-IO, like the core that owns it. It keeps which sequence numbers of each peer are
in (``SeqWindow``), every batch held (``ObsArchive``, which also answers the swarm's
history queries), the gaps to fetch, and, with a simulated clock, the messages held back
until a lockstep barrier names them. What is new for the algorithm waits in an inbox the
core empties at each decision.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from swarm_agent.algorithms.base import Samples
from swarm_agent.history import ObsArchive, SeqWindow, runs_missing
from swarm_agent.navigation import Neighbour
from swarm_agent.protocol import ObsBatch, Plan

PEER_PLAN_TIMEOUT_S = 1.0
# A peer whose plan is this old is treated as gone by the algorithm (its waypoint no
# longer repels): a hung agent's lease may take longer to expire than that.
PEER_FORGET_S = 1.0


@dataclass(frozen=True)
class Gap:
    """Messages of one sender that should have arrived: seqs [first, stop) on ``leaf``."""

    robot: int
    leaf: str  # "obs" or "plan"
    first: int
    stop: int


@dataclass
class _Peer:
    plan: Plan
    received_at: float
    neighbour: Neighbour  # built once per plan: every control step reads it


def _due(held: Mapping[int, object], stop: int) -> list[int]:
    """The held sequence numbers below ``stop``, in order (mostly one or none)."""
    if len(held) == 1:
        [seq] = held
        return [seq] if seq < stop else []
    return sorted(seq for seq in held if seq < stop)


class ExchangeStats(Protocol):
    """The counters of ``AgentStats`` the exchange keeps."""

    peer_samples: int
    obs_gaps: int
    gaps_filled: int
    tail_gaps: int
    stale_peers_forgotten: int
    peers_forgotten: list[tuple[int, float, str]]


class PeerExchange:
    """The peers as one agent knows them. ``stats`` is the agent's own counters."""

    def __init__(
        self, robot_id: int, stats: ExchangeStats, *, barriers: bool, uses_peer_data: bool
    ) -> None:
        self.robot_id = robot_id
        self.stats = stats
        self.barriers = barriers
        self.uses_peer_data = uses_peer_data
        self.archive = ObsArchive()
        self._peers: dict[int, _Peer] = {}
        self._windows: dict[int, SeqWindow] = {}
        self._plan_seen: dict[int, int] = {}
        self._gaps: list[Gap] = []
        self._stale: set[int] = set()
        self._held_obs: dict[int, dict[int, ObsBatch]] = {}
        self._held_plans: dict[int, dict[int, Plan]] = {}
        self._gone: set[int] = set()
        self._inbox_samples: list[tuple[int, Samples]] = []
        self._inbox_plans: list[tuple[int, tuple[float, float] | None]] = []
        self._inbox_forget: list[int] = []

    def on_obs(self, batch: ObsBatch) -> None:
        """A peer's batch: used at once, or held for the next barrier (see ``release``)."""
        if self.barriers:
            self._held_obs.setdefault(batch.robot, {})[batch.seq] = batch
        else:
            self._accept_obs(batch)

    def on_plan(self, plan: Plan, now: float) -> None:
        if self.barriers:
            self._held_plans.setdefault(plan.robot, {})[plan.seq] = plan
        else:
            self._accept_plan(plan, now)

    def take_inbox(
        self,
    ) -> tuple[list[tuple[int, Samples]], list[tuple[int, tuple[float, float] | None]], list[int]]:
        """What is new for the algorithm: peers' samples, their waypoints, who to forget."""
        inbox = self._inbox_samples, self._inbox_plans, self._inbox_forget
        self._inbox_samples, self._inbox_plans, self._inbox_forget = [], [], []
        return inbox

    def missing_for(self, sent: Sequence[tuple[int, int, int]]) -> int:
        """How many peer messages named by a barrier have not arrived yet.

        Called on every arrival while a tick waits, so it counts without building the
        ranges ``missing_ranges`` gives (same rules).
        """
        missing = 0
        for robot, obs_sent, plans_sent in sent:
            if robot == self.robot_id or robot in self._gone:
                continue
            window = self._windows.get(robot)
            if obs_sent > (window.contiguous if window is not None else 0):
                held = self._held_obs.get(robot, {})
                missing += (window or SeqWindow()).count_missing(obs_sent, held)
            if plans_sent > self._plan_seen.get(
                robot, 0
            ) and plans_sent not in self._held_plans.get(robot, {}):
                missing += 1
        return missing

    def missing_ranges(self, sent: Sequence[tuple[int, int, int]]) -> list[Gap]:
        """The peer messages a barrier names that are neither applied nor held.

        Of plans only the newest named one counts: it supersedes the ones before it, and
        one sender's messages arrive in order, so when it is here the others came too.
        """
        gaps: list[Gap] = []
        for robot, obs_sent, plans_sent in sent:
            if robot == self.robot_id or robot in self._gone:
                continue
            held_obs = self._held_obs.get(robot, {})
            window = self._windows.get(robot)
            ranges = window.missing(obs_sent) if window is not None else [(0, obs_sent)]
            for first, stop in ranges:
                gaps.extend(Gap(robot, "obs", a, b) for a, b in runs_missing(held_obs, first, stop))
            if plans_sent > self._plan_seen.get(
                robot, 0
            ) and plans_sent not in self._held_plans.get(robot, {}):
                gaps.append(Gap(robot, "plan", plans_sent, plans_sent + 1))
        return gaps

    def take_gaps(self) -> list[Gap]:
        """Gaps seen in peers' obs sequence numbers since the last call (to fetch)."""
        gaps, self._gaps = self._gaps, []
        return gaps

    def release(self, sent: Sequence[tuple[int, int, int]], now: float) -> None:
        """Apply exactly the peer messages a barrier names, by robot then sequence number.

        With a simulated clock, peers' messages race the simulator's ticks on other
        links. The simulator tells, with each tick, how many obs batches and plans every
        agent had sent when it answered an earlier tick; applying exactly those makes a
        lockstep run independent of delivery timing, hence repeatable from its seed.
        """
        for robot, obs_sent, plans_sent in sorted(sent):
            held_obs = self._held_obs.get(robot)
            if held_obs:
                for seq in _due(held_obs, obs_sent):
                    self._accept_obs(held_obs.pop(seq))
            held_plans = self._held_plans.get(robot)
            if held_plans:
                for seq in _due(held_plans, plans_sent + 1):
                    self._accept_plan(held_plans.pop(seq), now)

    def release_all(self, now: float) -> None:
        """Apply everything held (a simulator running in real time sends no barriers)."""
        robots = set(self._held_obs) | set(self._held_plans)
        if robots:
            big = 1 << 62
            self.release([(robot, big, big) for robot in robots], now)

    def _accept_obs(self, batch: ObsBatch) -> None:
        window = self._windows.setdefault(batch.robot, SeqWindow())
        highest = window.highest
        if not window.add(batch.seq):
            return
        if batch.seq > highest + 1:
            self.stats.obs_gaps += 1
            self._gaps.append(Gap(batch.robot, "obs", highest + 1, batch.seq))
        elif batch.seq < highest:
            self.stats.gaps_filled += 1
        self.archive.add(batch)
        if self.uses_peer_data:
            self._inbox_samples.append((batch.robot, Samples.from_obs(batch)))
            self.stats.peer_samples += len(batch.t)

    def _accept_plan(self, plan: Plan, now: float) -> None:
        previous = self._peers.get(plan.robot)
        if plan.seq <= self._plan_seen.get(plan.robot, 0):
            return
        self._plan_seen[plan.robot] = plan.seq
        here = Neighbour(plan.robot, plan.x, plan.y, plan.activity == "driving")
        self._peers[plan.robot] = _Peer(plan, now, here)
        if plan.robot in self._stale:
            self._stale.discard(plan.robot)
            previous = None  # the algorithm forgot it: tell its plan again
        if previous is None or previous.plan.waypoint != plan.waypoint:
            self._inbox_plans.append((plan.robot, plan.waypoint))
        self._ask_for_tail(plan)

    def _ask_for_tail(self, plan: Plan) -> None:
        """The plan says how many batches its sender published: fetch those not here.

        A lost batch is otherwise noticed only when a later one arrives, and the last
        batch before a mission ends has no later one.
        """
        window = self._windows.setdefault(plan.robot, SeqWindow())
        if plan.obs_sent <= window.contiguous:
            return
        held = self._held_obs.get(plan.robot, {})
        for first, stop in window.missing(plan.obs_sent):
            for a, b in runs_missing(held, first, stop):
                self._gaps.append(Gap(plan.robot, "obs", a, b))
                self.stats.tail_gaps += 1

    def on_peer_joined(self, robot: int) -> None:
        """A peer is (back) in the mission: count it in barriers again."""
        self._gone.discard(robot)

    def on_peer_left(self, robot: int, now: float | None = None) -> None:
        if robot == self.robot_id:
            return
        if robot in self._peers and now is not None:
            self.stats.peers_forgotten.append((robot, now, "left"))
        self._peers.pop(robot, None)
        # A restarted agent numbers its plans from 1 again; its obs carry on (restored).
        self._plan_seen.pop(robot, None)
        self._held_plans.pop(robot, None)
        self._stale.discard(robot)
        self._gone.add(robot)
        self._forget(robot)

    def _forget(self, robot: int) -> None:
        """Have the algorithm forget ``robot``: plans told before are void, later ones count
        (``run_decision`` applies forgetting first)."""
        self._inbox_plans = [(r, waypoint) for r, waypoint in self._inbox_plans if r != robot]
        self._inbox_forget.append(robot)

    def forget_stale(self, now: float) -> None:
        """Peers whose plan is ``PEER_FORGET_S`` old: the algorithm forgets them."""
        for robot, peer in self._peers.items():
            if robot not in self._stale and now - peer.received_at > PEER_FORGET_S:
                self._stale.add(robot)
                self._forget(robot)
                self.stats.stale_peers_forgotten += 1
                self.stats.peers_forgotten.append((robot, now, "silent"))

    def neighbours(self, now: float) -> list[Neighbour]:
        return [
            p.neighbour for p in self._peers.values() if now - p.received_at <= PEER_PLAN_TIMEOUT_S
        ]
