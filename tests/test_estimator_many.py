"""``HybridEstimator.update_many`` (the lean offline path) and the seeding API
(``prime_filters``, ``set_origin``): same values as tick-by-tick ``update``."""

from __future__ import annotations

import numpy as np

from mmt.core.estimator import HybridEstimator
from tests.synth_logs import Press, hc, kv, make_log


def _log() -> tuple[np.ndarray, np.ndarray]:
    k_hc = 8.0 / 0.006**1.4
    presses = [Press(kv(20000.0, 30.0), 0.0025), Press(hc(k_hc, 0.03 * k_hc, 1.4), 0.006)]
    log = make_log(np.random.default_rng(3), presses, 0.001, 0.05)
    p, f = log.p_m.copy(), log.f_N.copy()
    p[500, 1] = np.nan  # a missing sample on one axis
    f[2600, 2] = np.inf
    return p, f


def test_update_many_equals_update() -> None:
    p, f = _log()
    a, b = HybridEstimator(), HybridEstimator()
    outs = [a.update(p[k], f[k]) for k in range(p.shape[0])]
    half = p.shape[0] // 2  # two calls: the state carries over between them
    t1, t2 = b.update_many(p[:half], f[:half]), b.update_many(p[half:], f[half:])
    tr = [np.concatenate((x, y)) for x, y in zip(t1, t2, strict=True)]
    fields = ("contact", "origin_m", "direction", "model", "theta_kv", "theta_hc",
              "penetration_m", "penetration_rate_m_per_s", "f_pred_N")  # fmt: skip
    for name, got in zip(fields, tr, strict=True):
        want = np.stack([getattr(o, name) for o in outs])
        assert np.array_equal(got, want), name
    assert tr[0][:, 2].any() and (tr[3][:, 2] == 2).any()  # contact and HC were reached
    # afterwards both estimators are in the same state: the next tick agrees
    o1, o2 = a.update(p[-1], f[-1]), b.update(p[-1], f[-1])
    assert np.array_equal(o1.theta_hc, o2.theta_hc) and np.array_equal(o1.f_pred_N, o2.f_pred_N)


def test_set_origin_and_prime_filters() -> None:
    p, f = _log()
    on = int(np.flatnonzero(f[:, 2] > 2.0)[0])
    thetas = []
    for refit in (False, True):
        est = HybridEstimator(n_axes=3)
        assert not est.set_origin(2, 0.3)  # not in contact: nothing done
        est.prime_filters(2, float(p[on, 2]), float(f[on, 2]))
        tr = est.update_many(p[on : on + 30], f[on : on + 30])
        assert tr.contact[0, 2]  # primed under load: contact at the first sample
        new = float(p[on, 2]) + 0.001
        assert est.set_origin(2, new, refit_models=refit)
        assert not est.set_origin(2, float("nan"))
        tr2 = est.update_many(p[on + 30 : on + 31], f[on + 30 : on + 31])
        assert tr2.origin_m[0, 2] == new
        thetas.append(tr2.theta_kv[0, 2])
    # keeping θ (tracking) and re-fitting the models over the buffer differ
    assert not np.allclose(thetas[0], thetas[1])
