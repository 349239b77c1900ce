"""The link's frame codec: one publication of one side, as msgpack bytes (pure, no I/O).

**Frame** ``["F", LINK_VERSION, nonce, watermark, ticks, sent_wall_s, [[due_tick,
created_wall_s, message_bytes], ...], sent_ticks]``: covers the sender's ticks
``watermark − ticks + 1 .. watermark``; ``watermark`` is the tick the sender has finished.
``sent_ticks`` gives each message's send tick (empty when ``ticks == 1``: all at the
watermark). ``nonce`` is the random 63-bit id of the sending process: the receiver drops
frames of any other nonce (stale runs, rogue publishers). Injected loss removes messages,
never the frame (empty frames are published). Messages stay encoded bytes here; they are
decoded by :func:`mmt.transport.messages.decode` in the receiving node's thread.

Decoding is strict (:func:`parse_frame`): every field's type and range is checked and the
envelope is bounded by ``MAX_FRAME_BYTES`` / ``MAX_FRAME_MSGS``, so a malformed or hostile
frame raises :class:`~mmt.core.errors.MessageError` and never reaches the node.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import msgpack

from mmt.core.errors import MessageError
from mmt.transport.messages import unpack_strict

__all__ = [
    "LINK_VERSION",
    "MAX_FRAME_BYTES",
    "MAX_FRAME_MSGS",
    "Frame",
    "FrameEntry",
    "decode_frame",
    "encode_frame",
    "is_int",
    "is_time",
    "pack_frame",
    "parse_frame",
]

LINK_VERSION = 2
MAX_FRAME_BYTES = 1 << 20
MAX_FRAME_MSGS = 4096

# one message entry of a frame: (due tick, creation wall time s, encoded message)
FrameEntry = tuple[int, float, bytes]

#: ``msgpack.packb(obj, use_bin_type=True)`` without a Packer per call (as
#: :func:`mmt.transport.messages.encode`)
_PACK = msgpack.Packer(use_bin_type=True).pack


@dataclasses.dataclass(frozen=True)
class Frame:
    """One publication covering the sender's ticks ``watermark − ticks + 1 .. watermark``.

    ``msgs`` = [(due_tick, created_wall_s, message_bytes)]; ``sent_ticks``: the tick each
    message was sent at (empty: all at ``watermark``, the one-tick frame); ``ticks``: how many
    sender ticks the frame covers (1 unless batched).
    """

    nonce: int
    watermark: int
    sent_wall_s: float
    msgs: tuple[FrameEntry, ...]
    sent_ticks: tuple[int, ...] = ()
    ticks: int = 1


def pack_frame(
    nonce: int,
    watermark: int,
    ticks: int,
    sent_wall_s: float,
    body: Sequence[FrameEntry],
    sent_ticks: Sequence[int],
) -> bytes:
    """The wire form (msgpack packs tuples as arrays: no per-entry list copies)."""
    data: bytes = _PACK(["F", LINK_VERSION, nonce, watermark, ticks, sent_wall_s, body, sent_ticks])
    return data


def encode_frame(frame: Frame) -> bytes:
    """Serialize a frame (msgpack)."""
    return pack_frame(
        frame.nonce, frame.watermark, frame.ticks, frame.sent_wall_s, frame.msgs, frame.sent_ticks
    )


def is_int(v: Any, lo: int, hi: int) -> bool:
    """``v`` is an int (not a bool) in ``[lo, hi)``."""
    return type(v) is int and lo <= v < hi


def is_time(v: Any) -> bool:
    """``v`` is a finite float wall time in seconds since the epoch, in ``[0, 1e11)``."""
    return type(v) is float and math.isfinite(v) and 0.0 <= v < 1e11


FrameParts = tuple[int, int, int, float, list[Any], list[Any]]


def parse_frame(data: bytes) -> FrameParts:
    """Strictly validated (nonce, watermark, ticks, sent_wall_s, body, sent_ticks); body entries
    are ``[due, created, message_bytes]`` lists. Raises MessageError."""
    obj = unpack_strict(data, MAX_FRAME_BYTES)
    if type(obj) is not list or len(obj) != 8 or obj[0] != "F":
        raise MessageError("frame: bad envelope")
    _, ver, nonce, wm, span, sent, body, ticks = obj
    if type(ver) is not int or ver != LINK_VERSION:
        raise MessageError("frame: link version mismatch")
    if (
        not is_int(nonce, 0, 2**63)
        or not is_int(wm, -1, 2**53)
        or not is_int(span, 1, 2**31)
        or not is_time(sent)
    ):
        raise MessageError("frame: bad header")
    if type(body) is not list or len(body) > MAX_FRAME_MSGS:
        raise MessageError("frame: bad message list")
    if type(ticks) is not list or (ticks and len(ticks) != len(body)):
        raise MessageError("frame: bad send ticks")
    for e in body:
        if (
            type(e) is not list
            or len(e) != 3
            or not is_int(e[0], 0, 2**53)
            or not is_time(e[1])
            or type(e[2]) is not bytes
        ):
            raise MessageError("frame: bad message entry")
    for t in ticks:
        if not is_int(t, 0, 2**53):
            raise MessageError("frame: bad send ticks")
    return nonce, wm, span, sent, body, ticks


def decode_frame(data: bytes) -> Frame:
    """Decode a frame strictly (envelope only; messages stay bytes). Raises MessageError."""
    nonce, wm, span, sent, body, ticks = parse_frame(data)
    msgs = tuple((e[0], e[1], e[2]) for e in body)
    return Frame(nonce, wm, sent, msgs, tuple(ticks), span)
