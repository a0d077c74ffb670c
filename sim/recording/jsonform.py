"""A message's JSON form in a recording: one that Foxglove's JSON parser can read.

On the wire (msgpack) a point is a tuple and a missing value is nil. Foxglove's parser
knows neither tuples nor null, so in a recording:

- a tuple with named parts is an object: ``Plan.waypoint`` ``[0.7, 0.2]`` is
  ``{"x": 0.7, "y": 0.2}``, and ``Clock.sent`` is a list of
  ``{"robot", "obs_sent", "plans_sent"}`` objects;
- a field that is None is left out, and the schema does not require it;
- everything else is the message's own JSON (``msgspec.json``).

Reading takes this form and the one of older recordings (arrays and null) alike.
"""

from __future__ import annotations

import types
from dataclasses import dataclass
from functools import cache
from typing import Any, Union, get_args, get_origin, get_type_hints

import msgspec

from swarm_agent.protocol import Message

POINT = ("x", "y")

# (message type name, field) -> the names of the tuple's parts.
NAMED_TUPLES: dict[tuple[str, str], tuple[str, ...]] = {
    ("Plan", "waypoint"): POINT,
    ("Plan", "expected_source"): POINT,
    ("Belief", "expected_source"): POINT,
}
# (message type name, field) -> the names of the parts of each tuple in the list.
LISTS_OF_NAMED_TUPLES: dict[tuple[str, str], tuple[str, ...]] = {
    ("Clock", "sent"): ("robot", "obs_sent", "plans_sent"),
}


@dataclass(frozen=True)
class _Form:
    """What differs between one message type's wire form and its recording form."""

    tuples: dict[str, tuple[str, ...]]
    lists: dict[str, tuple[str, ...]]
    nullable: frozenset[str]  # fields that may be None (left out of the JSON then)
    nullable_required: frozenset[str]  # ... and have no default: None when absent

    @property
    def plain(self) -> bool:
        return not (self.tuples or self.lists or self.nullable)


def _is_optional(hint: Any) -> bool:
    if get_origin(hint) in (Union, types.UnionType):
        return type(None) in get_args(hint)
    return False


@cache
def form_of(message_type: type[Message]) -> _Form:
    name = message_type.__name__
    hints = get_type_hints(message_type, include_extras=True)
    fields = msgspec.structs.fields(message_type)
    nullable = frozenset(f.name for f in fields if _is_optional(hints[f.name]))
    return _Form(
        tuples={f: p for (t, f), p in NAMED_TUPLES.items() if t == name},
        lists={f: p for (t, f), p in LISTS_OF_NAMED_TUPLES.items() if t == name},
        nullable=nullable,
        nullable_required=frozenset(f.name for f in fields if f.required and f.name in nullable),
    )


class JsonForm:
    """Encodes messages to their recording JSON and decodes either JSON form back."""

    def __init__(self) -> None:
        self._encoder = msgspec.json.Encoder()
        self._decoders: dict[type[Message], msgspec.json.Decoder[Any]] = {}
        self._any = msgspec.json.Decoder()

    def encode(self, message: Message) -> bytes:
        form = form_of(type(message))
        if form.plain:
            return self._encoder.encode(message)
        document = msgspec.to_builtins(message)
        for name in form.nullable:
            if document.get(name, 0) is None:
                del document[name]
        for name, parts in form.tuples.items():
            value = document.get(name)
            if value is not None:
                document[name] = dict(zip(parts, value, strict=True))
        for name, parts in form.lists.items():
            document[name] = [dict(zip(parts, item, strict=True)) for item in document[name]]
        return self._encoder.encode(document)

    def decode(self, data: bytes, message_type: type[Message]) -> Message:
        """Raises ``msgspec.DecodeError`` or ``msgspec.ValidationError`` on a bad message."""
        form = form_of(message_type)
        if form.plain:
            decoder = self._decoders.get(message_type)
            if decoder is None:
                decoder = self._decoders[message_type] = msgspec.json.Decoder(message_type)
            message: Message = decoder.decode(data)
            return message
        document = self._any.decode(data)
        if not isinstance(document, dict):
            raise msgspec.ValidationError(f"Expected `object`, got `{type(document).__name__}`")
        for name, parts in form.tuples.items():
            document[name] = _parts(document.get(name), parts, name)
        for name, parts in form.lists.items():
            items = document.get(name)
            if isinstance(items, list):
                document[name] = [_parts(item, parts, name) for item in items]
        for name in form.nullable_required:
            document.setdefault(name, None)
        result: Message = msgspec.convert(document, message_type)
        return result


def _parts(value: Any, parts: tuple[str, ...], name: str) -> Any:
    """An object of named parts as the tuple's list; anything else (the older array form,
    None, a wrong value for ``msgspec.convert`` to reject) as it is."""
    if not isinstance(value, dict):
        return value
    try:
        return [value[part] for part in parts]
    except KeyError as missing:
        why = f"Object missing required field {missing} - at `$.{name}`"
        raise msgspec.ValidationError(why) from None
