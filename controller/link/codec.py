"""Wire format of the link: msgpack envelopes for commands and replies, packed telemetry rows.

Command  : {"id": int, "kind": CommandKind value, "args": {str: plain value}}
Reply    : {"id": int | None, "ok": bool, "reason": str, "data": {str: plain value}}
Estop    : {"reason": str}  (anything else on the estop socket still stops, see server.py)
Telemetry: [stream_id, first_seq, [row, row, ...]], each row a `TelemetrySample.to_row()` array;
           stream_id is drawn afresh by every LinkServer, so a restarted controller is recognised even
           when its sequence numbers happen to continue past the old ones.

"Plain" values are nil, bool, int, finite float, str, bytes, and lists and string-keyed maps of
them, at most `MAX_DEPTH` deep. NaN and infinity are refused wherever they appear, so a command can
never smuggle a non-finite set point past the controller's own checks.
"""

from __future__ import annotations

import math
import operator
from typing import Any

import msgpack

from controller.contract.errors import CommandRejected
from controller.contract.messages import CommandKind, Reply, TelemetrySample

MAX_DEPTH = 8
#: Largest command or estop message the server accepts (bigger ones drop the connection in ZeroMQ).
MAX_MESSAGE_BYTES = 1 << 20
_ENVELOPE_FIELDS = frozenset({"id", "kind", "args"})
_N_FIELDS = len(TelemetrySample.field_names())
_KINDS = {kind.value: kind for kind in CommandKind}
_packer_header = msgpack.Packer()
_FLOATS_ONLY = {float}


def check_plain(value: Any, where: str, depth: int = 0) -> None:
    """Raise CommandRejected naming `where` if `value` is not a plain, finite msgpack value."""
    if depth > MAX_DEPTH:
        raise CommandRejected(f"{where}: nested deeper than {MAX_DEPTH} levels", field=where)
    if value is None or isinstance(value, bool | str | bytes):
        return
    if isinstance(value, int):
        if not -(2**63) <= value < 2**64:
            raise CommandRejected(f"{where}: integer {value} outside the 64-bit range", field=where)
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise CommandRejected(f"{where}: non-finite value {value!r} refused", field=where)
        return
    if isinstance(value, list | tuple):
        # Fast path for a list of floats (a test's frequency response in a reply, checked on the
        # loop thread): C-level passes instead of a call and a field name per item (0.8 ms for
        # 4 x 200 points). A finite sum means finite items; an overflowing one takes the slow path.
        if value and set(map(type, value)) == _FLOATS_ONLY and math.isfinite(sum(value)):
            return
        for i, item in enumerate(value):
            check_plain(item, f"{where}[{i}]", depth + 1)
        return
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise CommandRejected(f"{where}: map key {key!r} is not a string", field=where)
            # Plain strings and finite floats inline: every reply carries the controller's status,
            # and naming each field before checking it cost most of the reply's encoding.
            kind = type(item)
            if kind is str or (kind is float and item - item == 0.0):
                continue
            check_plain(item, f"{where}.{key}", depth + 1)
        return
    raise CommandRejected(f"{where}: unsupported value of type {type(value).__name__}", field=where)


def _unpack(raw: bytes) -> Any:
    try:
        return msgpack.unpackb(raw, raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise CommandRejected(f"unreadable message ({len(raw)} bytes): {type(exc).__name__}") from exc


def encode_request(request_id: int, kind: CommandKind, args: dict[str, Any]) -> bytes:
    return bytes(msgpack.packb({"id": request_id, "kind": kind.value, "args": args}, use_bin_type=True))


def peek_request_id(raw: bytes) -> int | None:
    """The request id of a message, if it can be read at all (used to address error replies)."""
    try:
        message = msgpack.unpackb(raw, raw=False, strict_map_key=False)
    except Exception:
        return None
    if isinstance(message, dict):
        request_id = message.get("id")
        if isinstance(request_id, int) and not isinstance(request_id, bool):
            return request_id
    return None


def decode_request(raw: bytes) -> tuple[int, CommandKind, dict[str, Any]]:
    """Parse one command; CommandRejected with a reason for anything malformed."""
    message = _unpack(raw)
    if not isinstance(message, dict):
        raise CommandRejected(f"a command must be a map, not {type(message).__name__}")
    unknown = sorted(str(k) for k in message if k not in _ENVELOPE_FIELDS)
    if unknown:
        raise CommandRejected(f"unknown command field(s): {', '.join(unknown)}", field=unknown[0])
    request_id = message.get("id")
    if not isinstance(request_id, int) or isinstance(request_id, bool):
        raise CommandRejected("id: missing or not an integer", field="id")
    kind_value = message.get("kind")
    if not isinstance(kind_value, str):
        raise CommandRejected("kind: missing or not a string", field="kind")
    kind = _KINDS.get(kind_value)
    if kind is None:
        raise CommandRejected(
            f"kind: unknown command {kind_value[:40]!r} (known: {', '.join(sorted(_KINDS))})", field="kind"
        )
    args = message.get("args", {})
    if args is None:
        args = {}
    if not isinstance(args, dict):
        raise CommandRejected(f"args: must be a map, not {type(args).__name__}", field="args")
    check_plain(args, "args")
    return request_id, kind, args


def encode_reply(request_id: int | None, reply: Reply) -> bytes:
    """Pack a reply; a reply whose data cannot travel becomes a refusal saying so."""
    try:
        check_plain(reply.data, "data")
        return bytes(
            msgpack.packb(
                {"id": request_id, "ok": bool(reply.ok), "reason": str(reply.reason), "data": reply.data},
                use_bin_type=True,
            )
        )
    except (CommandRejected, TypeError, ValueError, OverflowError) as exc:
        reason = f"reply could not be encoded: {exc}"
        fallback: dict[str, Any] = {"id": request_id, "ok": False, "reason": reason, "data": {}}
        return bytes(msgpack.packb(fallback, use_bin_type=True))


def decode_reply(raw: bytes) -> tuple[int | None, Reply]:
    try:
        message = _unpack(raw)
    except CommandRejected as exc:
        return None, Reply.refuse(f"unreadable reply from the controller: {exc.reason}")
    if not isinstance(message, dict) or not isinstance(message.get("ok"), bool):
        return None, Reply.refuse("malformed reply from the controller")
    request_id = message.get("id")
    data = message.get("data")
    reason = message.get("reason")
    reply = Reply(
        message["ok"], reason if isinstance(reason, str) else "", data if isinstance(data, dict) else {}
    )
    return (request_id if isinstance(request_id, int) else None), reply


def encode_estop(reason: str) -> bytes:
    return bytes(msgpack.packb({"reason": reason}, use_bin_type=True))


def decode_estop_reason(raw: bytes) -> str:
    """The reason of an estop message; unreadable messages get a reason describing them."""
    try:
        message = msgpack.unpackb(raw, raw=False, strict_map_key=False)
    except Exception:
        return f"emergency stop (unreadable message of {len(raw)} bytes)"
    if isinstance(message, dict) and isinstance(message.get("reason"), str):
        return str(message["reason"])[:200] or "emergency stop"
    return f"emergency stop (malformed message of {len(raw)} bytes)"


#: The row of a sample, field by field: ~50 times faster than dataclasses.astuple (which deep-copies).
_row_of = operator.attrgetter(*TelemetrySample.field_names())


def pack_row(sample: TelemetrySample) -> bytes:
    """The sample's `to_row()` packed, without its cost (this runs in the tick)."""
    return bytes(msgpack.packb(_row_of(sample), use_bin_type=True))


def array_header(n: int) -> bytes:
    return bytes(_packer_header.pack_array_header(n))


def batch_message(stream_id: int, first_seq: int, packed_rows: list[bytes]) -> bytes:
    """[stream_id, first_seq, [rows...]] built by concatenating already packed rows (no re-packing)."""
    head = b"\x93" + bytes(msgpack.packb(stream_id)) + bytes(msgpack.packb(first_seq))
    return head + array_header(len(packed_rows)) + b"".join(packed_rows)


def _sample(row: Any) -> TelemetrySample:
    if not isinstance(row, list) or len(row) != _N_FIELDS or not isinstance(row[0], int):
        raise ValueError("telemetry row of the wrong shape")
    return TelemetrySample.from_row(row)


def decode_batch(raw: bytes) -> tuple[int, list[TelemetrySample]]:
    """(stream_id, samples) of one telemetry message; ValueError if it is malformed."""
    try:
        message = msgpack.unpackb(raw, raw=False)
    except Exception as exc:
        raise ValueError(f"unreadable telemetry message: {type(exc).__name__}") from exc
    if not (
        isinstance(message, list)
        and len(message) == 3
        and isinstance(message[0], int)
        and isinstance(message[2], list)
    ):
        raise ValueError("telemetry message of the wrong shape")
    return message[0], [_sample(row) for row in message[2]]


def decode_rows(packed: bytes) -> list[TelemetrySample]:
    """Samples from concatenated packed rows (the REPLAY reply)."""
    unpacker = msgpack.Unpacker(raw=False)
    unpacker.feed(packed)
    try:
        return [_sample(row) for row in unpacker]
    except Exception as exc:
        raise ValueError(f"unreadable replayed rows: {type(exc).__name__}") from exc
