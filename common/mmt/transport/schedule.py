"""The link's two scheduling policies: when messages go out, when ``receive`` may return.

One policy object is chosen once per :class:`~mmt.transport.peer.Peer` (:func:`make_schedule`);
the Peer asks it instead of testing the clock mode.

- :class:`LockstepSchedule`: the outbound :class:`~mmt.transport.delay.DelayLine` runs in tick
  time (``t = tick · dt``); every message is sent at once, stamped with its due tick
  ``max(round(release_s/dt), tick + d_out)`` (``d_out ≥ causal_ticks``: the slave has 1, so
  the master sees the slave's estimate of k−1 at k). The receiver holds it until then:
  ``receive(k)`` waits for the peer's watermark ``≥ k − d_in`` (:meth:`need_watermark`) and
  returns exactly the messages due at ``≤ k``, ordered by (due tick, send tick, position):
  deterministic. Delays and silence are in simulated time.
- :class:`RealtimeSchedule`: the DelayLine runs in wall seconds since the handshake; each
  ``send`` releases what is due within half a tick (rounding to the nearest tick, so the
  1 kHz send granularity adds no bias) and publishes one frame; ``receive`` returns whatever
  has arrived. Delays are measured (arrival − creation wall time), silence in wall time.

**Batching** (lockstep only): a sender with minimum outbound delay ``d_out ≥ 2`` ticks
publishes one frame per ``B = min(d_out, batch_max_ticks)`` ticks (realtime, and ``d_out ≤ 1``,
which causality needs for the ping-pong: one frame per tick). A partial batch is published
(:meth:`LockstepSchedule.flush`) before ``receive`` waits for the peer, before it could exceed
the frame limits, and on close. Deadlock-free: a waiting side has published all its finished
ticks, and the peer only needs ticks ``≤ k − d_in`` with ``B ≤ d``. Batching changes only how
the same entry sequence is cut into frames, so what ``receive`` returns is bit-identical with
batching on or off (tests/test_link.py).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Literal, Protocol

from mmt.core.errors import ConfigError
from mmt.transport.delay import DelayLine
from mmt.transport.frame import MAX_FRAME_BYTES, MAX_FRAME_MSGS, FrameEntry
from mmt.transport.messages import Message, encode

__all__ = [
    "ClockMode",
    "LockstepSchedule",
    "Publish",
    "RealtimeSchedule",
    "Schedule",
    "make_schedule",
]

ClockMode = Literal["lockstep", "realtime"]

# flush a batch early before it could exceed the receiver's frame limits
_BATCH_FLUSH_MSGS = MAX_FRAME_MSGS // 2
_BATCH_FLUSH_BYTES = MAX_FRAME_BYTES // 2

# the outbound DelayLine's items: (created wall s, send tick, encoded message)
OutItem = tuple[float, int, bytes]
# publish(watermark, ticks covered, entries, send ticks) puts one frame on the wire
Publish = Callable[[int, int, Sequence[FrameEntry], Sequence[int]], None]


class Schedule(Protocol):
    """What a :class:`~mmt.transport.peer.Peer` asks its scheduling policy."""

    clock: ClockMode
    batch_ticks: int  # ticks per published frame
    rejoin_allowed: bool  # may a restarted peer (new nonce) join mid-run?

    def send(self, tick: int, msgs: Sequence[Message], created: float, now_s: float | None) -> None:
        """Push ``msgs`` sent at ``tick`` into the outbound line and publish what is due."""
        ...

    def flush(self) -> None:
        """Publish what is pending now."""
        ...

    def close(self) -> None:
        """Publish nothing from now on."""
        ...

    def need_watermark(self, tick: int, d_in: int) -> int | None:
        """The peer watermark ``receive(tick)`` must wait for (None: do not wait)."""
        ...

    def due_limit(self, tick: int) -> float:
        """``receive(tick)`` delivers held messages due at ≤ this."""
        ...

    def delay_ms(self, due: int, sent_tick: int, recv_wall_s: float, created_s: float) -> float:
        """The one-way delay recorded for one delivered message (ms)."""
        ...

    def silence_s(
        self, tick: int, last_heard_tick: int | None, last_heard_mono_s: float | None
    ) -> float:
        """Seconds since the last delivered message (inf if never)."""
        ...


class LockstepSchedule:
    """Tick-time delays, due-tick stamping, watermark gate, batching (see the module doc)."""

    clock: ClockMode = "lockstep"
    rejoin_allowed = False  # the watermark sequence cannot restart mid-run

    def __init__(
        self,
        line: DelayLine[OutItem],
        dt_s: float,
        d_out: int,
        batch_max_ticks: int,
        publish: Publish,
    ) -> None:
        self._line = line
        self.dt_s = dt_s
        self._ms_per_tick = dt_s * 1e3
        self.d_out = d_out
        self.batch_ticks = min(d_out, batch_max_ticks) if d_out >= 2 else 1
        self._publish = publish
        self._delay_only = line.config.delay_only  # (a property: evaluated once)
        self._closed = False
        self.pub_wm = -1  # watermark of the last published frame
        self._pend_wm = -1  # last tick passed to send()
        self._pend: list[FrameEntry] = []
        self._pend_ticks: list[int] = []
        self._pend_bytes = 0

    def send(self, tick: int, msgs: Sequence[Message], created: float, now_s: float | None) -> None:
        dt = self.dt_s
        t = tick * dt
        d_out = self.d_out
        line = self._line
        new: list[FrameEntry]
        if self._delay_only:  # every message is due d_out ticks later
            due = tick + d_out
            new = [(due, created, encode(m)) for m in msgs]
            line.stats.sent += len(new)
        else:
            for m in msgs:
                line.push((created, tick, encode(m)), t)
            new = [
                (max(round(release_s / dt), sent_tick + d_out), c, data)
                for release_s, (c, sent_tick, data) in line.pop_all()
            ]
        if new:
            nbytes = sum([len(e[2]) for e in new])
            if self._pend and (
                len(self._pend) + len(new) > _BATCH_FLUSH_MSGS
                or self._pend_bytes + nbytes > _BATCH_FLUSH_BYTES
            ):
                self.flush()
            self._pend.extend(new)
            self._pend_ticks += [tick] * len(new)
            self._pend_bytes += nbytes
        if tick > self._pend_wm:
            self._pend_wm = tick
        if self._pend_wm - self.pub_wm >= self.batch_ticks:
            self.flush()

    def flush(self) -> None:
        span = self._pend_wm - self.pub_wm
        if span <= 0 or self._closed:
            return
        body, ticks = self._pend, self._pend_ticks
        self._pend, self._pend_ticks, self._pend_bytes = [], [], 0
        self.pub_wm = self._pend_wm
        # one-tick frame: every entry was sent at the watermark
        self._publish(self._pend_wm, span, body, ticks if span > 1 else ())

    def close(self) -> None:
        self._closed = True

    def need_watermark(self, tick: int, d_in: int) -> int | None:
        return tick - d_in

    def due_limit(self, tick: int) -> float:
        return tick

    def delay_ms(self, due: int, sent_tick: int, recv_wall_s: float, created_s: float) -> float:
        return (due - sent_tick) * self._ms_per_tick  # simulated: deterministic

    def silence_s(
        self, tick: int, last_heard_tick: int | None, last_heard_mono_s: float | None
    ) -> float:
        if last_heard_tick is None:
            return math.inf
        return (tick - last_heard_tick) * self.dt_s


class RealtimeSchedule:
    """Wall-time delays, one frame per send, no gate (see the module doc)."""

    clock: ClockMode = "realtime"
    batch_ticks = 1
    rejoin_allowed = True

    def __init__(
        self,
        line: DelayLine[OutItem],
        dt_s: float,
        publish: Publish,
        now_s: Callable[[], float],
    ) -> None:
        self._line = line
        self.dt_s = dt_s
        self._publish = publish
        self._now_s = now_s
        self.pub_wm = -1

    def send(self, tick: int, msgs: Sequence[Message], created: float, now_s: float | None) -> None:
        line = self._line
        t = self._now_s() if now_s is None else now_s
        for m in msgs:
            line.push((created, tick, encode(m)), t)
        body = [(tick, c, data) for c, _st, data in line.pop_due(t + 0.5 * self.dt_s)]
        span = max(1, tick - self.pub_wm)
        self.pub_wm = tick
        self._publish(tick, span, body, ())

    def flush(self) -> None:
        """Nothing is ever pending: every send publishes."""

    def close(self) -> None:
        """Nothing is ever pending."""

    def need_watermark(self, tick: int, d_in: int) -> int | None:
        return None

    def due_limit(self, tick: int) -> float:
        # the sender already released them in wall time; its ticks are not ours
        return math.inf

    def delay_ms(self, due: int, sent_tick: int, recv_wall_s: float, created_s: float) -> float:
        return (recv_wall_s - created_s) * 1e3  # measured (same host or synchronised clocks)

    def silence_s(
        self, tick: int, last_heard_tick: int | None, last_heard_mono_s: float | None
    ) -> float:
        if last_heard_mono_s is None:
            return math.inf
        return time.monotonic() - last_heard_mono_s


def make_schedule(
    clock: str,
    line: DelayLine[OutItem],
    *,
    dt_s: float,
    d_out: int,
    batch_max_ticks: int,
    publish: Publish,
    now_s: Callable[[], float],
) -> Schedule:
    """The policy for ``clock`` (raises ConfigError for anything but lockstep / realtime)."""
    if clock == "lockstep":
        return LockstepSchedule(line, dt_s, d_out, batch_max_ticks, publish)
    if clock == "realtime":
        return RealtimeSchedule(line, dt_s, publish, now_s)
    raise ConfigError(f"clock: must be lockstep or realtime, got {clock!r}")
