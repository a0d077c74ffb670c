"""``swarm-mission campaign`` and ``rerun`` as a user runs them: resume and repeat.

The campaign logic is the same whatever the backend, so these runs are in-process
(``--backend inprocess --jobs 1``: one run at a time, so an interruption is exact).
"""

from __future__ import annotations

import signal
from pathlib import Path

from helpers import Processes, read_json, run_script, script, wait_for, write_mission

INPROCESS = ["--backend", "inprocess", "--jobs", "1"]

CAMPAIGN = """
[campaign]
algorithms = ["bs-p"]
noise = ["noisy"]
runs = 3
"""


def _results(out: Path) -> list[dict[str, object]]:
    try:
        return list(read_json(out / "results.json"))
    except (OSError, ValueError):
        return []


def test_an_interrupted_campaign_finishes_without_redoing_runs(tmp_path: Path) -> None:
    config = write_mission(tmp_path / "m.toml", algorithm="bs-p", time_limit_s=60.0,
                           extra=CAMPAIGN)  # fmt: skip
    out = tmp_path / "out"
    command = [script("swarm-mission"), "campaign", str(config), "--out", str(out), *INPROCESS]
    with Processes(tmp_path / "logs") as procs:
        first = procs.spawn("campaign-1", command)
        assert wait_for(lambda: len(_results(out)) >= 1, 120.0), first.describe()
        first.signal(signal.SIGINT)
        assert first.wait(timeout=30.0) == 130, first.describe()
    before = _results(out)
    assert 1 <= len(before) < 3
    done = run_script(command, timeout=180.0)
    assert done.returncode == 0, done.stdout + done.stderr
    after = _results(out)
    assert [r["run_id"] for r in after] == [f"A-bs-p-noisy-r{i}" for i in range(3)]
    assert after[: len(before)] == before  # the finished runs were not run again
    assert f"{len(before)} of 3 runs already in" in done.stderr
    assert all(r["success"] for r in after)
    assert [r["seed"] for r in after] == [1, 2, 3]
    table = (out / "results.md").read_text()
    assert "| A | bs-p | noisy | 3/3 |" in table
    csv = (out / "results.csv").read_text().splitlines()
    assert csv[0].startswith("case,algorithm,noise,runs,successes") and len(csv) == 2
    assert (out / "mission-times-A.png").stat().st_size > 10_000
    assert (out / "mission-times-A.pdf").exists()
    machine = read_json(out / "campaign.json")["machine"]
    assert machine["cores"] and machine["python"]


def test_rerun_reproduces_a_lockstep_run(tmp_path: Path) -> None:
    config = write_mission(tmp_path / "m.toml", algorithm="bs-p", time_limit_s=60.0,
                           extra=CAMPAIGN)  # fmt: skip
    out = tmp_path / "out"
    campaign = [script("swarm-mission"), "campaign", str(config), "--out", str(out)]
    done = run_script([*campaign, "--runs", "1", *INPROCESS], timeout=120.0)
    assert done.returncode == 0, done.stdout + done.stderr
    (original,) = _results(out)
    assert original["outcome"] == "found"
    rerun = [script("swarm-mission"), "rerun", str(out), "A-bs-p-noisy-r0"]
    again = run_script([*rerun, "--out", str(tmp_path / "re")], timeout=120.0)
    assert again.returncode == 0, again.stdout + again.stderr
    (repeated,) = _results(tmp_path / "re")
    assert repeated["outcome"] == "found"
    assert repeated["mission_time_s"] == original["mission_time_s"]
    assert repeated["seed"] == original["seed"]
    assert "identical" in again.stdout


def test_rerun_of_an_unknown_run_names_it(tmp_path: Path) -> None:
    (tmp_path / "results.json").write_text("[]\n")
    done = run_script([script("swarm-mission"), "rerun", str(tmp_path), "C9-x-clean-r0"])
    assert done.returncode == 2
    assert "RUN_ID" in done.stderr and "C9-x-clean-r0" in done.stderr
