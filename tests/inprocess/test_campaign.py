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
# The folder and resume checks need runs, not a planner: random walk is the cheapest.
QUICK = """
[campaign]
algorithms = ["random-walk"]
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


def _campaign(config: Path, out: Path, *args: str) -> list[str]:
    return [script("swarm-mission"), "campaign", str(config), "--out", str(out), *INPROCESS, *args]


def test_resume_with_another_seed_is_refused_or_run_again_never_mixed(tmp_path: Path) -> None:
    config = write_mission(tmp_path / "m.toml", algorithm="random-walk", time_limit_s=20.0,
                           extra=QUICK)  # fmt: skip
    out = tmp_path / "out"
    first = run_script(_campaign(config, out, "--runs", "2"), timeout=180.0)
    assert first.returncode == 0, first.stdout + first.stderr
    before = (out / "results.json").read_text()
    refused = run_script(_campaign(config, out, "--runs", "2", "--seed", "7"), timeout=60.0)
    assert refused.returncode == 2, refused.stdout + refused.stderr
    [line] = [ln for ln in refused.stderr.splitlines() if "error" in ln]
    assert "2 of the 2 runs" in line and "seed 1 -> 7" in line and "--force" in line
    assert (out / "results.json").read_text() == before  # nothing lost, nothing mixed
    forced = run_script(
        _campaign(config, out, "--runs", "2", "--seed", "7", "--force"), timeout=180.0
    )
    assert forced.returncode == 0, forced.stdout + forced.stderr
    assert [r["seed"] for r in _results(out)] == [7, 8]
    assert "--force: 2 rows" in forced.stderr


def test_run_never_writes_into_a_campaigns_folder(tmp_path: Path) -> None:
    """``run --out`` on a campaign folder cut its results.json from 3 rows to 1."""
    config = write_mission(tmp_path / "m.toml", algorithm="random-walk", time_limit_s=20.0,
                           extra=QUICK)  # fmt: skip
    out = tmp_path / "out"
    assert run_script(_campaign(config, out, "--runs", "2"), timeout=180.0).returncode == 0
    before = (out / "results.json").read_text()
    run = [script("swarm-mission"), "run", str(config), "--out", str(out), "--backend",
           "inprocess"]  # fmt: skip
    done = run_script(run, timeout=60.0)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "holds the results of swarm-mission campaign" in done.stderr
    assert (out / "results.json").read_text() == before


def test_two_harnesses_on_one_folder_the_second_is_refused(tmp_path: Path) -> None:
    config = write_mission(tmp_path / "m.toml", algorithm="random-walk", time_limit_s=20.0,
                           extra=QUICK)  # fmt: skip
    out = tmp_path / "out"
    with Processes(tmp_path / "logs") as procs:
        # Many runs: the first must still hold the folder when the second starts.
        first = procs.spawn("campaign-1", _campaign(config, out, "--runs", "40"))
        assert wait_for(lambda: len(_results(out)) >= 1, 120.0), first.describe()
        second = run_script(_campaign(config, out), timeout=60.0)
        assert second.returncode == 2, second.stdout + second.stderr
        assert "is in use by swarm-mission campaign (pid" in second.stderr
        first.signal(signal.SIGINT)
        assert first.wait(timeout=30.0) == 130, first.describe()


def test_robots_that_cannot_start_apart_are_one_line_before_any_run(tmp_path: Path) -> None:
    config = write_mission(tmp_path / "m.toml", time_limit_s=60.0,
                           extra="[arena]\nx_min = -0.15\nx_max = 0.15\ny_min = -0.15\n"
                                 "y_max = 0.15\n",
                           cases=(("A", (0.0, 0.0), (0.1, 0.1)),))  # fmt: skip
    out = tmp_path / "out"
    run = [script("swarm-mission"), "run", str(config), "--out", str(out), "--robots", "16"]
    done = run_script([*run, "--backend", "inprocess"], timeout=60.0)
    assert done.returncode == 2, done.stdout + done.stderr
    [line] = [ln for ln in done.stderr.splitlines() if "error" in ln]
    assert "--robots: A: 16 robots in a 4 x 4 grid 0.15 m apart need" in line
    assert not out.exists()
