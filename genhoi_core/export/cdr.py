"""CDR encoding (little-endian, the encapsulation ROS 2 and MCAP use) of ROS 2 messages given as dicts.

mcap_ros2's own encoder interprets the message definition anew for every field of every message:
a 120-frame session (483 messages, ~180 000 fields) takes it 0.8-1.2 s, a third of a cold
``genhoi generate``. :func:`compile_encoder` reads the definitions once and builds one small
function per field; arrays of primitives are packed with one ``struct`` call. The bytes are
the same as mcap_ros2's for the same dict (``tests/test_export.py`` compares them message by
message), including its treatment of missing fields: the field's default, else zero, ``""``,
an empty array or a nested message of defaults.

Layout rules (OMG CDR as rmw_fastrtps writes it): a 4-byte header ``00 01 00 00``; every
primitive aligned to its size, counted from the end of the header; strings as a uint32 length
(with the terminating NUL), the UTF-8 bytes and a NUL; unbounded and bounded arrays as a uint32
count then the elements; fixed-size arrays as the elements alone; nested messages inline.
"""

from __future__ import annotations

import functools
import operator
import re
import struct
from typing import Callable, NamedTuple

import numpy as np

from genhoi_core.errors import GenHOIError

_HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation kind, options 0
_FORMATS = {"bool": "?", "byte": "B", "char": "B", "int8": "b", "uint8": "B", "int16": "h", "uint16": "H",
            "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q", "float32": "f", "float64": "d"}
_FLOATS = ("float32", "float64")
_STRINGS = ("string", "wstring")
_FIELD_RE = re.compile(r"^(?P<type>[A-Za-z0-9_/]+)(?:<=\d+)?(?P<array>\[(?P<bound><=)?(?P<size>\d*)\])?$")

Writer = Callable[[bytearray, object], None]  # appends one field's value to the buffer


class CdrError(GenHOIError):
    """A message definition this encoder cannot read, or a value that does not fit its field."""


def _pad(buf: bytearray, size: int) -> None:
    misalign = (len(buf) - len(_HEADER)) % size
    if misalign:
        buf.extend(b"\0" * (size - misalign))


def _coerce(type_name: str, value, default):
    if value is None:
        value = default
    if type_name in _FLOATS:
        return 0.0 if value is None else float(value)
    if type_name == "bool":
        return bool(value)
    return 0 if value is None else int(value)


@functools.lru_cache(maxsize=1024)  # frame ids and namespaces repeat in every message
def _string_bytes(text: str) -> bytes:
    data = text.encode("utf-8")
    return struct.pack("<I", len(data) + 1) + data + b"\0"


def _string_writer(default) -> Writer:
    def write(buf: bytearray, value) -> None:
        _pad(buf, 4)
        buf.extend(_string_bytes(str(value) if value is not None else (default or "")))
    return write


def _primitive_writer(type_name: str, default) -> Writer:
    if type_name in _STRINGS:
        return _string_writer(default)
    fmt = struct.Struct("<" + _FORMATS[type_name])

    def write(buf: bytearray, value) -> None:
        _pad(buf, fmt.size)
        buf.extend(fmt.pack(_coerce(type_name, value, default)))
    return write


def _primitive_array_writer(type_name: str, fixed: int | None, bound: int | None) -> Writer:
    string = type_name in _STRINGS
    element = _primitive_writer(type_name, None)
    coerce = float if type_name in _FLOATS else (bool if type_name == "bool" else int)
    raw = type_name in ("uint8", "byte", "char")

    def write(buf: bytearray, values) -> None:
        values = bytes(values) if raw and isinstance(values, (bytes, bytearray)) else list(values or [])
        if fixed is not None:
            pad = b"\0" if isinstance(values, bytes) else [None]
            values = (values + pad * fixed)[:fixed]
        else:
            values = values[:bound] if bound is not None else values
            _pad(buf, 4)
            buf.extend(struct.pack("<I", len(values)))
        if not len(values):
            return
        if isinstance(values, bytes):
            buf.extend(values)
        elif string or any(v is None for v in values):  # strings; a fixed-size array padded with defaults
            for value in values:
                element(buf, value)
        else:
            _pad(buf, struct.calcsize(_FORMATS[type_name]))
            buf.extend(struct.pack(f"<{len(values)}{_FORMATS[type_name]}", *map(coerce, values)))
    return write


def _fast_getter(paths: list[tuple[str, ...]]) -> Callable[[dict], tuple]:
    """The values at nested dict ``paths``, in order, as a tuple (KeyError or TypeError if one is missing)."""
    groups: list[tuple[str, list[tuple[str, ...]]]] = []
    for path in paths:
        if groups and groups[-1][0] == path[0] and len(path) > 1:
            groups[-1][1].append(path[1:])
        else:
            groups.append((path[0], [path[1:]] if len(path) > 1 else []))
    if all(not rest for _, rest in groups):
        get = operator.itemgetter(*[key for key, _ in groups])
        return (lambda value: (get(value),)) if len(groups) == 1 else get
    parts = [(key, _fast_getter(rest) if rest else None) for key, rest in groups]

    def getter(value) -> tuple:
        out = ()
        for key, inner in parts:
            out += inner(value[key]) if inner is not None else (value[key],)
        return out
    return getter


def _lookup(value, path: tuple[str, ...]):
    for key in path:
        value = value.get(key) if isinstance(value, dict) else getattr(value, key, None)
        if value is None:
            return None
    return value


class _NumericRun:
    """Consecutive numeric fields (nested messages of numbers included) packed with one ``struct`` call.

    The padding between fields depends only on the start offset modulo 8, so the eight formats
    are built once.
    """

    def __init__(self, layout: list[tuple[tuple[str, ...], str, object]]):
        self.layout = layout
        self.formats = []
        for start in range(8):
            fmt, offset = "<", start
            for _, kind, _ in layout:
                size = struct.calcsize(_FORMATS[kind])
                pad = -offset % size
                fmt, offset = fmt + "x" * pad + _FORMATS[kind], offset + pad + size
            self.formats.append(struct.Struct(fmt))
        self.fast = _fast_getter([path for path, _, _ in layout])

    def values(self, value) -> tuple:
        try:  # every field present (the usual dict): C-level lookups
            return self.fast(value)
        except (KeyError, TypeError):
            return tuple(_coerce(kind, _lookup(value, path), default) for path, kind, default in self.layout)

    def __call__(self, buf: bytearray, value) -> None:
        fmt = self.formats[(len(buf) - len(_HEADER)) % 8]
        values = self.values(value)
        try:
            buf.extend(fmt.pack(*values))
        except struct.error:  # e.g. a float given for an int field
            buf.extend(fmt.pack(*(_coerce(kind, v, d) for v, (_, kind, d) in zip(values, self.layout))))

    def write_array(self, buf: bytearray, values: list) -> bool:
        """All of ``values`` in one call when the padding repeats from element to element; else False."""
        start = (len(buf) - len(_HEADER)) % 8
        first = self.formats[start]
        after = (start + first.size) % 8
        steady = self.formats[after]
        if (after + steady.size) % 8 != after:
            return False
        try:
            flat = [v for value in values for v in self.fast(value)]
            buf.extend(struct.pack(first.format + steady.format[1:] * (len(values) - 1), *flat))
        except (KeyError, TypeError, struct.error):
            return False
        return True


def _with_absent_cached(element: Writer) -> Writer:
    """``element``, with the bytes of an absent value (a message of defaults) cached per alignment.

    Those bytes depend only on where the message starts modulo 8; a Marker's unused texture and
    mesh file are then one copy instead of a walk through their fields.
    """
    absent: dict[int, bytes] = {}

    def write(buf: bytearray, value) -> None:
        if value is not None:
            return element(buf, value)
        start = (len(buf) - len(_HEADER)) % 8
        if start not in absent:
            scratch = bytearray(_HEADER) + bytearray(start)
            element(scratch, None)
            absent[start] = bytes(scratch[len(_HEADER) + start:])
        buf.extend(absent[start])
    return write


class Field(NamedTuple):
    """One field of a ``.msg`` definition."""

    name: str
    type: str  # a primitive ("float64", "string") or a message, always as ``pkg/Type``
    is_array: bool
    fixed: int | None  # the size of a fixed-size array
    bound: int | None  # the upper bound of a bounded array
    default: object  # a primitive scalar's default value, else None

    @property
    def primitive(self) -> bool:
        return self.type in _FORMATS or self.type in _STRINGS


def short_type_name(type_name: str) -> str:
    """``pkg/msg/Type`` -> ``pkg/Type`` (other names unchanged)."""
    parts = type_name.split("/")
    return f"{parts[0]}/{parts[2]}" if len(parts) == 3 and parts[1] == "msg" else type_name


def parse_fields(name: str, definitions: dict[str, str]) -> list[Field]:
    """The fields of message ``name`` (``pkg/Type``) in ``definitions``, constants skipped."""
    if name not in definitions:
        raise CdrError(f"no definition for message type {name}")
    package, fields = name.split("/")[0], []
    for line in definitions[name].splitlines():
        tokens = line.split("#")[0].split()
        if not tokens:
            continue
        if len(tokens) < 2:
            raise CdrError(f"{name}: cannot read the field line {line!r}")
        if "=" in tokens[1] or (len(tokens) > 2 and tokens[2].startswith("=")):
            continue  # a constant, not a field
        match = _FIELD_RE.match(tokens[0])
        if not match:
            raise CdrError(f"{name}: cannot read the field type {tokens[0]!r}")
        base, size = match["type"], int(match["size"]) if match["size"] else None
        primitive = base in _FORMATS or base in _STRINGS
        if not primitive and "/" not in base:
            base = f"{package}/{base}"
        is_array = match["array"] is not None
        text = tokens[2] if len(tokens) > 2 else None
        default = None
        if text is not None and primitive and not is_array:
            default = (text.strip("'\"") if base in _STRINGS else
                       text.lower() == "true" if base == "bool" else _coerce(base, text, None))
        fields.append(Field(tokens[1], base, is_array, size if is_array and not match["bound"] else None,
                            size if match["bound"] else None, default))
    return fields


class _Compiler:
    """Message writers built from the ``.msg`` texts, each once (nested ones compiled on first use)."""

    def __init__(self, definitions: dict[str, str]):
        self.definitions = definitions
        self.writers: dict[str, Writer] = {}
        self.layouts: dict[str, list | None] = {}

    def numeric_layout(self, name: str) -> list | None:
        """(path, type, default) of every field when ``name`` holds only numbers, else None."""
        if name not in self.layouts:
            self.layouts[name] = None  # a recursive definition is not numeric
            layout = []
            for field, base, is_array, _, _, default in parse_fields(name, self.definitions):
                inner = None if is_array else self._field_layout(field, base, default)
                if inner is None:
                    layout = None
                    break
                layout += inner
            self.layouts[name] = layout or None
        return self.layouts[name]

    def _field_layout(self, field: str, base: str, default) -> list | None:
        if base in _FORMATS:
            return [((field,), base, default)]
        if base in _STRINGS:
            return None
        inner = self.numeric_layout(base)
        return None if inner is None else [((field, *path), kind, d) for path, kind, d in inner]

    def message_writer(self, name: str) -> Writer:
        if name in self.writers:
            return self.writers[name]
        steps: list[tuple[str | None, Writer]] = []  # (field, writer of its value) or (None, writer of the message)

        def write(buf: bytearray, value) -> None:
            value = value or {}
            if isinstance(value, dict):
                for key, writer in steps:
                    writer(buf, value if key is None else value.get(key))
            else:
                for key, writer in steps:
                    writer(buf, value if key is None else getattr(value, key, None))

        self.writers[name] = write  # registered first: a nested field may refer back to it
        run: list = []
        for field, base, is_array, fixed, bound, default in parse_fields(name, self.definitions):
            inner = None if is_array else self._field_layout(field, base, default)
            if inner is not None:
                run += inner
                continue
            if run:
                steps.append((None, _NumericRun(run)))
                run = []
            steps.append((field, self._field_writer(base, is_array, fixed, bound, default)))
        if run:
            steps.append((None, _NumericRun(run)))
        if not steps:  # ROS 2 gives an empty message one uint8 member
            steps.append((None, lambda buf, _: buf.append(0)))
        return write

    def _field_writer(self, base: str, is_array: bool, fixed, bound, default) -> Writer:
        if base in _FORMATS or base in _STRINGS:
            return _primitive_array_writer(base, fixed, bound) if is_array else _primitive_writer(base, default)
        if base not in self.definitions:
            raise CdrError(f"no definition for message type {base}")
        element = self.message_writer(base)  # (registered before its fields are built: recursion is fine)
        if not is_array:
            return _with_absent_cached(element)
        layout = self.numeric_layout(base)
        run = _NumericRun(layout) if layout else None
        kinds = {kind for _, kind, _ in layout or ()}
        # One field type throughout (Point: 3 float64, ColorRGBA: 4 float32): no padding between
        # elements, so an (n, fields) array is the CDR payload itself.
        dtype = np.dtype("<" + _FORMATS[kinds.pop()]) if len(kinds) == 1 and fixed is None else None

        def write_many(buf: bytearray, values) -> None:
            array = isinstance(values, np.ndarray)
            if array and (dtype is None or values.ndim != 2 or values.shape[1] != len(layout)):
                raise CdrError(f"a {base}[] field takes a list of messages, or an (n, {len(layout or ())}) "
                               f"array when every field is one number type; got an array of shape {values.shape}")
            if not array:
                values = list(values or [])
            if fixed is not None:  # never an array: dtype is None for fixed-size fields
                values = (values + [{}] * fixed)[:fixed]
            else:
                values = values[:bound] if bound is not None else values
                _pad(buf, 4)
                buf.extend(struct.pack("<I", len(values)))
            if array:
                if len(values):
                    _pad(buf, dtype.itemsize)
                    buf.extend(np.ascontiguousarray(values, dtype).tobytes())
                return
            if run is not None and values and run.write_array(buf, values):
                return
            for value in values:
                element(buf, value)
        return write_many


def as_dict_lists(type_name: str, message, definitions: dict[str, str]):
    """``message`` with each ``(n, fields)`` array of messages as the list of dicts it stands for.

    What encoders that take dicts only (mcap_ros2's) need; this module's encoder takes either.
    """
    compiler = _Compiler(definitions)

    def row_dict(paths, row) -> dict:
        out: dict = {}
        for path, value in zip(paths, row):
            node = out
            for key in path[:-1]:
                node = node.setdefault(key, {})
            node[path[-1]] = float(value)
        return out

    def convert(name: str, value):
        if not isinstance(value, dict):
            return value
        out = dict(value)
        for f in parse_fields(name, definitions):
            item = value.get(f.name)
            if item is None or f.primitive:
                continue
            if not f.is_array:
                out[f.name] = convert(f.type, item)
            elif isinstance(item, np.ndarray):
                paths = [path for path, _, _ in compiler.numeric_layout(f.type) or ()]
                out[f.name] = [row_dict(paths, row) for row in item.tolist()]
            else:
                out[f.name] = [convert(f.type, x) for x in item]
        return out
    return convert(short_type_name(type_name), message)


def compile_encoder(type_name: str, definitions: dict[str, str]) -> Callable[[object], bytes]:
    """A function ``message dict -> CDR bytes`` for ``type_name`` (``pkg/Type`` or ``pkg/msg/Type``).

    ``definitions`` maps ``pkg/Type`` to the ``.msg`` text (fields and constants; ``#`` comments
    allowed); types inside a definition without a package are looked up in its own package.
    """
    writer = _Compiler(definitions).message_writer(short_type_name(type_name))

    def encode(message) -> bytes:
        buf = bytearray(_HEADER)
        writer(buf, message)
        return bytes(buf)
    return encode
