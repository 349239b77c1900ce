"""6-DOF position-based admittance, paper eq. (10)-(11), with SO(3) orientation.

Translation (per world axis, decoupled, isotropic gains)::

    f_net = M_c ẍ + B_c ẋ                                        (10)

Rotation (world-frame angular velocity ω, isotropic inertia)::

    τ_net = M_o ω̇ + B_o ω                                        (11)

Sign convention (docs/DESIGN.md): forces are *the force the environment exerts on the tool*,
so the paper's ``f_h − f_e`` is ``f_operator_N + f_env_N`` here; :meth:`Admittance.step`
takes that net wrench (``f_N``, ``tau_Nm``) directly.

Discretisation: the net wrench is held constant over one step (zero-order hold) and the
linear mass-damper is integrated *exactly*; with ``a = exp(−B dt / M)`` and
``c = (M/B)(1 − a)``::

    v⁺ = a v + (1 − a) u / B
    x⁺ = x + c v + (u / B)(dt − c)

which is unconditionally stable for any ``dt``. The rotation increment is the exact
integral of ω over the step, ``Δφ = c ω + (τ/B_o)(dt − c)`` (world axes), applied with
the exponential map, ``q⁺ = exp(Δφ/2) ⊗ q`` (left multiplication: ω is in world axes),
then renormalised. For a constant rate this is the closed-form rotation; no Euler angles.

The state is the tool-tip pose ``p_W_tip_m`` / ``quat_W_tool_wxyz`` (w, x, y, z) and
the twist ``v_W_tip_m_per_s`` / ``omega_W_rad_per_s``. Rotation is about the tool tip
(translation and rotation are decoupled, as in the paper). Internally plain floats are
used: one step costs a few microseconds and allocates no numpy arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from mmt.core.configio import require_positive
from mmt.core.errors import ConfigError

__all__ = [
    "Admittance",
    "AdmittanceConfig",
    "AdmittanceState",
    "VecLike",
    "quat_exp_wxyz",
    "quat_log_wxyz",
    "quat_mul_wxyz",
    "quat_to_rotmat",
]

FloatArray = npt.NDArray[np.float64]
Vec3 = tuple[float, float, float]
#: what the APIs accept for a small vector: a tuple/list of floats or a numpy array
VecLike = Sequence[float] | npt.NDArray[np.floating[Any]]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class AdmittanceConfig:
    """Virtual mass/damping of eq. (10)-(11). Defaults: the paper's MMT values."""

    mass_kg: float = 5.0
    damping_N_s_per_m: float = 1.0
    inertia_kg_m2: float = 0.1
    rot_damping_N_m_s_per_rad: float = 0.05

    def __post_init__(self) -> None:
        require_positive("mass_kg", self.mass_kg)
        require_positive("damping_N_s_per_m", self.damping_N_s_per_m)
        require_positive("inertia_kg_m2", self.inertia_kg_m2)
        require_positive("rot_damping_N_m_s_per_rad", self.rot_damping_N_m_s_per_rad)

    @classmethod
    def mmt(cls) -> AdmittanceConfig:
        """Paper sec. IV: M_c = 5 kg, B_c = 1 Ns/m, M_o = 0.1 kg·m², B_o = 0.05 N·m·s/rad."""
        return cls()

    @classmethod
    def baseline(cls) -> AdmittanceConfig:
        """Paper sec. V-B3 force-exchange baseline: M_c = 10, B_c = 10, M_o = 0.2, B_o = 0.5."""
        return cls(10.0, 10.0, 0.2, 0.5)

    @classmethod
    def preset(cls, name: str) -> AdmittanceConfig:
        """``"mmt"`` or ``"baseline"`` (a scheme names its own: ``Scheme.admittance_preset``)."""
        if name == "mmt":
            return cls.mmt()
        if name == "baseline":
            return cls.baseline()
        raise ConfigError(f"admittance preset: unknown {name!r} (known: mmt, baseline)")


class AdmittanceState(NamedTuple):
    """Pose and twist after a step, as plain float tuples (world frame)."""

    p_W_tip_m: Vec3
    quat_W_tool_wxyz: Quat
    v_W_tip_m_per_s: Vec3
    omega_W_rad_per_s: Vec3


# ---------------------------------------------------------------- quaternion helpers


def quat_mul_wxyz(a: VecLike, b: VecLike) -> Quat:
    """Hamilton product ``a ⊗ b`` of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_exp_wxyz(phi: VecLike) -> Quat:
    """Unit quaternion of the rotation vector ``phi`` (rad): ``exp(phi/2)``."""
    x, y, z = phi[0], phi[1], phi[2]
    angle = math.sqrt(x * x + y * y + z * z)
    half = 0.5 * angle
    if angle < 1e-8:
        s = 0.5 - angle * angle / 48.0  # sin(θ/2)/θ series
    else:
        s = math.sin(half) / angle
    return (math.cos(half), s * x, s * y, s * z)


def quat_log_wxyz(q: VecLike) -> Vec3:
    """Rotation vector (rad, angle in [0, π]) of the unit quaternion ``q``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        k = 2.0 / w if w > 0 else 0.0
    else:
        k = 2.0 * math.atan2(n, w) / n
    return (k * x, k * y, k * z)


def quat_to_rotmat(q: VecLike) -> FloatArray:
    """3×3 rotation matrix ``R_W_tool`` of the (w, x, y, z) quaternion ``q``.

    ``q`` need not be normalised: ``s = 2/‖q‖²`` scales the products, so a quaternion that
    drifted off the unit sphere still gives an orthonormal matrix. Raises ValueError for a
    zero or non-finite ``q``.
    """
    w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    n2 = w * w + x * x + y * y + z * z
    if not math.isfinite(n2) or n2 < 1e-18:
        raise ValueError("quaternion: zero or non-finite")
    s = 2.0 / n2
    # one flat list, then the (3, 3) view: a nested list costs numpy a recursive scan
    return np.array([
        1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y),
        s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x),
        s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y),
    ]).reshape(3, 3)  # fmt: skip


def _coeffs(m: float, b: float, dt: float) -> tuple[float, float, float, float]:
    """(a, 1 − a, c, dt − c) of the exact ZOH mass-damper step."""
    r = b * dt / m
    a = math.exp(-r)
    one_minus_a = -math.expm1(-r)
    c = (m / b) * one_minus_a
    return a, one_minus_a, c, dt - c


class Admittance:
    """6-DOF admittance integrator (eq. 10-11), exact ZOH, orientation on SO(3)."""

    def __init__(
        self,
        config: AdmittanceConfig | None = None,
        p_W_tip_m: VecLike = (0.0, 0.0, 0.0),
        quat_W_tool_wxyz: VecLike = (1.0, 0.0, 0.0, 0.0),
    ) -> None:
        self.config = config if config is not None else AdmittanceConfig()
        self._dt = -1.0
        self._ct = (0.0, 0.0, 0.0, 0.0)
        self._co = (0.0, 0.0, 0.0, 0.0)
        self.reset(p_W_tip_m, quat_W_tool_wxyz)

    def reset(
        self,
        p_W_tip_m: VecLike,
        quat_W_tool_wxyz: VecLike,
        v_W_tip_m_per_s: VecLike = (0.0, 0.0, 0.0),
        omega_W_rad_per_s: VecLike = (0.0, 0.0, 0.0),
    ) -> None:
        """Set pose and twist (the quaternion is normalised)."""
        if len(p_W_tip_m) != 3 or len(quat_W_tool_wxyz) != 4:
            raise ValueError("reset: expected p (3,) and quat (4,)")
        w, x, y, z = (float(c) for c in quat_W_tool_wxyz)
        n = math.sqrt(w * w + x * x + y * y + z * z)
        if not n > 0 or not math.isfinite(n):
            raise ValueError("reset: quaternion must be finite and non-zero")
        self._p = [float(c) for c in p_W_tip_m]
        self._q: Quat = (w / n, x / n, y / n, z / n)
        self._v = [float(c) for c in v_W_tip_m_per_s]
        self._w = [float(c) for c in omega_W_rad_per_s]

    def step(self, f_N: VecLike, tau_Nm: VecLike, dt_s: float) -> AdmittanceState:
        """Advance by ``dt_s`` under the net wrench (``f_h − f_e`` of the paper).

        ``f_N``/``tau_Nm``: (3,) world axes, held constant over the step. Returns the
        new :class:`AdmittanceState`.
        """
        if dt_s != self._dt:
            if not dt_s > 0:
                raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
            cfg = self.config
            self._ct = _coeffs(cfg.mass_kg, cfg.damping_N_s_per_m, dt_s)
            self._co = _coeffs(cfg.inertia_kg_m2, cfg.rot_damping_N_m_s_per_rad, dt_s)
            self._dt = dt_s
        a, b1, c, d = self._ct
        inv_b = 1.0 / self.config.damping_N_s_per_m
        p, v = self._p, self._v
        for i in range(3):
            u = float(f_N[i]) * inv_b
            vi = v[i]
            p[i] += c * vi + u * d
            v[i] = a * vi + b1 * u
        a, b1, c, d = self._co
        inv_b = 1.0 / self.config.rot_damping_N_m_s_per_rad
        w = self._w
        phi = [0.0, 0.0, 0.0]
        for i in range(3):
            u = float(tau_Nm[i]) * inv_b
            wi = w[i]
            phi[i] = c * wi + u * d
            w[i] = a * wi + b1 * u
        q = quat_mul_wxyz(quat_exp_wxyz(phi), self._q)
        n = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        self._q = (q[0] * n, q[1] * n, q[2] * n, q[3] * n)
        return self.state

    @property
    def state(self) -> AdmittanceState:
        p, v, w = self._p, self._v, self._w
        return AdmittanceState((p[0], p[1], p[2]), self._q, (v[0], v[1], v[2]), (w[0], w[1], w[2]))

    @property
    def p_W_tip_m(self) -> FloatArray:
        return np.array(self._p)

    @property
    def quat_W_tool_wxyz(self) -> FloatArray:
        return np.array(self._q)

    @property
    def v_W_tip_m_per_s(self) -> FloatArray:
        return np.array(self._v)

    @property
    def omega_W_rad_per_s(self) -> FloatArray:
        return np.array(self._w)

    @property
    def R_W_tool(self) -> FloatArray:
        return quat_to_rotmat(self._q)
