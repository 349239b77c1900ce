"""Stability of the operator's holds (mmt.scenarios.evaluation, issue 14): a hold that
begins in free space and touches later is judged from ``settle`` after the first touch,
as a contact segment is; a hold that keeps bouncing is still caught."""

from __future__ import annotations

from typing import Any

import numpy as np

from mmt.scenarios.evaluation import evaluate_run
from tests._synthetic_run import press_logs

DT = 0.001
N = 3000
HOLD_START = 800  # the operator's hold: rows 800 to the end
TOUCH = 1200  # first touch, 0.4 s into the hold (later than the 0.3 s settle)


def _logs(bouncing: bool) -> tuple[dict[str, Any], dict[str, Any], np.ndarray]:
    """Telemetry of a tip that reaches the plate inside the hold with a one-tick rebound
    (in, out, in: three transitions, as the tool's impact on the steel plate), then
    presses 10 N; ``bouncing``: from 0.4 s after the touch it keeps leaving the plate
    (20 ms off every 60 ms)."""
    c = np.full(N, -1)
    c[TOUCH:] = 0
    c[TOUCH + 1] = -1  # the rebound
    if bouncing:
        for k in range(TOUCH + 400, N, 60):
            c[k : k + 20] = -1
    f = np.zeros((N, 3))
    f[:, 2] = np.where(c >= 0, 10.0, 0.0)
    p = np.zeros((N, 3))
    p[:, 2] = np.where(c >= 0, -5e-4, 1e-3)
    slave, master = press_logs(DT, c, f, p)
    hold = np.zeros(N, dtype=bool)
    hold[HOLD_START:] = True
    return slave, master, hold


def _holds(bouncing: bool) -> tuple[bool, list[dict[str, Any]]]:
    s, m, h = _logs(bouncing)
    ev = evaluate_run(
        s, m, dt_s=DT, delay_m2s_s=0.0, objects=[{"name": "plate", "truth": {}}], hold_mask=h
    )
    return bool(ev["stable"]), ev["holds"]


def test_a_touch_inside_the_hold_with_an_impact_rebound_is_stable() -> None:
    stable, holds = _holds(bouncing=False)
    (h,) = holds
    assert stable and h["stable"], holds
    assert h["chatter_transitions"] == 0 and h["in_contact_fraction"] == 1.0, h


def test_a_hold_that_keeps_bouncing_after_the_touch_is_unstable() -> None:
    stable, holds = _holds(bouncing=True)
    (h,) = holds
    assert not stable and not h["stable"], holds
    assert h["chatter_transitions"] > 2, h
