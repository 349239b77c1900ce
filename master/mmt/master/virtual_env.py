"""Local virtual environment (VE) of the master, paper eq. (12)-(13).

Per world axis ``i`` the latest estimate gives the selected model (0 none, 1 KV, 2 HC),
its parameters, a contact flag, a contact origin ``o_i`` and the contact-force direction
``d_i`` (±1, docs/DESIGN.md). The VE renders from the *master's own* state::

    δx_i  = −d_i (p_i − o_i)          penetration (m), p = master tool-tip position
    δẋ_i  = −d_i v_i                  penetration rate, v = master velocity
    KV (1):  m_i = K δx + B δẋ⁺                     for δx ≥ 0, else 0
    HC (2):  m_i = K δxⁿ (1 + (B/K) δẋ⁺)            for δx > 0, else 0,  K = e^{θ₀}
    f̂_i   = d_i m_i                                  (eq. 12, force on the tool)
    τ̂     = r × f̂,  r = R_W_tool r_tool              (eq. 13, about the wrist)

Contact-origin policies (``VirtualEnvConfig.origin_policy``):

- ``"slave_origin"`` (default): ``o_i`` is the contact origin the slave's estimator
  reports, so master and slave agree on where the object is, whatever the delay.
- ``"paper"``: the penetration is zeroed when the first estimate of a contact arrives
  (``o_i`` := the master's position at that tick, kept until the contact flag drops).

Blending (no perceivable steps). The rendered force is ``f̂_i = g (d_i s_i m_i + h_i)``:
``s_i`` is a gain and ``h_i`` a held residual. When a new estimate changes the law at the
current penetration, ``s_i``/``h_i`` are reset so that ``f̂`` is continuous; then, every
tick, ``h_i`` decays to 0 and ``s_i`` moves to 1, together by at most
``blend_fraction·|f̂_i| + blend_floor_N`` per tick. So a parameter update (including a
model switch, a contact onset under delay, or a contact loss reported by the slave)
never steps the force by more than the force JND (10 %, default ``blend_fraction`` 0.08
plus a 0.02 N floor below the absolute detection threshold). Motion of the master
changes ``m_i`` immediately (the haptic loop is not low-passed). When the master leaves
the object, ``δx ≤ 0`` gives ``m_i = 0``: the unilateral law releases it, without pull
(damping acts only while pushing in).

Contact onset: when the first estimate of a contact arrives the master may already be
inside the reported surface (detection latency, delay). Instead of a force step (or a
gain ramping up from zero, which lets the master sink in unopposed and then throws it
back: an active, bouncing contact), the surface is shifted by ``Δ_i`` to where the master
is: ``δx_i = −d_i (p_i − o_i) − Δ_i``. The master feels the full stiffness at once, the
force starts from zero, and ``Δ_i`` shrinks to 0, so master and slave end up agreeing on
the surface. Under a long delay ``Δ`` is large (the operator's hand went on into what was
free space for it: centimetres at 1–2 s round trip), and how it shrinks is what the
operator feels for seconds. It shrinks at a speed ``w_i`` (the surface moves out toward
the master at ``w_i``), per tick::

    w* = min(budget_N / (k_eff T),  w_cruise,  sqrt(2 a Δ)),   0 if the master is off it
    w ← min(w + a T, w*);   Δ ← Δ − min(Δ, w T)                                   (V1)
    δẋ_i = −d_i v_i + w_i                                                          (V2)
    w_cruise = clip(Δ₀ / reconcile_s, min_shift_rate, max_shift_rate)             (V4)

``budget_N = blend_fraction·|f̂| + floor`` (≤ a JND of force per tick, as before),
``k_eff`` the law's stiffness at δx, ``a = shift_accel_m_per_s2``, ``Δ₀`` the offset
set at the onset. Reasons: a speed that followed the per-tick force budget rose and fell
with the force, i.e. with the master's own bounce on the stiff surface (5 kg, 1 N·s/m
admittance), and pumped it: the master bounced for most of a second and the slave, one
delay later, lifted off and restarted its estimate. With (V1) the surface starts and
stops smoothly, cruises at a constant speed and waits while the master is off it. (V2):
the damping acts on the penetration rate into the moving surface (riding it is not
pushing in). (V4): a surface moving out at ``w`` must push the operator's hand back at
``w``, which a force-regulating hand resists with an extra force that grows with ``w``;
so the cruise is slow enough to stay near a JND of extra force for the offsets of a 1 s
round trip, and fast enough to take out the offsets of a 2 s one within the hold
(``reconcile_s``). The minimum rate (10 mm/s) only hurries offsets too small to be felt
for long; it must not bind at a 1 s round trip: the silicone cube's offset there is 26
mm, and at the former 15 mm/s minimum (instead of 26 mm / 2.5 s = 10.4 mm/s) the
simulated hand (force gain k_f = 0.01 m/(N s), extra force w / k_f) pressed the rendered
force to 9.03-9.10 N over its settled 8.0 N (seeds 1-3, 2026-12-15), the contact force
peak over steady 1.192 / 1.206 / 1.214 against issue 15's 1.2; at 10.4 mm/s 8.89-8.93 N
and 1.185 / 1.185 / 1.183. Offsets of 37.5 mm and more (a 2 s round trip's) cruise as
before; an 8 mm/s minimum left seed 2's settled master-slave position error at 0.50 mm
(0.015 mm at 10 mm/s). (V5): a master that moves off the shifted surface (back out of
the object) takes the surface along, ``Δ ← max(0, Δ + δx)`` for ``δx < 0``, without a
force (it is at ``δx = 0``): a surface left deeper than a master inside the object
rendered nothing there. (V3): when the slave refits the origin of the contact (an
estimate with the same direction and a new ``origin_m``) while the master presses on the
shifted surface, and the new origin would put the master outside it, the offset takes
the change instead, ``Δ' = max(0, Δ + d (o' − o))``: before, the master fell onto the
new surface.

Confirmation (issue 13): a contact is rendered in full only once the slave's estimator
confirms it as persistent (``EnvironmentEstimate.confirmed``). A *tentative* contact
(detected, not yet confirmed) is rendered from the same onset as a confirmed one, but its
force magnitude is capped at ``tentative_force_N`` (default 0.4 N: below the 0.5 N the
project accepts as a phantom force, issue 13), or at the force already being rendered on
the axis when the contact started, if larger (a re-touch of a kept model, no step down).
So a transient the estimator drops within its persistence window (a ringing of the tool
mount read as force) can at most be felt as a sub-threshold touch, while a real contact
brakes the master from its detection on instead of ``confirm_time_s`` later (the master
otherwise sinks unopposed for that time, and the slave follows it deeper: a larger onset
force peak). A tentative model ends with its contact (never kept after the slave left):
its force is blended out within the JND budget. At confirmation the cap goes: the surface
is shifted (as at an onset, below) so that the full stiffness acts at once from the
capped force. ``tentative_force_N = 0`` renders nothing before confirmation. If the slave
withdraws the confirmation of a confirmed, rendered contact (contact still flagged, no
longer confirmed: a new contact on that axis), the model is dropped and its force blended
out within the JND budget.

Contact end: when the slave reports that it left the object, the VE keeps the object's
model (the object is still there: the master may come back before the slave does, e.g.
under delay) until the master is ``release_distance_m`` outside it or ``keep_s`` passed;
then the model is forgotten (its force, if any, blended out).

Link loss: :meth:`VirtualEnvironment.fade_out` multiplies the output by ``g`` that decays
as ``exp(−t/fade_tau_s)`` (2 %/tick by default, far below the JND) and snaps to 0 below
``1e-3``; the next new estimate ends the fade and blends back in from the faded force.

The two laws are implemented locally (:func:`kv_force_mag`, :func:`hc_force_mag`) on
plain floats for speed; they are the same unilateral laws as ``mmt.core.models`` (eq. 1, 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from mmt.core.admittance import VecLike
from mmt.core.configio import require_nonnegative, require_positive, require_range
from mmt.core.errors import ConfigError
from mmt.core.models import HC_SOUND_EXPONENT
from mmt.core.perception import JND_FRACTION

__all__ = [
    "EstimateLike",
    "VeModel",
    "VeOutput",
    "VirtualEnvConfig",
    "VirtualEnvironment",
    "hc_force_mag",
    "kv_force_mag",
    "rotate_wxyz",
]

MODEL_NONE, MODEL_KV, MODEL_HC = 0, 1, 2
Vec3 = tuple[float, float, float]


class EstimateLike(Protocol):
    """What the VE reads from an estimate (``messages.EnvironmentEstimate`` fits)."""

    @property
    def model(self) -> Any: ...  # (3,) int 0/1/2
    @property
    def theta_kv(self) -> Any: ...  # (3, 2) [K, B]
    @property
    def theta_hc(self) -> Any: ...  # (3, 3) [ln K, B/K, n]
    @property
    def contact(self) -> Any: ...  # (3,) bool
    @property
    def origin_m(self) -> Any: ...  # (3,)
    @property
    def direction(self) -> Any: ...  # (3,) int ±1 (0 = unknown)


@dataclass(frozen=True)
class VeModel:
    """Plain-array estimate (same fields as ``EnvironmentEstimate``), for tests/tools."""

    model: npt.NDArray[np.int8]
    theta_kv: npt.NDArray[np.float64]
    theta_hc: npt.NDArray[np.float64]
    contact: npt.NDArray[np.bool_]
    origin_m: npt.NDArray[np.float64]
    direction: npt.NDArray[np.int8]

    @classmethod
    def single_axis(
        cls,
        axis: int,
        model: int,
        *,
        kv: VecLike = (0.0, 0.0),
        hc: VecLike = (0.0, 0.0, 1.0),
        origin_m: float = 0.0,
        direction: int = 1,
        contact: bool = True,
    ) -> VeModel:
        """An estimate with contact on one axis only (others: no model)."""
        m = np.zeros(3, np.int8)
        m[axis] = model
        tkv = np.zeros((3, 2))
        tkv[axis] = kv
        thc = np.zeros((3, 3))
        thc[:, 2] = 1.0
        thc[axis] = hc
        c = np.zeros(3, bool)
        c[axis] = contact
        o = np.zeros(3)
        o[axis] = origin_m
        d = np.zeros(3, np.int8)
        d[axis] = direction
        return cls(m, tkv, thc, c, o, d)


_TOUCH_M = 1e-6
"""The master counts as touching the shifted surface down to this far outside it (m)."""

# HC exponent n is clamped to the range the wire accepts for an EnvironmentEstimate
_N_LO, _N_HI = HC_SOUND_EXPONENT


@dataclass(frozen=True)
class VirtualEnvConfig:
    """VE settings. ``r_tool_m``: wrist → tool tip in the tool frame (m)."""

    origin_policy: Literal["slave_origin", "paper"] = "slave_origin"
    blend_fraction: float = 0.08
    blend_floor_N: float = 0.02
    fade_tau_s: float = 0.05
    max_force_N: float = 200.0
    max_gain: float = 4.0
    r_tool_m: tuple[float, float, float] = (0.0, 0.0, 0.1)
    release_distance_m: float = 0.003
    keep_s: float = 0.5
    max_shift_rate_m_per_s: float = 0.05
    min_shift_rate_m_per_s: float = 0.010
    reconcile_s: float = 2.5
    shift_accel_m_per_s2: float = 0.1
    tentative_force_N: float = 0.4

    def __post_init__(self) -> None:
        require_nonnegative("tentative_force_N", self.tentative_force_N)
        require_range("blend_fraction", self.blend_fraction, 1e-6, JND_FRACTION)
        require_nonnegative("release_distance_m", self.release_distance_m)
        require_nonnegative("keep_s", self.keep_s)
        require_positive("max_shift_rate_m_per_s", self.max_shift_rate_m_per_s)
        require_positive("shift_accel_m_per_s2", self.shift_accel_m_per_s2)
        require_positive("reconcile_s", self.reconcile_s)
        require_positive("min_shift_rate_m_per_s", self.min_shift_rate_m_per_s)
        if self.min_shift_rate_m_per_s > self.max_shift_rate_m_per_s:
            raise ConfigError("min_shift_rate_m_per_s: must be <= max_shift_rate_m_per_s")
        require_nonnegative("blend_floor_N", self.blend_floor_N)
        require_positive("fade_tau_s", self.fade_tau_s)
        require_positive("max_force_N", self.max_force_N)
        if not self.max_gain >= 1.0:
            raise ConfigError(f"max_gain: must be >= 1, got {self.max_gain!r}")
        for v in self.r_tool_m:
            if not math.isfinite(v):
                raise ConfigError(f"r_tool_m: must be finite, got {self.r_tool_m!r}")


class VeOutput(NamedTuple):
    """One rendered sample (world axes at the tool tip / wrist)."""

    f_env_N: Vec3  # f̂: force of the virtual object on the tool
    tau_env_Nm: Vec3  # τ̂ = r × f̂ about the wrist
    penetration_m: Vec3  # δx per axis (0 where no model)
    model: tuple[int, int, int]  # model code being rendered per axis


def kv_force_mag(k: float, b: float, dx: float, dxdot: float) -> float:
    """Eq. (1), unilateral: ``K δx + B δẋ⁺`` for δx ≥ 0, else 0."""
    if dx < 0.0:
        return 0.0
    return k * dx + (b * dxdot if dxdot > 0.0 else 0.0)


def hc_force_mag(k: float, b_over_k: float, n: float, dx: float, dxdot: float) -> float:
    """Eq. (2), unilateral: ``K δxⁿ (1 + (B/K) δẋ⁺)`` for δx > 0, else 0."""
    if dx <= 0.0:
        return 0.0
    f = k * dx**n
    if dxdot > 0.0:
        f *= 1.0 + b_over_k * dxdot
    return f


def rotate_wxyz(q: VecLike, v: VecLike) -> Vec3:
    """``R(q) v`` for a (w, x, y, z) unit quaternion, on floats."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    vx, vy, vz = v[0], v[1], v[2]
    # t = 2 (q_vec × v); v' = v + w t + q_vec × t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


class VirtualEnvironment:
    """Renders f̂, τ̂ from the latest estimate and the master's state (see module doc)."""

    def __init__(self, config: VirtualEnvConfig | None = None, dt_s: float = 0.001) -> None:
        self.config = config if config is not None else VirtualEnvConfig()
        require_positive("dt_s", dt_s)
        self.dt_s = dt_s
        self._fade_factor = math.exp(-dt_s / self.config.fade_tau_s)
        self.reset()

    def reset(self) -> None:
        """Forget all models (no force)."""
        self._code = [0, 0, 0]
        self._p1 = [0.0, 0.0, 0.0]  # KV: K     HC: K = e^θ0
        self._p2 = [0.0, 0.0, 0.0]  # KV: B     HC: B/K
        self._p3 = [1.0, 1.0, 1.0]  # HC: n
        self._origin = [0.0, 0.0, 0.0]
        self._dir = [0, 0, 0]
        self._contact = [False, False, False]
        self._s = [1.0, 1.0, 1.0]
        self._h = [0.0, 0.0, 0.0]
        self._moved = [False, False, False]  # blend changed s/h after the last render
        self._g = 1.0
        self._fading = False
        self._last: object | None = None
        self.n_updates = 0
        self._shift = [0.0, 0.0, 0.0]  # onset offset Δ_i ≥ 0 (m), see module doc
        self._w = [0.0, 0.0, 0.0]  # the speed w_i ≥ 0 (m/s) at which Δ_i shrinks (eq. V1)
        self._w_cap = [0.0, 0.0, 0.0]  # its cruise speed for this offset (eq. V4)
        self._released = [False, False, False]
        self._released_ticks = [0, 0, 0]
        # per axis: the model rendered is a tentative contact (not yet confirmed), its
        # force capped at _cap (module doc, confirmation)
        self._tent = [False, False, False]
        self._cap = [math.inf, math.inf, math.inf]
        self._cap_decays = [False, False, False]

    # ------------------------------------------------------------------ state
    @property
    def fading(self) -> bool:
        """True after :meth:`fade_out` until the next new estimate."""
        return self._fading

    @property
    def fade_gain(self) -> float:
        return self._g

    @property
    def settled(self) -> bool:
        """True when no blend is in progress (rendered force = contact model)."""
        return self._g == 1.0 and all(
            (s == 1.0 or c == 0) and h == 0.0
            for s, h, c in zip(self._s, self._h, self._code, strict=True)
        )

    @property
    def active_contact(self) -> tuple[bool, bool, bool]:
        """Per axis: a contact model the slave currently confirms is rendered (not a model
        kept after the slave left, not faded out). Sent to the slave (``ve_contact``)."""
        live = self._g > 0.5
        c, r, t = self._code, self._released, self._tent
        return (
            live and c[0] != MODEL_NONE and not r[0] and not t[0],
            live and c[1] != MODEL_NONE and not r[1] and not t[1],
            live and c[2] != MODEL_NONE and not r[2] and not t[2],
        )

    def fade_out(self) -> None:
        """Start fading the rendered force to zero (link lost); no step above the JND."""
        self._fading = True

    # --------------------------------------------------------------- helpers
    def _mag(self, i: int, p: float, v: float) -> tuple[float, float]:
        """(model magnitude m_i, penetration δx_i) on axis i."""
        code = self._code[i]
        if code == MODEL_NONE:
            return 0.0, 0.0
        d = self._dir[i]
        dx = -d * (p - self._origin[i]) - self._shift[i]
        # the rate into the *shifted* surface: δẋ = −d v − Δ̇, and Δ̇ = −w while the
        # onset offset shrinks at w (eq. V2); the damping acts on pushing into the surface
        # as it moves, not on riding it
        dxdot = -d * v + self._w[i]
        if code == MODEL_KV:
            m = kv_force_mag(self._p1[i], self._p2[i], dx, dxdot)
        else:
            m = hc_force_mag(self._p1[i], self._p2[i], self._p3[i], dx, dxdot)
        cap = self.config.max_force_N
        return (m if m < cap else cap), dx

    def _apply(self, est: EstimateLike, p: VecLike, v: VecLike) -> None:
        """Install a new estimate keeping the rendered force continuous."""
        cfg = self.config
        model = np.asarray(est.model).tolist()
        tkv = np.asarray(est.theta_kv, dtype=float).tolist()
        thc = np.asarray(est.theta_hc, dtype=float).tolist()
        contact = np.asarray(est.contact).tolist()
        # only contacts the slave confirms as persistent are rendered (issue 13); an
        # estimate without the flag (VeModel, tools) counts its contacts as confirmed
        conf_raw = getattr(est, "confirmed", None)
        confirmed = contact if conf_raw is None else np.asarray(conf_raw).tolist()
        render_tentative = cfg.tentative_force_N > 0.0
        origin = np.asarray(est.origin_m, dtype=float).tolist()
        direction = np.asarray(est.direction).tolist()
        g = self._g
        for i in range(3):
            pi, vi = float(p[i]), float(v[i])
            m_old, _ = self._mag(i, pi, vi)
            r_old = g * (self._dir[i] * self._s[i] * m_old + self._h[i])
            if self._tent[i] and abs(r_old) > self._cap[i]:
                r_old = math.copysign(self._cap[i], r_old)  # as rendered (step())
            # no blend step already scheduled for this tick (else steps would add up)
            settled = not self._moved[i] and self._h[i] == 0.0 and self._s[i] == 1.0
            d = int(direction[i])
            code = int(model[i])
            conf_i = bool(confirmed[i])
            valid = bool(contact[i]) and d in (-1, 1) and code in (MODEL_KV, MODEL_HC)
            if (
                valid
                and not conf_i
                and self._code[i] != MODEL_NONE
                and not self._tent[i]
                and not self._released[i]
            ):
                # the slave withdrew its confirmation of the contact being rendered (a
                # new contact on the axis): blend the old force out at the JND rate
                self._forget(i, r_old)
                continue
            in_contact = valid and (conf_i or render_tentative)
            if not in_contact and self._code[i] != MODEL_NONE:
                if self._tent[i] or (contact[i] and not conf_i and not self._released[i]):
                    # a tentative contact ended (never confirmed: e.g. a ringing), or the
                    # confirmation was withdrawn: no object there; blend the force out
                    # at the JND rate (_forget)
                    self._forget(i, r_old)
                    continue
                # the slave left the object: keep its model (the object is still there)
                # until the master leaves it too or keep_s passes (see module doc)
                if not self._released[i]:
                    self._released[i] = True
                    self._released_ticks[i] = 0
                continue
            onset = in_contact and (self._code[i] == MODEL_NONE or self._released[i])
            # the cap goes at confirmation: re-shift the surface as at an onset, so the
            # full stiffness acts at once from the (capped) force being rendered
            confirming = in_contact and conf_i and self._tent[i]
            tent_before = self._tent[i]
            kept_before = self._released[i]
            self._released[i] = False
            if not in_contact:
                code = MODEL_NONE
            # parameters, sanitised (never NaN, never negative stiffness/damping)
            if code == MODEL_KV:
                k, b = tkv[i][0], tkv[i][1]
                p1 = k if k > 0.0 else 0.0
                p2 = b if b > 0.0 else 0.0
                p3 = 1.0
            elif code == MODEL_HC:
                lnk, bk, n = thc[i][0], thc[i][1], thc[i][2]
                p1 = math.exp(min(lnk, 30.0))
                p2 = bk if bk > 0.0 else 0.0
                p3 = min(max(n, _N_LO), _N_HI)  # the wire's sound range
            else:
                p1, p2, p3 = 0.0, 0.0, 1.0
            if not all(math.isfinite(x) for x in (p1, p2, p3, origin[i])):
                code, p1, p2, p3 = MODEL_NONE, 0.0, 0.0, 1.0
                onset = confirming = False
            if code == MODEL_NONE:
                self._tent[i], self._cap[i] = False, math.inf
            elif not conf_i:
                if onset or not tent_before:  # cap: no step down from the force rendered
                    self._cap[i] = max(cfg.tentative_force_N, abs(r_old))
                    # a kept model's force stays (the object is there); anything else
                    # (a residual being blended out) comes down to the cap at the JND rate
                    self._cap_decays[i] = not kept_before
                self._tent[i] = True
            else:
                self._tent[i], self._cap[i] = False, math.inf
            if code != MODEL_NONE:
                if cfg.origin_policy == "slave_origin":
                    o_old = self._origin[i]
                    if (
                        not (onset or confirming)
                        and self._shift[i] > 0.0
                        and self._dir[i] == d
                        and -d * (pi - o_old) - self._shift[i] > 0.0  # inside it now
                        and -d * (pi - origin[i]) - self._shift[i] <= 0.0  # outside after
                    ):
                        # during an onset offset the slave refitted the origin of the
                        # contact so far into the object that the master, pressing on the
                        # surface, would be outside it: it would be left in free space at
                        # once (its force blended out) and fall onto the new surface. The
                        # surface stays where it is instead and the offset takes the
                        # change, Δ' = max(0, Δ + d (o' − o)) (eq. V3: it only shrinks,
                        # so the master ends on the new surface sooner); only the part
                        # beyond Δ moves the surface now (blended below). Any other refit
                        # is blended in by the gain as before.
                        self._shift[i] = max(0.0, self._shift[i] + d * (origin[i] - o_old))
                    self._origin[i] = origin[i]
                elif onset or self._dir[i] != d:
                    self._origin[i] = pi  # paper: zero the penetration at first estimate
            self._code[i], self._p1[i], self._p2[i], self._p3[i] = code, p1, p2, p3
            self._dir[i] = d if code != MODEL_NONE else 0
            self._contact[i] = code != MODEL_NONE
            if onset or confirming:
                # new contact: the master may already be inside the reported surface
                # (detection latency, delay). Shift the surface by Δ so the force starts
                # from the current one with the full stiffness; Δ then shrinks at a
                # JND-limited rate (step()).
                # Δ such that the static law at the master's penetration gives |r_old|
                # (0 N at a fresh touch; the force being rendered at a re-touch)
                self._shift[i] = 0.0
                self._w[i] = 0.0
                dx_full = -d * (pi - self._origin[i])
                dx_keep = self._static_depth(i, d * r_old)
                if dx_full > dx_keep:
                    self._shift[i] = dx_full - dx_keep + 1e-9
                # eq. (V4): the offset is taken out in reconcile_s at a constant speed
                # (within [min, max] shift rate), whatever its size
                self._w_cap[i] = min(
                    max(self._shift[i] / cfg.reconcile_s, cfg.min_shift_rate_m_per_s),
                    cfg.max_shift_rate_m_per_s,
                )
                self._s[i], self._h[i] = 1.0, 0.0
                m_new, _ = self._mag(i, pi, vi)
                self._h[i] = r_old - self._dir[i] * m_new
                continue
            if code == MODEL_NONE:
                self._shift[i] = 0.0
                self._w[i] = 0.0
            m_new, _ = self._mag(i, pi, vi)
            f_new = self._dir[i] * m_new
            small = abs(f_new - r_old) <= cfg.blend_fraction * abs(r_old) + cfg.blend_floor_N
            if small and settled and g == 1.0:
                self._s[i], self._h[i] = 1.0, 0.0  # within the JND: take it at once
            elif m_new > 1e-9 and self._dir[i] * r_old > 0.0:
                s = min(self._dir[i] * r_old / m_new, cfg.max_gain)
                self._s[i] = s
                self._h[i] = r_old - self._dir[i] * s * m_new
            else:
                self._s[i] = 0.0
                self._h[i] = r_old
        self._g = 1.0
        self._fading = False
        self.n_updates += 1

    def _static_depth(self, i: int, force_N: float) -> float:
        """Penetration (m) at which axis i's static law gives ``force_N`` (0 if ≤ 0)."""
        if force_N <= 0.0 or self._p1[i] <= 0.0:
            return 0.0
        if self._code[i] == MODEL_KV:
            return force_N / self._p1[i]
        return float((force_N / self._p1[i]) ** (1.0 / self._p3[i]))

    def _shrink_shift(self, i: int, r: float, dx: float) -> None:
        """Move the onset offset Δ_i toward 0 by at most the JND budget of force."""
        cfg = self.config
        if self._code[i] == MODEL_KV:
            k_eff = self._p1[i]
        else:
            n = self._p3[i]
            k_eff = n * self._p1[i] * max(dx, 1e-4) ** (n - 1.0)
        budget_N = cfg.blend_fraction * abs(r) + cfg.blend_floor_N
        dt = self.dt_s
        a = cfg.shift_accel_m_per_s2
        # eq. (V1): the speed target — the JND budget of force per tick, the rate cap, a
        # braking curve that stops the surface at Δ = 0, and 0 while the master does not
        # press the shifted surface (it is not chased out of it)
        w_max = min(
            budget_N / max(k_eff, 1e-9) / dt,
            max(self._w_cap[i], cfg.min_shift_rate_m_per_s),
            math.sqrt(2.0 * a * self._shift[i]),
        )
        if dx < -_TOUCH_M:
            # the master left the shifted surface (by more than 1 µm): the surface does not
            # chase it (w → 0) but follows it out, Δ ← max(0, Δ + δx) (eq. V5): a master
            # backing out of the object meets the surface where it turns back, not deeper
            # (no force is created: δx = 0 there)
            self._shift[i] = max(0.0, self._shift[i] + dx)
            self._w[i] = 0.0
            if self._shift[i] < 1e-12:
                self._shift[i] = 0.0
            return
        w = min(self._w[i] + a * dt, w_max)  # accelerate at ≤ a, slow down at once
        step_m = min(self._shift[i], w * dt)
        self._w[i] = w
        self._shift[i] -= step_m
        if self._shift[i] < 1e-12:
            self._shift[i] = 0.0
            self._w[i] = 0.0

    def _forget(self, i: int, r: float) -> None:
        """Drop the kept model of axis i, blending its force (if any) out."""
        self._released[i] = False
        self._code[i] = MODEL_NONE
        self._dir[i] = 0
        self._contact[i] = False
        self._shift[i] = 0.0
        self._w[i] = 0.0
        self._s[i] = 0.0
        self._h[i] = r
        self._tent[i] = False
        self._cap[i] = math.inf

    # ------------------------------------------------------------------ step
    def step(
        self,
        p_W_tip_m: VecLike,
        v_W_tip_m_per_s: VecLike,
        quat_W_tool_wxyz: VecLike,
        estimate: EstimateLike | None = None,
    ) -> VeOutput:
        """Render one tick at the master state; ``estimate``: the latest received one.

        Passing the same estimate object again is a no-op (identity check), so the node
        may pass "the latest estimate" every tick. Returns :class:`VeOutput`.
        """
        if estimate is not None and estimate is not self._last:
            self._last = estimate
            self._apply(estimate, p_W_tip_m, v_W_tip_m_per_s)
        cfg = self.config
        g = self._g
        f = [0.0, 0.0, 0.0]
        pen = [0.0, 0.0, 0.0]
        s_, h_, dir_, moved = self._s, self._h, self._dir, self._moved
        for i in range(3):
            moved[i] = False
            m, dx = self._mag(i, float(p_W_tip_m[i]), float(v_W_tip_m_per_s[i]))
            d = dir_[i]
            s, h = s_[i], h_[i]
            r = g * (d * s * m + h)
            cap = self._cap[i]
            if r > cap or -r > cap:  # a tentative contact (module doc)
                r = math.copysign(cap, r)
            if self._tent[i] and self._cap_decays[i] and cap > cfg.tentative_force_N:
                cap -= cfg.blend_fraction * cap + cfg.blend_floor_N
                self._cap[i] = cap if cap > cfg.tentative_force_N else cfg.tentative_force_N
            f[i] = r
            pen[i] = dx
            if h != 0.0 or (s != 1.0 and d != 0):
                moved[i] = True
                # converge the blend: total change ≤ blend_fraction·|r| + floor per tick
                budget = (cfg.blend_fraction * abs(r) + cfg.blend_floor_N) / (g if g > 0 else 1)
                if h != 0.0:
                    dh = min(abs(h), budget)
                    h_[i] = h - math.copysign(dh, h)
                    budget -= dh
                if d != 0 and s != 1.0 and budget > 0.0:
                    if m <= 1e-12:
                        s_[i] = 1.0  # master outside: no force either way
                    else:
                        ds = min(abs(1.0 - s), budget / m)
                        s_[i] = s + math.copysign(ds, 1.0 - s)
            elif d == 0:
                s_[i] = 1.0
            if self._shift[i] > 0.0:
                self._shrink_shift(i, r, dx)
            if self._released[i]:
                self._released_ticks[i] += 1
                if dx + self._shift[i] < -cfg.release_distance_m or (
                    self._released_ticks[i] * self.dt_s > cfg.keep_s
                ):
                    self._forget(i, r)
        if self._fading and g > 0.0:
            g *= self._fade_factor
            self._g = g if g > 1e-3 else 0.0
        rx, ry, rz = rotate_wxyz(quat_W_tool_wxyz, cfg.r_tool_m)
        fx, fy, fz = f
        tau = (ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx)
        return VeOutput(
            (fx, fy, fz),
            tau,
            (pen[0], pen[1], pen[2]),
            (
                self._code[0],
                self._code[1],
                self._code[2],
            ),
        )
