"""The example missions ship in the package (``sim/examples``): they are the repository's
``examples/`` files, every one loads, ``swarm-mission run NAME`` finds them by name and
``swarm-mission examples DIR`` copies them out; the wheel's package data and licence
cover them."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from sim import examples
from sim.examples import builtin_names, copy_examples, resolve_mission_path
from sim.harness.cli import main
from swarm_agent.config import load_mission
from swarm_agent.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
REPO_EXAMPLES = ROOT / "examples"
PACKAGED = Path(examples.__file__).resolve().parent
NAMES = ["demo", "lab", "paper", "robustness/big", "robustness/decoy",
         "robustness/lab-like", "robustness/reflection"]  # fmt: skip


def _repo_missions() -> list[str]:
    found = [*REPO_EXAMPLES.glob("*.toml"), *REPO_EXAMPLES.glob("robustness/*.toml")]
    return sorted(p.relative_to(REPO_EXAMPLES).with_suffix("").as_posix() for p in found)


def test_the_built_in_names_are_the_repository_examples() -> None:
    assert builtin_names() == NAMES
    assert _repo_missions() == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_each_packaged_copy_is_the_repository_file(name: str) -> None:
    packaged = (PACKAGED / f"{name}.toml").read_bytes()
    repository = (REPO_EXAMPLES / f"{name}.toml").read_bytes()
    assert packaged == repository, (
        f"sim/examples/{name}.toml differs from examples/{name}.toml: edit both "
        f"(cp examples/{name}.toml sim/examples/{name}.toml)"
    )


@pytest.mark.parametrize("name", NAMES)
def test_each_built_in_loads_without_files_beside_it(name: str) -> None:
    mission = load_mission(resolve_mission_path(name))
    assert mission.source.measured_csv is None  # nothing else would ship with it


def test_the_package_data_globs_take_every_mission_and_the_licence() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    globs = project["tool"]["setuptools"]["package-data"]["sim.examples"]
    shipped = {p.relative_to(PACKAGED).with_suffix("").as_posix()
               for g in globs for p in PACKAGED.glob(g)}  # fmt: skip
    assert shipped == set(NAMES)
    assert project["project"]["license-files"] == ["LICENSE"]
    assert "Apache License" in (ROOT / "LICENSE").read_text(encoding="utf-8")[:200]


def test_a_file_wins_over_a_name_and_a_name_needs_no_suffix(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert resolve_mission_path("paper") == PACKAGED / "paper.toml"
    assert resolve_mission_path("paper.toml") == PACKAGED / "paper.toml"
    assert resolve_mission_path(Path("robustness/lab-like")) == (
        PACKAGED / "robustness" / "lab-like.toml"
    )
    (tmp_path / "paper").mkdir()  # a folder of that name is not a mission file
    assert resolve_mission_path("paper") == PACKAGED / "paper.toml"
    (tmp_path / "paper.toml").write_text("[mission]\nname = 'mine'\n", encoding="utf-8")
    assert resolve_mission_path("paper.toml") == Path("paper.toml")


def test_an_unknown_name_is_one_line_listing_the_built_ins(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as caught:
        resolve_mission_path(tmp_path / "nope.toml")
    text = str(caught.value)
    assert "\n" not in text
    assert text.startswith(f"mission file: cannot read {tmp_path / 'nope.toml'}: no such file")
    assert "demo, lab, paper, robustness/big" in text


def test_run_names_the_missing_file_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["run", "papr", "--runs", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("swarm-mission: error: mission file: cannot read papr: no such file")
    assert main(["campaign", "papr"]) == 2
    assert "built-in mission (demo, lab, paper" in capsys.readouterr().err


def test_examples_copies_every_mission_and_never_overwrites(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["examples"]) == 0
    target = tmp_path / "swarm-search-examples"
    for name in NAMES:
        assert (target / f"{name}.toml").read_bytes() == (PACKAGED / f"{name}.toml").read_bytes()
    assert "7 example missions in swarm-search-examples" in capsys.readouterr().out
    edited = target / "paper.toml"
    edited.write_text("# mine\n", encoding="utf-8")
    assert main(["examples"]) == 2
    assert "would overwrite swarm-search-examples/demo.toml" in capsys.readouterr().err
    assert edited.read_text(encoding="utf-8") == "# mine\n"
    other = copy_examples(tmp_path / "deeper" / "copies")
    assert len(other) == len(NAMES)
    assert all(path.is_file() for path in other)
