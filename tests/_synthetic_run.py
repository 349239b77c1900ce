"""Synthetic telemetry of one press on axis z, for the evaluation's unit tests.

``mmt.scenarios.evaluation.evaluate_run`` reads a slave and a master telemetry dict; the
evaluation tests build them from a contact column, a force and a tip position (the
estimator's columns zero unless given), so each test states only what it varies.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def press_logs(
    dt_s: float,
    contact_object: np.ndarray,
    f_N: np.ndarray,
    p_tip_m: np.ndarray,
    *,
    est_contact: np.ndarray | None = None,
    est_model: np.ndarray | None = None,
    est_theta_kv: np.ndarray | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(slave, master) telemetry: measured = true = predicted = rendered force ``f_N``
    (n × 3), the tip and the handle at ``p_tip_m`` (n × 3)."""
    n = len(contact_object)
    t = np.arange(n) * dt_s
    z3 = np.zeros((n, 3))
    slave = {
        "t_s": t,
        "contact_object": contact_object,
        "f_meas_N": f_N,
        "f_true_N": f_N,
        "est_f_pred_N": f_N,
        "p_tip_m": p_tip_m,
        "p_port_W": z3,
        "est_contact": np.zeros((n, 3), dtype=bool) if est_contact is None else est_contact,
        "est_direction": z3,
        "est_model": np.zeros((n, 3), dtype=np.int64) if est_model is None else est_model,
        "est_pen_m": z3,
        "est_theta_hc": np.zeros((n, 3, 3)),
        "est_theta_kv": np.zeros((n, 3, 2)) if est_theta_kv is None else est_theta_kv,
    }
    master = {"t_s": t, "f_ve_N": f_N, "p_handle_m": p_tip_m, "p_port_W": z3,
              "est_age_s": np.zeros(n)}  # fmt: skip
    return slave, master
