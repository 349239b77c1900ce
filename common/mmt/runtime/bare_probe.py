"""A bare realtime loop run beside a node, in its own process, for the node's whole run.

Issue 16 compares a node's late ticks with "a bare loop measured in the same run": what
this machine's own stalls (the hypervisor, other work, the kernel) cost a loop that does
no work. Measured after the run, as the nodes did before, the bare loop saw another
stretch of time: this machine stalls for tens of milliseconds a few times a second, in
bursts that fall on both nodes' ticks at once, so a 4 s loop after a 15 s run (its count
scaled by 15 / 4) caught 0 of them in one run and 20 in the next. This probe is the
``cyclictest`` way: the same pacing (:class:`~mmt.runtime.clock.RealtimeClock`, the wait
the nodes use, no yield-poll), the node's realtime settings (inherited across the spawn,
applied again with :func:`~mmt.runtime.rt_tuning.tune_process`), at the same time as
the node's ticks. The node asks for the late ticks that fell in its tick loop's window
(monotonic clock, system-wide on Linux), scaled by the share of the window the probe
covered (its start-up, ≈ 0.1–0.3 s, is not).

One process per node, sleeping between ticks (a few % of a core); it exits when its
parent does (checked every tick), so a killed node leaves nothing behind. The node starts
it before its handshake and waits for its ``ready`` line (:meth:`BareProbe.wait_ready`)
before the handshake: the probe's own start-up (the interpreter, its imports, 40-130 ms
measured here) runs under the node's real-time policy, and while it overlapped the first
ticks the master's tick 2 started 11-22 ms late in every realtime run measured
(2026-12-15), 12-25 late ticks of its ≈ 70.

    python -m mmt.runtime.bare_probe ROLE DT_S      # "ready"; SIGTERM: the JSON, exit 0
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

from mmt.runtime.clock import RealtimeClock


@dataclass(frozen=True)
class ProbeWindow:
    """The probe's figures inside one window: late ticks, and the seconds it covered."""

    late_ticks: int
    covered_s: float

    def scaled_to(self, window_s: float) -> int | None:
        """Late ticks for the whole window (None if the probe covered none of it)."""
        if self.covered_s <= 0.0:
            return None
        return round(self.late_ticks * max(window_s, self.covered_s) / self.covered_s)


class BareProbe:
    """The node's handle on its probe process."""

    def __init__(self, role: str, dt_s: float) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "mmt.runtime.bare_probe", role, repr(dt_s)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            env=env,
        )

    def wait_ready(self, timeout_s: float) -> bool:
        """Wait until the probe's loop is about to start (its ``ready`` line), at most
        ``timeout_s``; False if it did not say so in time (or died)."""
        out = self._proc.stdout
        assert out is not None
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            if not select.select([out], [], [], left)[0]:
                return False
            line = out.readline()
            if not line:
                return False  # the probe exited
            if line.strip() == b"ready":
                return True
        return False

    def stop(self, t0_mono_s: float, t1_mono_s: float) -> ProbeWindow | None:
        """End the probe; its late ticks in [t0, t1] (None if it failed)."""
        try:
            self._proc.send_signal(signal.SIGTERM)
            out, _ = self._proc.communicate(timeout=5.0)
            data = json.loads(out.splitlines()[-1])  # after the ready line, if not read
        except (OSError, ValueError, subprocess.TimeoutExpired):
            self._proc.kill()
            self._proc.wait()
            return None
        start = max(t0_mono_s, float(data["t0"]))
        end = min(t1_mono_s, float(data["t1"]))
        late = sum(1 for t in data["late_at"] if t0_mono_s <= t <= t1_mono_s)
        return ProbeWindow(late, max(0.0, end - start))


def run_probe(dt_s: float) -> dict[str, object]:
    """Pace an empty loop until SIGTERM (or the parent is gone); the late ticks' times."""
    stop = False

    def on_term(_sig: int, _frm: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_term)
    parent = os.getppid()
    clock = RealtimeClock(dt_s)
    late_at: list[float] = []
    clock.start()
    t0 = time.monotonic()
    mono = time.monotonic
    while not stop:
        before = clock.late_ticks
        clock.wait()
        if clock.late_ticks != before:
            late_at.append(mono())
        if os.getppid() != parent:
            break
    return {"t0": t0, "t1": mono(), "late_at": late_at, "ticks": clock.tick + 1}


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    role, dt_s = args[0], float(args[1])
    from mmt.runtime.rt_tuning import tune_process

    tune_process(role)  # the node's settings (its SCHED_FIFO is inherited already)
    print("ready", flush=True)
    print(json.dumps(run_probe(dt_s)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
