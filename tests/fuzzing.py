"""Hypothesis strategies shared by the fuzz tests (``tests/unit/test_fuzz_*.py``).

The structured strategies are read off the msgspec schema of a type
(``msgspec.inspect.type_info``), so a field added to a message or a mission section is
fuzzed without touching the tests. ``nasty=False`` draws values the schema allows (what a
correct sender writes); ``nasty=True`` keeps the shape but draws NaN, infinities, integers
over the whole 64-bit range, lists of the wrong length and out-of-range numbers.
The budget is the Hypothesis profile loaded in ``tests/conftest.py`` (docs/fuzzing.md).
"""

from __future__ import annotations

import datetime
from typing import Any

import msgspec
import msgspec.inspect as mi
from hypothesis import assume, settings
from hypothesis import strategies as st

from swarm_agent.protocol import MESSAGE_TYPES, PROTOCOL_VERSION, Belief, Clock, Message, ObsBatch

MESSAGE_TYPE_LIST: list[type[Message]] = sorted(
    set(MESSAGE_TYPES.values()), key=lambda t: t.__name__
)

# MessagePack integers: what any sender on the wire can put in an integer field.
INT_MIN = -(2**63)
INT_MAX = 2**64 - 1

NASTY_FLOATS: tuple[float, ...] = (
    float("nan"), float("inf"), float("-inf"), -0.0, 1e308, -1e308, 5e-324, 2.0**63,
)  # fmt: skip
NASTY_INTS: tuple[int, ...] = (0, -1, 1, 4095, 4096, 9999, 10_000, INT_MIN, INT_MAX, 2**31, 2**63)

__all__ = [
    "INT_MAX",
    "INT_MIN",
    "MESSAGE_TYPE_LIST",
    "any_value",
    "budget",
    "fields_of",
    "mutated_bytes",
    "one_line",
    "struct_info",
    "toml_scalars",
    "valid_messages",
    "values_for",
]


def budget(share: float) -> settings:
    """``share`` of the loaded profile's examples, for a test run once per type or case."""
    loaded = settings.default
    assert loaded is not None, "tests/conftest.py loads a profile"
    return settings(max_examples=max(10, round(loaded.max_examples * share)))


def one_line(text: str) -> bool:
    """A non-empty message on exactly one line, without stray whitespace at its ends."""
    return bool(text) and "\n" not in text and "\r" not in text and text.strip() == text


def _floats(info: mi.FloatType, nasty: bool) -> st.SearchStrategy[float]:
    if nasty:
        return st.floats() | st.sampled_from(NASTY_FLOATS)
    return st.floats(
        min_value=info.ge if info.ge is not None else info.gt,
        max_value=info.le if info.le is not None else info.lt,
        exclude_min=info.gt is not None,
        exclude_max=info.lt is not None,
        allow_nan=False,
        allow_infinity=False,
    )


def _ints(info: mi.IntType, nasty: bool) -> st.SearchStrategy[int]:
    if nasty:
        return st.integers(INT_MIN, INT_MAX) | st.sampled_from(NASTY_INTS)
    low = info.ge if info.ge is not None else (info.gt + 1 if info.gt is not None else None)
    high = info.le if info.le is not None else (info.lt - 1 if info.lt is not None else None)
    low = max(INT_MIN, low) if low is not None else -(2**40)
    high = min(INT_MAX, high) if high is not None else 2**40
    return st.integers(low, high)


_STRATEGIES: dict[tuple[int, bool, int], tuple[mi.Type, st.SearchStrategy[Any]]] = {}


_STRUCTS: dict[type[msgspec.Struct], mi.StructType] = {}


def struct_info(struct: type[msgspec.Struct]) -> mi.StructType:
    """``msgspec.inspect.type_info`` of a Struct, computed once (strategies key on it)."""
    info = _STRUCTS.get(struct)
    if info is None:
        found = mi.type_info(struct)
        assert isinstance(found, mi.StructType)
        info = _STRUCTS[struct] = found
    return info


def values_for(info: mi.Type, *, nasty: bool, max_list: int = 6) -> st.SearchStrategy[Any]:
    """Builtin values (dicts, lists, scalars) of the shape ``info`` describes (built once
    per type: building strategies on every draw made the fuzz tests ten times slower)."""
    key = (id(info), nasty, max_list)
    hit = _STRATEGIES.get(key)
    if hit is None or hit[0] is not info:
        hit = _STRATEGIES[key] = (info, _values_for(info, nasty, max_list))
    return hit[1]


def _values_for(info: mi.Type, nasty: bool, max_list: int) -> st.SearchStrategy[Any]:
    if isinstance(info, mi.FloatType):
        return _floats(info, nasty)
    if isinstance(info, mi.IntType):
        return _ints(info, nasty)
    if isinstance(info, mi.BoolType):
        return st.booleans()
    if isinstance(info, mi.StrType):
        return st.text(max_size=12)
    if isinstance(info, mi.NoneType):
        return st.none()
    if isinstance(info, mi.AnyType):
        return any_value()
    if isinstance(info, mi.LiteralType):
        choices = st.sampled_from(info.values)
        return choices | st.text(max_size=8) if nasty else choices
    if isinstance(info, mi.UnionType):
        return st.one_of(*(values_for(t, nasty=nasty, max_list=max_list) for t in info.types))
    if isinstance(info, mi.TupleType):
        items = [values_for(t, nasty=nasty, max_list=max_list) for t in info.item_types]
        exact = st.tuples(*items).map(list)
        if not nasty or not items:
            return exact
        return exact | st.lists(items[0], max_size=len(items) + 2)
    if isinstance(info, mi.ListType):
        item = values_for(info.item_type, nasty=nasty, max_list=max_list)
        low = 0 if nasty else (info.min_length or 0)
        high = max_list if nasty or info.max_length is None else info.max_length
        return st.lists(item, min_size=low, max_size=max(low, high))
    if isinstance(info, mi.DictType):
        keys = values_for(info.key_type, nasty=False)
        value = values_for(info.value_type, nasty=nasty, max_list=max_list)
        return st.dictionaries(keys, value, max_size=3)
    if isinstance(info, mi.StructType):
        return fields_of(info.cls, nasty=nasty, max_list=max_list)
    raise NotImplementedError(f"no strategy for {info!r}: teach tests/fuzzing.py the type")


@st.composite
def fields_of(
    draw: st.DrawFn, struct: type[msgspec.Struct], *, nasty: bool, max_list: int = 6
) -> dict[str, Any]:
    """A field-name -> value map for ``struct``: every required field, some optional ones;
    with ``nasty`` also missing required fields and unknown ones."""
    info = struct_info(struct)
    out: dict[str, Any] = {}
    for field in info.fields:
        keep = field.required or draw(st.booleans())
        if nasty and field.required:
            keep = draw(st.integers(0, 15)) > 0
        if keep:
            out[field.encode_name] = draw(values_for(field.type, nasty=nasty, max_list=max_list))
    if nasty and draw(st.integers(0, 7)) == 0:
        out[draw(st.text(min_size=1, max_size=8))] = draw(any_value())
    return out


def any_value() -> st.SearchStrategy[Any]:
    """Any MessagePack-encodable value, nested a little."""
    scalars = st.one_of(
        st.none(),
        st.booleans(),
        st.integers(INT_MIN, INT_MAX),
        st.floats(),
        st.text(max_size=8),
        st.binary(max_size=8),
    )
    return st.recursive(
        scalars,
        lambda inner: (
            st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=4)
        ),
        max_leaves=12,
    )


def toml_scalars() -> st.SearchStrategy[Any]:
    """Every scalar ``tomllib`` can hand over: strings, integers of any size, floats with
    NaN and infinities, booleans, and dates and times."""
    return st.one_of(
        st.text(max_size=8),
        st.integers() | st.sampled_from(NASTY_INTS),
        st.floats() | st.sampled_from(NASTY_FLOATS),
        st.booleans(),
        st.datetimes(),
        st.dates(),
        st.times(),
        st.just(datetime.datetime(1979, 5, 27, 7, 32, tzinfo=datetime.UTC)),
    )


@st.composite
def mutated_bytes(draw: st.DrawFn, payload: bytes) -> bytes:
    """``payload`` after one to four random edits: bit flips, truncation, inserted,
    deleted or overwritten bytes, or junk appended."""
    data = bytearray(payload)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(("flip", "truncate", "insert", "delete", "overwrite", "append")))
        at = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "flip" and data:
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif op == "truncate":
            del data[at:]
        elif op == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=4))
        elif op == "delete" and data:
            del data[at : at + draw(st.integers(1, 4))]
        elif op == "overwrite" and data:
            chunk = draw(st.binary(min_size=1, max_size=4))
            data[at : at + len(chunk)] = chunk
        elif op == "append":
            data += draw(st.binary(min_size=1, max_size=8))
    return bytes(data)


@st.composite
def valid_messages(draw: st.DrawFn) -> Message:
    """A message any correct sender could send: every field within its type."""
    message_type = draw(st.sampled_from(MESSAGE_TYPE_LIST))
    fields = draw(fields_of(message_type, nasty=False))
    fields["version"] = PROTOCOL_VERSION
    if message_type is ObsBatch:
        n = min(len(fields[c]) for c in ("t", "x", "y", "spl"))
        for column in ("t", "x", "y", "spl"):
            fields[column] = fields[column][:n]
        drive = st.lists(st.floats(0.0, 1.0), min_size=n, max_size=n)
        fields["drive"] = draw(st.just([]) | drive)
    if message_type is Belief:
        fields["nx"], fields["ny"] = draw(st.integers(2, 4)), draw(st.integers(2, 4))
        size = fields["nx"] * fields["ny"]
        grid = st.lists(st.floats(), min_size=size, max_size=size)
        fields["mean_db"], fields["std_db"] = draw(grid), draw(grid)
        for low, high in (("x_min", "x_max"), ("y_min", "y_max")):
            fields[low], fields[high] = sorted((fields[low], fields[high]))
            assume(fields[low] < fields[high])
    if message_type is Clock:
        fields["t"] = abs(fields["t"])
    return msgspec.convert(fields, message_type)
