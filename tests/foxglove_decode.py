"""Decoding the Foxglove channels of a recording the way Foxglove does: with protobuf and
the schema (a FileDescriptorSet from foxglove-sdk) stored in the file. foxglove-sdk only
encodes, so the tests decode with Google's protobuf runtime (a dev dependency)."""

from __future__ import annotations

from functools import cache
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory


@cache
def _message_class(name: str, data: bytes) -> Any:
    files = descriptor_pb2.FileDescriptorSet.FromString(data)
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def decode(schema_name: str, schema_data: bytes, data: bytes) -> Any:
    """The protobuf message (``schema_name`` is e.g. ``foxglove.PoseInFrame``)."""
    message = _message_class(schema_name, schema_data)()
    message.ParseFromString(data)
    return message
