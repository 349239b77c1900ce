"""The a-priori prediction of the run evaluation (mmt.scenarios.evaluation module doc)."""

from __future__ import annotations

import numpy as np

from mmt.core.models import MODEL_KV, MODEL_NONE, kv_force_N
from mmt.scenarios.evaluation import _prior_prediction_N


def _telemetry(n: int, dt_s: float) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """A KV contact on z pressed at 5 mm/s whose origin the estimator refits by 1 mm at
    row 60 (δx jumps, the tip does not); row 0 is the tick before detection (no model,
    the KV prior θ₀ = (1e4, 200))."""
    k_N_per_m, b_Ns_per_m, v_m_per_s = 1000.0, 50.0, 0.005
    p_z = 0.2 - v_m_per_s * dt_s * np.arange(n)  # moving down into the object
    origin = np.where(np.arange(n) < 60, 0.2, 0.201)
    pen = origin - p_z  # δx = d·(origin − p), d = +z
    z3 = np.zeros((n, 3))
    tel: dict[str, np.ndarray] = {
        "p_tip_m": z3.copy(),
        "est_pen_m": z3.copy(),
        "est_direction": z3.copy(),
        "est_model": np.zeros((n, 3), dtype=np.int64),
        "est_theta_kv": np.zeros((n, 3, 2)),
        "est_theta_hc": np.zeros((n, 3, 3)),
    }
    tel["p_tip_m"][:, 2] = p_z
    tel["est_pen_m"][1:, 2] = pen[1:]
    tel["est_direction"][:, 2] = 1.0
    tel["est_model"][:, 2] = MODEL_KV
    tel["est_model"][0, 2] = MODEL_NONE
    tel["est_theta_kv"][:, 2] = (k_N_per_m, b_Ns_per_m)
    tel["est_theta_kv"][0, 2] = (1e4, 200.0)
    tel["est_theta_hc"][:, 2] = (np.log(3000.0), 1 / 30, 1.3)
    exact = kv_force_N(pen, v_m_per_s, k_N_per_m, b_Ns_per_m)
    return tel, exact, pen


def test_prior_uses_the_tip_rate_and_the_model_before_the_sample() -> None:
    dt_s = 1e-3
    tel, exact, _pen = _telemetry(120, dt_s)
    f_prior = _prior_prediction_N(tel, 0, 120, 2, dt_s)  # rows 1..119
    # detection tick: no model before the sample, no prediction (was θ₀ on δx: 21 N)
    assert f_prior[0] == 0.0
    # every later tick, the origin refit at row 60 included (was B·1 m/s = 50 N extra),
    # is the law at the tip's true rate
    np.testing.assert_allclose(f_prior[1:], exact[2:], rtol=1e-9, atol=1e-12)
