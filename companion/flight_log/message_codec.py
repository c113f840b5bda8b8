"""Exact JSON for the typed messages and configs, with a JSON Schema for each type.

Why generic: the log records exactly the dataclasses the stages exchange
(STYLE.md: ulog records the uORB topics), so the codec walks each dataclass's
type hints instead of carrying one hand-written encoder per message. A field
added to a message is then logged, shown in Foxglove and replayed without
touching this file.

Why exact: replay compares setpoints bit for bit, so every float must come
back as the same double. Python's json writes floats with ``repr``, the
shortest text that reads back to the same double (``-0.0`` included). JSON
has no NaN or Infinity, yet configs hold them (``SdreWeights.paper_literal``
has ``max_term = inf``): ±inf is written as ``±1e999``, a valid JSON number
that every JSON reader (Python, JavaScript, so Foxglove) reads back as ±inf
and that validates as a schema ``number``. NaN has no such spelling; it is
written as the string ``"NaN"`` — still strict JSON and still exact, but
the one value that departs from its field's schema.

Why the schemas look the way they do: Foxglove builds its message
definitions from the schema and rejects ``anyOf``, type lists and ``null``.
So every property has one ``type``; an optional field that is ``None`` is
left out of the object (and out of ``required``) instead of written as
``null``; enums are strings with an ``enum`` list; fixed-length tuples are
arrays with ``minItems`` = ``maxItems``.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import json
import math
import types
import typing
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")
Encoder = Callable[[Any], Any]
Decoder = Callable[[Any], Any]

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_COMPACT_JSON = json.JSONEncoder(separators=(",", ":"), allow_nan=False)


class CodecError(TypeError):
    """A type the codec cannot represent, or JSON that does not fit the type asked for."""


def schema_name(cls: type) -> str:
    """The name a type's schema carries in the log: where the type is defined, so it is unique."""
    return f"{cls.__module__}.{cls.__qualname__}"


def _optional_inner(hint: Any) -> Any | None:
    """X for ``X | None``; None when ``hint`` is not an optional."""
    origin = typing.get_origin(hint)
    if origin is typing.Union or origin is types.UnionType:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(hint)) == 2:
            return args[0]
        raise CodecError(f"only 'X | None' unions can be logged, not {hint!r}")
    return None


@functools.cache
def _field_hints(cls: type) -> tuple[tuple[str, Any, bool], ...]:
    """(name, type hint, has a default) of each field, resolved once per class."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        has_default = (
            f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        )
        out.append((f.name, hints[f.name], has_default))
    return tuple(out)


def _decode_float(data: Any) -> float:
    if isinstance(data, str):
        if data != "NaN":
            raise CodecError(f"expected a number, got {data!r}")
        return math.nan
    if isinstance(data, bool) or not isinstance(data, int | float):
        raise CodecError(f"expected a number, got {data!r}")
    return float(data)


def _decode_int(data: Any) -> int:
    if isinstance(data, bool) or not isinstance(data, int):
        raise CodecError(f"expected an integer, got {data!r}")
    return data


def _decode_bool(data: Any) -> bool:
    if not isinstance(data, bool):
        raise CodecError(f"expected true or false, got {data!r}")
    return data


def _decode_str(data: Any) -> str:
    if not isinstance(data, str):
        raise CodecError(f"expected a string, got {data!r}")
    return data


def _tuple_items(hint: Any) -> tuple[Any, int | None]:
    """(item type, fixed length or None) of a homogeneous tuple hint."""
    args = typing.get_args(hint)
    if len(args) == 2 and args[1] is Ellipsis:
        return args[0], None
    if not args or any(a != args[0] for a in args):
        raise CodecError(f"only homogeneous tuples can be logged, not {hint!r}")
    return args[0], len(args)


@functools.cache
def _encoder(hint: Any) -> Encoder:
    """A function turning a value of type ``hint`` into JSON-ready Python, built once per type."""
    if _optional_inner(hint) is not None:
        inner = _encoder(_optional_inner(hint))
        return lambda v: None if v is None else inner(v)
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return _dataclass_encoder(hint)
    if typing.get_origin(hint) is tuple:
        item = _encoder(_tuple_items(hint)[0])
        return lambda v: [item(x) for x in v]
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return lambda v: v.value
    if hint is bool:
        return bool
    if hint is int:
        return int
    if hint is float:
        return float
    if hint is str:
        return str
    raise CodecError(f"no JSON encoding for {hint!r}")


def _dataclass_encoder(cls: type) -> Encoder:
    fields = [(name, _encoder(hint)) for name, hint, _ in _field_hints(cls)]

    def encode_object(value: Any) -> dict[str, Any]:
        out = {}
        for name, encode_field in fields:
            item = getattr(value, name)
            if item is not None:  # optional fields are omitted, never null (Foxglove)
                out[name] = encode_field(item)
        return out

    return encode_object


@functools.cache
def _decoder(hint: Any) -> Decoder:
    """The inverse of ``_encoder``, checking types as it goes (a log is outside input)."""
    inner = _optional_inner(hint)
    if inner is not None:
        decode_inner = _decoder(inner)
        return lambda d: None if d is None else decode_inner(d)
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return _dataclass_decoder(hint)
    if typing.get_origin(hint) is tuple:
        item_hint, length = _tuple_items(hint)
        item = _decoder(item_hint)

        def decode_tuple(d: Any) -> tuple[Any, ...]:
            if not isinstance(d, list) or (length is not None and len(d) != length):
                raise CodecError(f"expected {hint!r} as a list, got {d!r}")
            return tuple(item(x) for x in d)

        return decode_tuple
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        members = {m.value: m for m in hint}

        def decode_enum(d: Any) -> enum.Enum:
            if isinstance(d, list | dict) or d not in members:
                raise CodecError(f"{d!r} is not a {hint.__name__} (one of {sorted(members)})")
            return members[d]

        return decode_enum
    simple: dict[Any, Decoder] = {
        bool: _decode_bool,
        int: _decode_int,
        float: _decode_float,
        str: _decode_str,
    }
    if hint in simple:
        return simple[hint]
    raise CodecError(f"no JSON decoding for {hint!r}")


def _dataclass_decoder(cls: type) -> Decoder:
    fields = [
        (name, _decoder(hint), _optional_inner(hint) is not None, has_default)
        for name, hint, has_default in _field_hints(cls)
    ]
    known = {name for name, *_ in fields}

    def decode_object(d: Any) -> Any:
        if not isinstance(d, dict):
            raise CodecError(f"expected a {cls.__name__} object, got {d!r}")
        unknown = set(d) - known
        if unknown:
            raise CodecError(f"{cls.__name__} has no field(s) {sorted(unknown)}")
        kwargs = {}
        for name, decode_field, optional, has_default in fields:
            if name in d:
                kwargs[name] = decode_field(d[name])
            elif optional:
                kwargs[name] = None
            elif not has_default:
                raise CodecError(f"{cls.__name__} is missing field {name!r}")
        return cls(**kwargs)

    return decode_object


def to_jsonable(value: Any) -> Any:
    """A dataclass instance as plain Python (dicts, lists, numbers, strings) for ``json``."""
    return _encoder(type(value))(value)


def _dumps_non_finite(data: Any) -> str:
    """The slow path, for the rare message holding ±inf or NaN (see the module docstring)."""
    if isinstance(data, float) and not math.isfinite(data):
        return '"NaN"' if math.isnan(data) else ("1e999" if data > 0 else "-1e999")
    if isinstance(data, dict):
        items = (f"{_COMPACT_JSON.encode(k)}:{_dumps_non_finite(v)}" for k, v in data.items())
        return "{" + ",".join(items) + "}"
    if isinstance(data, list):
        return "[" + ",".join(_dumps_non_finite(v) for v in data) + "]"
    return _COMPACT_JSON.encode(data)


def from_jsonable(cls: type[T], data: Any) -> T:
    """The inverse of ``to_jsonable``."""
    return typing.cast(T, _decoder(cls)(data))


def encode(value: Any) -> bytes:
    """One message as compact, strict JSON (UTF-8), the payload of an MCAP message."""
    data = to_jsonable(value)
    try:
        text = _COMPACT_JSON.encode(data)  # C speed; refuses non-finite floats
    except ValueError:
        text = _dumps_non_finite(data)
    return text.encode()


def decode(cls: type[T], payload: bytes) -> T:
    return from_jsonable(cls, json.loads(payload))


def _description(cls: type) -> str | None:
    """The docstring's first paragraph, unless it is the signature dataclass writes itself."""
    doc = (cls.__doc__ or "").strip()
    if not doc or doc.startswith(f"{cls.__name__}("):
        return None
    return " ".join(doc.split("\n\n")[0].split())


def _schema_of(hint: Any) -> dict[str, Any]:
    inner = _optional_inner(hint)
    if inner is not None:
        return _schema_of(inner)  # optionality is expressed by leaving it out of "required"
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        properties: dict[str, Any] = {}
        required = []
        for name, field_hint, _ in _field_hints(hint):
            properties[name] = _schema_of(field_hint)
            if _optional_inner(field_hint) is None:
                required.append(name)
        schema: dict[str, Any] = {"type": "object", "title": hint.__name__}
        description = _description(hint)
        if description:
            schema["description"] = description
        schema.update(properties=properties, required=required, additionalProperties=False)
        return schema
    if typing.get_origin(hint) is tuple:
        item, length = _tuple_items(hint)
        array: dict[str, Any] = {"type": "array", "items": _schema_of(item)}
        if length is not None:
            array.update(minItems=length, maxItems=length)
        return array
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        values = [m.value for m in hint]
        if not all(isinstance(v, str) for v in values):
            raise CodecError(f"only string-valued enums can be logged, not {hint!r}")
        return {"type": "string", "enum": values}
    simple = {bool: "boolean", int: "integer", float: "number", str: "string"}
    if hint in simple:
        return {"type": simple[hint]}
    raise CodecError(f"no JSON Schema for {hint!r}")


def json_schema(cls: type) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a dataclass type's encoding."""
    schema = _schema_of(cls)
    schema["title"] = schema_name(cls)
    return {"$schema": JSON_SCHEMA_DIALECT, **schema}
