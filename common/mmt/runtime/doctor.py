"""Realtime self-check (``mmt doctor``): can this machine hold the 1 kHz node loops?

Like ``cyclictest``, for this use. Three measurements, in this order, in one process with the
realtime settings the nodes apply (:func:`mmt.runtime.rt_tuning.tune_process`):

1. **standalone tick**: the work (one node's real tick, or both nodes' ticks back to back)
   run unpaced for ``standalone_ticks`` ticks, start-up objects frozen out of the collector
   as in a lockstep loop (:meth:`IdleGC.freeze_startup`): the median and p99 compute time
   of each part, the figure a node's benchmark gives.
2. **bare loop**: :func:`mmt.runtime.clock.measure_bare_loop` for ``seconds``: the late ticks
   this machine produces with no work at all (its own stalls).
3. **paced loop**: the same work paced by :class:`mmt.runtime.clock.RealtimeClock` at 1/dt for
   ``seconds``, with the loop's garbage-collection policy (:class:`IdleGC`): late ticks, mean
   rate, compute p50/p99 of each part.

4. **sleep inflation**: the same work for ``inflation_ticks`` ticks each with, between ticks,
   nothing (back to back), a ``time.sleep`` of ``gap_s``, and a ``sched_yield`` poll of
   ``gap_s``: the median compute of the whole tick after each. On the VMs measured here a
   tick right after a sleep runs much slower than back to back (the thread's caches and TLB
   are refilled after the vCPU halted or another thread ran); this is what the nodes' wait
   policy (:func:`mmt.runtime.rt_tuning.wait_yield_s`) answers, and the report says how much
   of it a yield-poll avoids on this machine.

Verdict (the acceptance of issue 16, measured here): the loop *holds* 1/dt when its late ticks
are at most 1 % of its ticks and at most 3× the bare loop's (a machine that stalls by itself
is not the loop's fault, but it still has to be told), and every part's paced p99 is at most
2× its standalone median. ``max_rate_hz`` = 1 / (sum of the parts' paced p99): the tick rate
one core could give this work with no slack left.

No I/O besides the clock; the caller prints :func:`format_report`. The work is a callable
``work(k) -> per-part compute seconds`` so this module needs no node (the composition with
the real nodes is :mod:`mmt.scenarios.doctor`).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Sequence

import numpy as np

from mmt.runtime.clock import LoopStats, RealtimeClock, measure_bare_loop
from mmt.runtime.rt_tuning import IdleGC, tune_process, wait_notice, wait_yield_s

__all__ = [
    "DoctorReport",
    "Inflation",
    "PartTiming",
    "format_report",
    "measure_inflation",
    "run_doctor",
]

Work = Callable[[int], Sequence[float]]  # tick k -> compute seconds of each part

LATE_FRACTION_MAX = 0.01  # ≤ 1 % late ticks
LATE_VS_BARE_MAX = 3.0  # ≤ 3× the bare loop's late ticks
P99_VS_STANDALONE_MAX = 2.0  # paced p99 ≤ 2× the standalone median


@dataclasses.dataclass(frozen=True)
class PartTiming:
    """Compute time of one part (µs): standalone median/p99, paced median/p99."""

    name: str
    standalone_p50_us: float
    standalone_p99_us: float
    paced_p50_us: float
    paced_p99_us: float


@dataclasses.dataclass(frozen=True)
class Inflation:
    """Median compute of the whole tick (µs) back to back, after a sleep, after a yield-poll
    of ``gap_s`` between ticks (module doc, 4)."""

    gap_s: float
    back_to_back_us: float
    after_sleep_us: float
    after_yield_us: float

    @property
    def sleep_ratio(self) -> float:
        return self.after_sleep_us / max(self.back_to_back_us, 1e-9)

    @property
    def yield_ratio(self) -> float:
        return self.after_yield_us / max(self.back_to_back_us, 1e-9)


@dataclasses.dataclass(frozen=True)
class DoctorReport:
    """Everything :func:`run_doctor` measured (see the module doc)."""

    tuning: list[str]
    dt_s: float
    bare: LoopStats
    paced: LoopStats
    parts: list[PartTiming]
    inflation: Inflation | None = None

    @property
    def late_fraction(self) -> float:
        return self.paced.late_ticks / max(self.paced.ticks, 1)

    @property
    def bare_late_fraction(self) -> float:
        return self.bare.late_ticks / max(self.bare.ticks, 1)

    @property
    def max_rate_hz(self) -> float:
        """1 / (sum of the parts' paced p99): one core's rate for this work, no slack."""
        busy_us = sum(p.paced_p99_us for p in self.parts)
        return 1e6 / busy_us if busy_us > 0 else float("inf")

    @property
    def checks(self) -> list[tuple[str, bool]]:
        """(what, passed) for each criterion of the verdict."""
        lf, blf = self.late_fraction, self.bare_late_fraction
        out = [
            (f"late ticks {lf:.2%} <= {LATE_FRACTION_MAX:.0%}", lf <= LATE_FRACTION_MAX),
            (
                f"late ticks {lf:.2%} <= {LATE_VS_BARE_MAX:g}x the bare loop's {blf:.2%}",
                lf <= LATE_VS_BARE_MAX * blf or self.paced.late_ticks == 0,
            ),
        ]
        for p in self.parts:
            ok = p.paced_p99_us <= P99_VS_STANDALONE_MAX * p.standalone_p50_us
            out.append(
                (
                    f"{p.name} tick p99 {p.paced_p99_us:.0f} us <= {P99_VS_STANDALONE_MAX:g}x"
                    f" its standalone median {p.standalone_p50_us:.0f} us",
                    ok,
                )
            )
        return out

    @property
    def holds(self) -> bool:
        return all(ok for _, ok in self.checks)


def _timed(work: Work, ticks: int, k0: int, n_parts: int) -> np.ndarray:
    out = np.empty((ticks, n_parts))
    for i in range(ticks):
        out[i] = work(k0 + i)
    return out


def measure_inflation(
    work: Work, ticks: int, k0: int, gap_s: float = 0.0006
) -> tuple[Inflation, int]:
    """Module doc, 4: the three waits interleaved in rounds of 50 ticks (so a change of the
    machine's load during the measurement hits all three alike); returns the figures and the
    next tick index."""
    pc = time.perf_counter
    yld = os.sched_yield
    per: dict[str, list[float]] = {"none": [], "sleep": [], "yield": []}
    k = k0
    rounds = max(1, ticks // 50)
    for _ in range(rounds):
        for mode, acc in per.items():
            for _ in range(50):
                if mode == "sleep":
                    time.sleep(gap_s)
                elif mode == "yield":
                    end = pc() + gap_s
                    while pc() < end:
                        yld()
                acc.append(float(sum(work(k))))
                k += 1
    med = {m: float(np.median(v[5:] if len(v) > 10 else v) * 1e6) for m, v in per.items()}
    return Inflation(gap_s, med["none"], med["sleep"], med["yield"]), k


def run_doctor(
    work: Work,
    part_names: Sequence[str],
    *,
    seconds: float = 3.0,
    dt_s: float = 0.001,
    standalone_ticks: int = 1000,
    role: str = "slave",
    tune: bool = True,
    inflation_ticks: int = 600,
) -> DoctorReport:
    """Measure as the module doc says; ``work`` is called with consecutive ticks (standalone
    first, then paced), so a scenario's state runs on. ``role``: whose tuning to apply."""
    if not seconds > 0 or not dt_s > 0 or standalone_ticks < 1:
        raise ValueError("seconds, dt_s and standalone_ticks must be > 0")
    tuning = tune_process(role) if tune else []
    yield_s = wait_yield_s(role)
    tuning.append(wait_notice(yield_s))
    n = len(part_names)
    # standalone as a lockstep loop runs: start-up objects frozen out of the collector
    # (IdleGC.freeze_startup). Unfrozen, the collections rescanned the models built for
    # ``work``: 250 of paper_session's 15 500 slave ticks over 1 ms, 25 frozen
    frozen = IdleGC()
    frozen.freeze_startup()
    try:
        standalone = _timed(work, standalone_ticks, 0, n)
    finally:
        frozen.stop()
    bare = measure_bare_loop(seconds, dt_s)
    gc_policy = IdleGC()
    clock = RealtimeClock(dt_s, idle=gc_policy, yield_s=yield_s)
    n_paced = max(1, round(seconds / dt_s))
    paced = np.empty((n_paced, n))
    gc_policy.start()
    try:
        clock.start()
        for i in range(n_paced):
            clock.wait()
            paced[i] = work(standalone_ticks + i)
    finally:
        gc_policy.stop()
    stats = clock.stats()
    parts = [
        PartTiming(
            name,
            float(np.median(standalone[:, j]) * 1e6),
            float(np.percentile(standalone[:, j], 99) * 1e6),
            float(np.median(paced[:, j]) * 1e6),
            float(np.percentile(paced[:, j], 99) * 1e6),
        )
        for j, name in enumerate(part_names)
    ]
    inflation = None
    if inflation_ticks > 0:
        inflation, _ = measure_inflation(work, inflation_ticks, standalone_ticks + n_paced)
    return DoctorReport(tuning, dt_s, bare, stats, parts, inflation)


def format_report(rep: DoctorReport, what: str) -> list[str]:
    """The lines ``mmt doctor`` prints (``what``: the work, e.g. ``steel_plate ticks``)."""
    hz = 1.0 / rep.dt_s
    lines = ["realtime settings (applied or refused):"]
    lines += [f"  {t}" for t in rep.tuning] or ["  none (not tuned)"]
    b, p = rep.bare, rep.paced
    lines += [
        f"bare {hz:g} Hz loop, {b.duration_s:.1f} s: late ticks {b.late_ticks} of {b.ticks}"
        f" ({rep.bare_late_fraction:.2%}), worst {b.max_late_s * 1e3:.1f} ms late,"
        f" spinning {b.spun_s / max(b.duration_s, 1e-9):.1%} of a core",
        f"{what} at {hz:g} Hz, {p.duration_s:.1f} s: late ticks {p.late_ticks} of {p.ticks}"
        f" ({rep.late_fraction:.2%}), mean rate {p.mean_rate_hz:.1f} Hz,"
        f" worst {p.max_late_s * 1e3:.1f} ms late",
    ]
    for t in rep.parts:
        lines.append(
            f"  {t.name} tick: standalone median {t.standalone_p50_us:.0f} us"
            f" (p99 {t.standalone_p99_us:.0f}), paced median {t.paced_p50_us:.0f} us"
            f" p99 {t.paced_p99_us:.0f} us"
        )
    inf = rep.inflation
    if inf is not None:
        lines.append(
            f"sleep inflation: the whole tick back to back {inf.back_to_back_us:.0f} us, after"
            f" a {inf.gap_s * 1e3:g} ms sleep {inf.after_sleep_us:.0f} us"
            f" ({inf.sleep_ratio:.2f}x), after a {inf.gap_s * 1e3:g} ms yield-poll"
            f" {inf.after_yield_us:.0f} us ({inf.yield_ratio:.2f}x)"
            + (
                ": sleeping between ticks slows the next tick here; the slave's wait"
                " yield-polls the end of its slack (MMT_RT_YIELD_US)"
                if inf.sleep_ratio > 1.2
                else ""
            )
        )
    lines.append(
        f"this work alone on one core could run at up to {rep.max_rate_hz:.0f} Hz"
        f" (1 / the sum of the paced p99s)"
    )
    for text, ok in rep.checks:
        lines.append(f"  [{'ok' if ok else 'FAIL'}] {text}")
    lines.append(
        f"verdict: this machine {'holds' if rep.holds else 'does NOT hold'} {hz:g} Hz for"
        f" {what} now" + ("" if rep.holds else " (see the FAIL lines; load: `uptime`)")
    )
    return lines
