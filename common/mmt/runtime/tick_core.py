"""A core of its own for the slave's tick thread; everything else of both nodes off it.

Why (issue 16, lockstep; measured on this 2-core VM, ``steel_plate``, 6 s, load ≈ 1): in
lockstep at zero delay the two nodes play ping-pong, so only one thread has work at any
moment. Yet the slave's tick ran at 242 µs (mean), against 171–180 µs when it never waits
(25 ms one way, pipelined). While the slave waited for the master's reply, the scheduler
ran the master, Zenoh's receive and transmit threads of both processes and the slave's own
on the slave's core; each evicted the tick's caches and branch history (the "sleep
inflation" that ``mmt doctor`` measures for a sleeping loop). With the slave's tick thread
alone on one core and every other thread of both nodes on the rest, the slave's tick is
192 µs, and the loop 0.49 ms a tick instead of 0.62 ms (2.0× real time instead of 1.6×).

How:

- **claim** (:func:`claim_core`, the slave, before its handshake): a core is claimed by
  holding an exclusive ``flock`` on ``cpu<N>.lock`` in :func:`claims_dir`. The kernel drops
  the lock when the process exits, even on SIGKILL, so a killed slave leaves no stale claim.
  The slave claims the highest allowed CPU that no other process holds, and only if at
  least one allowed CPU stays unclaimed for the rest. So with 2 CPUs only one slave pins:
  the second slave of two concurrent runs (a sweep with ``--jobs 2``) is left to the
  scheduler, because pinning it would leave the other threads no core.
- **pin** (:meth:`CoreClaim.pin_threads`, after the handshake, when Zenoh has started its
  link threads): the calling thread (the tick thread) goes on the claimed core. Every other
  thread of the process (Zenoh's runtime and link threads, the checkpoint writer, Rerun's)
  goes on the allowed CPUs no one has claimed. Threads they start later inherit that mask.
- **avoid** (:meth:`CoreWatch.start` of the master, after its handshake): all of its
  threads go on the allowed CPUs that no process has claimed. The slave claims before it
  answers the handshake, so its claim is visible by then.

- **watch** (:class:`CoreWatch`, both nodes, every ``WATCH_PERIOD_S`` of wall time in the
  tick loop): a pinned thread cannot leave its core when another program wants it. On this
  machine, with two other jobs running (load 3–4), the pinned 0 ms lockstep loop took
  1.3–1.7 ms a tick against 1.0–1.1 ms unpinned: the master's and Zenoh's threads queued
  behind the other jobs on the one core left to them while the slave's core sat idle. So
  each process reads how long its own threads waited runnable for a CPU in the last period
  (``/proc/self/task/*/schedstat``, the run-queue wait; our threads alone on a quiet
  machine hardly wait). Above ``UNPIN_WAIT`` of the period, the slave drops its claim and
  its pinning; after ``REPIN_PERIODS`` periods below ``REPIN_WAIT`` it claims again. The
  master follows the claim: it pins off a claimed core, and releases when no core is
  claimed. The slave does not watch under ``SCHED_FIFO`` (a realtime node where the OS
  grants it, :mod:`mmt.runtime.rt_tuning`): a real-time thread preempts every normal one,
  so other programs cannot take its core, and what its threads queue behind there is each
  other. Measured: a realtime session's slave released its core at load 2.6 with 12 %
  queued.

**Realtime: off unless ``MMT_TICK_CORE=1``.** Under ``SCHED_FIFO`` the pinned slave's tick
got faster: in ``paper_session`` at load 2.3–2.9 the median went from 336–344 to 216–243 µs
and the p99 from 559–641 to 366–560 µs. But its late ticks, the figure a person on the
device feels, grew under load. At load 4–5, in 3 interleaved pairs, they were 207, 159 and
99 against 100, 145 and 55 of 15 500 ticks unpinned. Once, in a clean-clone CI at load ≈ 9,
they reached 180, over the 1 % bound. The cause was not found: the slave's own core does
not let it escape a stall of that vCPU, and its Zenoh threads queue behind the master's
real-time threads on the other one.

Not done when fewer than 2 CPUs are allowed, when ``MMT_TICK_CORE=0``, where the OS has
no ``sched_setaffinity`` or ``flock``, or (realtime) when ``MMT_RT_TUNE=0``. Each case is a
one-line notice, never a failure. Lockstep behaviour does not change: a lockstep run is the
same computation whichever core runs it, and the telemetry digests hold. Claims are per
user (the directory is per uid).
"""

from __future__ import annotations

import os
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "REPIN_PERIODS",
    "REPIN_WAIT",
    "UNPIN_WAIT",
    "WATCH_PERIOD_S",
    "CoreClaim",
    "CoreWatch",
    "claim_core",
    "claims_dir",
    "enabled",
    "run_queue_wait_s",
    "wanted",
]

WATCH_PERIOD_S = 0.5  # how often a node looks at its threads' run-queue wait
UNPIN_WAIT = 0.15  # s queued per s of wall time (all threads of the process): unpin above
REPIN_WAIT = 0.05  # ... and pin again after REPIN_PERIODS periods below this
REPIN_PERIODS = 4

try:  # POSIX only
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]


def wanted(clock: str) -> bool:
    """Whether a node on ``clock`` uses the tick core: ``MMT_TICK_CORE=1`` in both clocks,
    ``0`` in neither, unset (or ``auto``) in lockstep only (module doc, "realtime")."""
    mode = os.environ.get("MMT_TICK_CORE", "auto").strip()
    if mode == "0":
        return False
    return mode == "1" or clock == "lockstep"


def enabled() -> bool:
    """False when ``MMT_TICK_CORE=0`` (or the OS lacks affinity or file locks)."""
    if os.environ.get("MMT_TICK_CORE", "1").strip() == "0":
        return False
    return fcntl is not None and hasattr(os, "sched_setaffinity")


def claims_dir() -> Path:
    """Where claims live: ``$MMT_CORE_CLAIMS`` or ``<tmp>/mmt-cores-<uid>``."""
    raw = os.environ.get("MMT_CORE_CLAIMS")
    if raw:
        return Path(raw)
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"mmt-cores-{uid}"


def _try_lock(path: Path) -> int | None:
    """An fd holding an exclusive lock on ``path``, or None when another process holds it."""
    assert fcntl is not None
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def claimed_by_others(cpus: list[int], root: Path, mine: int | None = None) -> set[int]:
    """The CPUs of ``cpus`` another process holds a claim on (``mine`` is skipped)."""
    taken: set[int] = set()
    for cpu in cpus:
        if cpu == mine:
            continue
        fd = _try_lock(root / f"cpu{cpu}.lock")
        if fd is None:
            taken.add(cpu)
        else:
            os.close(fd)  # closing drops the lock: only tested
    return taken


def _pin_all(tick_cpus: set[int], other_cpus: set[int]) -> int:
    """Pin this process's threads: the calling one to ``tick_cpus``, all others to
    ``other_cpus``; returns how many other threads were pinned. Without ``/proc`` (not
    Linux) only the calling thread is pinned (threads it starts later inherit its mask)."""
    me = threading.get_native_id()
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        os.sched_setaffinity(0, tick_cpus)
        return 0
    n = 0
    for tid in tids:
        try:
            os.sched_setaffinity(tid, tick_cpus if tid == me else other_cpus)
        except ProcessLookupError:  # the thread ended meanwhile
            continue
        n += tid != me
    return n


@dataclass
class CoreClaim:
    """A held claim on ``cpu`` (or none: ``cpu`` None and ``notice`` says why)."""

    cpu: int | None
    notice: str
    allowed: list[int] = field(default_factory=list)
    root: Path | None = None
    _fd: int | None = None

    def pin_threads(self) -> str:
        """Tick thread (the caller) on the claimed core, all other threads on the unclaimed
        allowed CPUs; the notice of what was done."""
        if self.cpu is None or self.root is None:
            return self.notice
        try:
            others = claimed_by_others(self.allowed, self.root, self.cpu)
            rest = set(self.allowed) - {self.cpu} - others
            if not rest:  # every other CPU claimed meanwhile: share the allowed ones
                rest = set(self.allowed) - {self.cpu}
            n = _pin_all({self.cpu}, rest)
        except OSError as err:
            self.release()
            return f"tick core: not pinned ({err.strerror})"
        cpus = ",".join(str(c) for c in sorted(rest))
        return f"tick core: tick thread on CPU {self.cpu}, its {n} other threads on CPU {cpus}"

    def adopt(self, other: CoreClaim) -> None:
        """Hold ``other``'s claim (a new one, after this one was released) as this one."""
        self.release()
        self.cpu, self.notice, self._fd = other.cpu, other.notice, other._fd
        other._fd, other.cpu = None, None

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        self.cpu = None


def claim_core(root: Path | None = None, allowed: list[int] | None = None) -> CoreClaim:
    """Claim a core for this process's tick thread (module doc, "claim")."""
    if not enabled():
        return CoreClaim(None, "tick core: not claimed (MMT_TICK_CORE=0 or not available here)")
    cpus = sorted(os.sched_getaffinity(0)) if allowed is None else sorted(allowed)
    if len(cpus) < 2:
        return CoreClaim(None, f"tick core: not claimed ({len(cpus)} CPU allowed)")
    root = claims_dir() if root is None else root
    try:
        root.mkdir(mode=0o700, parents=True, exist_ok=True)
        taken = claimed_by_others(cpus, root)
        for cpu in reversed(cpus):
            if cpu in taken:
                continue
            if len(cpus) - len(taken) - 1 < 1:
                break  # the last unclaimed CPU stays for everything else
            fd = _try_lock(root / f"cpu{cpu}.lock")
            if fd is None:  # claimed in between
                taken.add(cpu)
                continue
            return CoreClaim(cpu, f"tick core: CPU {cpu} claimed", cpus, root, fd)
    except OSError as err:
        return CoreClaim(None, f"tick core: not claimed ({root}: {err.strerror})")
    held = ",".join(str(c) for c in sorted(taken))
    return CoreClaim(None, f"tick core: not claimed (CPU {held} claimed by other runs)")


def run_queue_wait_s() -> float | None:
    """Seconds the threads of this process have waited runnable for a CPU, summed (Linux
    schedstat; None where it is not available). Threads that ended are not counted."""
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return None
    total = 0
    for t in tids:
        try:
            with open(f"/proc/self/task/{t}/schedstat", "rb") as f:
                total += int(f.read().split()[1])
        except (OSError, IndexError, ValueError):
            continue
    return total * 1e-9


class CoreWatch:
    """Keeps the pinning only while the process's threads do not queue for a CPU (module
    doc, "watch"). ``poll(now_s)`` once per tick (a comparison; the work once a period)
    returns a notice when the pinning changed, else None."""

    def __init__(
        self,
        role: str,
        claim: CoreClaim,
        *,
        period_s: float = WATCH_PERIOD_S,
        root: Path | None = None,
        allowed: list[int] | None = None,
        wait_s: object = run_queue_wait_s,
        watch_load: bool = True,
    ) -> None:
        self.role = role
        self.claim = claim
        self.period_s = period_s
        self._root = root
        self._allowed = allowed
        self._wait_s = wait_s  # (injected in tests)
        self._next = -1.0  # the first poll starts the first period
        self._last_wait: float | None = None
        self._quiet = 0
        self.unpinned = 0  # times the pinning was dropped for load
        self.repinned = 0
        self.active = enabled() and (role != "slave" or claim.cpu is not None)
        self.watch_load = watch_load  # False: the slave keeps its core whatever the load
        self._slave_gave_up = False  # the slave dropped its claim for load
        self._master_pinned = False

    def start(self) -> str:
        """Pin after the handshake (module doc, "pin" and "avoid"); the notice."""
        if self.role == "slave":
            return self.claim.pin_threads()
        if not enabled():
            return "tick core: left alone (MMT_TICK_CORE=0 or not available here)"
        try:
            note = self._master()
            self.repinned = 0  # counted from here on
            return note or "tick core: no core claimed, threads left to the scheduler"
        except OSError as err:
            self.active = False
            return f"tick core: left alone ({err.strerror})"

    def poll(self, now_s: float) -> str | None:
        if not self.active or now_s < self._next:
            return None
        self._next = now_s + self.period_s
        wait = self._wait_s()  # type: ignore[operator]
        last, self._last_wait = self._last_wait, wait
        if wait is None or last is None:
            return None
        frac = (wait - last) / self.period_s
        try:
            return self._slave(frac) if self.role == "slave" else self._master()
        except OSError as err:  # never a failure of the loop: stop watching
            self.active = False
            return f"tick core: no longer watched ({err.strerror})"

    def _slave(self, frac: float) -> str | None:
        if not self.watch_load:
            return None
        if not self._slave_gave_up:
            if frac <= UNPIN_WAIT:
                return None
            allowed = self.claim.allowed
            self.claim.release()
            _pin_all(set(allowed), set(allowed))
            self._slave_gave_up, self._quiet = True, 0
            self.unpinned += 1
            return f"tick core: released (threads queued {frac:.0%} of the time: machine busy)"
        self._quiet = self._quiet + 1 if frac < REPIN_WAIT else 0
        if self._quiet < REPIN_PERIODS:
            return None
        self._quiet = 0
        claim = claim_core(self._root, self._allowed or self.claim.allowed)
        if claim.cpu is None:
            return None
        self.claim.adopt(claim)  # the loop's claim again: it releases it at the end
        self._slave_gave_up = False
        self.repinned += 1
        return self.claim.pin_threads() + " (the machine is quiet again)"

    def _master(self) -> str | None:
        """Follow the claims: off a claimed core while there is one, else everywhere."""
        cpus = sorted(os.sched_getaffinity(0)) if self._allowed is None else self._allowed
        self._allowed = cpus
        root = claims_dir() if self._root is None else self._root
        taken = claimed_by_others(cpus, root) if root.is_dir() else set()
        rest = set(cpus) - taken
        want = bool(taken) and bool(rest)
        if want == self._master_pinned:
            return None
        self._master_pinned = want
        if want:
            _pin_all(rest, rest)
            free = ",".join(str(c) for c in sorted(rest))
            self.repinned += 1
            busy = ",".join(str(c) for c in sorted(taken))
            return f"tick core: threads on CPU {free}, off the claimed CPU {busy}"
        _pin_all(set(cpus), set(cpus))
        self.unpinned += 1
        return "tick core: no core claimed now, threads left to the scheduler"
