"""The example plugin package installs from outside the repo and runs a real mission.

This is the path a lab takes (docs/algorithms.md): build and install a separate
distribution that registers a ``swarm_search.algorithms`` entry point, then select it by
name. Nothing here imports the plugin; discovery goes through the installed metadata only.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PLUGIN_SOURCE = REPO / "examples" / "plugins" / "swarm-search-spiral"

MISSION = """\
[mission]
name = "plugin-test"
robots = 4
time_limit_s = 40.0
algorithm = "spiral"
seed = 1

[sim]
clock = "lockstep"

[algorithms.spiral]
turn_deg = 45.0

[[cases]]
name = "near"
start = [0.0, 0.0]
source = [0.3, 0.3]
"""


def _script(name: str) -> list[str]:
    """A console script of this environment, or its module when it is not installed."""
    candidate = Path(sys.executable).parent / name
    if candidate.exists():
        return [str(candidate)]
    modules = {"swarm-agent": "swarm_agent.cli"}
    return [sys.executable, "-m", modules[name]]


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """The environment with the example plugin installed in a private site directory."""
    tmp_path = tmp_path_factory.mktemp("plugin")
    # Build from a copy, so setuptools leaves no build/ or egg-info in the repository.
    plugin_dir = tmp_path / "src" / PLUGIN_SOURCE.name
    shutil.copytree(PLUGIN_SOURCE, plugin_dir, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    site = tmp_path / "site"
    env = dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1")
    install = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation",
         "--target", str(site), str(plugin_dir)],
        capture_output=True, text=True, timeout=180, env=env, check=False,
    )  # fmt: skip
    assert install.returncode == 0, install.stdout + install.stderr
    env["PYTHONPATH"] = str(site)
    return env


def test_list_algorithms_shows_the_plugin(plugin_env: dict[str, str]) -> None:
    listed = subprocess.run(
        [*_script("swarm-agent"), "--list-algorithms"],
        capture_output=True, text=True, timeout=60, env=plugin_env, check=False,
    )  # fmt: skip
    assert listed.returncode == 0, listed.stderr
    names = [line.split()[0] for line in listed.stdout.splitlines() if line.strip()]
    assert "spiral" in names, listed.stdout
    assert {"pso", "random-walk"} <= set(names)
    line = next(line for line in listed.stdout.splitlines() if line.startswith("spiral"))
    assert "swarm_search_spiral.Spiral" in line


def test_the_plugin_keeps_the_algorithm_contract(
    plugin_env: dict[str, str], tmp_path: Path
) -> None:
    mission = tmp_path / "mission.toml"
    mission.write_text(MISSION)
    checked = subprocess.run(
        [*_script("swarm-agent"), "--check-algorithm", "spiral", "--config", str(mission)],
        capture_output=True, text=True, timeout=120, env=plugin_env, check=False,
    )  # fmt: skip
    assert checked.returncode == 0, checked.stdout + checked.stderr
    assert checked.stdout.startswith("spiral: keeps the contract\n"), checked.stdout


def test_mission_runs_with_the_plugin(plugin_env: dict[str, str], tmp_path: Path) -> None:
    mission = tmp_path / "mission.toml"
    mission.write_text(MISSION)
    out = tmp_path / "out"
    run = subprocess.run(
        [sys.executable, "-m", "sim.harness.cli", "run", str(mission),
         "--algorithm", "spiral", "--runs", "1", "--out", str(out)],
        capture_output=True, text=True, timeout=240, env=plugin_env, cwd=tmp_path, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    results = json.loads((out / "results.json").read_text())
    assert len(results) == 1
    (result,) = results
    assert result["algorithm"] == "spiral"
    assert result["case"] == "near"
    assert result["outcome"] in ("found", "timeout"), result
    assert result["decisions"] > 0, result
    assert all(code == 0 for code in result["exit_codes"].values()), result["exit_codes"]
    stats = json.loads((Path(result["dir"]) / "agent-0.json").read_text())
    assert stats["algorithm"] == "spiral"
