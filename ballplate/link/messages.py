"""Pack and unpack message payloads, driven by the protocol table (no per-message code).

A decoded message is a plain dict of field name -> int (arrays as lists); a
message with a repeated tail also has ``items``: a list of dicts.
"""

from __future__ import annotations

import struct

from ballplate.core.errors import ProtocolError
from ballplate.link.protocol_table import BY_ID, BY_NAME, FIELD_TYPES, Message


def _struct_format(fields) -> str:
    return "<" + "".join(FIELD_TYPES[f.type][2] * f.count for f in fields)


_FIXED = {m.id: struct.Struct(_struct_format(m.fields)) for m in BY_ID.values()}
_TAIL = {m.id: struct.Struct(_struct_format(m.tail)) for m in BY_ID.values() if m.tail}


def _flatten(fields, values: dict, what: str) -> list[int]:
    flat: list[int] = []
    for f in fields:
        if f.name not in values:
            raise ProtocolError(f"{what}: missing field '{f.name}'")
        v = values[f.name]
        if f.count == 1:
            flat.append(int(v))
        else:
            v = list(v)
            if len(v) != f.count:
                raise ProtocolError(f"{what}.{f.name}: expected {f.count} values, got {len(v)}")
            flat += [int(x) for x in v]
    return flat


def _unflatten(fields, flat) -> dict:
    out, i = {}, 0
    for f in fields:
        if f.count == 1:
            out[f.name] = flat[i]
        else:
            out[f.name] = list(flat[i:i + f.count])
        i += f.count
    return out


def pack(name: str, **values) -> tuple[int, bytes]:
    """(message id, payload) for the message ``name``; raises ProtocolError on bad fields."""
    m = BY_NAME.get(name)
    if m is None:
        raise ProtocolError(f"unknown message {name!r}")
    items = values.pop("items", [])
    try:
        payload = _FIXED[m.id].pack(*_flatten(m.fields, values, name))
        if m.tail:
            if len(items) > m.tail_max:
                raise ProtocolError(f"{name}: at most {m.tail_max} items, got {len(items)}")
            for it in items:
                payload += _TAIL[m.id].pack(*_flatten(m.tail, it, name))
    except struct.error as exc:
        raise ProtocolError(f"{name}: field out of range: {exc}") from None
    return m.id, payload


def unpack(msg_id: int, payload: bytes) -> tuple[Message, dict] | None:
    """(message, fields) or None when the id is unknown or the length does not fit."""
    m = BY_ID.get(msg_id)
    if m is None:
        return None
    fixed = _FIXED[msg_id]
    if m.tail:
        rest = len(payload) - fixed.size
        if rest < 0 or rest % m.tail_size or rest // m.tail_size > m.tail_max:
            return None
    elif len(payload) != fixed.size:
        return None
    values = _unflatten(m.fields, fixed.unpack_from(payload, 0))
    if m.tail:
        tail = _TAIL[msg_id]
        values["items"] = [_unflatten(m.tail, tail.unpack_from(payload, off))
                           for off in range(fixed.size, len(payload), tail.size)]
    return m, values
