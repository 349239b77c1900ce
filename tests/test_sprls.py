"""SPRLS eq. (4)-(7), batched and masked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mmt.core.sprls import BatchSprls, Sprls2, Sprls3, batch_least_squares, nint


def _make(beta: float = 0.0, gamma: float = 1.0) -> BatchSprls:
    return BatchSprls(3, [0.0, 0.0], [1e6, 1e6], gamma, beta, 1e-9, 1e9)


def test_nint() -> None:
    np.testing.assert_array_equal(nint([0.49, 0.5, 3.0]), [0.0, 0.5, 3.0])


def test_converges_and_masks() -> None:
    rng = np.random.default_rng(0)
    est = _make()
    truth = np.array([[2.0, -1.0], [0.5, 3.0], [1.0, 1.0]])
    for _ in range(500):
        phi = rng.normal(size=(3, 2))
        y = np.sum(phi * truth, axis=1) + rng.normal(0, 0.01, 3)
        est.update(y, phi, np.array([True, True, False]))
    np.testing.assert_allclose(est.theta[:2], truth[:2], atol=0.01)
    np.testing.assert_array_equal(est.theta[2], [0.0, 0.0])  # never updated
    np.testing.assert_array_equal(est.P[2], np.diag([1e6, 1e6]))


def test_p_symmetric_bounded_and_nonfinite_is_missing() -> None:
    rng = np.random.default_rng(1)
    est = BatchSprls(2, [0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 1e6, 1e3, 1e-6, 1e3)
    for _ in range(300):
        phi = rng.normal(size=(2, 3)) * 1e3
        y = rng.normal(size=2) * 1e6
        est.update(y, phi, np.array([True, True]))
        assert np.allclose(est.P, np.swapaxes(est.P, 1, 2))
        diag = np.diagonal(est.P, axis1=1, axis2=2)
        assert np.all(diag <= 1e3 * (1 + 1e-12)) and np.all(diag >= 1e-6 * (1 - 1e-12))
    before = est.theta.copy()
    e = est.update(np.array([np.nan, np.inf]), np.ones((2, 3)), np.array([True, True]))
    np.testing.assert_array_equal(e, [0.0, 0.0])
    np.testing.assert_array_equal(est.theta, before)


def test_perturbation_reopens_p_and_tracks_change() -> None:
    rng = np.random.default_rng(2)
    sp = _make(beta=50.0)
    rls = _make(beta=0.0)
    for k in range(4000):
        truth = np.array([1.0, 2.0]) if k < 2000 else np.array([3.0, 2.0])
        phi = rng.normal(size=(3, 2))
        y = phi @ truth + rng.normal(0, 0.05, 3)
        sp.update(y, phi, np.ones(3, bool))
        rls.update(y, phi, np.ones(3, bool))
        if k == 2100:
            assert np.all(np.abs(sp.theta[:, 0] - 3.0) < 0.05)
            assert np.all(np.abs(rls.theta[:, 0] - 3.0) > 0.5)


def test_batch_ls_equals_rls() -> None:
    rng = np.random.default_rng(3)
    phi = rng.normal(size=(200, 2))
    y = phi @ np.array([1.5, -0.5]) + rng.normal(0, 0.1, 200)
    est = BatchSprls(1, [0.3, 0.2], [10.0, 10.0], 1.0, 0.0, 1e-12, 1e12)
    for row, yy in zip(phi, y, strict=True):
        est.update(np.array([yy]), row[None], np.array([True]))
    th, P = batch_least_squares([0.3, 0.2], [10.0, 10.0], phi, y)
    np.testing.assert_allclose(est.theta[0], th, rtol=1e-9)
    np.testing.assert_allclose(est.P[0], P, rtol=1e-7)


def _random_stream(rng: np.random.Generator, m: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    truth = rng.normal(size=m) * 3.0
    phi = rng.normal(size=(n, m)) * rng.choice([1e-3, 1.0, 30.0], size=(n, 1))
    y = phi @ truth + rng.normal(0, 0.3, n)
    y[n // 2 :] += 5.0  # a jump: the perturbation fires
    return phi, y


@pytest.mark.parametrize("m", [2, 3])
@pytest.mark.parametrize(("gamma", "beta"), [(1.0, 50.0), (20.0, 1.0), (1.0, 0.0), (1e6, 1e3)])
def test_scalar_sprls_equals_batch(m: int, gamma: float, beta: float) -> None:
    """Sprls2 / Sprls3 (the estimator's per-tick path) = one axis of BatchSprls."""
    rng = np.random.default_rng(10 + m)
    th0 = [0.5, -0.2, 1.3][:m]
    p0 = [1e3, 10.0, 1.0][:m]
    lo, hi = [-4.0, -1.0, 0.0][:m], [4.0, 2.0, 3.0][:m]
    ref = BatchSprls(1, th0, p0, gamma, beta, 1e-6, 1e4, lo, hi)
    fast = (Sprls2 if m == 2 else Sprls3)(th0, p0, gamma, beta, 1e-6, 1e4, lo, hi)  # type: ignore[arg-type]
    phi, y = _random_stream(rng, m, 600)
    phi[77] = np.nan  # missing sample: both skip it
    for row, yy in zip(phi, y, strict=True):
        e_ref = ref.update(np.array([yy]), row[None], np.array([True]))[0]
        e_fast = fast.update(float(yy), *row.tolist())
        assert e_fast == pytest.approx(e_ref, rel=1e-10, abs=1e-10)
        np.testing.assert_allclose(fast.theta, ref.theta[0], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(fast.P, ref.P[0], rtol=1e-9, atol=1e-12)
    ref.set_state(0, [9.0, 9.0, 9.0][:m], np.eye(m) * 1e6)
    fast.set_state([9.0, 9.0, 9.0][:m], np.eye(m) * 1e6)
    np.testing.assert_allclose(fast.theta, ref.theta[0])
    np.testing.assert_allclose(fast.P, ref.P[0])
    fast.reset()
    assert fast.theta == tuple(th0)


def test_weighted_update_equals_weighted_batch() -> None:
    rng = np.random.default_rng(5)
    phi = np.column_stack((np.ones(300), rng.uniform(0, 0.01, 300), rng.uniform(-7, -5, 300)))
    y = phi @ np.array([10.0, 0.03, 1.5]) + rng.normal(0, 0.01, 300)
    w = rng.uniform(0.3, 8.0, 300)
    est = Sprls3((8.0, 0.03, 1.3), (100.0, 1.0, 10.0), 1.0, 0.0, 1e-12, 1e12)
    for row, yy, ww in zip(phi, y, w, strict=True):
        e = est.update(float(yy), float(row[0]), float(row[1]), float(row[2]), float(ww))
        assert est.e_prev == e  # the unweighted error is kept
    th, P = batch_least_squares((8.0, 0.03, 1.3), (100.0, 1.0, 10.0), phi, y, w)
    np.testing.assert_allclose(est.theta, th, rtol=1e-7)
    np.testing.assert_allclose(est.P, P, rtol=1e-5, atol=1e-12)


@pytest.mark.parametrize("impl", ["scalar", "batch"])
def test_box_projection_keeps_correlated_fit(impl: str) -> None:
    """A Hunt–Crossley law outside the n box (n = 4.5 > 3) over a narrow penetration range
    (ln δx nearly constant: ln K and n collinear). Clipping n alone left ln K where the
    unconstrained n put it and the prediction off by e^(1.5·|ln δx|) ≈ 2000× (the foam
    block under delay); the P⁻¹-metric projection keeps the fit: ln K follows n onto its
    bound and the prediction stays near the best fit with n = 3."""
    rng = np.random.default_rng(5)
    d = rng.uniform(5.5e-3, 6.5e-3, 400)
    f = 2e11 * d**4.5 * np.exp(rng.normal(0.0, 0.01, d.size))  # ≈ 1–2 N
    y, phi = np.log(f), np.stack([np.ones_like(d), np.zeros_like(d), np.log(d)], axis=1)
    lo, hi = (-10.0, 0.0, 0.5), (30.0, 10.0, 3.0)
    args = ((math.log(3000.0), 1 / 30, 1.3), (100.0, 1.0, 10.0), 20.0, 1.0, 1e-9, 1e3)
    if impl == "scalar":
        s3 = Sprls3(*args, theta_lo=lo, theta_hi=hi)
        for k in range(d.size):
            s3.update(float(y[k]), *(float(v) for v in phi[k]))
        theta = np.array(s3.theta)
    else:
        bs = BatchSprls(1, *args, theta_lo=lo, theta_hi=hi)
        for k in range(d.size):
            bs.update(y[k : k + 1], phi[k : k + 1], np.array([True]))
        theta = bs.theta[0]
    assert theta[2] == pytest.approx(3.0)
    ln_k_best = float(np.mean(y - 3.0 * np.log(d)))  # least squares with n on its bound
    resid = y - phi @ theta
    assert abs(theta[0] - ln_k_best) < 0.2
    assert float(np.sqrt(np.mean(resid**2))) < 0.2
