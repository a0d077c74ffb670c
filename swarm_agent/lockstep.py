"""The lockstep clock's rules (docs/protocol.md, "The lockstep clock"), with no I/O.

A lockstep mission is defined by ticks alone: which command applies at tick k (the answer
to tick ``k - lag_ticks``), which peer messages an agent holds when it handles tick k (the
barrier ``Clock.sent``), when the mission starts and ends. Both sides live here:

* ``LockstepScheduler``: the world's side. It keeps every robot's answers, applies
  exactly the one a tick needs, and writes the barrier into the next ``Clock``.
* ``AgentDriver``: one agent's side. It buffers the tick's sensors, applies the
  barrier's peer messages, runs the core's control step and builds the answer.

Two transports drive them: ``swarm-sim`` and ``swarm-agent`` over Zenoh (which add the
waits, re-sends and timeouts a network needs) and ``sim.engine`` in one process (which
needs none). Given the same messages in the same order, both make the same mission.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence
from typing import NamedTuple, Protocol

from swarm_agent.clock import SimulatedClock
from swarm_agent.core import AgentCore, DecisionRequest, Gap, StepOutput
from swarm_agent.protocol import Barrier, Clock, Cmd, MicPacket, MissionPhase, Pose

# How many of its latest answers an agent re-sends when the simulator repeats a tick:
# the simulator waits for tick k - lag_ticks, not k.
RECENT_ANSWERS = 8


class Answer(NamedTuple):
    """An agent's answer to one tick: the twist and the barrier counts it promises."""

    v: float
    omega: float
    obs_sent: int
    plans_sent: int


class Body(Protocol):
    """What the scheduler needs of a world: set or stop a robot's wheels."""

    t: float

    def set_command(self, robot: int, v: float, omega: float) -> None: ...

    def stop(self, robot: int) -> None: ...


class LockstepScheduler:
    """The world's side of the lockstep clock: whose answer applies at which tick.

    ``tick`` is the tick whose sensors were published last. The world may step once every
    agent it waits for (alive, not lagging) has answered ``need = tick - lag_ticks``; the
    step applies exactly those answers, and their counts become the next tick's barrier.
    Timeouts are the transport's: it calls ``mark_lagging`` for agents too slow to wait for.
    """

    def __init__(self, robots: Sequence[int], *, lag_ticks: int, cmd_timeout_s: float) -> None:
        self.robots = list(robots)
        self.lag = lag_ticks
        self.cmd_timeout_s = cmd_timeout_s
        self.tick = 0
        self.alive: set[int] = set()
        self.lagging: set[int] = set()
        self.peers_seen: dict[int, int] = {}
        self._answers: dict[int, dict[int, Answer]] = {r: {} for r in self.robots}
        self._sent: dict[int, tuple[int, int]] = {r: (0, 0) for r in self.robots}
        self._latest: dict[int, tuple[float, float, float]] = {}

    @property
    def need(self) -> int:
        """The tick whose answers the next step applies (negative: none yet, robots rest)."""
        return self.tick - self.lag

    def knows(self, robot: int | None) -> bool:
        return robot in self._answers

    def on_cmd(self, robot: int, cmd: Cmd, t: float) -> bool:
        """Take a command that arrived at world time ``t``; True if it answers ``need``.

        The first answer to a tick wins: a repeat may carry later counts.
        """
        self._latest[robot] = (cmd.v, cmd.omega, t)
        self.peers_seen[robot] = cmd.peers
        barrier = cmd.lockstep
        if barrier is None:
            return False
        self._answers[robot].setdefault(
            barrier.tick, Answer(cmd.v, cmd.omega, barrier.obs_sent, barrier.plans_sent)
        )
        if barrier.tick >= self.need:
            self.lagging.discard(robot)
        return barrier.tick == self.need

    def join(self, robot: int, *, running: bool) -> None:
        """An agent is up. One that joins a running mission answers the current tick, not
        the one needed now: it counts again once it has (see ``on_cmd``)."""
        if running and robot not in self.alive:
            self.lagging.add(robot)
        self.alive.add(robot)

    def leave(self, robot: int) -> None:
        self.alive.discard(robot)

    def answered(self, tick: int) -> bool:
        """Every agent waited for answered ``tick`` (and there is one to wait for).

        With nobody to wait for the world does not run on alone: it would race to the
        time limit in a blink and report a timeout that no agent took part in.
        """
        waited = False
        for robot in self.alive:
            if robot in self.lagging:
                continue
            if tick not in self._answers[robot]:
                return False
            waited = True
        return waited

    def may_step(self) -> bool:
        need = self.need
        return need < 0 or self.answered(need)

    def late(self) -> list[int]:
        """The agents waited for that have not answered ``need`` yet."""
        need = self.need
        return sorted(r for r in self.alive - self.lagging if need not in self._answers[r])

    def mark_lagging(self, robots: Iterable[int]) -> None:
        self.lagging.update(robots)

    def handshake_done(self) -> bool:
        """Every robot's agent is up, sees all its peers and answered tick 0."""
        everyone = set(self.robots)
        others = len(everyone) - 1
        return (
            self.alive >= everyone
            and all(self.peers_seen.get(r, -1) >= others for r in everyone)
            and all(0 in self._answers[r] for r in everyone)
        )

    def silent(self) -> list[int]:
        return sorted(r for r in self.robots if 0 not in self._answers[r])

    def alone(self) -> list[int]:
        others = len(self.robots) - 1
        return sorted(r for r in self.robots if self.peers_seen.get(r, -1) < others)

    def apply(self, world: Body, need: int | None) -> None:
        """Set every robot's twist for the coming step; stop robots nobody drives.

        ``need`` None (a real-time world): each robot's latest command, if recent.
        """
        for robot in self.robots:
            if robot not in self.alive:
                world.stop(robot)
                continue
            answer = self._answers[robot].get(need) if need is not None else None
            if answer is not None:
                world.set_command(robot, answer.v, answer.omega)
                self._sent[robot] = (answer.obs_sent, answer.plans_sent)
                continue
            latest = self._latest.get(robot)
            if (
                latest is not None
                and world.t - latest[2] <= self.cmd_timeout_s
                and (need is None or robot in self.lagging)
            ):
                world.set_command(robot, latest[0], latest[1])
            else:
                world.stop(robot)
        if need is not None:
            for answers in self._answers.values():
                for old in [tick for tick in answers if tick <= need]:
                    del answers[old]

    def stepped(self) -> None:
        self.tick += 1

    def barrier(self) -> list[tuple[int, int, int]]:
        """``Clock.sent``: the counts of the answers applied last, per robot."""
        return [(robot, *self._sent[robot]) for robot in self.robots]

    def clock(self, t: float, *, lockstep: bool, phase: MissionPhase, mic: bool) -> Clock:
        return Clock(
            t=t, tick=self.tick, lockstep=lockstep, sent=self.barrier(), phase=phase, mic=mic
        )


class TickStep(NamedTuple):
    """One tick's control step: the command to send, after the decision if one is due."""

    tick: int
    t: float
    out: StepOutput
    request: DecisionRequest | None
    gaps: list[Gap]


class AgentDriver:
    """Drives one agent core: control steps and answers on either clock; with a simulated
    clock also the lockstep agent's side: sensors by tick, the barrier, repeated ticks.

    Sensors are buffered until the tick they belong to is handled: a transport may deliver
    tick k + 1's pose before tick k's clock (with ``lag_ticks`` >= 1 the world runs ahead).
    """

    def __init__(self, core: AgentCore) -> None:
        self.core = core
        self.clock = SimulatedClock()
        self.recent: deque[tuple[int, float, StepOutput]] = deque(maxlen=RECENT_ANSWERS)
        self._early: list[Pose | MicPacket] = []
        self._last_step_t: float | None = None

    def on_sensor(self, message: Pose | MicPacket) -> None:
        self._early.append(message)

    def has_sensors(self, message: Clock) -> bool:
        """The tick's own packets are here (the same float the simulator stamped)."""
        pose = any(isinstance(m, Pose) and m.t == message.t for m in self._early)
        mic = not message.mic or any(
            isinstance(m, MicPacket) and m.t == message.t for m in self._early
        )
        return pose and mic

    def ready(self, message: Clock) -> bool:
        """Everything the tick needs is here: it can be handled without waiting."""
        if not message.lockstep:
            return True
        return self.has_sensors(message) and self.core.missing_for(message.sent) == 0

    def is_repeat(self, message: Clock) -> bool:
        """The simulator re-asks a tick already answered (answer with ``recent`` again)."""
        return message.tick == self.clock.tick and bool(self.recent)

    def begin(self, message: Clock) -> bool:
        """Move to the tick's time; False for a tick already passed (ignore it).

        The caller follows ``message.phase`` next, and then applies the barrier.
        """
        if not self.clock.advance(message.t, message.tick):
            return False
        if not message.lockstep:
            self.release_sensors(message.t)
        return True

    def release_sensors(self, now: float) -> None:
        """Hand the core the sensor messages stamped up to ``now``, in time order.

        Poses before microphone packets of the same time: a sample takes the pose of its
        own tick, whichever arrived first.
        """
        if not self._early:
            return
        due = [m for m in self._early if m.t <= now]
        self._early = [m for m in self._early if m.t > now]
        for message in sorted(due, key=lambda m: (m.t, isinstance(m, MicPacket))):
            if isinstance(message, Pose):
                self.core.on_pose(message, now)
            else:
                self.core.on_mic(message, now)

    def apply_barrier(
        self, message: Clock, sensors: tuple[Pose, MicPacket | None] | None = None
    ) -> None:
        """The tick's sensors, then exactly the peer messages its barrier names.

        ``sensors``: the tick's own pose and microphone packet, handed over directly by a
        transport that delivers exactly those (in-process); else the buffered ones.
        """
        if not message.lockstep:
            self.core.release_all(message.t)  # ``begin`` released the sensors
            return
        if sensors is None:
            self.release_sensors(message.t)
        else:  # as ``release_sensors`` orders them: the pose first
            pose, mic = sensors
            self.core.on_pose(pose, message.t)
            if mic is not None:
                self.core.on_mic(mic, message.t)
        self.core.release(message.sent, message.t)

    def control_step(self, now: float) -> tuple[StepOutput, DecisionRequest | None, list[Gap]]:
        """One step of the core at ``now``; a decision request if the robot arrived."""
        dt = 0.0 if self._last_step_t is None else max(0.0, now - self._last_step_t)
        self._last_step_t = now
        out = self.core.step(now, dt)
        request = self.core.begin_decision(now) if out.wants_decision else None
        return out, request, self.core.take_gaps()

    def step(
        self, message: Clock, sensors: tuple[Pose, MicPacket | None] | None = None
    ) -> TickStep:
        """Barrier and control step of a tick ``begin`` accepted (``sensors``: see
        ``apply_barrier``)."""
        self.apply_barrier(message, sensors)
        out, request, gaps = self.control_step(message.t)
        return TickStep(message.tick, message.t, out, request, gaps)

    def answer(
        self, out: StepOutput, now: float, tick: int, *, peers: int, repeat: bool = False
    ) -> Cmd:
        """The command for ``tick``; its counts promise the obs and plans sent before it.

        ``repeat``: a re-send of an answer in ``recent`` (the simulator asked again).
        """
        if tick >= 0 and not repeat:
            self.recent.append((tick, now, out))
        return command(self.core, out.v, out.omega, now, tick, peers=peers)


def command(core: AgentCore, v: float, omega: float, now: float, tick: int, *, peers: int) -> Cmd:
    """A ``Cmd`` of ``core``'s robot with the barrier counts as they stand now."""
    pose_t = core.pose.t if core.pose is not None else -1.0
    return Cmd(t=now, v=v, omega=omega, peers=peers, pose_t=pose_t, lockstep=barrier(core, tick))


def barrier(core: AgentCore, tick: int) -> Barrier | None:
    """What an answer to ``tick`` promises (None for a negative tick: the wall clock)."""
    if tick < 0:
        return None
    return Barrier(tick=tick, obs_sent=core.obs_sent, plans_sent=core.plans_sent)
