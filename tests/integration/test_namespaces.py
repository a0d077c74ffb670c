"""Two missions on one Zenoh network at once, kept apart by their namespaces alone.

Every process of both missions connects to one Zenoh router on loopback (``RunSpec.connect``),
so each could hear the other's keys were they the same; a subscriber to ``swarm/**`` on that
router watches both. Mission A runs alone first, then again beside mission B (another
namespace, seed and team size): in lockstep a run depends only on its seed and what it
hears, so anything of B's reaching A would change A's result.
"""

from __future__ import annotations

import json
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh
from helpers import write_mission

from sim.harness.runner import RunOutcome, RunSpec, run_mission
from swarm_agent.summary import MissionSummary
from swarm_agent.transport import use_small_runtime

COMPARED = ("phase", "mission_time_s", "who", "ticks", "collisions", "trajectories")


class SharedRouter:
    """A Zenoh router on a free loopback port that counts every key routed through it."""

    def __init__(self, port: int) -> None:
        use_small_runtime()
        conf = zenoh.Config()
        conf.insert_json5("mode", '"router"')
        conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.session = zenoh.open(conf)
        self.keys: Counter[str] = Counter()
        self.lock = threading.Lock()
        self.session.declare_subscriber("swarm/**", self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.keys[str(sample.key_expr)] += 1

    def namespaces(self) -> dict[str, set[str]]:
        """Namespace -> the robot keys heard in it, as ``robot/ID/leaf``."""
        found: dict[str, set[str]] = {}
        with self.lock:
            for key in self.keys:
                parts = key.split("/")
                found.setdefault(parts[1], set())
                if parts[2] == "robot":
                    found[parts[1]].add("/".join(parts[2:]))
        return found


@pytest.fixture
def router(free_port: Callable[[], int]) -> Iterator[SharedRouter]:
    shared = SharedRouter(free_port())
    try:
        yield shared
    finally:
        shared.session.close()


def _spec(config: Path, namespace: str, *, seed: int, robots: int, connect: str) -> RunSpec:
    return RunSpec(
        config=config,
        case="near",
        run=0,
        seed=seed,
        algorithm="random-walk",
        robots=robots,
        noise="clean",
        time_limit_s=30.0,
        clock="lockstep",
        namespace=namespace,
        record=False,
        connect=(connect,),
    )


def _run_together(
    specs: dict[str, RunSpec], out: Path
) -> tuple[dict[str, RunOutcome], dict[str, tuple[float, float]]]:
    """Run every spec at once, each on a thread of its own; outcomes and (start, end) times."""
    outcomes: dict[str, RunOutcome] = {}
    spans: dict[str, tuple[float, float]] = {}
    errors: list[BaseException] = []
    stop = threading.Event()

    def run(name: str) -> None:
        started = time.monotonic()
        try:
            outcomes[name] = run_mission(specs[name], out / name, stop)
            spans[name] = (started, time.monotonic())
        except BaseException as error:  # re-raised below, in the test's thread
            errors.append(error)

    threads = [threading.Thread(target=run, args=(name,)) for name in specs]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120.0)
    stop.set()
    assert not errors, errors
    assert set(outcomes) == set(specs), "a mission did not finish in 120 s"
    return outcomes, spans


def _check_clean(outcome: RunOutcome) -> MissionSummary:
    result = outcome.result
    assert result.outcome == "found", (result.reason, result.dir)
    assert all(code == 0 for code in result.exit_codes.values()), result.exit_codes
    assert result.tick_timeouts == 0, "a timeout makes a run depend on timing"
    assert set(result.dropped_messages.values()) == {0}, result.dropped_messages
    assert outcome.summary is not None
    return outcome.summary


def test_two_missions_on_one_router_do_not_hear_each_other(
    tmp_path: Path, router: SharedRouter, namespace: str
) -> None:
    config = write_mission(
        tmp_path / "mission.toml",
        robots=4,
        time_limit_s=30.0,
        cases=(("near", (0.0, 0.0), (-0.4, 0.5)),),
        extra="[sim]\ntick_timeout_s = 20.0\n",
    )
    a_ns, b_ns = f"{namespace}-a", f"{namespace}-b"
    a = _spec(config, a_ns, seed=11, robots=4, connect=router.endpoint)
    b = _spec(config, b_ns, seed=12, robots=3, connect=router.endpoint)

    solo = _run_together({"a": a}, tmp_path / "alone")[0]["a"]
    alone = _check_clean(solo)
    assert set(router.namespaces()) == {a_ns}, "mission A's traffic did not cross the router"
    together, spans = _run_together({"a": a, "b": b}, tmp_path / "together")
    # They did run at the same time: B's mission ran while A's did, most of A's span long.
    overlap = min(spans["a"][1], spans["b"][1]) - max(spans["a"][0], spans["b"][0])
    assert overlap > 0.5 * min(end - start for start, end in spans.values()), spans
    print({name: round(end - start, 1) for name, (start, end) in spans.items()})
    beside = _check_clean(together["a"])
    _check_clean(together["b"])

    # Both missions' traffic crossed the shared router, each under its own robots only.
    heard = router.namespaces()
    assert set(heard) == {a_ns, b_ns}
    for ns, robots in ((a_ns, 4), (b_ns, 3)):
        assert {key.split("/")[1] for key in heard[ns]} == {str(r) for r in range(robots)}
        assert {f"robot/{r}/cmd" for r in range(robots)} <= heard[ns]
    # A beside B is A alone, tick for tick.
    assert {k: getattr(beside, k) for k in COMPARED} == {k: getattr(alone, k) for k in COMPARED}
    counted = ("decisions", "samples")
    paired = [getattr(together["a"].result, k) for k in counted]
    assert paired == [getattr(solo.result, k) for k in counted]
