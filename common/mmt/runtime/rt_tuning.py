"""Process settings for a realtime node loop: timer slack, priority, CPU affinity, the GC.

Each setting is tried where the OS allows it and reported as one line; a refusal is a notice,
never a failure. Reasons:

- **timer slack** (Linux ``prctl(PR_SET_TIMERSLACK)``): the kernel may delay a sleep's wake-up
  by the thread's slack (50 µs by default) to batch timers; at 1 kHz that is 5 % of a tick
  the clock would have to spin away. Unprivileged.
- **GIL switch interval** 0.5 ms (Python's default 5 ms): a thread waiting for the GIL (the
  telemetry writer, Zenoh's receive callback) is let in after at most this, and a waiting
  node thread gets it back as quickly, instead of losing up to five ticks.
- **priority**: first the real-time policy ``SCHED_FIFO`` at a low real-time priority
  (``RT_PRIORITY``, like ``cyclictest -p``): a node thread that wakes for its tick then
  preempts every normal process at once, so other programs' load no longer decides when a
  tick runs (under a niced, normal policy a waking node still queues behind ten runnable
  processes for tens of ms). Safe because a node sleeps between ticks, and the kernel's
  real-time throttling (``sched_rt_runtime_us``, 95 % by default) keeps a share of each core
  for everything else; refused when that throttling is off (a runaway real-time loop could
  then freeze the machine). Set before Zenoh starts its threads, which inherit it. Needs
  CAP_SYS_NICE (or ``RLIMIT_RTPRIO``); refused otherwise, and then ``setpriority`` nice −10
  is tried (the scheduler prefers the node's threads), also refused without the right.
- **CPU affinity**: only with at least 4 CPUs, each role on its own core (slave the last,
  master the one before). With fewer, pinning a whole process would stop the scheduler
  moving a node off a core that another process occupies, so it is left alone (reported);
  the slave's tick thread alone can get a core instead (:mod:`mmt.runtime.tick_core`: by
  default in lockstep only, where it was measured faster; in realtime with
  ``MMT_TICK_CORE=1``, where it measured more late ticks under load).
- **garbage collector** (:class:`IdleGC`): the objects of start-up (models, modules) are
  frozen out of the collector (``gc.freeze``), automatic collection is off during the loop,
  and the young generation is collected in a tick's slack (the clock's ``idle`` hook) once
  enough allocations piled up; a full collection runs only after the loop. A lockstep loop
  only freezes the start-up objects (:meth:`IdleGC.freeze_startup`): no slack to collect in.

- **CPU idle latency** (Linux PM QoS, ``/dev/cpu_dma_latency``, as ``cyclictest`` does by
  default): while the file is held open with a 0 µs request the idle CPUs only poll (the
  cpuidle ``POLL`` state) instead of halting. On the VMs measured here a halted vCPU is
  given back to the host, and the tick after a sleep ran 1.5–1.7× slower than back to back
  ("sleep inflation", ``mmt doctor``); with the request it is 1.1–1.2×. The polling is the
  idle loop's, so any runnable thread still gets the core at once; what it costs is host
  CPU (a laptop's battery), for the session only: the kernel drops the request when the
  process exits. Needs write access to the file (root); refused otherwise, with a notice.

- **wait** (:func:`wait_yield_s`, used by :class:`mmt.runtime.clock.RealtimeClock`): on the
  VMs measured here a Python tick runs much slower right after its thread slept (caches and
  TLB refilled after the vCPU halted or another thread ran; ``mmt doctor`` measures this
  "sleep inflation" on any machine). The heavy node (the slave) therefore stops sleeping
  ``YIELD_LEAD_S`` before its deadline and polls the clock with ``sched_yield`` until it: the
  thread stays on its core, and any runnable thread (Zenoh's, the other node's) still gets
  the core at once; a pure spin there starved those threads and was worse. Bounded (a
  fraction of each tick) because under ``SCHED_FIFO`` a yield only lets real-time threads in.
  The light master sleeps (its tick is short; polling both nodes measured no better).
  ``MMT_RT_YIELD_US=slave:400,master:0`` sets it per role (0: sleep only).

``MMT_RT_TUNE=0`` in the environment turns priority, affinity and the idle latency off;
``MMT_RT_TUNE=nice`` keeps the normal policy (nice only) (timer slack and the GC policy stay:
they cost the machine nothing).
"""

from __future__ import annotations

import ctypes
import gc
import math
import os
import struct
import sys

from mmt.core.errors import ConfigError

__all__ = [
    "CPU_LATENCY_US",
    "NICE_REALTIME",
    "PM_QOS_PATH",
    "RT_PRIORITY",
    "SWITCH_INTERVAL_S",
    "TIMER_SLACK_NS",
    "YIELD_LEAD_S",
    "IdleGC",
    "tune_process",
    "wait_notice",
    "wait_yield_s",
]

NICE_REALTIME = -10
RT_PRIORITY = 10  # SCHED_FIFO priority (1..99): above every normal process, below the kernel's
TIMER_SLACK_NS = 10_000
SWITCH_INTERVAL_S = 0.0005
_PR_SET_TIMERSLACK = 29
PM_QOS_PATH = "/dev/cpu_dma_latency"
CPU_LATENCY_US = 0  # the PM QoS request: idle CPUs poll, never halt
_pm_qos_fd: int | None = None  # held open for the life of the process (the request's lifetime)
# wait policy: the heavy node (the slave: MuJoCo, IK, estimator) yield-polls the last 0.4 ms
YIELD_LEAD_S = {"slave": 0.0004, "master": 0.0}


def _timer_slack(ns: int) -> str:
    if not sys.platform.startswith("linux"):
        return "timer slack: not available on this OS (sleeps may wake late)"
    try:
        # the process's own symbols (dlopen(NULL)): ``ctypes.util.find_library`` runs
        # ``ldconfig -p`` in a child process, 10 ms, under the real-time policy by then
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) != 0:
            return f"timer slack: refused ({os.strerror(ctypes.get_errno())})"
    except (OSError, AttributeError) as err:
        return f"timer slack: not set ({err})"
    return f"timer slack {ns / 1000:g} µs"


def _switch_interval(s: float) -> str:
    sys.setswitchinterval(s)
    return f"GIL switch interval {s * 1e3:g} ms"


def _cpu_latency(us: int, path: str = PM_QOS_PATH) -> str:
    """Hold a PM QoS CPU latency request of ``us`` µs for the rest of the process (module
    doc, "CPU idle latency"); the notice of what was done."""
    global _pm_qos_fd
    if _pm_qos_fd is not None:
        return f"CPU idle latency ≤ {us} µs (held)"
    if not sys.platform.startswith("linux"):
        return "CPU idle latency: not available on this OS (idle CPUs may halt)"
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError as err:
        return f"CPU idle latency: left alone ({path}: {err.strerror}; needs root)"
    try:
        os.write(fd, struct.pack("i", us))
    except OSError as err:
        os.close(fd)
        return f"CPU idle latency: refused ({path}: {err.strerror})"
    _pm_qos_fd = fd
    return f"CPU idle latency ≤ {us} µs (PM QoS: idle CPUs poll, they do not halt)"


def _priority(nice: int) -> str:
    if not hasattr(os, "setpriority"):
        return "priority: not available on this OS (normal priority)"
    try:
        before = os.getpriority(os.PRIO_PROCESS, 0)
        if before <= nice:
            return f"priority: nice {before} already"
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except OSError as err:
        return (
            f"priority: nice {nice} refused ({err.strerror}; needs CAP_SYS_NICE), normal priority"
        )
    return f"priority nice {nice}"


def _rt_throttled() -> bool:
    """True when the kernel keeps a share of each core for normal processes."""
    try:
        with open("/proc/sys/kernel/sched_rt_runtime_us") as f:
            return int(f.read().strip()) >= 0
    except (OSError, ValueError):
        return False


def _realtime_policy(prio: int) -> str | None:
    """SCHED_FIFO at ``prio``; None when not possible (then nice is tried), else the notice."""
    if not hasattr(os, "sched_setscheduler") or not hasattr(os, "SCHED_FIFO"):
        return None
    if not _rt_throttled():
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except OSError:
        return None
    return f"priority: real-time SCHED_FIFO {prio} (kernel RT throttling keeps 5 % for others)"


def _affinity(role: str) -> str:
    if not hasattr(os, "sched_setaffinity"):
        return "CPU affinity: not available on this OS"
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 4:
        n = len(cpus)
        return (
            f"CPU affinity: process not pinned ({n} CPUs: the scheduler may move a node off a"
            " busy core; MMT_TICK_CORE=1 gives the slave's tick thread a core of its own)"
        )
    cpu = cpus[-1] if role == "slave" else cpus[-2]
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError as err:
        return f"CPU affinity: refused ({err.strerror})"
    return f"pinned to CPU {cpu}"


def tune_process(
    role: str, *, priority: bool | None = None, affinity: bool | None = None
) -> list[str]:
    """Apply the settings of the module doc to this process (call before Zenoh opens, so
    its threads inherit them); return one line per setting, what was done or why not."""
    mode = os.environ.get("MMT_RT_TUNE", "1")
    allowed = mode != "0"
    lines = [_timer_slack(TIMER_SLACK_NS)]
    if allowed:
        lines.append(_switch_interval(SWITCH_INTERVAL_S))
    if allowed if priority is None else priority:
        fifo = None if mode == "nice" else _realtime_policy(RT_PRIORITY)
        if fifo is not None:
            lines.append(fifo)
        else:
            why = "MMT_RT_TUNE=nice" if mode == "nice" else "SCHED_FIFO refused"
            lines.append(f"{_priority(NICE_REALTIME)} ({why})")
    else:
        lines.append("priority: left alone (MMT_RT_TUNE=0)")
    lines.append(
        _affinity(role)
        if (allowed if affinity is None else affinity)
        else "CPU affinity: left alone (MMT_RT_TUNE=0)"
    )
    lines.append(
        _cpu_latency(CPU_LATENCY_US) if allowed else "CPU idle latency: left alone (MMT_RT_TUNE=0)"
    )
    return lines


class IdleGC:
    """The loop's garbage-collection policy (module doc). ``start()`` after start-up,
    call the instance from the clock's idle hook, ``stop()`` after the loop."""

    def __init__(self, young_threshold: int = 500) -> None:
        self.young_threshold = young_threshold
        self.collections = 0
        self._was_enabled = gc.isenabled()
        self._active = False
        self._frozen = False

    def start(self) -> None:
        gc.collect()
        gc.freeze()  # start-up objects: never scanned again
        gc.disable()
        self._active = True

    def freeze_startup(self) -> None:
        """Lockstep: only freeze the start-up objects (collection stays automatic).

        A lockstep tick has no slack to collect in, but the collector's older generations
        would otherwise rescan every start-up object (models, modules, Zenoh) on each of
        their runs (measured on the slave: ~7 µs a tick on average, ~0.3 µs frozen). What a
        collection frees never changes a computed value: behaviour-neutral."""
        gc.collect()
        gc.freeze()
        self._frozen = True

    def __call__(self) -> None:
        if self._active and gc.get_count()[0] >= self.young_threshold:
            gc.collect(0)
            self.collections += 1

    def stop(self) -> None:
        if self._frozen:
            self._frozen = False
            gc.unfreeze()
        if not self._active:
            return
        self._active = False
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()


def wait_yield_s(role: str) -> float:
    """The realtime wait policy of ``role`` (module doc, "wait"): how long before its deadline
    the clock stops sleeping and yield-polls (s). ``MMT_RT_YIELD_US`` overrides it, e.g.
    ``slave:400,master:0`` (µs, 0..900; roles not named keep their default); ConfigError on
    anything else."""
    lead = YIELD_LEAD_S.get(role, 0.0)
    raw = os.environ.get("MMT_RT_YIELD_US", "").strip()
    if not raw:
        return lead
    for part in raw.split(","):
        r, sep, v = part.partition(":")
        try:
            us = float(v) if sep else math.nan
        except ValueError:
            us = math.nan
        if r.strip() not in ("slave", "master") or not (0.0 <= us <= 900.0):
            raise ConfigError(
                f"MMT_RT_YIELD_US: expected role:µs pairs like slave:400,master:0 (0..900 µs),"
                f" got {raw!r}"
            )
        if r.strip() == role:
            lead = us * 1e-6
    return lead


def wait_notice(yield_s: float) -> str:
    """The one-line notice of the wait policy."""
    if yield_s <= 0.0:
        return "wait: sleep, then spin only the sleep's own overshoot"
    return f"wait: sleep, then yield-poll the last {yield_s * 1e6:.0f} µs before each deadline"
