"""Peak over steady (mmt.scenarios.evaluation, issue 15): the force peak over the force the
operator settled on, the mean over the last ``SETTLED_S`` of the steady window.

The default delay sweep's steel plate at 0 ms round trip read 1.19-1.22 (seeds 1-3) for a
force that never overshot: the steady window starts 0.3 s into the hold, while the
simulated hand's force regulation is still closing in on its 10 N (7 N there, τ ≈ 0.55 s),
and the window's mean (8.8 N) counted that approach as the steady force; the peak was the
tremor ripple on the settled force (10.6-10.8 N). Here the same shape, synthetic: a force
rising to 10 N with a 0.5 N ripple, and, against it, a real overshoot to 13 N."""

from __future__ import annotations

from typing import Any

import numpy as np

from mmt.scenarios.evaluation import evaluate_run
from tests._synthetic_run import press_logs

DT = 0.001
N = 4000
TOUCH = 500  # first touch (slow approach: no impact window)
HOLD_START = 1100  # the operator's hold, 0.6 s after the touch, to the end of the run
F_SET = 10.0  # the force the hand settles on
TAU_S = 0.55  # the hand's force regulation on the plate
RIPPLE_N = 0.5  # tremor ripple, 10 Hz


def _logs(f_z: np.ndarray) -> tuple[dict[str, Any], dict[str, Any], np.ndarray]:
    c = np.where(np.arange(N) >= TOUCH, 0, -1)
    f = np.zeros((N, 3))
    f[:, 2] = np.where(c >= 0, f_z, 0.0)
    p = np.zeros((N, 3))
    p[:, 2] = np.where(c >= 0, -f[:, 2] / 2e4, 1e-3)  # at rest before the touch
    slave, master = press_logs(DT, c, f, p)
    hold = np.zeros(N, dtype=bool)
    hold[HOLD_START:] = True
    return slave, master, hold


def _contact(f_z: np.ndarray) -> dict[str, Any]:
    s, m, h = _logs(f_z)
    ev = evaluate_run(
        s, m, dt_s=DT, delay_m2s_s=0.0, objects=[{"name": "plate", "truth": {}}], hold_mask=h
    )
    (c,) = ev["contacts"]
    return c


def _ripple(t: np.ndarray) -> np.ndarray:
    return RIPPLE_N * np.sin(2.0 * np.pi * 10.0 * t)


def test_a_force_still_closing_in_on_the_hold_does_not_read_as_an_overshoot() -> None:
    t = (np.arange(N) - TOUCH) * DT
    f = F_SET * (1.0 - np.exp(-np.clip(t, 0.0, None) / TAU_S)) + _ripple(t)
    c = _contact(f)
    # the condition of the sweep point: the steady window (0.3 s into the hold) starts
    # on the approach, its mean well below the settled force
    assert f[HOLD_START + 300] < 0.85 * F_SET
    # no overshoot: the peak is the ripple on the settled force (1.05); over the whole
    # window's mean it read 1.09 here
    assert c["peak_over_steady"] <= (F_SET + RIPPLE_N) / F_SET + 0.01, c["peak_over_steady"]
    assert abs(c["steady_force_N"] - F_SET) < 0.05 * F_SET, c["steady_force_N"]


def test_an_overshoot_past_the_settled_force_still_reads_as_one() -> None:
    """The meaning the issue bounds: a slave that presses 13 N at the onset and settles on
    10 N reads 1.3."""
    t = (np.arange(N) - TOUCH) * DT
    tc = np.clip(t, 0.0, None)
    # up to 13 N in 0.1 s, then back to 10 N (τ 0.2 s)
    f = np.where(tc < 0.1, 13.0 * tc / 0.1, F_SET + 3.0 * np.exp(-(tc - 0.1) / 0.2))
    c = _contact(f)
    assert abs(c["peak_over_steady"] - 1.3) < 0.02, c["peak_over_steady"]
    assert abs(c["steady_force_N"] - F_SET) < 0.01 * F_SET, c["steady_force_N"]
