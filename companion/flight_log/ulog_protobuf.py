"""PX4's ULog message formats as protobuf types, built at run time, and rows encoded in them.

Why protobuf and not JSON: a ULog carries float32, 64-bit integers and NaN
(unset setpoints are NaN), which JSON cannot hold exactly (or at all);
protobuf's float, double, (u)int64 and bool hold every ULog value as it
is, and Foxglove decodes protobuf from the schema in the file. Each ULog
format (``uORB`` message definition, as the log itself states it) becomes
one message ``px4.<format>`` in its own file ``px4/<format>.proto`` that
imports the formats it nests, so a nested type shared by several topics is
defined once.

Mapping: float → float, double → double, (u)int8/16/32 → (u)int32,
(u)int64 → (u)int64, bool → bool, char[N] → string (up to the first NUL),
arrays → repeated, nested formats → messages. ``_padding*`` fields are
alignment bytes, not data, and are left out.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import Message

from companion.flight_log.wire_schema import WireSchema, protobuf_schema

PACKAGE = "px4"
_F = descriptor_pb2.FieldDescriptorProto
_SCALARS = {
    "float": _F.TYPE_FLOAT,
    "double": _F.TYPE_DOUBLE,
    "int8_t": _F.TYPE_INT32,
    "int16_t": _F.TYPE_INT32,
    "int32_t": _F.TYPE_INT32,
    "uint8_t": _F.TYPE_UINT32,
    "uint16_t": _F.TYPE_UINT32,
    "uint32_t": _F.TYPE_UINT32,
    "int64_t": _F.TYPE_INT64,
    "uint64_t": _F.TYPE_UINT64,
    "bool": _F.TYPE_BOOL,
    "char": _F.TYPE_STRING,
}
Field = tuple[str, int, str]  # pyulog's (type, array size (0: not an array), name)
Columns = Mapping[str, Sequence[Any]]
RowEncoder = Callable[[int], dict[str, Any]]


def is_padding(name: str) -> bool:
    return name.startswith("_padding")


def chars_to_text(codes: Sequence[int]) -> str:
    """A ULog char array (pyulog gives its bytes as int8) as text, up to the first NUL."""
    raw = bytes(c & 0xFF for c in codes)
    return raw.split(b"\0", 1)[0].decode("latin-1")


class UlogTypes:
    """Protobuf classes for every format of one ULog (pyulog's ``message_formats``)."""

    def __init__(self, formats: Mapping[str, Any]) -> None:
        self._formats = {name: fmt.fields for name, fmt in formats.items()}
        self._pool = descriptor_pool.DescriptorPool()
        self._files: dict[str, str] = {}
        self._classes: dict[str, type[Message]] = {}

    def _file(self, name: str) -> str:
        """Add ``px4/<name>.proto`` (after the files it imports) and return its file name."""
        done = self._files.get(name)
        if done is not None:
            return done
        proto = descriptor_pb2.FileDescriptorProto(
            name=f"{PACKAGE}/{name}.proto", package=PACKAGE, syntax="proto3"
        )
        message = proto.message_type.add(name=name)
        number = 0
        for type_name, size, field_name in self._formats[name]:
            if is_padding(field_name):
                continue
            number += 1
            field = message.field.add(name=field_name, number=number)
            if type_name in _SCALARS:
                field.type = _SCALARS[type_name]
                repeated = size > 0 and type_name != "char"
            else:
                field.type = _F.TYPE_MESSAGE
                field.type_name = f".{PACKAGE}.{type_name}"
                dependency = self._file(type_name)
                if dependency not in proto.dependency:
                    proto.dependency.append(dependency)
                repeated = size > 0
            field.label = _F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL
        self._pool.Add(proto)
        self._files[name] = proto.name
        return proto.name

    def message_class(self, name: str) -> type[Message]:
        cls = self._classes.get(name)
        if cls is None:
            self._file(name)
            descriptor = self._pool.FindMessageTypeByName(f"{PACKAGE}.{name}")
            cls = self._classes[name] = message_factory.GetMessageClass(descriptor)
        return cls

    def schema(self, name: str) -> WireSchema:
        return protobuf_schema(self.message_class(name))

    def row_encoder(self, name: str, columns: Columns, prefix: str = "") -> RowEncoder:
        """A function of the row index giving the keyword arguments of ``px4.<name>``.

        ``columns`` are pyulog's flattened columns (``q[0]``, ``esc[3].esc_rpm``)
        as Python lists, so every value is a Python int / float / bool.
        """
        parts: list[Callable[[int], tuple[str, Any]]] = []
        for type_name, size, field_name in self._formats[name]:
            if is_padding(field_name):
                continue
            key = prefix + field_name
            if type_name == "char" and size > 0:
                cols = [columns[f"{key}[{k}]"] for k in range(size)]
                parts.append(lambda i, n=field_name, c=cols: (n, chars_to_text([x[i] for x in c])))
            elif type_name in _SCALARS:
                cast = bool if type_name == "bool" else None
                if size > 0:
                    cols = [columns[f"{key}[{k}]"] for k in range(size)]
                    if cast:
                        parts.append(lambda i, n=field_name, c=cols: (n, [bool(x[i]) for x in c]))
                    else:
                        parts.append(lambda i, n=field_name, c=cols: (n, [x[i] for x in c]))
                else:
                    col = columns[key]
                    if cast:
                        parts.append(lambda i, n=field_name, c=col: (n, bool(c[i])))
                    else:
                        parts.append(lambda i, n=field_name, c=col: (n, c[i]))
            else:
                cls = self.message_class(type_name)
                if size > 0:
                    subs = [
                        self.row_encoder(type_name, columns, f"{key}[{k}].") for k in range(size)
                    ]
                    parts.append(lambda i, n=field_name, s=subs, m=cls: (n, [m(**e(i)) for e in s]))
                else:
                    sub = self.row_encoder(type_name, columns, f"{key}.")
                    parts.append(lambda i, n=field_name, e=sub, m=cls: (n, m(**e(i))))

        def encode(i: int) -> dict[str, Any]:
            return dict(part(i) for part in parts)

        return encode
