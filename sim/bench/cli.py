"""``swarm-bench``: benchmarks a lab runs on its own machine (see docs/benchmarks.md)."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

from sim.bench.decision import (
    DEFAULT_DECISIONS,
    DecisionResult,
    batch_size,
    default_decisions,
    warm_samples,
)
from sim.bench.report import NAIVE, format_table, write_json
from sim.bench.worker import BenchError, measure_in_subprocess
from swarm_agent import __version__
from swarm_agent.algorithms import registry
from swarm_agent.console import console_main
from swarm_agent.errors import ConfigError, UnknownAlgorithmError

DEFAULT_N = "250,1000,2000,8000,32000"
DEFAULT_PLANNERS = f"bs-r,bs-p,bayes-swarm,{NAIVE}"
DEFAULT_OUT = Path("bench-results") / "decision.json"


def _sample_counts(text: str) -> list[int]:
    """``--n``: comma-separated positive integers, measured in increasing order."""
    try:
        counts = {int(part) for part in text.split(",") if part.strip()}
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not a comma-separated list of integers: {text!r}"
        ) from None
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"sample counts must be 1 or more: {text!r}")
    return sorted(counts)


def _names(text: str) -> list[str]:
    """``--planners``: comma-separated names, duplicates dropped, order kept."""
    names = list(dict.fromkeys(part.strip() for part in text.split(",") if part.strip()))
    if not names:
        raise argparse.ArgumentTypeError("no planner named")
    return names


def _at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer no smaller than ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be {minimum} or more: {value}")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-bench",
        description="Benchmarks of swarm-search a lab runs on its own machine.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    decision = commands.add_parser(
        "decision",
        help="decision latency of planners against the samples they hold",
        description=(
            "Time planner decisions (tell the new samples and the peers' plans, then ask) "
            "for robot 0 of a simulated 4-robot mission, one fresh process per planner and "
            "sample count. Prints a table, writes a JSON list to --out and reports progress "
            "on stderr. See docs/benchmarks.md for the protocol."
        ),
    )
    decision.add_argument(
        "--n",
        type=_sample_counts,
        default=_sample_counts(DEFAULT_N),
        metavar="N[,N...]",
        help=f"samples the planner holds at the last timed decision (default: {DEFAULT_N})",
    )
    decision.add_argument(
        "--planners",
        type=_names,
        default=_names(DEFAULT_PLANNERS),
        metavar="NAME[,NAME...]",
        help=f"registered algorithms to measure (default: {DEFAULT_PLANNERS})",
    )
    decision.add_argument(
        "--naive-max-n",
        type=_at_least(0),
        default=2000,
        metavar="N",
        help=f"measure {NAIVE} only for n up to this (default: 2000)",
    )
    decision.add_argument(
        "--decisions",
        type=_at_least(1),
        default=None,
        metavar="K",
        help=(
            f"timed decisions per measurement (default: {DEFAULT_DECISIONS}, "
            f"{default_decisions(NAIVE)} for {NAIVE})"
        ),
    )
    decision.add_argument(
        "--seed",
        type=_at_least(0),
        default=1,
        help="seed of the paths, the noise and the planner's RNG (default: 1)",
    )
    decision.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        metavar="FILE",
        help=f"JSON results; the directory is created (default: {DEFAULT_OUT})",
    )
    return parser


def _plan(args: argparse.Namespace) -> list[tuple[str, int, int]]:
    """(planner, n, decisions) to measure, in order; raises before anything is measured."""
    for name in args.planners:
        try:
            registry.algorithm_class(name)
        except UnknownAlgorithmError as error:  # its message lists the registered names
            raise ConfigError("--planners", error.problem) from None
    jobs = []
    for name in args.planners:
        decisions = args.decisions or default_decisions(name)
        for n in args.n:
            if name == NAIVE and n > args.naive_max_n:
                continue
            try:
                warm_samples(n, decisions)
            except ValueError as error:
                raise ConfigError("--n", str(error)) from None
            jobs.append((name, n, decisions))
    return jobs


def _progress(index: int, total: int, result: DecisionResult, decisions: int, wall: float) -> str:
    return (
        f"[{index}/{total}] {result.planner} n={result.n}: p50 {result.p50_ms:.3f} ms, "
        f"p95 {result.p95_ms:.3f} ms, peak RSS {result.peak_rss_mb:.1f} MB "
        f"({decisions} decisions of {batch_size(result.n)} samples, wall {wall:.1f} s)"
    )


def run_decision(args: argparse.Namespace) -> int:
    jobs = _plan(args)
    try:  # before minutes of measuring, not after
        args.out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError("--out", f"cannot create {args.out.parent}: {error.strerror}") from None
    print(
        f"decision benchmark: {len(jobs)} measurements, one process each -> {args.out}",
        file=sys.stderr,
        flush=True,
    )
    results = []
    for index, (name, n, decisions) in enumerate(jobs, start=1):
        started = time.monotonic()
        result = measure_in_subprocess(name, n, decisions=decisions, seed=args.seed)
        wall = time.monotonic() - started
        print(_progress(index, len(jobs), result, decisions, wall), file=sys.stderr, flush=True)
        results.append(result)
    try:
        write_json(results, args.out)
    except OSError as error:
        raise BenchError(f"cannot write {args.out}: {error.strerror}") from None
    print(format_table(results))
    print(f"\nresults: {args.out}")
    return 0


@console_main("swarm-bench")
def main(argv: list[str] | None = None) -> int:
    return run_decision(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
