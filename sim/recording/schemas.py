"""One JSON Schema per message type, generated from the msgspec types of the protocol.

A recording stores each topic's schema next to its messages, so a viewer (Foxglove, a
script with ``jsonschema``) knows every field without this package. The schemas come
from ``msgspec.json.schema``, so they say exactly what ``swarm_agent.protocol`` says,
turned into what Foxglove's JSON Schema parser reads (``foxglove_problems`` lists what
it does not): every definition inlined (no ``$ref``), enums typed, nullable
fields plain and not required (absent when None), tuples with named parts objects, other
tuples arrays of one item type; the messages follow (``jsonform``).

Topics drop the mission namespace (``swarm/NS/robot/2/pose`` is ``/swarm/robot/2/pose``),
so a Foxglove layout fits every recording; the namespace is in the file's metadata.
"""

from __future__ import annotations

import json
from functools import cache
from typing import Any

import msgspec

from sim.recording.jsonform import LISTS_OF_NAMED_TUPLES, NAMED_TUPLES
from swarm_agent.protocol import KEY_ROOT, MESSAGE_TYPES, Message

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
LIVELINESS_LEAF = "alive"
LIVELINESS_SCHEMA_NAME = "Liveliness"

# A liveliness token has no payload: its channel records when it appeared and vanished.
LIVELINESS_SCHEMA: dict[str, Any] = {
    "$schema": JSON_SCHEMA_DIALECT,
    "title": LIVELINESS_SCHEMA_NAME,
    "description": "A Zenoh liveliness token: put when it is declared, delete when it goes.",
    "type": "object",
    "properties": {"kind": {"type": "string", "enum": ["put", "delete"]}},
    "required": ["kind"],
}


@cache
def message_schema(message_type: type[Message]) -> dict[str, Any]:
    """The JSON Schema of one message type, as a dict (a fresh copy is not made)."""
    generated = msgspec.json.schema(message_type)
    definitions = dict(generated.get("$defs", {}))
    name = message_type.__name__
    root = generated.get("$ref") == f"#/$defs/{name}"
    schema: dict[str, Any] = {"$schema": JSON_SCHEMA_DIALECT}
    if root:
        schema.update(definitions.pop(name))
    else:  # not a plain struct reference: keep msgspec's schema as it is
        schema.update(generated)
        definitions = {}
    return _recording_form(schema, name, definitions)


def _recording_form(
    schema: dict[str, Any], name: str, definitions: dict[str, Any]
) -> dict[str, Any]:
    """msgspec's schema of ``name`` as its messages are in a recording (``jsonform``);
    nested structs (``Cmd.lockstep``) are inlined from ``definitions``: no ``$ref``."""
    required = list(schema.get("required", []))
    properties = {}
    for field, generated in schema.get("properties", {}).items():
        prop = generated
        alternatives = prop.get("anyOf")
        if alternatives is not None:
            kept = [a for a in alternatives if a != {"type": "null"}]
            if len(kept) != 1 or len(alternatives) != 2:
                raise ValueError(f"{name}.{field}: only 'X or None' unions have a JSON form")
            rest = {k: v for k, v in prop.items() if k not in ("anyOf", "default")}
            prop = {**kept[0], **rest}
            if field in required:
                required.remove(field)
        reference = prop.get("$ref")
        if isinstance(reference, str) and reference.startswith("#/$defs/"):
            nested = reference.removeprefix("#/$defs/")
            rest = {k: v for k, v in prop.items() if k != "$ref"}
            inlined = _recording_form(dict(definitions[nested]), nested, definitions)
            prop = {**inlined, **rest}
        properties[field] = _field_form(prop, name, field)
    schema = {**schema, "properties": properties}
    if required:
        schema["required"] = required
    else:
        schema.pop("required", None)
    return schema


def _field_form(prop: dict[str, Any], name: str, field: str) -> dict[str, Any]:
    if "enum" in prop and "type" not in prop:
        prop = {"type": _enum_type(prop["enum"], f"{name}.{field}"), **prop}
    if "prefixItems" in prop:
        prop = _tuple_form(prop, NAMED_TUPLES.get((name, field)), f"{name}.{field}")
    items = prop.get("items")
    if isinstance(items, dict) and "prefixItems" in items:
        parts = LISTS_OF_NAMED_TUPLES.get((name, field))
        if parts is None:
            raise ValueError(f"{name}.{field}: a list of tuples needs names for their parts")
        prop = {**prop, "items": _tuple_form(items, parts, f"{name}.{field}[]")}
    return prop


def _tuple_form(prop: dict[str, Any], parts: tuple[str, ...] | None, where: str) -> dict[str, Any]:
    """An object of named parts, or (unnamed, one item type) an array of fixed length."""
    items = prop["prefixItems"]
    extra = {k: v for k, v in prop.items() if k in ("title", "description")}
    if parts is not None:
        if len(parts) != len(items):
            raise ValueError(f"{where}: {len(items)} parts, {len(parts)} names")
        return {
            **extra,
            "type": "object",
            "properties": dict(zip(parts, items, strict=True)),
            "required": list(parts),
        }
    if any(item != items[0] for item in items):
        raise ValueError(f"{where}: a tuple of mixed items needs names for its parts")
    return {
        **extra, "type": "array", "items": items[0], "minItems": len(items),
        "maxItems": len(items),
    }  # fmt: skip


def _enum_type(values: list[Any], where: str) -> str:
    if all(isinstance(v, str) for v in values):
        return "string"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "integer"
    raise ValueError(f"{where}: an enum of mixed values has no JSON type")


# What Foxglove's JSON Schema parser (``parseJsonSchema`` of its mcap-support package)
# takes as a field's type; anything else (no type, a list of types, null) it rejects.
FOXGLOVE_SCALARS = ("boolean", "string", "number", "integer")
FOXGLOVE_UNSUPPORTED = ("anyOf", "oneOf", "allOf", "not", "$ref", "prefixItems")


def foxglove_problems(schema: dict[str, Any], where: str = "") -> list[str]:
    """Why Foxglove's parser would reject ``schema`` (empty: it reads it). Stricter than
    the parser only in rejecting ``oneOf`` altogether (it takes numeric constants)."""
    problems: list[str] = []
    root = where or str(schema.get("title", "schema"))
    if schema.get("type") != "object":
        problems.append(f"{root}: type must be 'object', not {schema.get('type')!r}")
    properties = schema.get("properties")
    if not isinstance(properties, dict):
        return [*problems, f"{root}: an object needs 'properties'"]
    for field, prop in properties.items():
        path = f"{root}.{field}"
        problems += [f"{path}: '{k}' is not supported" for k in FOXGLOVE_UNSUPPORTED if k in prop]
        kind = prop.get("type")
        if kind == "object":
            problems += foxglove_problems(prop, path)
        elif kind == "array":
            problems += _array_problems(prop.get("items"), path)
        elif kind not in FOXGLOVE_SCALARS:
            problems.append(f"{path}: type {kind!r} is not supported")
        elif kind == "string" and prop.get("contentEncoding", "base64") != "base64":
            problems.append(f"{path}: contentEncoding {prop['contentEncoding']!r}")
    return problems


def _array_problems(items: Any, path: str) -> list[str]:
    if not isinstance(items, dict):
        return [f"{path}: an array needs one 'items' schema, not {items!r}"]
    kind = items.get("type")
    if kind == "object":
        return foxglove_problems(items, f"{path}[]")
    if kind not in FOXGLOVE_SCALARS:
        return [f"{path}[]: array items of type {kind!r} are not supported"]
    if kind == "string" and "contentEncoding" in items:
        return [f"{path}[]: array items with a contentEncoding are not supported"]
    return []


def all_schemas() -> dict[str, dict[str, Any]]:
    """Schema name -> schema, for every topic of ``MESSAGE_TYPES`` and for liveliness."""
    schemas = {t.__name__: message_schema(t) for t in MESSAGE_TYPES.values()}
    schemas[LIVELINESS_SCHEMA_NAME] = LIVELINESS_SCHEMA
    return schemas


def schema_bytes(schema: dict[str, Any]) -> bytes:
    return json.dumps(schema, separators=(",", ":"), sort_keys=True).encode()


def leaf_of(key: str) -> str:
    """The last chunk of a key expression: the topic's name (``pose``, ``mission``...)."""
    return key.rsplit("/", 1)[-1]


def message_type_of(key: str) -> type[Message] | None:
    """The message type that travels on ``key`` (by its last chunk), or None."""
    if not key.startswith(f"{KEY_ROOT}/"):
        return None
    return MESSAGE_TYPES.get(leaf_of(key))


def topic_of(key: str) -> str:
    """The recording's topic of a key: ``swarm/NS/rest`` is ``/swarm/rest``, the same for
    every namespace (which the file's metadata holds)."""
    root, _namespace, rest = key.split("/", 2)
    return f"/{root}/{rest}"


def robot_of(name: str) -> int | None:
    """The robot id in a key (``swarm/NS/robot/ID/...``) or a topic of either form
    (``/swarm/robot/ID/...``, older ``swarm/NS/robot/ID/...``), in its canonical spelling."""
    parts = name.split("/")
    if len(parts) >= 5 and parts[2] == "robot":
        chunk = parts[3]
        if chunk.isdigit() and chunk.isascii() and str(int(chunk)) == chunk:
            return int(chunk)
    return None
