"""Finding search algorithms by name, through the ``swarm_search.algorithms`` entry points.

The built-ins register themselves in this project's ``pyproject.toml`` the same way a lab's
own plugin does, so there is one discovery path and no hard-coded list. A plugin that fails
to import does not break the others: ``available`` logs it and leaves it out, and ``create``
raises a ``ConfigError`` naming it when a mission asks for it.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from importlib.metadata import EntryPoint, entry_points
from typing import Any

import msgspec
import numpy as np

from swarm_agent.algorithms.base import AlgorithmContext, SearchAlgorithm
from swarm_agent.config import MissionFile, explain
from swarm_agent.errors import ConfigError, UnknownAlgorithmError

ENTRY_POINT_GROUP = "swarm_search.algorithms"

_log = logging.getLogger(__name__)


def _entry_points() -> dict[str, EntryPoint]:
    """Entry points of the group by name; the first of duplicate names wins (logged)."""
    found: dict[str, EntryPoint] = {}
    for point in entry_points(group=ENTRY_POINT_GROUP):
        if point.name in found:
            if found[point.name].value != point.value:
                _log.warning(
                    "algorithm %r registered twice (%s and %s); using the first",
                    point.name,
                    found[point.name].value,
                    point.value,
                )
            continue
        found[point.name] = point
    return found


def _load(point: EntryPoint) -> type[SearchAlgorithm]:
    """The class behind ``point``; ``ConfigError`` if it cannot be imported or is not one."""
    field = "mission.algorithm"
    try:
        loaded = point.load()
    except Exception as error:  # a broken plugin of any kind must surface as a config problem
        raise ConfigError(
            field,
            f"algorithm plugin {point.name!r} ({point.value}) failed to import: "
            f"{type(error).__name__}: {error}",
        ) from error
    if not (isinstance(loaded, type) and issubclass(loaded, SearchAlgorithm)):
        raise ConfigError(
            field, f"algorithm plugin {point.name!r} ({point.value}) is not a SearchAlgorithm"
        )
    if not (isinstance(loaded.Params, type) and issubclass(loaded.Params, msgspec.Struct)):
        raise ConfigError(field, f"algorithm plugin {point.name!r}: Params is not a msgspec.Struct")
    return loaded


def available() -> dict[str, type[SearchAlgorithm]]:
    """Every algorithm that loads, by entry-point name (sorted); broken plugins are logged."""
    algorithms: dict[str, type[SearchAlgorithm]] = {}
    for name, point in sorted(_entry_points().items()):
        try:
            algorithms[name] = _load(point)
        except ConfigError as error:
            _log.warning("%s", error)
    return algorithms


def algorithm_class(name: str) -> type[SearchAlgorithm]:
    """The class registered as ``name``.

    Raises ``UnknownAlgorithmError`` for a name nobody registered, and ``ConfigError`` for
    a registered plugin that cannot be loaded.
    """
    points = _entry_points()
    point = points.get(name)
    if point is None:
        raise UnknownAlgorithmError(name, list(points))
    return _load(point)


def parse_params(name: str, cls: type[SearchAlgorithm], params: Mapping[str, Any]) -> Any:
    """``params`` validated into ``cls.Params``; errors name ``algorithms.<name>.<field>``."""
    try:
        return msgspec.convert(dict(params), cls.Params, strict=True)
    except msgspec.ValidationError as error:
        problem = explain(error, root=cls.Params)
        section = f"algorithms.{name}"
        field = section if problem.field == "(top level)" else f"{section}.{problem.field}"
        raise ConfigError(field, problem.problem) from None


def create(
    name: str, context: AlgorithmContext, params: Mapping[str, Any] | None = None
) -> SearchAlgorithm:
    """A new instance of algorithm ``name`` for one robot, with validated ``params``.

    ``params`` is the ``[algorithms.<name>]`` table of the mission file (empty or None
    for the defaults).
    """
    cls = algorithm_class(name)
    return cls(context, parse_params(name, cls, params or {}))


def create_for_mission(
    name: str, mission: MissionFile, robot_id: int, seed: int, *, robots: int | None = None
) -> SearchAlgorithm:
    """Algorithm ``name`` for robot ``robot_id`` as ``swarm-agent`` builds it: the context
    of ``mission_context`` and the ``[algorithms.<name>]`` table."""
    context = mission_context(mission, robot_id, seed, robots=robots)
    return create(name, context, mission.algorithms.get(name, {}))


def mission_context(
    mission: MissionFile, robot_id: int, seed: int, *, robots: int | None = None
) -> AlgorithmContext:
    """Robot ``robot_id``'s context from the mission file (arena, agent settings, success
    radius) and its seeded RNG; ``robots`` overrides the team size."""
    settings = mission.agent
    return AlgorithmContext(
        robot_id=robot_id,
        robots=robots or mission.mission.robots,
        arena=mission.arena,
        margin_m=settings.arena_margin_m,
        nominal_speed_mps=settings.nominal_speed_mps,
        decision_horizon_s=settings.decision_horizon_s,
        rng=context_seed(seed, robot_id),
        success_radius_m=mission.mission.success_radius_m,
    )


def context_seed(seed: int, robot_id: int) -> np.random.Generator:
    """A generator for robot ``robot_id`` in a mission seeded with ``seed``.

    Independent streams per robot (``SeedSequence([seed, robot_id])``), reproducible from
    the pair; both numbers must be non-negative.
    """
    if seed < 0 or robot_id < 0:
        raise ValueError("seed and robot id must be non-negative")
    return np.random.default_rng(np.random.SeedSequence([seed, robot_id]))
