"""``csa.Tick``: the per-tick protobuf message, encoded and decoded with numpy.

Every field of ``csa.Tick`` is written explicitly, with fixed-size wire types (double,
fixed32, sfixed32, one-byte bools and enums, packed doubles of a fixed count), so every
message of a run has the same length and layout. A block of ticks is then encoded as one
numpy structured array (``encode_block``) and decoded the same way (``decode_block``).
The bytes are ordinary protobuf: any protobuf decoder (Foxglove, ``mcap-protobuf-support``)
reads them with the schema written into the MCAP (``FILE_DESCRIPTOR_SET``), and
``decode_generic`` reads messages from other writers (any field order, omitted
defaults, unpacked repeated fields).

No protobuf package is needed: the schema is encoded by hand below.
"""

from __future__ import annotations

import struct

import numpy as np

from .schema import FLAG_FIELD_NUMBERS, FLAG_NAMES, MODES, NUMERIC_FIELDS

SCHEMA_NAME = "csa.Tick"

# protobuf wire types
_VARINT, _I64, _LEN, _I32 = 0, 1, 2, 5


def varint(value: int) -> bytes:
    """Protobuf base-128 varint of a non-negative int (also /tf's, mcap_write)."""
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _tag(number: int, wire: int) -> bytes:
    return varint((number << 3) | wire)


def _wire_of(kind: str, shape: tuple[int, ...]) -> int:
    if shape:
        return _LEN
    return {"f8": _I64, "i4": _I32, "u4": _I32, "b1": _VARINT, "mode": _VARINT}[kind]


# (name, number, kind, count) of every message field, flags' bools last.
_FIELDS: list[tuple[str, int, str, int]] = [
    (f.name, f.number, f.kind, f.shape[0] if f.shape else 0) for f in NUMERIC_FIELDS
] + [(name, FLAG_FIELD_NUMBERS[name], "b1", 0) for name in FLAG_NAMES]


def _layout(fields) -> tuple[np.dtype, bytes, list[tuple[str, str]]]:
    """Structured dtype of one message of ``fields`` (entries of ``_FIELDS``), its tag
    template and (name, value field) pairs."""
    names, formats, template = [], [], bytearray()
    values = []
    for name, number, kind, count in fields:
        head = _tag(number, _LEN if count else _wire_of(kind, ()))
        if count:
            head += varint(8 * count)
        names.append(f"_h_{name}")
        formats.append(("u1", (len(head),)))
        template += head
        vfmt = {"f8": "<f8", "i4": "<i4", "u4": "<u4", "b1": "u1", "mode": "u1"}[kind]
        names.append(name)
        formats.append((vfmt, (count,)) if count else vfmt)
        size = np.dtype(vfmt).itemsize * max(count, 1)
        template += b"\x00" * size
        values.append((name, kind))
    dtype = np.dtype({"names": names, "formats": formats})
    assert dtype.itemsize == len(template)
    return dtype, bytes(template), values


def _decoding(added: tuple[str, ...] = ()):
    """The fixed layout of every field but ``added`` (this writer's with none; an earlier
    csa.log/1 writer's, before the fields ``added`` were): (dtype, message size, byte
    mask of its tag and length bytes, its template bytes, (name, kind) of its values,
    the count of each field it lacks)."""
    fields = [f for f in _FIELDS if f[0] not in added]
    dtype, template, values = _layout(fields)
    mask = np.zeros(dtype.itemsize, dtype=bool)
    for name, *_rest in fields:
        off = dtype.fields[f"_h_{name}"][1]
        mask[off : off + dtype.fields[f"_h_{name}"][0].itemsize] = True
    missing = {f[0]: f[3] for f in _FIELDS if f[0] in added}
    return dtype, dtype.itemsize, mask, np.frombuffer(template, dtype=np.uint8), values, missing


#: The fixed layouts decode_block reads: this writer's, then those of earlier csa.log/1
#: writers (before a field was added), decoded as fast, the fields they lack as NaN
#: (one numpy view of the block, not decode_generic's message-by-message walk).
_DECODINGS = [_decoding(), _decoding(("tau",))]
TICK_DTYPE, MESSAGE_SIZE, _MASK, _TEMPLATE_ARR, _VALUES, _ = _DECODINGS[0]
_TEMPLATE = _TEMPLATE_ARR.tobytes()
#: Message sizes of the fixed layouts decode_block reads (this writer's first).
LAYOUT_SIZES = tuple(d[1] for d in _DECODINGS)


def encode_block(columns: dict[str, np.ndarray]) -> bytes:
    """Encode n ticks into n back-to-back ``csa.Tick`` messages of MESSAGE_SIZE bytes.

    columns : numeric per-tick columns (``mode`` already 0/1), each of length n
    """
    n = len(columns["t"])
    arr = np.frombuffer(bytearray(_TEMPLATE * n), dtype=TICK_DTYPE)  # tags in place
    for name, _kind in _VALUES:
        if name in FLAG_FIELD_NUMBERS:
            continue
        arr[name] = columns[name]
    flags = np.asarray(columns["flags"], dtype=np.uint32)
    for i, name in enumerate(FLAG_NAMES):
        arr[name] = (flags >> i) & 1
    return arr.tobytes()


def decode_block(data: bytes) -> dict[str, np.ndarray] | None:
    """Decode back-to-back fixed-layout messages, of this writer or an earlier one (the
    fields it lacked: NaN); None if the bytes are neither."""
    for dtype, size, mask, template, values, missing in _DECODINGS:
        if len(data) % size:
            continue
        raw = np.frombuffer(data, dtype=np.uint8).reshape(-1, size)
        if not np.array_equal(raw[:, mask], np.broadcast_to(template[mask], raw[:, mask].shape)):
            continue
        out = _columns_from(np.frombuffer(data, dtype=dtype), values)
        n = len(raw)
        for name, count in missing.items():
            out[name] = np.full((n, count) if count else n, np.nan)
        return {name: out[name] for name, *_ in _FIELDS}  # in the current field order
    return None


def _columns_from(arr, values=None) -> dict[str, np.ndarray]:
    out = {}
    for name, kind in _VALUES if values is None else values:
        col = np.array(arr[name])
        if kind == "b1":
            col = col.astype(bool)
        elif kind == "i4":
            col = col.astype(np.int64)
        elif kind == "u4":
            col = col.astype(np.int64)
        elif kind == "mode":
            col = col.astype(np.int64)
        out[name] = col
    return out


def decode_generic(messages: list[bytes]) -> dict[str, np.ndarray]:
    """Decode ``csa.Tick`` messages written by any protobuf encoder (slow path).

    Omitted scalars take protobuf's default (0: proto3 encoders omit zeros); an omitted
    vector (an empty repeated field: no values, e.g. a field added to ``csa.Tick`` after
    the writer's version) reads as NaN. Repeated doubles may be packed or not; unknown
    fields are skipped.
    """
    by_number = {number: (name, kind, count) for name, number, kind, count in _FIELDS}
    arr = np.zeros(len(messages), dtype=TICK_DTYPE)
    for name, _number, _kind, count in _FIELDS:
        if count:
            arr[name] = np.nan
    for row, msg in enumerate(messages):
        pos, end = 0, len(msg)
        seen: dict[str, list[float]] = {}
        while pos < end:
            key, pos = _read_varint(msg, pos)
            number, wire = key >> 3, key & 7
            spec = by_number.get(number)
            if wire == _VARINT:
                value, pos = _read_varint(msg, pos)
            elif wire == _I64:
                value = struct.unpack_from("<d", msg, pos)[0] if spec else 0.0
                if spec and spec[1] != "f8":
                    value = struct.unpack_from("<q", msg, pos)[0]
                pos += 8
            elif wire == _I32:
                fmt = "<i" if spec and spec[1] == "i4" else "<I"
                value = struct.unpack_from(fmt, msg, pos)[0]
                pos += 4
            elif wire == _LEN:
                length, pos = _read_varint(msg, pos)
                value = msg[pos : pos + length]
                pos += length
            else:
                raise ValueError(f"unsupported protobuf wire type {wire}")
            if spec is None:
                continue
            name, kind, count = spec
            if count:
                vals = seen.setdefault(name, [])
                if wire == _LEN:
                    vals.extend(struct.unpack(f"<{len(value) // 8}d", value))
                else:
                    vals.append(value)
            else:
                arr[row][name] = value
        for name, vals in seen.items():
            count = by_number[[n for n, (nm, *_) in by_number.items() if nm == name][0]][2]
            if len(vals) != count:
                raise ValueError(f"field {name}: expected {count} values, got {len(vals)}")
            arr[row][name] = vals
    return _columns_from(arr)


def _read_varint(buf: bytes, pos: int) -> tuple[int, int]:
    result, shift = 0, 0
    while True:
        byte = buf[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7


# --- the schema, as a google.protobuf.FileDescriptorSet ------------------------------


def _len_field(number: int, payload: bytes) -> bytes:
    return _tag(number, _LEN) + varint(len(payload)) + payload


def _int_field(number: int, value: int) -> bytes:
    return _tag(number, _VARINT) + varint(value)


def _field_descriptor(name: str, number: int, kind: str, count: int) -> bytes:
    # FieldDescriptorProto: name=1, number=3, label=4, type=5, type_name=6, json_name=10
    ptype = {"f8": 1, "u4": 7, "b1": 8, "mode": 14, "i4": 15}[kind]  # double fixed32 bool
    out = _len_field(1, name.encode()) + _int_field(3, number)  # enum sfixed32
    out += _int_field(4, 3 if count else 1) + _int_field(5, ptype)
    if kind == "mode":
        out += _len_field(6, b".csa.Mode")
    parts = name.split("_")
    json_name = parts[0] + "".join(p.capitalize() for p in parts[1:])
    return out + _len_field(10, json_name.encode())


def _file_descriptor_set() -> bytes:
    message = _len_field(1, SCHEMA_NAME.split(".")[1].encode())
    for name, number, kind, count in _FIELDS:
        message += _len_field(2, _field_descriptor(name, number, kind, count))
    enum = _len_field(1, b"Mode")
    for i, mode in enumerate(MODES):
        enum += _len_field(2, _len_field(1, mode.upper().encode()) + _int_field(2, i))
    file = _len_field(1, b"csa/tick.proto") + _len_field(2, b"csa")
    file += _len_field(4, message) + _len_field(5, enum) + _len_field(12, b"proto3")
    return _len_field(1, file)


FILE_DESCRIPTOR_SET: bytes = _file_descriptor_set()
