"""Self-perturbing recursive least squares (SPRLS), eq. (4)–(7), batched over axes.

For every axis a (independently) and tick k::

    e_k = y_k − φ_kᵀ θ_{k−1}                                   a-priori error
    K_k = P_{k−1} φ_k / (1 + φ_kᵀ P_{k−1} φ_k)                 eq. (5)
    θ_k = θ_{k−1} + K_k e_k                                     eq. (4)
    P_k = (I − K_k φ_kᵀ) P_{k−1} + β · NINT(γ e_{k−1}²) · I     eq. (6)
    NINT(v) = v if v ≥ 0.5 else 0                               eq. (7)

With β = 0 this is plain RLS (no forgetting): P shrinks like 1/k and the estimate stops
tracking. The perturbation term re-opens P when the previous error grows.

Robustness (not in the paper):

- P is updated in the symmetric form ``P − (Pφ)(Pφ)ᵀ / (1 + φᵀPφ)`` (equal to eq. (6)'s
  first term in exact arithmetic) and bounded: if its largest diagonal exceeds
  ``p_max`` it is scaled down to it (collapse of a blow-up, stays PSD); if its smallest
  diagonal falls below ``p_min`` that deficit is added to the diagonal (stays PSD and
  can never collapse to zero, so tracking is never lost for good).
- θ is projected onto the box ``[theta_lo, theta_hi]`` after each update; with three
  parameters (Hunt–Crossley) in the metric of P⁻¹ (:func:`project_box`; two-parameter
  KV fits are clipped, see ``Sprls2.update``): the coordinate furthest outside its
  bound (in units of its std ``√P_ii``) is set onto the bound and the others move with
  it along P's column, ``θ ← θ + P_{:,i} (b_i − θ_i) / P_ii`` (the minimiser of
  ``(θ − θ̂)ᵀ P⁻¹ (θ − θ̂)`` with ``θ_i = b_i``: the constrained least-squares estimate
  for one active bound); then any coordinate still outside is clipped. Clipping alone
  is wrong for correlated parameters: HC's ln K and n are nearly collinear (``ln δx``
  varies little within a contact), so clipping n by Δn without moving ln K shifts the
  prediction by ``Δn · ln δx`` log units (at n clipped from 4.8 to 3 and δx = 6 mm:
  e⁹ ≈ 8000× the force; seen on the foam block under a 500 ms round trip).
- A sample is *missing* for an axis when ``mask`` is False there: that axis keeps θ,
  P and the stored previous error unchanged (explicit "no sample").
- Non-finite y or φ are treated as missing.

P₀: the estimator passes a diagonal P₀ per model (see ``EstimatorConfig``). P has the
units of θ² per unit output variance (the ``1 +`` in eq. (5) sets the output noise
variance to 1 in the model's output unit), so P₀ is the prior variance of θ expressed
against a 1 N (KV) or 1 log-unit (HC) sample error.

Two implementations of the same step:

- :class:`BatchSprls`: numpy, batched over axes, any ``m`` (tests, offline use).
- :class:`Sprls2` / :class:`Sprls3`: one axis of a 2- / 3-parameter model in plain Python
  floats, the update written out (no numpy, whose per-call overhead would dominate so
  small an update; ``benchmarks/bench_estimator.py``). This is the estimator's per-tick path. Same
  operations in the same order as
  :class:`BatchSprls` (equal to rounding; ``tests/test_sprls.py`` checks it).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["BatchSprls", "Sprls2", "Sprls3", "batch_least_squares", "nint", "project_box"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def nint(v: ArrayLike) -> FloatArray:
    """Eq. (7): ``v`` where ``v ≥ 0.5`` else 0 (component-wise)."""
    arr = np.asarray(v, dtype=np.float64)
    return np.where(arr >= 0.5, arr, 0.0)


def project_box(
    theta: list[float], P: list[list[float]], lo: list[float], hi: list[float]
) -> list[float]:
    """θ onto the box ``[lo, hi]`` in the metric of P⁻¹ (module doc, "Robustness").

    Plain Python (called only when θ left its box; the per-tick path stays float code).
    θ already inside is returned unchanged."""
    m = len(theta)
    th = list(theta)
    worst, i_w, b_w = 0.0, -1, 0.0
    for i in range(m):
        b = lo[i] if th[i] < lo[i] else hi[i] if th[i] > hi[i] else th[i]
        if b != th[i]:
            pii = P[i][i]
            v = abs(b - th[i]) / math.sqrt(pii) if pii > 0.0 else math.inf
            if v > worst or i_w < 0:
                worst, i_w, b_w = v, i, b
    if i_w < 0:
        return th
    pii = P[i_w][i_w]
    if pii > 0.0 and math.isfinite(pii):
        step = (b_w - th[i_w]) / pii
        th = [th[j] + P[j][i_w] * step for j in range(m)]  # θ + P_{:,i} (b_i − θ_i) / P_ii
        th[i_w] = b_w
    return [min(max(th[j], lo[j]), hi[j]) for j in range(m)]


class BatchSprls:
    """SPRLS state for ``n_axes`` independent axes of an ``m``-parameter model."""

    def __init__(
        self,
        n_axes: int,
        theta0: ArrayLike,
        p0_diag: ArrayLike,
        gamma: float,
        beta: float,
        p_min: float,
        p_max: float,
        theta_lo: ArrayLike | None = None,
        theta_hi: ArrayLike | None = None,
    ) -> None:
        self.theta0: FloatArray = np.array(theta0, dtype=np.float64).reshape(-1)
        self.m = int(self.theta0.size)
        self.n_axes = int(n_axes)
        self.p0: FloatArray = np.diag(np.array(p0_diag, dtype=np.float64).reshape(self.m))
        self.gamma = float(gamma)
        self.beta = float(beta)
        self.p_min = float(p_min)
        self.p_max = float(p_max)
        lo = -np.inf if theta_lo is None else theta_lo
        hi = np.inf if theta_hi is None else theta_hi
        self.theta_lo: FloatArray = np.broadcast_to(np.asarray(lo, np.float64), (self.m,)).copy()
        self.theta_hi: FloatArray = np.broadcast_to(np.asarray(hi, np.float64), (self.m,)).copy()
        self.theta: FloatArray = np.empty((self.n_axes, self.m))
        self.P: FloatArray = np.empty((self.n_axes, self.m, self.m))
        self.e_prev: FloatArray = np.zeros(self.n_axes)
        self._eye = np.eye(self.m)
        self._di = np.arange(self.m)
        self.reset()

    def reset(self, axes: ArrayLike | None = None) -> None:
        """Back to θ₀, P₀ and zero previous error (all axes, or a bool mask / indices)."""
        sel = slice(None) if axes is None else np.asarray(axes)
        self.theta[sel] = self.theta0
        self.P[sel] = self.p0
        self.e_prev[sel] = 0.0

    def set_state(self, axis: int, theta: ArrayLike, P: ArrayLike) -> None:
        """Initialise one axis from an external (batch) solution; previous error → 0."""
        th = np.asarray(theta, dtype=np.float64).reshape(self.m)
        pm = np.asarray(P, dtype=np.float64).reshape(self.m, self.m)
        if np.all(np.isfinite(th)) and np.all(np.isfinite(pm)):
            self.P[axis] = self._bound(0.5 * (pm + pm.T)[None])[0]
            self.theta[axis] = self._project(th, self.P[axis])
            self.e_prev[axis] = 0.0

    def _project(self, th: FloatArray, P: FloatArray) -> FloatArray:
        inside = np.all((th >= self.theta_lo) & (th <= self.theta_hi))
        # two parameters (KV): plain clipping, as the scalar Sprls2.update (reason there)
        if inside or self.m < 3 or not np.isfinite(th).all():
            return np.clip(th, self.theta_lo, self.theta_hi)
        return np.array(
            project_box(th.tolist(), P.tolist(), self.theta_lo.tolist(), self.theta_hi.tolist())
        )

    def _bound(self, P: FloatArray) -> FloatArray:
        diag = P[:, self._di, self._di]
        if diag.max() > self.p_max:
            dmax = diag.max(axis=1)
            scale = np.where(dmax > self.p_max, self.p_max / np.maximum(dmax, 1e-300), 1.0)
            P = P * scale[:, None, None]
            diag = P[:, self._di, self._di]
        if diag.min() < self.p_min:
            lift = np.maximum(self.p_min - diag.min(axis=1), 0.0)
            P = P + lift[:, None, None] * self._eye
        return P

    def update(self, y: ArrayLike, phi: ArrayLike, mask: ArrayLike) -> FloatArray:
        """One masked SPRLS step. ``y`` (A,), ``phi`` (A, m), ``mask`` (A,) bool.

        Returns the a-priori error ``e_k`` (0 where the axis had no sample).
        """
        y_arr = np.asarray(y, dtype=np.float64)
        phi_arr = np.asarray(phi, dtype=np.float64)
        ok = np.asarray(mask, dtype=bool) & np.isfinite(y_arr) & np.isfinite(phi_arr).all(axis=1)
        if not ok.any():
            return np.zeros(self.n_axes)
        all_ok = bool(ok.all())
        if not all_ok:
            y_arr = np.where(ok, y_arr, 0.0)
            phi_arr = phi_arr * ok[:, None]
        theta, P = self.theta, self.P
        e = y_arr - (phi_arr * theta).sum(axis=1)  # e_k = y_k − φ_kᵀ θ_{k−1}
        p_phi = np.matmul(P, phi_arr[:, :, None])[:, :, 0]  # P_{k−1} φ_k
        denom = 1.0 + (phi_arr * p_phi).sum(axis=1)  # 1 + φ_kᵀ P_{k−1} φ_k
        gain = p_phi / denom[:, None]  # eq. (5): K_k = P φ / (1 + φᵀ P φ)
        theta_new = theta + gain * e[:, None]  # eq. (4): θ_k = θ_{k−1} + K_k e_k
        # eq. (6), first term in symmetric form: (I − K φᵀ) P = P − (Pφ)(Pφ)ᵀ / (1 + φᵀPφ)
        p_new = P - gain[:, :, None] * p_phi[:, None, :]
        p_new += np.swapaxes(p_new, 1, 2)
        p_new *= 0.5
        # eq. (6)–(7), perturbation: + β · NINT(γ e_{k−1}²) · I
        if self.beta > 0.0:
            g = self.gamma * self.e_prev * self.e_prev
            if g.max() >= 0.5:
                pert = np.minimum(self.beta * np.where(g >= 0.5, g, 0.0), self.p_max)
                p_new[:, self._di, self._di] += pert[:, None]
        p_new = self._bound(p_new)
        out = ((theta_new < self.theta_lo) | (theta_new > self.theta_hi)).any(axis=1)
        for a in np.flatnonzero(out):  # P⁻¹-metric projection (module doc)
            theta_new[a] = self._project(theta_new[a], p_new[a])
        if all_ok and np.isfinite(theta_new).all() and np.isfinite(p_new).all():
            self.theta[:] = theta_new
            self.P[:] = p_new
            self.e_prev[:] = e
            return e
        finite = ok & np.isfinite(theta_new).all(axis=1) & np.isfinite(p_new).all(axis=(1, 2))
        self.theta[finite] = theta_new[finite]
        self.P[finite] = p_new[finite]
        self.e_prev[finite] = e[finite]
        return np.where(finite, e, 0.0)


_isfinite = math.isfinite


class Sprls2:
    """One axis of a 2-parameter SPRLS (KV: θ = [K, B]) in Python floats.

    Same semantics as one axis of :class:`BatchSprls` (P symmetric: stored as
    ``p00, p01, p11``). ``update`` returns the a-priori error (0.0 if the sample was
    non-finite or the result would be; state unchanged then).
    """

    __slots__ = (
        "beta",
        "e_prev",
        "gamma",
        "hi0",
        "hi1",
        "lo0",
        "lo1",
        "p0",
        "p00",
        "p01",
        "p11",
        "p_max",
        "p_min",
        "t0",
        "t1",
        "theta0",
    )

    def __init__(
        self,
        theta0: tuple[float, float],
        p0_diag: tuple[float, float],
        gamma: float,
        beta: float,
        p_min: float,
        p_max: float,
        theta_lo: tuple[float, float] = (-math.inf, -math.inf),
        theta_hi: tuple[float, float] = (math.inf, math.inf),
    ) -> None:
        self.theta0 = (float(theta0[0]), float(theta0[1]))
        self.p0 = (float(p0_diag[0]), float(p0_diag[1]))
        self.gamma, self.beta = float(gamma), float(beta)
        self.p_min, self.p_max = float(p_min), float(p_max)
        self.lo0, self.lo1 = float(theta_lo[0]), float(theta_lo[1])
        self.hi0, self.hi1 = float(theta_hi[0]), float(theta_hi[1])
        self.reset()

    def reset(self) -> None:
        """Back to θ₀, P₀ and zero previous error."""
        self.t0, self.t1 = self.theta0
        self.p00, self.p11 = self.p0
        self.p01 = 0.0
        self.e_prev = 0.0

    @property
    def theta(self) -> tuple[float, float]:
        return (self.t0, self.t1)

    @property
    def P(self) -> FloatArray:
        return np.array([[self.p00, self.p01], [self.p01, self.p11]])

    def set_state(self, theta: ArrayLike, P: ArrayLike) -> None:
        """Initialise from an external (batch) solution; previous error → 0."""
        th = np.asarray(theta, dtype=np.float64).reshape(2)
        pm = np.asarray(P, dtype=np.float64).reshape(2, 2)
        if not (np.all(np.isfinite(th)) and np.all(np.isfinite(pm))):
            return
        p01 = 0.5 * (float(pm[0, 1]) + float(pm[1, 0]))
        self.p00, self.p01, self.p11 = self._bound(float(pm[0, 0]), p01, float(pm[1, 1]))
        self.t0 = min(max(float(th[0]), self.lo0), self.hi0)  # clipped: see update()
        self.t1 = min(max(float(th[1]), self.lo1), self.hi1)
        self.e_prev = 0.0

    def _bound(self, a: float, b: float, c: float) -> tuple[float, float, float]:
        dmax = a if a > c else c
        if dmax > self.p_max:
            s = self.p_max / dmax
            a, b, c = a * s, b * s, c * s
        dmin = a if a < c else c
        if dmin < self.p_min:
            lift = self.p_min - dmin
            a += lift
            c += lift
        return a, b, c

    def update(self, y: float, f0: float, f1: float) -> float:
        """One SPRLS step with output ``y`` and regressor ``φ = [f0, f1]``."""
        t0, t1 = self.t0, self.t1
        a, b, c = self.p00, self.p01, self.p11
        e = y - (f0 * t0 + f1 * t1)  # e_k = y_k − φ_kᵀ θ_{k−1}
        q0 = a * f0 + b * f1  # P φ
        q1 = b * f0 + c * f1
        den = 1.0 + (f0 * q0 + f1 * q1)  # 1 + φᵀ P φ
        g0 = q0 / den  # eq. (5): K_k = P φ / (1 + φᵀ P φ)
        g1 = q1 / den
        n0 = t0 + g0 * e  # eq. (4): θ_k = θ_{k−1} + K_k e_k
        n1 = t1 + g1 * e
        a = a - g0 * q0  # eq. (6), first term in symmetric form: P − (Pφ)(Pφ)ᵀ / (1 + φᵀPφ)
        b = ((b - g0 * q1) + (b - g1 * q0)) * 0.5
        c = c - g1 * q1
        if self.beta > 0.0:
            ep = self.e_prev
            g = self.gamma * ep * ep  # eq. (6)–(7): + β · NINT(γ e_{k−1}²) · I
            if g >= 0.5:
                pert = self.beta * g
                if pert > self.p_max:
                    pert = self.p_max
                a += pert
                c += pert
        a, b, c = self._bound(a, b, c)  # P bounded (module doc, "Robustness")
        # plain clipping, not the P⁻¹-metric projection of :func:`project_box`: KV's K and B
        # are not collinear the way HC's ln K and n are (δx and δẋ are different signals),
        # and on the steel-plate press (tests/test_teleoperator.py) the projection gave the
        # same final θ but a worse transient (NRMSE 1.03 % against 0.95 % clipped)
        n0 = min(max(n0, self.lo0), self.hi0)
        n1 = min(max(n1, self.lo1), self.hi1)
        if not (
            _isfinite(e)
            and _isfinite(n0)
            and _isfinite(n1)
            and _isfinite(a)
            and _isfinite(b)
            and _isfinite(c)
        ):
            return 0.0
        self.t0, self.t1 = n0, n1
        self.p00, self.p01, self.p11 = a, b, c
        self.e_prev = e
        return e


class Sprls3:
    """One axis of a 3-parameter SPRLS (HC: θ = [ln K, B/K, n]) in Python floats.

    As :class:`Sprls2`; P stored as ``p00, p01, p02, p11, p12, p22``.
    """

    __slots__ = (
        "beta",
        "e_prev",
        "gamma",
        "hi0",
        "hi1",
        "hi2",
        "lo0",
        "lo1",
        "lo2",
        "p0",
        "p00",
        "p01",
        "p02",
        "p11",
        "p12",
        "p22",
        "p_max",
        "p_min",
        "t0",
        "t1",
        "t2",
        "theta0",
    )

    def __init__(
        self,
        theta0: tuple[float, float, float],
        p0_diag: tuple[float, float, float],
        gamma: float,
        beta: float,
        p_min: float,
        p_max: float,
        theta_lo: tuple[float, float, float] = (-math.inf, -math.inf, -math.inf),
        theta_hi: tuple[float, float, float] = (math.inf, math.inf, math.inf),
    ) -> None:
        self.theta0 = (float(theta0[0]), float(theta0[1]), float(theta0[2]))
        self.p0 = (float(p0_diag[0]), float(p0_diag[1]), float(p0_diag[2]))
        self.gamma, self.beta = float(gamma), float(beta)
        self.p_min, self.p_max = float(p_min), float(p_max)
        self.lo0, self.lo1, self.lo2 = (float(v) for v in theta_lo)
        self.hi0, self.hi1, self.hi2 = (float(v) for v in theta_hi)
        self.reset()

    def reset(self) -> None:
        """Back to θ₀, P₀ and zero previous error."""
        self.t0, self.t1, self.t2 = self.theta0
        self.p00, self.p11, self.p22 = self.p0
        self.p01 = self.p02 = self.p12 = 0.0
        self.e_prev = 0.0

    @property
    def theta(self) -> tuple[float, float, float]:
        return (self.t0, self.t1, self.t2)

    @property
    def P(self) -> FloatArray:
        return np.array(
            [
                [self.p00, self.p01, self.p02],
                [self.p01, self.p11, self.p12],
                [self.p02, self.p12, self.p22],
            ]
        )

    def set_state(self, theta: ArrayLike, P: ArrayLike) -> None:
        """Initialise from an external (batch) solution; previous error → 0."""
        th = np.asarray(theta, dtype=np.float64).reshape(3)
        pm = np.asarray(P, dtype=np.float64).reshape(3, 3)
        if not (np.all(np.isfinite(th)) and np.all(np.isfinite(pm))):
            return
        ps = 0.5 * (pm + pm.T)
        (
            self.p00,
            self.p01,
            self.p02,
            self.p11,
            self.p12,
            self.p22,
        ) = self._bound(
            float(ps[0, 0]),
            float(ps[0, 1]),
            float(ps[0, 2]),
            float(ps[1, 1]),
            float(ps[1, 2]),
            float(ps[2, 2]),
        )
        self.t0, self.t1, self.t2 = self._project(
            (float(th[0]), float(th[1]), float(th[2])),
            (self.p00, self.p01, self.p02, self.p11, self.p12, self.p22),
        )
        self.e_prev = 0.0

    def _project(
        self, t: tuple[float, float, float], p: tuple[float, float, float, float, float, float]
    ) -> tuple[float, float, float]:
        t0, t1, t2 = t
        if self.lo0 <= t0 <= self.hi0 and self.lo1 <= t1 <= self.hi1 and self.lo2 <= t2 <= self.hi2:
            return t0, t1, t2
        lo, hi = [self.lo0, self.lo1, self.lo2], [self.hi0, self.hi1, self.hi2]
        if not (_isfinite(t0) and _isfinite(t1) and _isfinite(t2)):
            return (
                min(max(t0, lo[0]), hi[0]),
                min(max(t1, lo[1]), hi[1]),
                min(max(t2, lo[2]), hi[2]),
            )
        a, b, c, d, e, f = p
        r = project_box([t0, t1, t2], [[a, b, c], [b, d, e], [c, e, f]], lo, hi)
        return r[0], r[1], r[2]

    def _bound(
        self, a: float, b: float, c: float, d: float, e: float, f: float
    ) -> tuple[float, float, float, float, float, float]:
        # a b c / b d e / c e f
        dmax = max(a, d, f)
        if dmax > self.p_max:
            s = self.p_max / dmax
            a, b, c, d, e, f = a * s, b * s, c * s, d * s, e * s, f * s
        dmin = min(a, d, f)
        if dmin < self.p_min:
            lift = self.p_min - dmin
            a += lift
            d += lift
            f += lift
        return a, b, c, d, e, f

    def update(self, y: float, f0: float, f1: float, f2: float, w: float = 1.0) -> float:
        """One SPRLS step with output ``y`` and regressor ``φ = [f0, f1, f2]``.

        ``w`` > 0 weights the sample (weighted least squares: ``y`` and ``φ`` are scaled
        by ``w``, i.e. the sample's noise std is ``1/w`` in the output unit). The returned
        and stored error (the one the perturbation uses) is the *unweighted* one.
        """
        if w != 1.0:
            y, f0, f1, f2 = y * w, f0 * w, f1 * w, f2 * w
        t0, t1, t2 = self.t0, self.t1, self.t2
        a, b, c = self.p00, self.p01, self.p02
        d, e_, f = self.p11, self.p12, self.p22
        err = y - (f0 * t0 + f1 * t1 + f2 * t2)  # e_k = y_k − φ_kᵀ θ_{k−1}
        q0 = a * f0 + b * f1 + c * f2  # P φ
        q1 = b * f0 + d * f1 + e_ * f2
        q2 = c * f0 + e_ * f1 + f * f2
        den = 1.0 + (f0 * q0 + f1 * q1 + f2 * q2)  # 1 + φᵀ P φ
        g0 = q0 / den  # eq. (5): K_k = P φ / (1 + φᵀ P φ)
        g1 = q1 / den
        g2 = q2 / den
        n0 = t0 + g0 * err  # eq. (4): θ_k = θ_{k−1} + K_k e_k
        n1 = t1 + g1 * err
        n2 = t2 + g2 * err
        na = a - g0 * q0  # eq. (6), first term in symmetric form: P − (Pφ)(Pφ)ᵀ / (1 + φᵀPφ)
        nb = ((b - g0 * q1) + (b - g1 * q0)) * 0.5
        nc = ((c - g0 * q2) + (c - g2 * q0)) * 0.5
        nd = d - g1 * q1
        ne = ((e_ - g1 * q2) + (e_ - g2 * q1)) * 0.5
        nf = f - g2 * q2
        if self.beta > 0.0:
            ep = self.e_prev
            g = self.gamma * ep * ep  # eq. (6)–(7): + β · NINT(γ e_{k−1}²) · I
            if g >= 0.5:
                pert = self.beta * g
                if pert > self.p_max:
                    pert = self.p_max
                na += pert
                nd += pert
                nf += pert
        na, nb, nc, nd, ne, nf = self._bound(na, nb, nc, nd, ne, nf)  # P bounded (module doc)
        # θ onto its box in the metric of P⁻¹ (module doc); inside (the usual tick) as it is
        n0, n1, n2 = self._project((n0, n1, n2), (na, nb, nc, nd, ne, nf))
        if not (
            _isfinite(err)
            and _isfinite(n0)
            and _isfinite(n1)
            and _isfinite(n2)
            and _isfinite(na)
            and _isfinite(nb)
            and _isfinite(nc)
            and _isfinite(nd)
            and _isfinite(ne)
            and _isfinite(nf)
        ):
            return 0.0
        self.t0, self.t1, self.t2 = n0, n1, n2
        self.p00, self.p01, self.p02 = na, nb, nc
        self.p11, self.p12, self.p22 = nd, ne, nf
        if w != 1.0:
            err = err / w
        self.e_prev = err
        return err


def batch_least_squares(
    theta0: ArrayLike,
    p0_diag: ArrayLike,
    phi: ArrayLike,
    y: ArrayLike,
    w: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray]:
    """What RLS started at (θ₀, P₀) reaches after all rows, without perturbation.

    ``θ = (P₀⁻¹ + ΦᵀΦ)⁻¹ (P₀⁻¹ θ₀ + Φᵀ y)``, ``P = (P₀⁻¹ + ΦᵀΦ)⁻¹``. Used to (re-)run the
    estimate from the contact onset over buffered samples in one step. ``w`` (per row)
    scales row i of Φ and y by ``w[i]`` (as ``Sprls3.update(..., w)``).
    """
    th0 = np.asarray(theta0, dtype=np.float64).reshape(-1)
    p0_inv = np.diag(1.0 / np.asarray(p0_diag, dtype=np.float64).reshape(-1))
    ph = np.asarray(phi, dtype=np.float64).reshape(-1, th0.size)
    yy = np.asarray(y, dtype=np.float64).reshape(-1)
    if w is not None:
        ww = np.asarray(w, dtype=np.float64).reshape(-1)
        ph = ph * ww[:, None]
        yy = yy * ww
    info = p0_inv + ph.T @ ph
    rhs = p0_inv @ th0 + ph.T @ yy
    P = np.linalg.inv(info)
    theta = P @ rhs
    return theta, 0.5 * (P + P.T)
