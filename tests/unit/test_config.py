"""Mission files: the examples load, defaults match DESIGN, and every error is one line
naming the dotted field."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm_agent.config import (
    MissionFile,
    ResolvedMission,
    load_mission,
    parse_mission,
    resolved_instead_of,
    write_resolved,
)
from swarm_agent.epuck import MAX_WHEEL_SPEED_MPS
from swarm_agent.errors import ConfigError, SwarmSearchError

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"

GOOD_CASE = '[[cases]]\nname = "C1"\nstart = [0.0, 0.0]\nsource = [0.85, 0.85]\n'


def _write(tmp_path: Path, text: str, name: str = "mission.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _load_error(tmp_path: Path, text: str) -> ConfigError:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    error = info.value
    message = str(error)
    assert "\n" not in message, f"error is not one line: {message!r}"
    assert message.strip() == message and message
    assert str(path) in message, "the error should say which file"
    assert isinstance(error, SwarmSearchError)
    return error


# -- the examples ------------------------------------------------------------------------------


def test_paper_example_loads() -> None:
    mission = load_mission(EXAMPLES / "paper.toml")
    assert [case.name for case in mission.cases] == ["C1", "C2", "C3", "C4", "RW"]
    assert mission.mission.robots == 4
    assert mission.mission.time_limit_s == 300.0
    assert mission.mission.success_radius_m == 0.2
    assert mission.mission.runs == 5
    assert mission.case("C3").start == (0.85, -0.85)
    assert mission.case("C3").source == (-0.85, 0.85)
    assert mission.case("RW").start == "random"
    assert mission.sim.clock == "lockstep"


def test_demo_example_loads() -> None:
    mission = load_mission(EXAMPLES / "demo.toml")
    assert mission.mission.name == "demo"
    assert mission.mission.seed == 7
    assert mission.source.noise == "noisy"
    assert [(c.name, c.start, c.source) for c in mission.cases] == [
        ("C1", (0.0, 0.0), (0.85, 0.85))
    ]


def test_paper_cases_match_design() -> None:
    """DESIGN section 11: start of all robots -> source, per case."""
    mission = load_mission(EXAMPLES / "paper.toml")
    expected = {
        "C1": ((0.0, 0.0), (0.85, 0.85)),
        "C2": ((0.85, -0.85), (0.85, 0.85)),
        "C3": ((0.85, -0.85), (-0.85, 0.85)),
        "C4": ((0.0, 0.0), (-0.85, 0.85)),
        "RW": ("random", (0.85, 0.85)),
    }
    assert {c.name: (c.start, c.source) for c in mission.cases} == expected


# -- defaults -----------------------------------------------------------------------------------


def test_defaults_match_design() -> None:
    mission = MissionFile()
    arena = mission.arena
    assert (arena.x_min, arena.x_max, arena.y_min, arena.y_max) == (-1.0, 1.0, -1.0, 1.0)
    assert mission.mission.success_radius_m == 0.2
    assert mission.mission.time_limit_s == 300.0
    assert mission.mission.robots == 4
    assert mission.source.p0_pa == pytest.approx(0.00495)
    assert 0 < mission.agent.nominal_speed_mps <= MAX_WHEEL_SPEED_MPS
    assert mission.agent.pose_timeout_s == 0.25
    assert mission.cases == []


def test_an_empty_file_is_an_error_but_one_table_is_all_defaults(tmp_path: Path) -> None:
    for text in ("", "# only a comment\n\n"):
        with pytest.raises(ConfigError, match="mission file: is empty"):
            load_mission(_write(tmp_path, text))
    assert load_mission(_write(tmp_path, "[mission]\n")) == MissionFile()


def test_integers_are_accepted_for_floats(tmp_path: Path) -> None:
    mission = load_mission(_write(tmp_path, "[mission]\ntime_limit_s = 30\n"))
    assert mission.mission.time_limit_s == 30.0


# -- errors ---------------------------------------------------------------------------------------

BAD_FILES = [
    # (id, TOML text, the field named, a word of the problem)
    ("unknown key", "[agent]\nnominal_speed = 0.1\n", "agent.nominal_speed", "unknown"),
    ("unknown section", "[robots]\ncount = 4\n", "robots", "unknown"),
    ("unknown nested key", "[agent.heading]\nkp = 1.0\nkq = 2.0\n", "agent.heading.kq", "unknown"),
    ("unknown case key", GOOD_CASE + "colour = 'red'\n", "cases[0].colour", "unknown"),
    ("wrong type", '[agent]\nnominal_speed_mps = "fast"\n', "agent.nominal_speed_mps", "str"),
    ("wrong type int", "[mission]\nrobots = 4.5\n", "mission.robots", "int"),
    ("wrong type bool", "[mission]\nseed = true\n", "mission.seed", "bool"),
    ("too fast", "[agent]\nnominal_speed_mps = 0.5\n", "agent.nominal_speed_mps", "<="),
    ("negative speed", "[agent]\nnominal_speed_mps = -0.1\n", "agent.nominal_speed_mps", ">"),
    ("no robots", "[mission]\nrobots = 0\n", "mission.robots", ">="),
    ("too many robots", "[mission]\nrobots = 65\n", "mission.robots", "<="),
    ("zero time limit", "[mission]\ntime_limit_s = 0.0\n", "mission.time_limit_s", ">"),
    ("negative gain", "[agent.heading]\nkp = -1.0\n", "agent.heading.kp", ">="),
    ("window zero", "[agent.signal]\nwindow = 0\n", "agent.signal.window", ">="),
    ("missing case source", '[[cases]]\nname = "x"\nstart = [0.0, 0.0]\n', "cases[0].source",
     "missing"),
    ("missing case name", "[[cases]]\nstart = [0.0, 0.0]\nsource = [1.0, 1.0]\n",
     "cases[0].name", "missing"),
    ("second case missing start", GOOD_CASE + '[[cases]]\nname = "y"\nsource = [0.0, 0.0]\n',
     "cases[1].start", "missing"),
    ("short point", '[[cases]]\nname = "x"\nstart = [0.0]\nsource = [1.0, 1.0]\n',
     "cases[0].start", "length"),
    ("bad start word", '[[cases]]\nname = "x"\nstart = "middle"\nsource = [1.0, 1.0]\n',
     "cases[0].start", "middle"),
    ("bad noise enum", '[source]\nnoise = "loud"\n', "source.noise", "loud"),
    ("bad clock enum", '[sim]\nclock = "fast"\n', "sim.clock", "fast"),
    # Found by fuzzing (test_fuzz_config.py): TOML's nan and inf were accepted, an empty or
    # multi-line quoted key made a message with no key or on two lines.
    ("NaN bound", "[arena]\nx_min = nan\n", "arena.x_min", "finite"),
    ("inf time limit", "[mission]\ntime_limit_s = inf\n", "mission.time_limit_s", "<="),
    ("NaN point", "[source]\nposition = [0.0, -nan]\n", "source.position[1]", "finite"),
    ("inf start", GOOD_CASE.replace("[0.0, 0.0]", "[inf, 0.0]"), "cases[0].start[0]", "finite"),
    ("empty key", '[mission]\n"" = 1\n', "mission.''", "unknown"),
    ("backtick key", '[mission]\n"a`b" = 1\n', "mission.a`b", "unknown"),
    ("newline key", '[mission]\n"a\\nb" = 1\n', "mission.'a\\nb'", "unknown"),
    ("NUL in csv name", '[source]\nkind = "measured"\nmeasured_csv = "a\\u0000.csv"\n',
     "source.measured_csv", "null"),
    # Sizes that keep grids and time limits tractable (issue 14).
    ("huge arena", "[arena]\nx_min = -1e300\nx_max = 1e300\n", "arena", "within 1000 m"),
    ("wide arena", "[arena]\nx_min = -60.0\nx_max = 60.0\n", "arena", "at most 100 m"),
    ("far arena", "[arena]\nx_min = 5000.0\nx_max = 5001.0\n", "arena", "within 1000 m"),
    ("day-long limit", "[mission]\ntime_limit_s = 1e6\n", "mission.time_limit_s", "<="),
    ("huge timeout", "[sim]\ntick_timeout_s = 1e300\n", "sim.tick_timeout_s", "<="),
]  # fmt: skip


@pytest.mark.parametrize(
    ("text", "field", "word"),
    [(text, field, word) for _, text, field, word in BAD_FILES],
    ids=[name for name, *_ in BAD_FILES],
)
def test_bad_file_is_one_line_naming_the_field(
    tmp_path: Path, text: str, field: str, word: str
) -> None:
    error = _load_error(tmp_path, text)
    assert error.field == field
    assert f": {field}: " in str(error)
    assert word in error.problem


def test_inconsistent_arena_names_the_section(tmp_path: Path) -> None:
    error = _load_error(tmp_path, "[arena]\nx_min = 1.0\nx_max = -1.0\n")
    assert error.field == "arena"
    assert "x_min" in error.problem


@pytest.mark.parametrize(
    "text",
    ["[mission\nrobots = 4\n", "robots = = 4\n", "[mission]\nname = 'unterminated\n",
     "[mission]\nrobots = 4\nrobots = 5\n"],
    ids=["open bracket", "double equals", "unterminated string", "duplicate key"],
)  # fmt: skip
def test_invalid_toml_is_one_line(tmp_path: Path, text: str) -> None:
    error = _load_error(tmp_path, text)
    assert error.field == "mission file"
    assert "TOML" in error.problem


def test_a_file_that_is_not_utf8_is_a_config_error(tmp_path: Path) -> None:
    """Found by fuzzing: UnicodeDecodeError escaped load_mission."""
    path = tmp_path / "mission.toml"
    path.write_bytes(b"[mission]\nname = '\xff'\n")
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    assert info.value.field == "mission file"
    assert "UTF-8" in str(info.value) and "\n" not in str(info.value)


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        load_mission(tmp_path / "nope.toml")
    assert "\n" not in str(info.value)
    assert "nope.toml" in str(info.value)


def test_parse_mission_names_the_field_without_a_file() -> None:
    with pytest.raises(ConfigError) as info:
        parse_mission({"agent": {"sample_rate_hz": "often"}})
    assert info.value.field == "agent.sample_rate_hz"
    assert str(info.value).startswith("agent.sample_rate_hz: ")


def test_unknown_case_name_lists_the_cases(tmp_path: Path) -> None:
    mission = load_mission(_write(tmp_path, GOOD_CASE))
    with pytest.raises(ConfigError) as info:
        mission.case("C9")
    assert "C9" in str(info.value) and "C1" in str(info.value)
    assert "\n" not in str(info.value)


def test_a_bad_choice_lists_the_allowed_values(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('[source]\nnoise = "loud"\n')
    with pytest.raises(ConfigError) as caught:
        load_mission(path)
    message = str(caught.value)
    assert message.endswith("source.noise: 'loud' is not one of 'clean', 'lab-like', 'noisy'")


def test_a_resolved_mission_round_trips_and_takes_no_flag_it_holds(tmp_path: Path) -> None:
    mission = load_mission(EXAMPLES / "paper.toml")
    resolved = ResolvedMission(
        mission=mission, case=mission.cases[2], robots=4, seed=9, algorithm="bs-p"
    )
    path = write_resolved(tmp_path / "mission.json", resolved)
    assert resolved_instead_of(path, {"config": None, "seed": None}) == resolved
    with pytest.raises(ConfigError, match=r"--mission: takes no --seed: it has them all"):
        resolved_instead_of(path, {"config": None, "seed": 3})
    path.write_text('{"version": 1, "mission": {}}')
    with pytest.raises(ConfigError, match="case"):
        resolved_instead_of(path, {})
    path.write_text("not json")
    with pytest.raises(ConfigError, match=r"--mission: .* is not a resolved mission"):
        resolved_instead_of(path, {})


# -- the cases: safe names, in the arena -------------------------------------------------------

_CASE = '[[cases]]\nname = "{name}"\nstart = {start}\nsource = {source}\n'


@pytest.mark.parametrize(
    ("cases", "field", "word"),
    [
        ([("../../etc", "[0.0, 0.0]", "[0.5, 0.5]")], "cases[0].name", "letters"),
        ([("a/b", "[0.0, 0.0]", "[0.5, 0.5]")], "cases[0].name", "letters"),
        ([(".hidden", "[0.0, 0.0]", "[0.5, 0.5]")], "cases[0].name", "leading dot"),
        ([("x" * 65, "[0.0, 0.0]", "[0.5, 0.5]")], "cases[0].name", "64"),
        (
            [("C1", "[0.0, 0.0]", "[0.5, 0.5]"), ("C1", "[0.1, 0.0]", "[0.5, 0.5]")],
            "cases[1].name",
            "twice",
        ),
        ([("C1", "[0.0, 0.0]", "[1.5, 0.5]")], "cases[0].source", "outside the arena"),
        ([("C1", "[-2.0, 0.0]", "[0.5, 0.5]")], "cases[0].start", "outside the arena"),
    ],
)
def test_case_names_are_safe_and_unique_and_cases_lie_in_the_arena(
    tmp_path: Path, cases: list[tuple[str, str, str]], field: str, word: str
) -> None:
    text = "".join(_CASE.format(name=n, start=s, source=src) for n, s, src in cases)
    error = _load_error(tmp_path, text)
    assert error.field == field
    assert word in error.problem


def test_a_random_start_and_a_source_on_the_border_are_fine(tmp_path: Path) -> None:
    text = _CASE.format(name="RW_1.b-c", start='"random"', source="[1.0, -1.0]")
    mission = load_mission(_write(tmp_path, text))
    assert mission.cases[0].name == "RW_1.b-c"


@pytest.mark.parametrize(
    ("text", "field", "word"),
    [
        ("[mission]\nsuccess_radius_m = 2.0\n", "mission.success_radius_m", "not smaller"),
        ("[sim]\nrate_hz = 50.0\nmic_rate_hz = 100.0\n", "sim.mic_rate_hz", "above sim.rate_hz"),
        (
            "[source.reflection]\nposition = [0.0, 0.0]\ngain_db = 3.0\n",
            "source.reflection.gain_db",
            "quieter",
        ),
        (
            "[source.reflection]\nposition = [0.5, 0.5]\n"
            + _CASE.format(name="C1", start="[0.0, 0.0]", source="[0.55, 0.5]"),
            "source.reflection.position",
            "success radius",
        ),
    ],
)
def test_a_world_that_cannot_mean_anything_is_one_line(
    tmp_path: Path, text: str, field: str, word: str
) -> None:
    error = _load_error(tmp_path, text)
    assert error.field == field
    assert word in error.problem
