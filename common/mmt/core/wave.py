"""Wave-variable teleoperation (Niemeyer & Slotine), per axis, pure and I/O-free.

References: G. Niemeyer, J.-J. E. Slotine, "Stable adaptive teleoperation", IEEE J. Oceanic
Eng. 16(1), 1991; G. Niemeyer, J.-J. E. Slotine, "Telemanipulation with time delays",
Int. J. Robotics Research 23(9), 2004 (wave integrals, filtering, impedance matching);
G. Niemeyer, PhD thesis, MIT 1996. Reflection coefficients as in transmission-line theory.

Sign conventions (DESIGN.md): every force here is *the force the environment exerts on the
tool* (``f_env_N``), world axes. The wave two-port uses the power-port forces
``F_m = −f_m`` (the force the master applies to the channel) and ``F_s = −f_s`` (the force
the channel applies to the slave, i.e. the slave's push on the environment), so that at
zero delay the channel is the identity ``ẋ_s = ẋ_m``, ``F_s = F_m`` (``f_m = f_s``).

Wave transform, impedance ``b`` > 0 per axis (N·s/m)::

    u = (b ẋ + F) / √(2b),   v = (b ẋ − F) / √(2b)                     (W1)
    ẋ F = ½ (u² − v²)        (power into the port = forward − returning wave power)  (W2)

u travels master → slave, v slave → master; the channel only delays them
(``u_s(k) = u_m(k − d)``, ``v_m(k) = v_s(k − d)``), so its stored energy
``Σ ½u_m² dt − Σ ½u_s² dt + Σ ½v_s² dt − Σ ½v_m² dt`` (the waves in flight) is ≥ 0 for any
constant delay: the channel is passive.

**Master side** (impedance causality: velocity in, force out), from (W1)::

    F_m = b ẋ_m − √(2b) v_m                                            (W3)
    u_m = √(2b) ẋ_m − v_m                                              (W4)
    f_m = −F_m − b_M ẋ_m = √(2b) v_m − (b + b_M) ẋ_m   rendered force  (W5)

``b_M`` is the master's *matching damper* (parallel, grounded; default ``b``). A light
master (device impedance Z_dev ≪ b) would reflect an arriving wave almost completely
(reflection coefficient (Z − b)/(Z + b) → −1), so a wave reflected by a wall would bounce
between the two ends every round trip. With ``b_M`` in parallel the line sees
``Z_dev + b_M`` and the reflection coefficient becomes ``Z_dev / (Z_dev + 2b)`` ≈ 0 at
``b_M = b``. It costs free-space drag ``b_M ẋ`` but no static force: the hold force, and
so the perceived stiffness, is unchanged.

**Slave side** (admittance causality: force in, velocity/position command out). The
channel's slave end drives a *virtual slave termination*: a mass ``M_s`` with the matching
damper b to ground, pushed by the port force and pushing on the environment through the
measured force; its velocity is the command (implicit Euler, k the tick)::

    F_port = √(2b) u_s − b ẋ_sd                     (port force, from W1)   (W6)
    M_s (ẋ_sd,k − ẋ_sd,k−1)/dt = F_port − b ẋ_sd,k − F_e,  F_e = −f_s (measured)
    ⇒ ẋ_sd,k = (M_s/dt ẋ_sd,k−1 + √(2b) u_s − F_e) / (M_s/dt + 2b)         (W7)
    v_s = (b ẋ_sd − F_port)/√(2b) = √(2b) ẋ_sd − u_s                        (W8)
    (M_s = 0: ẋ_sd = (√(2b) u_s − F_e)/(2b), v_s = −F_e/√(2b))              (W9)

*Why the mass.* With M_s = 0 the termination is a pure damper 2b between the measured
force and the velocity command: a force sample moves the next command by
``δẋ = δF/(2b)``, and the wrist sensor's inertia compensation (the tool's mass m_t times a
second difference of the rigid flange motion, a tick late: :mod:`mmt.slave.sensor`) reads
that jump back as ``m_t δẋ/dt``. The loop gain at the Nyquist frequency is
``m_t/(2b dt)`` ≈ 1.04 for m_t = 0.21 kg and b = 100 N·s/m: the slave rang at 500 Hz in
free space (±3 N measured, 0 J from the channel, which only sees waves) and the
sampled stiff-contact loop chattered on the plate. A termination mass makes the gain
``m_t/(M_s + 2b dt)`` (0.3 at M_s = 0.5 kg). The contact mode of the termination on an
object of stiffness K is ``√(K/M_s)`` with damping ratio ``b/√(K M_s)`` (steel plate, series
≈ 20 kN/m, M_s = 0.5 kg: 32 Hz, ζ ≈ 1), well inside the 1 kHz loop.

*Passivity* of the termination (the slave node logs ``F_e ẋ_sd`` as the channel's power
into the slave): ``F_e ẋ_sd = F_port ẋ_sd − b ẋ_sd² − M_s (ẋ_sd,k − ẋ_sd,k−1) ẋ_sd,k`` and
``M_s (ẋ_k − ẋ_k−1) ẋ_k ≥ ½ M_s (ẋ_k² − ẋ_k−1²)`` (implicit Euler), so the logged energy
into the slave never exceeds what the wave channel delivered, minus the damper's and
the mass's share: the termination is passive. (A low-pass filter on the measured force
would also break the 500 Hz loop but is not passive in this sense.)

*Matching.* The line sees ``M_s s + b + Z_s`` (Z_s: servoed slave and environment),
reflection coefficient ``(M_s s + Z_s)/(M_s s + Z_s + 2b)``: zero in free space below
``2b/M_s`` (400 rad/s at M_s = 0.5 kg, b = 100), where an unmatched, well-tracking slave
(Z_s ≈ 0) would return every wave (Γ = +1) and the operator would feel his own motion a
round trip later; against a wall the reflection is the contact information, and at
M_s = 0 (W9) shows that the returning wave carries exactly the measured force and no
echo of ``u_s``. In free space nothing returns, so ``u_s = √(2b) ẋ_m(t − T)`` and (W7)
gives ``ẋ_sd → ẋ_m(t − T)`` (lagged by ``M_s/(2b)``, 2.5 ms). Unmatched
(``match_slave=False``): no grounded damper, ``ẋ_sd,k = (M_s/dt ẋ_sd,k−1 + √(2b) u_s −
F_e)/(M_s/dt + b)``, ``v_s = √(2b) ẋ_sd − u_s`` (W10).

**Wave filtering.** Every incoming wave is low-passed, ``y ← y + a (x − y)``,
``a = 1 − exp(−2π f_c dt)`` (W11): a first-order filter with DC gain 1 and |H| ≤ 1 at
every frequency, so Σ y² ≤ Σ x² over any prefix (zero initial state): the filter is a
passive wave element (Niemeyer & Slotine 2004, sec. "wave filtering"). It removes the
high-frequency content of the reflected wave (the step of a wall contact returns as a
step in v; unfiltered it is rendered as a force step and excites the master).

**Position drift and wave integrals.** Each message carries the wave sample and its
integral ``U = Σ u dt`` (``V = Σ v dt``). With (W7) the slave command is a function of
integrals only, ``x_sd = x_sd0 + (√(2b) U_s − P_e − M_s ẋ_sd) / (2b)`` with
``P_e = Σ F_e dt`` (summing W7; the mass term vanishes at rest), and with (W4), (W9)
``U_m = √(2b) x_m − V_m``, ``V_s = −P_e/√(2b)``, so at rest
``x_sd(t) = x_m(t − T) − (P_e(t) − P_e(t − 2T)) / (2b)``: once the force has been zero for a
round trip the command equals the delayed master position exactly (no accumulated drift
from rounding or filtering; a filter's integral lags by ``τ y`` and returns to 0 with the
wave). Under a constant contact force the channel itself is compliant,
``x_sd − x_m = −F_e T / b`` (T one-way): that is the wave scheme's stiffness ``b / T``, not
drift. A lost message is recovered from the next integral (below).

**Loss: energy-limited reconstruction.** The receiver tracks the sender's integral. When
messages are missing, the ``n − 1`` lost samples between two received ticks carried at
least ``½ L² / ((n − 1) dt)`` energy (Cauchy–Schwarz, L = their integral); each received
sample adds ``½ s² dt``. The reconstructed wave sample is the integral backlog per tick,
limited so that Σ ½ y² dt never exceeds this energy budget (W12): reconstruction never
creates energy, and the backlog (hence the position) is caught up when the budget allows.
Without loss this is the identity (to rounding).

**Loss: the matching dampers fund the catch-up** (W13). The bound of (W12) has no slack:
the burst's budget is spent on the first released tick, and afterwards each new sample
brings only its own energy, so part of every burst's integral stayed unreleased while the
sender kept moving (measured on the lossy link: master and slave 60–106 mm apart in free
space). Each end's grounded matching damper (b_M at the master, b at the slave) dissipates
``b ẋ² dt`` per tick of energy that came through the channel; that energy is credited to
the local receiver's budget, ``budget ← budget + b ẋ² dt``. The channel alone may then
release up to that much more than it received, but the network the nodes log (channel
plus matching dampers, ``p_port_W``) still generates nothing: its energy is the wave
channel's minus what the dampers dissipated, and the credits never exceed the latter.
Without loss nothing is clipped and the credit changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from mmt.core.admittance import VecLike
from mmt.core.configio import require_nonnegative, require_positive
from mmt.core.errors import ConfigError

__all__ = [
    "WaveConfig",
    "WaveMaster",
    "WaveMasterOut",
    "WaveReceiver",
    "WaveSlave",
    "WaveSlaveOut",
]

Vec3 = tuple[float, float, float]

#: float slack (J) when comparing a reconstructed sample's energy with the budget
_ENERGY_EPS_J = 1e-15
#: s: time constant over which a backlog beyond this tick's sample is released (W14)
CATCH_UP_TAU_S = 0.01


@dataclass(frozen=True)
class WaveConfig:
    """Wave scheme parameters (per axis where a triple).

    - ``impedance_N_s_per_m``: wave impedance b per axis. Larger b: stiffer contact under
      delay (channel stiffness ≈ b/T) but more free-space drag (≈ b_M ẋ at the master).
    - ``filter_cutoff_hz``: first-order low-pass on every incoming wave (W11); 0 = off
      (default: with both ends matched the loop is stable without it on the 1-DOF
      benchmark loop, and a filter's lag τ = 1/(2π f_c) adds to the delay in the
      channel compliance (T + τ)/b, i.e. costs stiffness).
    - ``match_master`` / ``master_matching_N_s_per_m``: the parallel matching damper b_M
      (W5); ``None`` = b of the axis.
    - ``match_slave``: matched slave termination (W6)-(W8), else (W10).
    - ``slave_mass_kg``: M_s of the slave termination (W7); 0 = a pure damper, which
      rings at the Nyquist frequency with the wrist sensor's inertia compensation for
      b < m_t/(2 dt) (module doc). 0.5 kg: loop gain 0.3 at b = 100 N·s/m, contact mode
      on the steel plate critically damped.
    """

    impedance_N_s_per_m: tuple[float, float, float] = (100.0, 100.0, 100.0)
    filter_cutoff_hz: float = 0.0
    match_master: bool = True
    master_matching_N_s_per_m: tuple[float, float, float] | None = None
    match_slave: bool = True
    slave_mass_kg: float = 0.5

    def __post_init__(self) -> None:
        if len(self.impedance_N_s_per_m) != 3:
            raise ConfigError("impedance_N_s_per_m: expected 3 values")
        for i, b in enumerate(self.impedance_N_s_per_m):
            require_positive(f"impedance_N_s_per_m[{i}]", b)
        require_nonnegative("filter_cutoff_hz", self.filter_cutoff_hz)
        require_nonnegative("slave_mass_kg", self.slave_mass_kg)
        if self.master_matching_N_s_per_m is not None:
            if len(self.master_matching_N_s_per_m) != 3:
                raise ConfigError("master_matching_N_s_per_m: expected 3 values")
            for i, b in enumerate(self.master_matching_N_s_per_m):
                require_nonnegative(f"master_matching_N_s_per_m[{i}]", b)

    def matching_damping(self) -> Vec3:
        """b_M per axis (0 where matching at the master is off)."""
        if not self.match_master:
            return (0.0, 0.0, 0.0)
        m = self.master_matching_N_s_per_m
        b = m if m is not None else self.impedance_N_s_per_m
        return (float(b[0]), float(b[1]), float(b[2]))

    def filter_gain(self, dt_s: float) -> float:
        """``a`` of (W11); 1.0 (no filtering) when the cutoff is 0."""
        if self.filter_cutoff_hz == 0.0:
            return 1.0
        return -math.expm1(-2.0 * math.pi * self.filter_cutoff_hz * dt_s)


class WaveReceiver:
    """Incoming side of one wave direction (3 axes): integral tracking (W12) + filter (W11).

    ``receive(tick, wave, integral)`` for every delivered message (any order; older ticks
    than the newest are ignored), then ``step()`` once per local tick returns the wave
    sample to use. State is plain floats.
    """

    def __init__(self, dt_s: float, filter_gain: float) -> None:
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        self._dt = float(dt_s)
        self._a = float(filter_gain)
        self.last_tick = -1
        self._target = [0.0, 0.0, 0.0]  # newest received integral
        self._used = [0.0, 0.0, 0.0]  # integral already released
        self._budget = [0.0, 0.0, 0.0]  # J, energy the sender provably put in (W12)
        self._y = [0.0, 0.0, 0.0]  # filter state
        self.raw: Vec3 = (0.0, 0.0, 0.0)  # last reconstructed (unfiltered) sample
        self.clipped_ticks = 0  # ticks where the budget limited an axis
        self._fresh = [0.0, 0.0, 0.0]  # sample of the newest message of this tick (W14)
        self._k_c = self._dt / max(CATCH_UP_TAU_S, self._dt)

    def receive(self, tick: int, wave: VecLike, integral: VecLike) -> bool:
        """Latch one message; returns False (ignored) for a tick not newer than the last."""
        if tick <= self.last_tick:
            return False
        dt = self._dt
        n = tick - self.last_tick if self.last_tick >= 0 else 1
        tg, bud = self._target, self._budget
        for i in range(3):
            s = float(wave[i])
            big = float(integral[i])
            e = 0.5 * s * s * dt
            if n > 1:  # n − 1 lost samples with integral L: energy ≥ ½ L²/((n−1) dt)
                lost = big - tg[i] - s * dt
                e += 0.5 * lost * lost / ((n - 1) * dt)
            bud[i] += e
            tg[i] = big
            self._fresh[i] = s
        self.last_tick = tick
        return True

    def credit(self, energy_J: VecLike) -> None:
        """Add energy dissipated locally by the matching damper to the budget (W13)."""
        bud = self._budget
        for i in range(3):
            bud[i] += float(energy_J[i])

    def step(self) -> Vec3:
        """Release this tick's wave sample (energy-limited, W12) and filter it (W11)."""
        dt, a = self._dt, self._a
        tg, used, bud, y = self._target, self._used, self._budget, self._y
        raw = [0.0, 0.0, 0.0]
        clipped = False
        fresh, k_c = self._fresh, self._k_c
        for i in range(3):
            sn = fresh[i]
            s = sn + (tg[i] - used[i] - sn * dt) * k_c / dt  # eq. (W14)
            fresh[i] = 0.0
            e = 0.5 * s * s * dt
            if e > bud[i] + _ENERGY_EPS_J:
                lim = math.sqrt(2.0 * bud[i] / dt) if bud[i] > 0.0 else 0.0
                s = lim if s > 0.0 else -lim
                e = bud[i]
                clipped = True
            bud[i] = bud[i] - e if bud[i] > e else 0.0
            used[i] += s * dt
            raw[i] = s
            y[i] += a * (s - y[i])  # eq. (W11)
        if clipped:
            self.clipped_ticks += 1
        self.raw = (raw[0], raw[1], raw[2])
        return (y[0], y[1], y[2])

    @property
    def backlog(self) -> Vec3:
        """Integral received but not yet released (m·√(N·s/m)... wave-integral units)."""
        t, u = self._target, self._used
        return (t[0] - u[0], t[1] - u[1], t[2] - u[2])


class WaveMasterOut(NamedTuple):
    """One master tick. Send ``u`` and ``u_integral`` (with the tick) to the slave."""

    f_env_N: Vec3  # force to render on the master (W5), DESIGN.md sign
    u: Vec3  # outgoing wave (W4), √W
    u_integral: Vec3  # Σ u dt, sent for drift-free positions and loss recovery
    v_in: Vec3  # incoming wave used (reconstructed + filtered)
    power_in_W: Vec3  # F_m ẋ_m = ½(u² − v²): power into the channel at this port (W2)
    energy_in_J: Vec3  # cumulative Σ power_in dt (the port's net energy into the channel)


class WaveMaster:
    """Master side of the wave scheme (3 axes, plain floats)."""

    def __init__(self, config: WaveConfig | None = None, dt_s: float = 0.001) -> None:
        self.config = config if config is not None else WaveConfig()
        self.dt_s = float(dt_s)
        self.rx = WaveReceiver(self.dt_s, self.config.filter_gain(self.dt_s))
        b = self.config.impedance_N_s_per_m
        self._b = (float(b[0]), float(b[1]), float(b[2]))
        self._s2b = tuple(math.sqrt(2.0 * x) for x in self._b)
        self._bm = self.config.matching_damping()
        self._U = [0.0, 0.0, 0.0]
        self._E = [0.0, 0.0, 0.0]

    def receive(self, tick: int, v_wave: VecLike, v_integral: VecLike) -> bool:
        """Latch the slave's wave of ``tick`` (its ``v`` and ``v_integral``)."""
        return self.rx.receive(tick, v_wave, v_integral)

    def step(self, v_W_master_m_per_s: VecLike) -> WaveMasterOut:
        """One tick with the master's current velocity (before applying the force)."""
        vin = self.rx.step()
        dt = self.dt_s
        b, s2b, bm, big_u, en = self._b, self._s2b, self._bm, self._U, self._E
        f = [0.0, 0.0, 0.0]
        u = [0.0, 0.0, 0.0]
        p = [0.0, 0.0, 0.0]
        cr = [0.0, 0.0, 0.0]
        for i in range(3):
            xd = float(v_W_master_m_per_s[i])
            fm = b[i] * xd - s2b[i] * vin[i]  # eq. (W3), port force F_m
            ui = s2b[i] * xd - vin[i]  # eq. (W4)
            f[i] = -fm - bm[i] * xd  # eq. (W5)
            cr[i] = bm[i] * xd * xd * dt  # eq. (W13): the matching damper's dissipation
            u[i] = ui
            p[i] = fm * xd  # eq. (W2) = ½(u² − v²)
            big_u[i] += ui * dt
            en[i] += p[i] * dt
        self.rx.credit(cr)
        return WaveMasterOut(
            (f[0], f[1], f[2]),
            (u[0], u[1], u[2]),
            (big_u[0], big_u[1], big_u[2]),
            vin,
            (p[0], p[1], p[2]),
            (en[0], en[1], en[2]),
        )


class WaveSlaveOut(NamedTuple):
    """One slave tick. Send ``v`` and ``v_integral`` (with the tick) to the master."""

    p_W_tip_des_m: Vec3  # position command for the slave's servo (Σ ẋ_sd dt)
    v_W_tip_des_m_per_s: Vec3  # ẋ_sd (W7 / W10), velocity feed-forward
    v: Vec3  # outgoing wave (W8 / W10)
    v_integral: Vec3  # Σ v dt
    u_in: Vec3  # incoming wave used (reconstructed + filtered)
    power_out_W: Vec3  # F_port ẋ_sd = ½(u² − v²): power out of the channel at this port
    energy_out_J: Vec3  # cumulative Σ power_out dt


class WaveSlave:
    """Slave side of the wave scheme (3 axes, plain floats).

    ``p_W_tip0_m`` is the slave's initial tool-tip position (the command starts there).
    """

    def __init__(
        self,
        config: WaveConfig | None = None,
        dt_s: float = 0.001,
        p_W_tip0_m: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.config = config if config is not None else WaveConfig()
        self.dt_s = float(dt_s)
        self.rx = WaveReceiver(self.dt_s, self.config.filter_gain(self.dt_s))
        b = self.config.impedance_N_s_per_m
        self._b = (float(b[0]), float(b[1]), float(b[2]))
        self._s2b = tuple(math.sqrt(2.0 * x) for x in self._b)
        self._matched = self.config.match_slave
        self._m_dt = self.config.slave_mass_kg / self.dt_s  # M_s/dt of (W7)
        self._vd = [0.0, 0.0, 0.0]  # ẋ_sd of the last tick
        self._xd = [float(c) for c in p_W_tip0_m]
        self._V = [0.0, 0.0, 0.0]
        self._E = [0.0, 0.0, 0.0]

    def receive(self, tick: int, u_wave: VecLike, u_integral: VecLike) -> bool:
        """Latch the master's wave of ``tick`` (its ``u`` and ``u_integral``)."""
        return self.rx.receive(tick, u_wave, u_integral)

    def step(self, f_env_N: VecLike) -> WaveSlaveOut:
        """One tick with the measured contact force (force on the tool, world axes)."""
        uin = self.rx.step()
        dt = self.dt_s
        b, s2b, xd, big_v, en = self._b, self._s2b, self._xd, self._V, self._E
        vd = [0.0, 0.0, 0.0]
        vw = [0.0, 0.0, 0.0]
        p = [0.0, 0.0, 0.0]
        m_dt, vprev = self._m_dt, self._vd
        cr = [0.0, 0.0, 0.0]
        for i in range(3):
            fe = -float(f_env_N[i])  # F_e = −f_s
            drive = m_dt * vprev[i] + s2b[i] * uin[i] - fe
            if self._matched:
                vdi = drive / (m_dt + 2.0 * b[i])  # eq. (W7)
            else:
                vdi = drive / (m_dt + b[i])  # eq. (W10)
            fport = s2b[i] * uin[i] - b[i] * vdi  # eq. (W6)
            vwi = s2b[i] * vdi - uin[i]  # eq. (W8) / (W10)
            vprev[i] = vdi
            if self._matched:
                cr[i] = b[i] * vdi * vdi * dt  # eq. (W13): the matching damper's dissipation
            xd[i] += vdi * dt
            vd[i] = vdi
            vw[i] = vwi
            p[i] = fport * vdi  # eq. (W2), = ½(u² − v²)
            big_v[i] += vwi * dt
            en[i] += p[i] * dt
        self.rx.credit(cr)
        return WaveSlaveOut(
            (xd[0], xd[1], xd[2]),
            (vd[0], vd[1], vd[2]),
            (vw[0], vw[1], vw[2]),
            (big_v[0], big_v[1], big_v[2]),
            uin,
            (p[0], p[1], p[2]),
            (en[0], en[1], en[2]),
        )
