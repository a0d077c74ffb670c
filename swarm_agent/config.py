"""Mission files: TOML decoded into typed, validated structs.

One file describes a whole mission (arena, source, simulator, agents, algorithms and the
cases to run), and every console script loads it the same way. An unknown key, a wrong
type or an out-of-range value raises ``ConfigError`` with a one-line message that names
the field, e.g. ``demo.toml: agent.nominal_speed_mps: expected a number, got a string``.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import msgspec

from swarm_agent.epuck import MAX_WHEEL_SPEED_MPS
from swarm_agent.errors import ConfigError
from swarm_agent.faults import FaultSyntaxError, parse_fault

# No setting means anything near 1e300 (an arena that size killed the agents with
# "Maximum allowed size exceeded"): positive numbers stop at a million, sizes far sooner.
Positive = Annotated[float, msgspec.Meta(gt=0, le=1e6)]
ARENA_MAX_SIDE_M = 100.0
ARENA_MAX_COORDINATE_M = 1000.0
TIME_LIMIT_MAX_S = 86_400.0
NonNegative = Annotated[float, msgspec.Meta(ge=0)]
Fraction = Annotated[float, msgspec.Meta(ge=0, le=1)]
Point = tuple[float, float]
NoiseVariant = Literal["clean", "noisy", "lab-like"]
NOISE_VARIANTS: tuple[str, ...] = ("clean", "noisy", "lab-like")


class _Section(msgspec.Struct, forbid_unknown_fields=True, kw_only=True, frozen=True):
    """Base of every section: unknown keys are errors, not silently ignored."""


class Arena(_Section, frozen=True):
    """The rectangle robots must stay in (metres), and the geofence around it.

    The geofence is this rectangle grown by ``geofence_margin_m`` on every side; both the
    agent and the e-puck2 bridge cut any command that would take a robot across it within
    ``geofence_horizon_s`` (``swarm_agent.geofence``). It lives here, not under ``agent``,
    because two processes must enforce the same fence.
    """

    x_min: float = -1.0
    x_max: float = 1.0
    y_min: float = -1.0
    y_max: float = 1.0
    geofence_margin_m: NonNegative = 0.10
    geofence_horizon_s: Annotated[float, msgspec.Meta(gt=0, le=10)] = 0.25

    def __post_init__(self) -> None:
        if self.x_min >= self.x_max:
            raise ValueError("x_min must be below x_max")
        if self.y_min >= self.y_max:
            raise ValueError("y_min must be below y_max")
        edges = (self.x_min, self.x_max, self.y_min, self.y_max)
        if any(abs(edge) > ARENA_MAX_COORDINATE_M for edge in edges):
            raise ValueError(f"edges must lie within {ARENA_MAX_COORDINATE_M:g} m of the origin")
        if max(self.x_max - self.x_min, self.y_max - self.y_min) > ARENA_MAX_SIDE_M:
            raise ValueError(f"at most {ARENA_MAX_SIDE_M:g} m across (grids grow with it)")

    @property
    def diagonal(self) -> float:
        return float(((self.x_max - self.x_min) ** 2 + (self.y_max - self.y_min) ** 2) ** 0.5)

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        return (
            self.x_min + margin <= x <= self.x_max - margin
            and self.y_min + margin <= y <= self.y_max - margin
        )

    def clamp(self, x: float, y: float, margin: float = 0.0) -> tuple[float, float]:
        return (
            min(max(x, self.x_min + margin), self.x_max - margin),
            min(max(y, self.y_min + margin), self.y_max - margin),
        )


class Reflection(_Section, frozen=True):
    """A weaker image source (a wall or table edge) that makes a local optimum."""

    position: Point
    gain_db: float = -6.0


class NoiseModel(_Section, frozen=True):
    """What each noise variant adds to the true SPL, in dB.

    ``clean`` ignores it; ``noisy`` uses ``sigma_db``; ``lab-like`` uses everything.
    """

    sigma_db: NonNegative = 1.5
    lab_sigma_db: NonNegative = 2.0
    outlier_probability: Fraction = 0.02
    outlier_db: tuple[float, float] = (15.0, 40.0)
    motor_noise_db: NonNegative = 3.0
    motor_noise_floor_db: float = 50.0


SourceKind = Literal["point", "measured"]


class Source(_Section, frozen=True):
    """The acoustic source: the paper's point source (section V-B), or a measured map.

    ``kind = "measured"`` reads the noise-free field from ``measured_csv`` (an ``x,y,spl``
    file of ``swarm-mission scan``) instead of the point-source formula; ``p0_pa`` and
    ``reflection`` then do not apply, the noise variants still do, and the case's
    ``source`` stays the point the mission must reach.
    """

    position: Point = (0.85, 0.85)
    p0_pa: Positive = 0.00495
    noise: NoiseVariant = "clean"
    reflection: Reflection | None = None
    noise_model: NoiseModel = NoiseModel()
    kind: SourceKind = "point"
    measured_csv: str | None = None


class SimSettings(_Section, frozen=True):
    """How ``swarm-sim`` runs the world."""

    clock: Literal["lockstep", "realtime"] = "lockstep"
    rate_hz: Annotated[float, msgspec.Meta(gt=0, le=1000)] = 50.0
    mic_rate_hz: Annotated[float, msgspec.Meta(gt=0, le=1000)] = 50.0
    speedup: Annotated[float, msgspec.Meta(gt=0, le=1000)] = 1.0
    lag_ticks: Annotated[int, msgspec.Meta(ge=0, le=5)] = 2
    start_spacing_m: Annotated[float, msgspec.Meta(ge=0.08)] = 0.15
    cmd_timeout_s: Positive = 0.5
    wait_for_agents_s: Positive = 60.0
    tick_timeout_s: Positive = 2.0
    motor_noise: NonNegative = 0.02


class PidGains(_Section, frozen=True):
    kp: NonNegative
    ki: NonNegative = 0.0
    kd: NonNegative = 0.0


class SignalSettings(_Section, frozen=True):
    """Outlier filter and smoothing of the scalar signal (paper section III-D)."""

    window: Annotated[int, msgspec.Meta(ge=1, le=101)] = 5
    outlier_margin_db: NonNegative | None = None
    smoothing: Annotated[int, msgspec.Meta(ge=1, le=101)] = 3


class Calibration(_Section, frozen=True):
    """Amplitude to SPL: ``spl = offset_db + gain_db * log10(amplitude)``.

    ``file`` points to a coefficients file written by ``swarm-calibrate``; it wins over
    the inline numbers when given.
    """

    offset_db: float = 17.76
    gain_db: Positive = 20.0
    file: str | None = None


class AgentSettings(_Section, frozen=True):
    """The mission loop of every ``swarm-agent`` (DESIGN section 5)."""

    control_rate_hz: Annotated[float, msgspec.Meta(gt=0, le=500)] = 50.0
    nominal_speed_mps: Annotated[float, msgspec.Meta(gt=0, le=MAX_WHEEL_SPEED_MPS)] = 0.12
    max_omega_rps: Positive = 4.0
    sample_rate_hz: Annotated[float, msgspec.Meta(gt=0, le=500)] = 10.0
    waypoint_tolerance_m: Positive = 0.04
    decision_horizon_s: Positive = 4.0
    safe_distance_m: Positive = 0.18
    pose_timeout_s: Positive = 0.25
    # The judge (simulator or supervisor) gone this long ends the mission for this agent;
    # its robot stops at once whatever this is. Longer rides out a network partition.
    supervisor_grace_s: Positive = 1.0
    plan_rate_hz: Positive = 5.0
    obs_flush_s: Positive = 0.5
    planning_time_charge: NonNegative = 0.0
    belief_period_s: NonNegative = 2.0
    belief_grid: Annotated[int, msgspec.Meta(ge=2, le=201)] = 21
    arena_margin_m: NonNegative = 0.05
    heading: PidGains = PidGains(kp=2.5, ki=0.0, kd=0.05)
    speed: PidGains = PidGains(kp=1.5)
    signal: SignalSettings = SignalSettings()
    calibration: Calibration = Calibration()


class Case(_Section, frozen=True):
    """One benchmark case: where the robots start and where the source is.

    ``start = "random"`` draws each robot's start uniformly in the arena per run.
    """

    name: str
    start: Point | Literal["random"]
    source: Point
    robots: Annotated[int, msgspec.Meta(ge=1, le=64)] | None = None


class MissionSettings(_Section, frozen=True):
    name: str = "mission"
    robots: Annotated[int, msgspec.Meta(ge=1, le=64)] = 4
    time_limit_s: Annotated[float, msgspec.Meta(gt=0, le=TIME_LIMIT_MAX_S)] = 300.0
    success_radius_m: Positive = 0.2
    algorithm: str = "pso"
    seed: Annotated[int, msgspec.Meta(ge=0)] = 0
    runs: Annotated[int, msgspec.Meta(ge=1)] = 1
    # Faults every run of this file injects (``swarm-mission run --fault`` adds to them).
    faults: list[str] = []


class LabRobot(_Section, frozen=True):
    """One real robot: its id in the mission, its e-puck2's address, its mocap body."""

    id: Annotated[int, msgspec.Meta(ge=0, le=9999)]
    host: str
    port: Annotated[int, msgspec.Meta(ge=1, le=65535)] = 1000
    body: str | None = None

    @property
    def body_name(self) -> str:
        """The mocap rigid-body name; ``epuckID`` unless the file names it."""
        return self.body if self.body else f"epuck{self.id}"


class EpuckBridgeSettings(_Section, frozen=True):
    """How ``swarm-epuck-bridge`` talks to the robots and when it stops their motors.

    With ``geofence`` the bridge fences every command with the robot's pose (``[arena]``'s
    geofence) and stops a robot whose pose is older than ``pose_timeout_s``.
    """

    poll_hz: Annotated[float, msgspec.Meta(gt=0, le=200)] = 50.0
    cmd_timeout_s: Positive = 0.5
    mission_timeout_s: Positive = 2.0
    connect_timeout_s: Positive = 2.0
    reply_timeout_s: Positive = 0.5
    backoff_min_s: Positive = 0.1
    backoff_max_s: Positive = 5.0
    battery_period_s: Positive = 1.0
    geofence: bool = True
    pose_timeout_s: Positive = 0.25


MocapSystem = Literal["vicon", "optitrack", "qualisys", "vrpn", "nokov", "mock"]
MOCAP_SYSTEMS: tuple[str, ...] = ("vicon", "optitrack", "qualisys", "vrpn", "nokov", "mock")


class MocapSettings(_Section, frozen=True):
    """How ``swarm-mocap-bridge`` reaches the motion-capture system."""

    system: MocapSystem = "vicon"
    host: str = ""
    lost_after_s: Positive = 0.2
    connect_timeout_s: Positive = 5.0
    frame_timeout_s: Positive = 2.0
    backoff_max_s: Positive = 10.0


class LabSettings(_Section, frozen=True):
    """The real lab: which robots exist and how the bridges reach them."""

    robots: list[LabRobot] = []
    epuck: EpuckBridgeSettings = EpuckBridgeSettings()
    mocap: MocapSettings = MocapSettings()

    def __post_init__(self) -> None:
        ids = [robot.id for robot in self.robots]
        if len(ids) != len(set(ids)):
            raise ValueError("robot ids must be unique")
        bodies = [robot.body_name for robot in self.robots]
        if len(bodies) != len(set(bodies)):
            raise ValueError("mocap body names must be unique")


class CampaignSettings(_Section, frozen=True):
    """What ``swarm-mission campaign`` runs: every case x algorithm x noise x run.

    Empty lists mean the mission's own choice (``mission.algorithm``, ``source.noise``,
    every case); ``runs`` defaults to ``mission.runs``.
    """

    algorithms: list[str] = []
    noise: list[NoiseVariant] = []
    cases: list[str] = []
    runs: Annotated[int, msgspec.Meta(ge=1)] | None = None


class MissionFile(_Section, frozen=True):
    """The whole mission file."""

    mission: MissionSettings = MissionSettings()
    arena: Arena = Arena()
    source: Source = Source()
    sim: SimSettings = SimSettings()
    agent: AgentSettings = AgentSettings()
    algorithms: dict[str, dict[str, Any]] = {}
    cases: list[Case] = []
    lab: LabSettings = LabSettings()
    campaign: CampaignSettings = CampaignSettings()

    def case(self, name: str) -> Case:
        for case in self.cases:
            if case.name == name:
                return case
        known = ", ".join(c.name for c in self.cases) or "none"
        raise ConfigError("cases", f"no case named {name!r} (cases: {known})")


_PATH_RE = re.compile(r" - at `\$(?P<path>[^`]*)`$")
_UNKNOWN_RE = re.compile(r"^Object contains unknown field `(?P<name>.*)`$", re.DOTALL)
_MISSING_RE = re.compile(r"^Object missing required field `(?P<name>[^`]+)`")
_ENUM_RE = re.compile(r"^Invalid enum value (?P<value>.+)$")


def _field_path(raw: str) -> str:
    path = raw.lstrip(".")
    return path or "(top level)"


def _allowed_values(root: type[msgspec.Struct], path: str) -> tuple[str, ...]:
    """The literal choices of the field at a dotted path (``cases[0].start``), if any."""
    info: Any = msgspec.inspect.type_info(root)
    for part in re.split(r"\.|\[\d+\]", path):
        if not part:
            while isinstance(info, msgspec.inspect.ListType):
                info = info.item_type
            continue
        while isinstance(info, msgspec.inspect.ListType | msgspec.inspect.DictType):
            info = info.item_type if isinstance(info, msgspec.inspect.ListType) else info.value_type
        if not isinstance(info, msgspec.inspect.StructType):
            return ()
        field = next((f for f in info.fields if f.name == part), None)
        if field is None:
            return ()
        info = field.type
    literals = [info] if isinstance(info, msgspec.inspect.LiteralType) else []
    if isinstance(info, msgspec.inspect.UnionType):
        literals = [t for t in info.types if isinstance(t, msgspec.inspect.LiteralType)]
    return tuple(str(value) for lit in literals for value in lit.values)


def explain(
    error: msgspec.ValidationError,
    *,
    source: str | None = None,
    root: type[msgspec.Struct] | None = None,
) -> ConfigError:
    """Turn msgspec's message into a ConfigError naming the dotted field."""
    text = str(error)
    match = _PATH_RE.search(text)
    path = _field_path(match.group("path")) if match else ""
    problem = text[: match.start()] if match else text
    unknown = _UNKNOWN_RE.match(problem)
    missing = _MISSING_RE.match(problem)
    if unknown:
        name = unknown.group("name")
        name = name if name.isprintable() and name else repr(name)  # TOML keys may be "" or "\n"
        field = f"{path}.{name}" if path and path != "(top level)" else name
        return ConfigError(field, "unknown key", source=source)
    if missing:
        name = missing.group("name")
        field = f"{path}.{name}" if path and path != "(top level)" else name
        return ConfigError(field, "required key is missing", source=source)
    enum = _ENUM_RE.match(problem)
    if enum:
        allowed = _allowed_values(root or MissionFile, path) if path else ()
        if allowed:
            choices = ", ".join(repr(a) for a in allowed)
            return ConfigError(
                path, f"{enum.group('value')} is not one of {choices}", source=source
            )
    problem = problem.replace("Expected `", "expected ").replace("`, got `", ", got ")
    problem = problem.replace("`", "")
    return ConfigError(path or "(top level)", problem, source=source)


def parse_mission(data: dict[str, Any], *, source: str | None = None) -> MissionFile:
    """Validate an already-parsed TOML document."""
    try:
        mission = msgspec.convert(data, MissionFile, strict=True)
    except msgspec.ValidationError as error:
        raise explain(error, source=source) from None
    _check_finite(mission, "", source)
    _check_source(mission.source, source)
    _check_cases(mission, source)
    _check_world(mission, data, source)
    _check_faults(mission.mission.faults, source)
    return mission


def _named(data: dict[str, Any], wanted: str, other: str) -> str:
    """``wanted`` (a dotted key) if the file gives it, else ``other``: an error between two
    keys names the one the file set."""
    section, key = wanted.split(".", 1)
    given = data.get(section)
    return wanted if isinstance(given, dict) and key in given else other


def _check_world(mission: MissionFile, data: dict[str, Any], source: str | None) -> None:
    """Rules between sections that a mission cannot mean otherwise."""
    arena, sim = mission.arena, mission.sim
    radius = mission.mission.success_radius_m
    smaller_side = min(arena.x_max - arena.x_min, arena.y_max - arena.y_min)
    if radius >= smaller_side:
        field = _named(data, "mission.success_radius_m", "arena")
        if field == "arena":
            problem = (
                f"{smaller_side} m across: not wider than mission.success_radius_m ({radius} m)"
            )
        else:
            problem = f"{radius} m is not smaller than the arena ({smaller_side} m across)"
        raise ConfigError(field, problem, source=source)
    if sim.mic_rate_hz > sim.rate_hz:
        problem = f"{sim.mic_rate_hz} Hz is above sim.rate_hz ({sim.rate_hz} Hz)"
        raise ConfigError(_named(data, "sim.mic_rate_hz", "sim.rate_hz"), problem, source=source)
    reflection = mission.source.reflection
    if reflection is None:
        return
    if reflection.gain_db >= 0.0:
        problem = f"{reflection.gain_db} dB: a reflection is quieter than its source (below 0 dB)"
        raise ConfigError("source.reflection.gain_db", problem, source=source)
    sources = [case.source for case in mission.cases] or [mission.source.position]
    for x, y in sources:
        if math.hypot(reflection.position[0] - x, reflection.position[1] - y) <= radius:
            problem = f"within the success radius of the source at ({x}, {y})"
            raise ConfigError("source.reflection.position", problem, source=source)


CASE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
"""A case name becomes part of run ids and folder names: letters, digits, '-', '_' and '.',
not starting with a dot, at most 64 characters."""


def _check_cases(mission: MissionFile, source: str | None) -> None:
    """Case names that are safe as paths and unique, sources and starts in the arena."""
    arena, seen = mission.arena, set()
    for index, case in enumerate(mission.cases):
        where = f"cases[{index}]"
        if not CASE_NAME.fullmatch(case.name):
            problem = (
                f"{case.name!r}: use letters, digits, '-', '_' and '.' (at most 64, no leading dot)"
            )
            raise ConfigError(f"{where}.name", problem, source=source)
        if case.name in seen:
            raise ConfigError(f"{where}.name", f"{case.name!r} is used twice", source=source)
        seen.add(case.name)
        points = [("source", case.source)] + (
            [] if case.start == "random" else [("start", case.start)]
        )
        for key, (x, y) in points:
            if not (arena.x_min <= x <= arena.x_max and arena.y_min <= y <= arena.y_max):
                problem = (
                    f"({x}, {y}) is outside the arena "
                    f"[{arena.x_min}, {arena.x_max}] x [{arena.y_min}, {arena.y_max}]"
                )
                raise ConfigError(f"{where}.{key}", problem, source=source)


def _check_faults(faults: list[str], source: str | None) -> None:
    for index, text in enumerate(faults):
        try:
            parse_fault(text)
        except FaultSyntaxError as error:
            raise ConfigError(f"mission.faults[{index}]", str(error), source=source) from None


def _check_finite(value: Any, path: str, source: str | None) -> None:
    """Reject the NaN and infinities TOML allows: no setting means anything with them.
    ``[algorithms]`` tables are left to each algorithm's ``Params``."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(path, f"{value} is not a finite number", source=source)
    if isinstance(value, msgspec.Struct):
        for name in value.__struct_fields__:
            if path or name != "algorithms":
                _check_finite(getattr(value, name), f"{path}.{name}" if path else name, source)
    elif isinstance(value, list | tuple):
        for index, item in enumerate(value):
            _check_finite(item, f"{path}[{index}]", source)


def _check_source(settings: Source, source: str | None) -> None:
    """The rules between ``source`` keys, each a ConfigError naming the key at fault."""
    if settings.kind == "measured":
        if not settings.measured_csv:
            raise ConfigError(
                "source.measured_csv",
                "required with kind = 'measured' (an x,y,spl CSV file)",
                source=source,
            )
        if settings.reflection is not None:
            raise ConfigError(
                "source.reflection", "does not apply to kind = 'measured'", source=source
            )
    elif settings.measured_csv is not None:
        raise ConfigError(
            "source.measured_csv", "is only read with kind = 'measured'", source=source
        )


def load_mission(path: str | Path) -> MissionFile:
    """Read and validate a mission file; every problem is a one-line ``ConfigError``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ConfigError("mission file", f"cannot read {path}: {error.strerror}") from None
    except UnicodeDecodeError as error:
        problem = f"not UTF-8 text: {error.reason} at byte {error.start}"
        raise ConfigError("mission file", problem, source=str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError("mission file", f"not valid TOML: {error}", source=str(path)) from None
    if not data:
        problem = "is empty: a mission needs at least a [mission] table or a [[cases]] entry"
        raise ConfigError("mission file", problem, source=str(path))
    return _resolve_files(parse_mission(data, source=str(path)), path)


def _resolve_files(mission: MissionFile, path: Path) -> MissionFile:
    """Make ``source.measured_csv`` absolute (relative to the mission file) and check that
    it can be read, so that every process of a mission reads the same file."""
    csv_name = mission.source.measured_csv
    if csv_name is None:
        return mission
    csv_path = Path(csv_name).expanduser()
    if not csv_path.is_absolute():
        csv_path = path.resolve().parent / csv_path
    try:
        with csv_path.open("rb"):
            pass
    except OSError as error:
        raise ConfigError(
            "source.measured_csv", f"cannot read {csv_path}: {error.strerror}", source=str(path)
        ) from None
    except ValueError as error:  # a NUL character in the name
        raise ConfigError("source.measured_csv", f"{error}", source=str(path)) from None
    return replace(mission, source=replace(mission.source, measured_csv=str(csv_path)))


S = TypeVar("S", bound=msgspec.Struct)


def replace(struct: S, **changes: Any) -> S:
    """A copy of a (frozen) settings struct with some fields changed."""
    return msgspec.structs.replace(struct, **changes)


# -- one run's resolved mission ---------------------------------------------------------------

RESOLVED_VERSION = 1


class ResolvedMission(_Section, frozen=True, kw_only=True):
    """One run's mission with every override applied (noise, clock, case, team, seed,
    algorithm): written once by ``swarm-mission`` into the run folder as JSON, read by
    every process of the run (``--mission FILE``), so none of them re-parses the mission
    file or re-applies the overrides, and all of them run the very same mission."""

    version: int = RESOLVED_VERSION
    mission: MissionFile
    case: Case
    robots: Annotated[int, msgspec.Meta(ge=1, le=64)]
    seed: Annotated[int, msgspec.Meta(ge=0)]
    algorithm: str


def resolved_instead_of(path: str | Path, given: dict[str, object]) -> ResolvedMission:
    """The resolved mission of ``--mission PATH``, which takes none of the flags ``given``
    (option name to value; None is not given): it has them all."""
    clash = [f"--{name}" for name, value in given.items() if value is not None]
    if clash:
        raise ConfigError("--mission", f"takes no {', '.join(clash)}: it has them all")
    return load_resolved(path)


def write_resolved(path: Path, resolved: ResolvedMission) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(msgspec.json.format(msgspec.json.encode(resolved)) + b"\n")
    return path


def load_resolved(path: str | Path) -> ResolvedMission:
    """Read a resolved mission; every problem is a one-line ``ConfigError`` naming ``--mission``."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise ConfigError("--mission", f"cannot read {path}: {error.strerror}") from None
    try:
        resolved = msgspec.json.decode(data, type=ResolvedMission, strict=True)
    except msgspec.ValidationError as error:
        raise explain(error, source=str(path)) from None
    except msgspec.DecodeError as error:
        raise ConfigError("--mission", f"{path} is not a resolved mission: {error}") from None
    if resolved.version != RESOLVED_VERSION:
        raise ConfigError("--mission", f"{path}: version {resolved.version}, expected 1")
    return resolved
