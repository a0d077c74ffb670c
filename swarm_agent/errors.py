"""One exception hierarchy, so callers can catch everything of ours with one clause."""

from __future__ import annotations


class SwarmSearchError(Exception):
    """Base of every error raised on purpose by swarm-search.

    ``exit_code`` is what a console script exits with on it (``console.console_main``):
    2 for a wrong input, 1 for a failure while running.
    """

    exit_code = 2


class ConfigError(SwarmSearchError):
    """A mission file or command-line value is wrong; the message names the field."""

    def __init__(self, field: str, problem: str, *, source: str | None = None) -> None:
        self.field = field
        self.problem = problem
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field}: {problem}")


class OutputError(SwarmSearchError):
    """A file of ours could not be written: a full disk, a read-only folder."""

    exit_code = 1


class UnknownAlgorithmError(ConfigError):
    """The requested search algorithm is neither built in nor installed as a plugin."""

    def __init__(self, name: str, known: list[str]) -> None:
        super().__init__(
            "algorithm", f"unknown algorithm {name!r}; installed: {', '.join(sorted(known))}"
        )
        self.name = name
