"""Shutdown under load: SIGINT a 4-robot mission while CPU-bound processes load the machine.

Issue 14, item 8: under load, agents did not exit within the harness's grace (3 s from
its SIGINT to theirs) and were SIGKILLed (exit -9; before their report or, in the lab,
their zero command went out, those are lost). This measures, per run, how long each
agent process takes from the SIGINT to the harness to its exit (polled in ``/proc`` every
few milliseconds), and whether the harness had to kill it (its exit code and its "did not
stop within" line).

Run it by hand (``python tests/bench/shutdown_under_load.py --runs 5``; ``--help`` for
the load, the moment and the Ctrl-C variant) or through ``make bench``
(``tests/bench/test_shutdown_bench.py``). The process tier's
``tests/integration/test_shutdown_under_load.py`` asserts the same of one run, and that
each agent's last command is zero.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MISSION = ROOT / "tests" / "bench" / "shutdown.toml"
GRACE_S = 3.0  # sim.harness.processes.stop_all's default
KILLED_LINE = "did not stop within"
POLL_S = 0.005

log = logging.getLogger("shutdown_under_load")


@dataclass
class ShutdownRun:
    """One SIGINT of a loaded mission: what each agent did and how long it took."""

    run: int
    loaders: int
    ctrl_c: bool
    after_running_s: float
    exit_s: dict[str, float | None] = field(default_factory=dict)  # agents, from the SIGINT
    others_exit_s: dict[str, float | None] = field(default_factory=dict)  # sim, recorder
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    killed: list[str] = field(default_factory=list)
    harness_exit_s: float | None = None
    harness_code: int | None = None
    out: str = ""

    @property
    def agents_by_themselves(self) -> bool:
        """Every agent exited 0 before the harness gave up on it."""
        agents = [name for name in self.exit_codes if name.startswith("swarm-agent")]
        return bool(agents) and not self.killed and all(self.exit_codes[a] == 0 for a in agents)

    @property
    def max_exit_s(self) -> float | None:
        times = list(self.exit_s.values())
        if not times or any(t is None for t in times):
            return None
        return max(t for t in times if t is not None)


@contextlib.contextmanager
def cpu_loaders(count: int) -> Iterator[list[subprocess.Popen[bytes]]]:
    """``count`` busy loops, each one process at the default priority, for the block.

    Each in a session of its own: with the kernel's autogroup scheduling (Linux's default,
    ``/proc/sys/kernel/sched_autogroup_enabled``) CPU time is shared between sessions
    first, and the harness starts every child in its own session. Four loops in one
    session would weigh as much as one agent; four sessions load the machine as four
    other programs (or four other test workers) do.
    """
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", "while True: pass"],
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        for _ in range(count)
    ]
    try:
        yield procs
    finally:
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.wait()


def _alive(pid: int, start_ticks: str) -> bool:
    """The process ``pid`` (started at ``start_ticks``) still runs: not gone, not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    fields = stat.rsplit(")", 1)[1].split()
    return fields[0] != "Z" and fields[19] == start_ticks


def _start_ticks(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def mission_processes(out: Path) -> dict[str, tuple[int, str]]:
    """The processes of the mission writing to ``out``: name -> (pid, start time).

    Agents are ``swarm-agent N`` (as the harness names them), then ``swarm-sim`` and
    ``swarm-record``: every child of the harness names a file under ``out/runs``.
    """
    found: dict[str, tuple[int, str]] = {}
    marker = str(out / "runs")
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in argv]
        if not any(w.startswith(marker) for w in words):
            continue
        scripts = [Path(w).name for w in words[:3]]
        if "swarm-agent" in scripts or "swarm_agent.cli" in words:
            name = f"swarm-agent {words[words.index('--id') + 1]}"
        elif "swarm-sim" in scripts or "sim.cli" in words:
            name = "swarm-sim"
        elif "swarm-record" in scripts or "sim.recording.cli" in words:
            name = "swarm-record"
        else:
            continue
        pid = int(entry.name)
        ticks = _start_ticks(pid)
        if ticks is not None:
            found[name] = (pid, ticks)
    return found


def _wait_for_running(out: Path, harness: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for judge_log in [*out.glob("runs/*/sim.log"), *out.glob("runs/*/supervisor.log")]:
            if "mission running" in judge_log.read_text(errors="replace"):
                return
        if harness.poll() is not None:
            raise RuntimeError(f"the harness exited with {harness.returncode} before the start")
        time.sleep(0.05)
    raise TimeoutError(f"the mission in {out} did not start within {timeout_s:.0f} s")


def measure_once(
    out: Path,
    *,
    run: int = 0,
    mission: Path = MISSION,
    robots: int = 4,
    loaders: int = 4,
    after_running_s: float = 3.0,
    ctrl_c: bool = False,
    harness_args: tuple[str, ...] = (),
    start_timeout_s: float = 120.0,
    after_start_s: float | None = None,
) -> ShutdownRun:
    """Start a mission under ``loaders`` busy loops, SIGINT the harness ``after_running_s``
    after the mission runs (or ``after_start_s`` after the harness started, to hit the
    agents' start-up), and time every child's exit from that SIGINT.

    ``ctrl_c``: signal the harness's whole process group, as a terminal's Ctrl-C does (the
    harness's children run in sessions of their own, so they hear of it from the harness).
    """
    out.mkdir(parents=True, exist_ok=True)
    result = ShutdownRun(run, loaders, ctrl_c, after_running_s, out=str(out))
    command = [
        sys.executable, "-m", "sim.harness.cli", "run", str(mission),
        "--out", str(out), "--robots", str(robots), "--seed", str(run), *harness_args,
    ]  # fmt: skip
    with cpu_loaders(loaders), (out / "harness.log").open("wb") as harness_log:
        harness = subprocess.Popen(
            command,
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=harness_log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        try:
            if after_start_s is None:
                _wait_for_running(out, harness, start_timeout_s)
                time.sleep(after_running_s)
            else:
                time.sleep(after_start_s)
            children = mission_processes(out)
            found = sum(name.startswith("swarm-agent") for name in children)
            if found != robots:
                raise RuntimeError(f"found {found} of {robots} agent processes")
            sent = time.monotonic()
            if ctrl_c:
                os.killpg(harness.pid, signal.SIGINT)
            else:
                harness.send_signal(signal.SIGINT)
            pending = dict(children)
            exits: dict[str, float | None] = dict.fromkeys(children)
            while pending and time.monotonic() - sent < GRACE_S + 30.0:
                for name, (pid, ticks) in list(pending.items()):
                    if not _alive(pid, ticks):
                        exits[name] = time.monotonic() - sent
                        del pending[name]
                if harness.poll() is not None and result.harness_exit_s is None:
                    result.harness_exit_s = time.monotonic() - sent
                time.sleep(POLL_S)
            result.exit_s = {n: exits[n] for n in sorted(exits) if n.startswith("swarm-agent")}
            result.others_exit_s = {n: exits[n] for n in exits if not n.startswith("swarm-agent")}
            result.harness_code = harness.wait(timeout=120)
            if result.harness_exit_s is None:
                result.harness_exit_s = time.monotonic() - sent
        finally:
            if harness.poll() is None:
                os.killpg(harness.pid, signal.SIGKILL)
                harness.wait()
    text = (out / "harness.log").read_text(errors="replace")
    result.killed = [
        line.split(" did not stop", 1)[0].split(" WARNING ", 1)[-1]
        for line in text.splitlines()
        if KILLED_LINE in line
    ]
    results = out / "results.json"
    if results.exists():
        result.exit_codes = json.loads(results.read_text())[0]["exit_codes"]
    return result


def measure(
    out: Path,
    *,
    runs: int,
    loaders: int = 4,
    after_running_s: float = 3.0,
    ctrl_c: bool = False,
    harness_args: tuple[str, ...] = (),
    after_start_s: float | None = None,
) -> list[ShutdownRun]:
    """``runs`` rounds of ``measure_once``, one after the other, each logged."""
    records = []
    for run in range(runs):
        record = measure_once(
            out / f"run-{run}",
            run=run,
            loaders=loaders,
            after_running_s=after_running_s,
            ctrl_c=ctrl_c,
            harness_args=harness_args,
            after_start_s=after_start_s,
        )
        times = ", ".join(
            f"{name.removeprefix('swarm-agent ')}: {t:.2f}" if t is not None else f"{name}: -"
            for name, t in record.exit_s.items()
        )
        others = ", ".join(
            f"{name.removeprefix('swarm-')}: {t:.2f}" if t is not None else f"{name}: -"
            for name, t in record.others_exit_s.items()
        )
        log.info(
            "run %d: agents exited after %s s (%s); killed: %s; by themselves: %s",
            run,
            times,
            others,
            ", ".join(record.killed) or "none",
            record.agents_by_themselves,
        )
        records.append(record)
    return records


def report(records: list[ShutdownRun]) -> dict[str, object]:
    """The JSON written to ``bench-results/shutdown-under-load.json``."""
    maxima = [r.max_exit_s for r in records]
    return {
        "benchmark": "shutdown-under-load",
        "grace_s": GRACE_S,
        "cores": os.cpu_count(),
        "runs_all_by_themselves": sum(r.agents_by_themselves for r in records),
        "runs": len(records),
        "max_agent_exit_s": max((m for m in maxima if m is not None), default=None),
        "records": [asdict(r) | {"max_exit_s": r.max_exit_s} for r in records],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--loaders", type=int, default=4, help="CPU-bound processes")
    parser.add_argument("--after", type=float, default=3.0, help="s after the mission runs")
    parser.add_argument(
        "--after-start", type=float, help="instead: s after the harness starts (start-up)"
    )
    parser.add_argument("--ctrl-c", action="store_true", help="SIGINT the process group")
    parser.add_argument("--out", type=Path, default=Path("/tmp/shutdown-under-load"))
    parser.add_argument("--json", type=Path, help="also write the report here")
    parser.add_argument("harness_args", nargs="*", help="more swarm-mission run options (after --)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    records = measure(
        args.out, runs=args.runs, loaders=args.loaders, after_running_s=args.after,
        ctrl_c=args.ctrl_c, harness_args=tuple(args.harness_args),
        after_start_s=args.after_start,
    )  # fmt: skip
    summary = report(records)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
    log.info(
        "%d of %d runs: every agent exited by itself; slowest agent %.2f s after the SIGINT",
        summary["runs_all_by_themselves"],
        summary["runs"],
        summary["max_agent_exit_s"] or float("nan"),
    )
    return 0 if summary["runs_all_by_themselves"] == summary["runs"] else 1


if __name__ == "__main__":
    sys.exit(main())
