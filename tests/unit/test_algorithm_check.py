"""The conformance check over every registered algorithm, and what it says of broken ones."""

from __future__ import annotations

import threading
from typing import ClassVar

import msgspec
import numpy as np
import pytest

from swarm_agent.algorithms import registry
from swarm_agent.algorithms.base import BeliefMap, Point, Proposal, Samples, SearchAlgorithm
from swarm_agent.algorithms.check import CheckReport, check_algorithm
from swarm_agent.cli import main as agent_main
from swarm_agent.errors import ConfigError

DECISIONS = 12  # enough for every call of the contract, forget included


@pytest.mark.parametrize("name", sorted(registry.available()))
def test_every_registered_algorithm_keeps_the_contract(name: str) -> None:
    report = check_algorithm(name, decisions=DECISIONS)
    assert report.ok, report.lines()
    assert any("asks: p50" in note for note in report.notes)


class Centre(SearchAlgorithm):
    """Goes to the arena's centre: keeps the contract; the broken ones below derive."""

    name: ClassVar[str] = "centre"

    def tell(self, robot: int, samples: Samples) -> None:
        pass

    def ask(self, position: Point, t: float) -> Proposal:
        return Proposal(waypoint=self.clip(0.1, 0.2))


def _check(cls: type[SearchAlgorithm], name: str = "centre") -> CheckReport:
    return check_algorithm(name, cls=cls, decisions=DECISIONS)


def test_a_well_behaved_plugin_passes_and_a_long_step_is_only_a_note() -> None:
    class FarCorner(Centre):
        def ask(self, position: Point, t: float) -> Proposal:
            return Proposal(waypoint=self.clip(*((-1.0, -1.0) if position[0] > 0 else (1.0, 1.0))))

    assert _check(Centre).ok
    far = _check(FarCorner)
    assert far.ok, far.lines()
    assert any("above V*T" in note for note in far.notes)


class Outside(Centre):
    def ask(self, position: Point, t: float) -> Proposal:
        return Proposal(waypoint=(5.0, 0.0))


class NotFinite(Centre):
    def ask(self, position: Point, t: float) -> Proposal:
        return Proposal(waypoint=(float("nan"), 0.0))


class GlobalRandom(Centre):
    def ask(self, position: Point, t: float) -> Proposal:
        return Proposal(waypoint=self.clip(*np.random.uniform(-1.0, 1.0, 2)))


class SharedState(Centre):
    asked: ClassVar[list[float]] = []  # outlives the instance: a second mission differs

    def ask(self, position: Point, t: float) -> Proposal:
        self.asked.append(t)
        return Proposal(waypoint=self.clip(0.01 * len(self.asked), 0.0))


class BadWait(Centre):
    def ask(self, position: Point, t: float) -> Proposal:
        return Proposal(waypoint=position, wait_s=-1.0)


class BadSource(Centre):
    def ask(self, position: Point, t: float) -> Proposal:
        return Proposal(waypoint=self.clip(0.0, 0.0), expected_source=(0.0, float("inf")))


class RaisesInTell(Centre):
    def tell(self, robot: int, samples: Samples) -> None:
        if robot != self.context.robot_id:
            raise KeyError(robot)


class StartsThread(Centre):
    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.done = threading.Event()
        threading.Thread(target=self.done.wait, args=(2.0,), daemon=True).start()


class WrongMap(Centre):
    def belief_map(self, nx: int, ny: int) -> BeliefMap | None:
        return BeliefMap(np.zeros((nx, ny)), np.zeros((nx, ny)), None, 0)


class LooseParams(msgspec.Struct, frozen=True):
    step: float = 0.1


class Loose(Centre):
    Params: ClassVar[type[msgspec.Struct]] = LooseParams


@pytest.mark.parametrize(
    ("cls", "problem"),
    [
        (Outside, "ask #0: waypoint (5.000, 0.000) is outside the arena minus the margin"),
        (NotFinite, "ask #0: waypoint (nan, 0.0) is not two finite numbers"),
        (GlobalRandom, "two runs from the same seed differ from ask #0 on"),
        (SharedState, "two runs from the same seed differ from ask #0 on"),
        (BadWait, "ask #0: wait_s -1.0 is not a finite number >= 0"),
        (BadSource, "ask #0: expected_source (0.0, inf) is not two finite numbers"),
        (RaisesInTell, "tell (peer 1) raised KeyError: 1"),
        (StartsThread, "2 thread(s) started and still running"),  # one per run
        (WrongMap, "belief_map(7, 5).mean_db has shape (7, 5), not (5, 7)"),
        (Loose, "Params accepts a key it does not have"),
    ],
)  # fmt: skip
def test_each_broken_promise_is_named(cls: type[SearchAlgorithm], problem: str) -> None:
    report = _check(cls)
    assert not report.ok
    assert any(p.startswith(problem) for p in report.problems), report.problems


def test_a_class_named_otherwise_than_registered_is_a_problem() -> None:
    report = _check(Centre, name="middle")
    assert report.problems == [
        "the class's name is 'centre', not the registered 'middle' (plans and reports carry "
        "the class's name)"
    ]


def test_invalid_parameters_are_the_users_error_not_a_finding() -> None:
    with pytest.raises(ConfigError, match=r"algorithms\.pso\.inertia"):
        check_algorithm("pso", params={"inertia": "fast"}, decisions=DECISIONS)


def test_the_command_prints_the_report_and_names_its_option(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert agent_main(["--check-algorithm", "pso"]) == 0
    assert capsys.readouterr().out.startswith("pso: keeps the contract\n")
    assert agent_main(["--check-algorithm", "nope"]) == 2
    assert capsys.readouterr().err.startswith(
        "swarm-agent: error: --check-algorithm: unknown algorithm 'nope'; installed: "
    )
