"""Clocks: realtime pacing without drift (compared with a bare loop), lockstep time."""

from __future__ import annotations

import time

from mmt.runtime.clock import LockstepClock, RealtimeClock, measure_bare_loop


def test_lockstep_clock() -> None:
    c = LockstepClock(0.001)
    assert c.tick == 0 and c.now_s() == 0.0
    for _ in range(1500):
        c.advance()
    assert c.tick == 1500 and abs(c.now_s() - 1.5) < 1e-12


def test_realtime_rate_and_no_drift() -> None:
    c = RealtimeClock(0.001)
    c.start()
    t0 = time.monotonic()
    for k in range(1000):
        assert c.wait() == k
        if k == 300:
            time.sleep(0.05)  # an overrun: the schedule catches up, no drift
    elapsed = time.monotonic() - t0
    st = c.stats()
    assert st.ticks == 1000
    assert 0.998 <= elapsed <= 1.06  # tick 999 is due at 0.999 s; small scheduler slack
    assert st.late_ticks >= 40  # the 50 ms overrun made the next ~49 ticks late
    assert st.max_late_s >= 0.045


def test_bare_loop_reference() -> None:
    st = measure_bare_loop(0.5)
    assert st.ticks == 500
    assert 900 <= st.mean_rate_hz <= 1010
