"""How a channel's messages are encoded on the wire: the schema record and the message encoding.

Why one small type: a log (and the live view) carries two families of
channels — the project's typed messages as JSON with a JSON Schema (exact,
replayable, see ``message_codec``) and Foxglove's well-known schemas as
protobuf, the encoding Foxglove documents for them — and every sink (the
MCAP file, the WebSocket server) needs the same four facts to declare a
channel: schema name, schema encoding, schema bytes, message encoding.

A protobuf schema is the ``FileDescriptorSet`` of the message's file and
everything it imports, as MCAP's protobuf profile and Foxglove expect.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from typing import Any

from google.protobuf import descriptor_pb2
from google.protobuf.descriptor import FileDescriptor
from google.protobuf.message import Message

from companion.flight_log import message_codec


@dataclass(frozen=True)
class WireSchema:
    name: str
    encoding: str  # the schema's encoding: "jsonschema" or "protobuf"
    data: bytes
    message_encoding: str  # "json" or "protobuf"


def json_wire_schema(name: str, schema: dict[str, Any]) -> WireSchema:
    return WireSchema(name, "jsonschema", json.dumps(schema).encode(), "json")


@functools.cache
def typed_message_schema(cls: type) -> WireSchema:
    """A project dataclass's JSON Schema (``message_codec``), built once per type."""
    return json_wire_schema(message_codec.schema_name(cls), message_codec.json_schema(cls))


def _add_file(files: descriptor_pb2.FileDescriptorSet, seen: set[str], fd: FileDescriptor) -> None:
    for dependency in fd.dependencies:
        _add_file(files, seen, dependency)
    if fd.name not in seen:
        seen.add(fd.name)
        fd.CopyToProto(files.file.add())


@functools.cache
def protobuf_schema(message_class: type[Message]) -> WireSchema:
    """A protobuf message type's schema: its full name and its file descriptor set."""
    descriptor = message_class.DESCRIPTOR
    files = descriptor_pb2.FileDescriptorSet()
    _add_file(files, set(), descriptor.file)
    return WireSchema(descriptor.full_name, "protobuf", files.SerializeToString(), "protobuf")
