"""An independent, deliberately plain reference of the phantom figures (issue 13) for the
tests of real runs, and the acceptance bounds of issue 13.

It walks the master's ticks one by one and finds the slave's row with a plain forward
scan over the command each slave row tracked (``tick − cmd_age_s/dt``; without that
column, or after a restart, by tick value one m2s delay later), so a vectorisation or
alignment slip in :mod:`mmt.scenarios.phantom` shows up as a mismatch.
"""

from __future__ import annotations

import bisect
import itertools
from typing import Any

import numpy as np
import pytest

MARGIN_TICKS = 50  # 50 ms at dt = 1 ms
MAX_PHANTOM_N = 0.5  # issue 13 acceptance: largest phantom force
MAX_FALSE_CONTACT_MS = 20.0  # issue 13 acceptance: no false declaration longer than this
MAX_DETECTION_MS = 50.0  # issue 13 acceptance: every true contact detected within this

ISSUE13_PENDING = pytest.mark.xfail(strict=True, reason="issue 13 fix pending")
"""Marks the acceptance cases that fail today (the baseline, docs/phantom_baseline.md);
the fix removes it, and strict xfail fails the suite if a marked case passes early."""


def naive_phantom(
    slave: dict[str, Any], master: dict[str, Any], d_ticks: int, dt_s: float = 0.001
) -> dict[str, float]:
    """max |f_ve| [N], Σ|f_ve|·dt [N·s] and ticks > 0.5 N over the master's free ticks
    (``d_ticks``: the m2s shift used without ``cmd_age_s``)."""
    f_true = np.asarray(slave["f_true_N"])
    truth = (
        (np.asarray(slave["contact_object"]) >= 0)
        | (np.asarray(slave["pen_true_m"]) > 0)
        | np.any(f_true != 0, axis=1)
    )
    true_rows = np.flatnonzero(truth).tolist()
    s_ticks = [int(k) for k in np.asarray(slave["tick"]).tolist()]
    m_ticks = [int(k) for k in np.asarray(master["tick"]).tolist()]
    row_of = {k: i for i, k in enumerate(s_ticks)}
    increasing = all(b > a for a, b in itertools.pairwise(s_ticks)) and all(
        b > a for a, b in itertools.pairwise(m_ticks)
    )
    by_command = "cmd_age_s" in slave and increasing
    tracked: list[int] = []
    if by_command:  # the master tick of the command slave row j tracks (never decreasing)
        newest = -1
        for k, age in zip(s_ticks, np.asarray(slave["cmd_age_s"]).tolist(), strict=True):
            if age == age:  # not NaN: a command is tracked
                newest = max(newest, k - round(age / dt_s))
            tracked.append(newest)
    f_ve = np.asarray(master["f_ve_N"])
    max_f = impulse = 0.0
    over = 0
    j_scan = 0
    for i, k in enumerate(m_ticks):
        if by_command:  # the first slave row tracking a command of master tick >= k
            while j_scan < len(tracked) and tracked[j_scan] < k:
                j_scan += 1
            j: int | None = j_scan if j_scan < len(tracked) else None
        else:
            j = row_of.get(k + d_ticks)
        if j is None:
            continue
        p = bisect.bisect_left(true_rows, j - MARGIN_TICKS)
        if p < len(true_rows) and true_rows[p] <= j + MARGIN_TICKS:
            continue  # a true contact within 50 ms: not free space
        f = float(np.sqrt(np.sum(f_ve[i] ** 2)))
        max_f = max(max_f, f)
        impulse += f * dt_s
        over += f > 0.5
    return {"max_force_N": max_f, "impulse_Ns": impulse, "ticks_over_threshold": over}


def naive_false_declarations(slave: dict[str, Any]) -> list[float]:
    """Durations [ms] of the estimator's contact runs that begin (rising edge) at a slave
    tick with no true contact within 50 ms, each counted while that stays so."""
    f_true = np.asarray(slave["f_true_N"])
    truth = (
        (np.asarray(slave["contact_object"]) >= 0)
        | (np.asarray(slave["pen_true_m"]) > 0)
        | np.any(f_true != 0, axis=1)
    )
    n = len(truth)
    free = [not truth[max(0, i - MARGIN_TICKS) : i + MARGIN_TICKS + 1].any() for i in range(n)]
    est = np.asarray(slave["est_contact"], dtype=bool)
    out = []
    for a in range(est.shape[1]):
        i = 0
        while i < n:
            if est[i, a] and free[i] and (i == 0 or not est[i - 1, a]):
                j = i
                while j < n and est[j, a] and free[j]:
                    j += 1
                out.append(float(j - i))
                i = j
            else:
                i += 1
    return sorted(out)


def acceptance_failures(ph: dict[str, Any]) -> list[str]:
    """What breaks issue 13's acceptance in a report's ``phantom`` entry (empty: passes)."""
    bad = []
    if ph["max_force_N"] > MAX_PHANTOM_N:
        bad.append(f"phantom force {ph['max_force_N']:.2f} N > {MAX_PHANTOM_N} N")
    long = [f for f in ph["false_contacts"] if f["duration_ms"] > MAX_FALSE_CONTACT_MS]
    if long:
        bad.append(f"{len(long)} false declarations > {MAX_FALSE_CONTACT_MS:g} ms")
    for c in ph["true_contacts"]:
        if c["latency_ms"] is None or c["latency_ms"] > MAX_DETECTION_MS:
            bad.append(f"contact at {c['t_onset_s']:.2f} s detected after {c['latency_ms']} ms")
    return bad
