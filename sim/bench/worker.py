"""One measurement per fresh process, so each peak RSS is one planner's at one n.

The parent (``swarm-bench``) runs ``python -m sim.bench.worker PLANNER N DECISIONS SEED``
with the environment the harness gives agents (one OpenMP/BLAS thread unless set), and
reads one JSON object from the last line of its stdout. Nothing the parent imported or
allocated, and no earlier planner, counts towards the child's memory.
"""

from __future__ import annotations

import json
import subprocess
import sys

from sim.bench.data import paper_mission
from sim.bench.decision import DecisionResult, measure
from sim.harness.processes import child_environment
from swarm_agent.errors import SwarmSearchError


class BenchError(SwarmSearchError):
    """A measurement failed; the message says which one and why, in one line."""

    exit_code = 1


def measure_in_subprocess(planner: str, n: int, *, decisions: int, seed: int) -> DecisionResult:
    """``measure`` in a fresh interpreter; ``BenchError`` if it fails."""
    argv = [sys.executable, "-m", "sim.bench.worker", planner, str(n), str(decisions), str(seed)]
    done = subprocess.run(
        argv,
        capture_output=True,
        text=True,
        env=child_environment(),
        stdin=subprocess.DEVNULL,
        check=False,
    )
    what = f"{planner} at n = {n}"
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines() or ["no output"]
        raise BenchError(f"{what} failed (exit {done.returncode}): {lines[-1]}")
    try:
        return DecisionResult.from_json(json.loads(done.stdout.strip().splitlines()[-1]))
    except (IndexError, KeyError, TypeError, ValueError) as error:
        raise BenchError(f"{what}: unreadable result ({error})") from None


def main(argv: list[str] | None = None) -> int:
    """Child side: measure, print the result as one JSON line."""
    args = sys.argv[1:] if argv is None else argv
    try:
        planner, n, decisions, seed = args[0], int(args[1]), int(args[2]), int(args[3])
    except (IndexError, ValueError):
        print("usage: python -m sim.bench.worker PLANNER N DECISIONS SEED", file=sys.stderr)
        return 2
    try:
        result = measure(planner, n, decisions=decisions, seed=seed, mission=paper_mission())
    except (SwarmSearchError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(json.dumps(result.to_json()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
