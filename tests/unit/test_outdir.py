"""An --out folder is held by one harness and keeps the command that made it; what cannot
be written is one line (a file in the way, a read-only folder, a full disk)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import tmpfs

from sim.harness.outdir import LOCK_FILE, claim, write_text
from swarm_agent.errors import ConfigError, OutputError


def _refusal(out: Path, command: str) -> str:
    """The one line ``claim`` refuses ``out`` with."""
    with pytest.raises(ConfigError) as info, claim(out, command):
        pass
    assert info.value.field == "--out" and "\n" not in str(info.value)
    return str(info.value)


def test_a_second_harness_on_one_folder_is_refused_until_the_first_ends(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with claim(out, "campaign"):
        with pytest.raises(ConfigError) as info, claim(out, "campaign"):
            pass
        assert info.value.field == "--out"
        assert f"is in use by swarm-mission campaign (pid {os.getpid()}" in str(info.value)
    with claim(out, "campaign"):  # released: the same command may resume
        pass


def test_the_lock_goes_with_the_process(tmp_path: Path) -> None:
    """A harness killed while it holds the folder leaves no lock behind (flock)."""
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, os, sys, time\n"
         f"fd = os.open({str(out / LOCK_FILE)!r}, os.O_RDWR | os.O_CREAT)\n"
         "fcntl.flock(fd, fcntl.LOCK_EX)\nprint('held', flush=True)\ntime.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline() == "held\n"
        with pytest.raises(ConfigError, match="in use"), claim(out, "run"):
            pass
    finally:
        holder.kill()
        holder.wait()
    with claim(out, "run"):
        pass


def test_a_folder_keeps_the_command_that_made_it(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with claim(out, "campaign"):
        pass
    assert json.loads((out / LOCK_FILE).read_text())["command"] == "campaign"
    with pytest.raises(ConfigError) as info, claim(out, "run"):
        pass
    assert "holds the results of swarm-mission campaign; run would mix" in str(info.value)


@pytest.mark.parametrize(("left", "command"), [("campaign.json", "campaign"), ("faults.json",
                         "faults"), ("results.json", "run")])  # fmt: skip
def test_a_folder_made_before_lock_files_is_known_by_its_files(
    tmp_path: Path, left: str, command: str
) -> None:
    (tmp_path / left).write_text("[]\n")
    other = "rerun"
    assert f"results of swarm-mission {command};" in _refusal(tmp_path, other)
    with claim(tmp_path, command):
        pass


def test_a_file_as_out_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    assert _refusal(tmp_path / "f", "run").endswith("/f is a file, not a folder")
    assert "cannot create" in _refusal(tmp_path / "f" / "sub", "run")


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 64 KiB disk that fills up and can be made read-only."""
    with tmpfs(tmp_path / "disk", "size=64k") as mount:
        yield mount


def test_a_read_only_out_is_one_line(small_disk: Path) -> None:
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk)], check=True)
    assert _refusal(small_disk, "run").endswith(
        f"cannot write in {small_disk}: Read-only file system"
    )
    assert _refusal(small_disk / "new", "run").endswith(": Read-only file system")


def test_a_full_disk_is_one_line_and_leaves_no_half_file(small_disk: Path) -> None:
    results = small_disk / "results.json"
    write_text(results, "[]\n")
    with pytest.raises(OutputError, match=r"cannot write .*results.json: the disk is full$"):
        write_text(results, "x" * 200_000)
    assert results.read_text() == "[]\n"  # the last good file stands
    assert sorted(p.name for p in small_disk.iterdir()) == ["results.json"]


def test_a_fault_studys_scenario_folder_is_the_studys(tmp_path: Path) -> None:
    """``run --out STUDY/SCENARIO`` would replace that scenario's rows."""
    study = tmp_path / "study"
    with claim(study, "faults"), claim(study / "kill-1-at-10", "faults"):
        pass
    assert "results of swarm-mission faults" in _refusal(study / "kill-1-at-10", "run")
    legacy = tmp_path / "old-study"  # before lock files: faults.json beside the scenarios
    (legacy / "none").mkdir(parents=True)
    (legacy / "faults.json").write_text("[]\n")
    (legacy / "none" / "results.json").write_text("[]\n")
    assert "results of swarm-mission faults" in _refusal(legacy / "none", "campaign")
    with claim(legacy / "none", "faults"):
        pass
