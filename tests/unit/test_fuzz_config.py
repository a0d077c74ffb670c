"""Fuzzing the mission file loader: whatever the file holds, ``load_mission`` returns a
``MissionFile`` or raises ``ConfigError`` with one line that names the field at fault,
never a raw KeyError, TypeError or ValueError. See docs/fuzzing.md."""

from __future__ import annotations

import datetime
import json
import math
from pathlib import Path
from typing import Any

import pytest
from fuzzing import budget, one_line, struct_info, toml_scalars, values_for
from hypothesis import given
from hypothesis import strategies as st

from swarm_agent.config import MissionFile, load_mission, parse_mission
from swarm_agent.errors import ConfigError

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
EXAMPLE_TEXTS = [path.read_text() for path in sorted(EXAMPLES.glob("*.toml"))]


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz-config") / "mission.toml"


def _paths(value: Any, here: str = "") -> set[str]:
    """Every field path into ``value`` as ConfigError spells it (``a.b``, ``a[0].b``; an
    unprintable or empty key quoted with repr)."""
    found = {here} if here else set()
    if isinstance(value, dict):
        for key, item in value.items():
            name = key if key.isprintable() and key else repr(key)
            found |= _paths(item, f"{here}.{name}" if here else name)
    elif isinstance(value, list):
        for index, item in enumerate(value):
            found |= _paths(item, f"{here}[{index}]")
    return found


def _names_a_field_of(data: dict[str, Any], error: ConfigError) -> bool:
    """The error's field is a path into ``data``; a missing key's path may end one step
    past it, and msgspec names a dict's entry as ``[...]``."""
    paths = _paths(data)
    field = error.field
    if field in paths:
        return True
    parent = field.rsplit(".", 1)[0] if "." in field else ""
    if "required" in error.problem and (parent in paths or not parent):
        return True
    return field.endswith("[...]") and field.removesuffix("[...]") in paths


def check_parse(data: dict[str, Any]) -> MissionFile | None:
    try:
        mission = parse_mission(data)
    except ConfigError as error:
        assert one_line(str(error)), str(error)
        assert _names_a_field_of(data, error), (error.field, str(error))
        return None
    _assert_finite(mission)
    return mission


def _assert_finite(value: Any) -> None:
    if isinstance(value, float):
        assert math.isfinite(value)
    elif isinstance(value, list | tuple):
        for item in value:
            _assert_finite(item)
    elif hasattr(value, "__struct_fields__") and not isinstance(value, dict):
        for name in value.__struct_fields__:
            if name != "algorithms":
                _assert_finite(getattr(value, name))


# -- parsed TOML documents -------------------------------------------------------------------

_SECTIONS = {field.name: field.type for field in struct_info(MissionFile).fields}


@st.composite
def documents(draw: st.DrawFn, *, nasty: bool) -> dict[str, Any]:
    """One to three sections of a mission file, each drawn from its schema (a whole file
    at once is slow to draw and shrink)."""
    names = st.sampled_from(sorted(_SECTIONS))
    chosen = draw(st.lists(names, min_size=1, max_size=3, unique=True))
    return {name: draw(values_for(_SECTIONS[name], nasty=nasty, max_list=2)) for name in chosen}


@given(documents(nasty=False))
def test_documents_the_schema_allows_load_or_name_the_field(data: dict[str, Any]) -> None:
    """Each value within its type; cross-field rules (arena bounds, unique robots, the
    measured source) may still fail, and must say where."""
    check_parse(data)


@given(documents(nasty=True))
def test_nasty_values_name_the_field(data: dict[str, Any]) -> None:
    """NaN, infinities, huge integers, wrong-length lists, unknown words, missing and
    unknown keys, in the real sections."""
    check_parse(data)


def _containers(value: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    found = [path]
    if isinstance(value, dict):
        for key, item in value.items():
            found += _containers(item, (*path, key))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            found += _containers(item, (*path, index))
    return found


_junk = st.recursive(
    toml_scalars(),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3)
    ),
    max_leaves=6,
)


@given(st.data())
def test_one_value_swapped_for_any_toml_value_names_the_field(data: st.DataObject) -> None:
    document = data.draw(documents(nasty=False))
    path = data.draw(st.sampled_from(_containers(document)[1:] or [("mission",)]))
    target: Any = document
    for step in path[:-1]:
        target = target[step]
    target[path[-1]] = data.draw(_junk)
    check_parse(document)


@given(st.lists(st.integers(0, 2**70) | st.floats(), min_size=0, max_size=300))
def test_huge_lists_name_the_field(values: list[Any]) -> None:
    check_parse({"cases": [{"name": "x", "start": values, "source": values}]})
    check_parse({"lab": {"robots": [{"id": v, "host": "h"} for v in values[:50]]}})


# -- the file ----------------------------------------------------------------------------------


def check_load(path: Path) -> MissionFile | None:
    try:
        mission = load_mission(path)
    except ConfigError as error:
        assert one_line(str(error)), str(error)
        assert str(error).startswith(f"{path}: "), str(error)
        assert error.field
        return None
    _assert_finite(mission)
    return mission


def _toml(value: Any) -> str:
    """A TOML value: inline tables and arrays (None and bytes have no TOML form)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return str(value)  # nan, inf and -inf are TOML too
    if isinstance(value, datetime.date | datetime.time):
        return value.isoformat()
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value if _representable(v)) + "]"
    if isinstance(value, dict):
        items = (f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items() if _representable(v))
        return "{" + ", ".join(items) + "}"
    raise TypeError(value)


def _representable(value: Any) -> bool:
    return value is not None and not isinstance(value, bytes)


def toml_document(data: dict[str, Any]) -> str:
    return "".join(f"{json.dumps(k)} = {_toml(v)}\n" for k, v in data.items() if _representable(v))


@budget(0.5)
@given(documents(nasty=True))
def test_a_written_nasty_document_loads_or_names_the_field(
    scratch: Path, data: dict[str, Any]
) -> None:
    """The same documents, written as TOML text: through ``tomllib`` and the file-name
    resolution of ``load_mission`` (``source.measured_csv``)."""
    scratch.write_text(toml_document(data), encoding="utf-8")
    check_load(scratch)


@given(st.sampled_from(EXAMPLE_TEXTS), st.data())
def test_mutated_example_files_load_or_name_the_field(
    scratch: Path, text: str, data: st.DataObject
) -> None:
    chars = list(text)
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(chars)))
        op = data.draw(st.sampled_from(("insert", "delete", "replace")))
        new = data.draw(st.text(min_size=1, max_size=3) | st.sampled_from(list("[]=\"'.,\n#")))
        if op == "insert":
            chars[at:at] = list(new)
        elif op == "delete":
            del chars[at : at + len(new)]
        else:
            chars[at : at + len(new)] = list(new)
    scratch.write_text("".join(chars), encoding="utf-8", errors="surrogatepass")
    check_load(scratch)


@given(
    st.binary(max_size=120)
    | st.text(max_size=120).map(lambda t: t.encode("utf-8", "surrogatepass"))
)
def test_random_files_load_or_are_config_errors(scratch: Path, raw: bytes) -> None:
    scratch.write_bytes(raw)
    check_load(scratch)
