"""Convergence vs truth (mmt.scenarios.evaluation, issue 15) over a first touch shorter
than a contact segment: the default delay sweep's steel plate at 100 ms round trip touches
for 0.26 s (impact, hold, back-off), lifts off, and the segment starts at the re-touch
with the KV estimate carried over the lift-off (``mmt.core.estimator`` R1). From the
segment's onset the figure read 0.00 s in seeds 1-3, a convergence it never saw; it
counts the contact time from the first touch (0.15-0.18 s there)."""

from __future__ import annotations

from typing import Any

import numpy as np

from mmt.core.models import MODEL_KV, MODEL_NONE
from mmt.scenarios.evaluation import evaluate_run
from tests._synthetic_run import press_logs

DT = 0.001
N = 3000
K_TRUE = 2e4
TOUCH = (500, 760)  # the first touch: 0.26 s, no segment (< 0.5 s)
RETOUCH = 1100  # the re-touch, a segment to the end of the run
CONVERGED = 650  # K within 5 % of the truth from 0.15 s into the first touch


def _logs(first_touch: bool) -> dict[str, Any]:
    c = np.full(N, -1)
    c[RETOUCH:] = 0
    if first_touch:
        c[TOUCH[0] : TOUCH[1]] = 0
    f = np.zeros((N, 3))
    f[:, 2] = np.where(c >= 0, 5.0, 0.0)
    p = np.zeros((N, 3))
    p[:, 2] = np.where(c >= 0, -f[:, 2] / K_TRUE, 1e-3)
    est_contact = np.zeros((N, 3), dtype=bool)
    est_contact[:, 2] = c >= 0
    model = np.zeros((N, 3), dtype=np.int64)
    model[:, 2] = np.where(c >= 0, MODEL_KV, MODEL_NONE)
    theta_kv = np.zeros((N, 3, 2))
    # the prior, then 40 % low while the touch spans no force range, then the truth, held
    # over the lift-off and resumed at the re-touch
    k0 = TOUCH[0] if first_touch else RETOUCH
    k1 = CONVERGED if first_touch else RETOUCH + CONVERGED - TOUCH[0]
    theta_kv[:, 2, 0] = np.where(np.arange(N) < k1, 0.6 * K_TRUE, K_TRUE)
    theta_kv[:k0, 2, 0] = 1e4
    slave, master = press_logs(
        DT, c, f, p, est_contact=est_contact, est_model=model, est_theta_kv=theta_kv
    )
    truth = {"law": "kv", "K": K_TRUE, "K_series": K_TRUE}
    (c0,) = evaluate_run(
        slave, master, dt_s=DT, delay_m2s_s=0.0, objects=[{"name": "plate", "truth": truth}]
    )["contacts"]
    return c0


def test_a_first_touch_shorter_than_a_segment_counts_towards_convergence() -> None:
    c = _logs(first_touch=True)
    assert c["t_onset_s"] == RETOUCH * DT  # the first touch is no segment of its own
    # the contact time from the first touch to K within 5 % (it read 0.00 s)
    assert abs(c["convergence_truth_s"] - (CONVERGED - TOUCH[0]) * DT) < 2 * DT, c
    assert c["t_first_touch_s"] == TOUCH[0] * DT, c


def test_the_free_space_between_the_touches_does_not_count() -> None:
    """The same estimate learned over the same contact time, without the first touch:
    the same figure (the 0.34 s lift-off is not counted)."""
    with_touch = _logs(first_touch=True)["convergence_truth_s"]
    without = _logs(first_touch=False)["convergence_truth_s"]
    assert abs(without - (CONVERGED - TOUCH[0]) * DT) < 2 * DT, without
    assert abs(with_touch - without) < 2 * DT, (with_touch, without)
