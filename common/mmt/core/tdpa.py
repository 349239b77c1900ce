"""Time-domain passivity approach (TDPA) with the time-delay power network, per axis.

References: B. Hannaford, J.-H. Ryu, "Time-domain passivity control of haptic interfaces",
IEEE Trans. Robotics and Automation 18(1), 2002 (passivity observer PO / controller PC);
J.-H. Ryu, J. Artigas, C. Preusche, "A passive bilateral control scheme for a teleoperator
with time-varying communication delay", Mechatronics 20(7), 2010 (the time-delay power
network, TDPN: energies measured at each port and sent with the data);
J. Artigas, J.-H. Ryu, C. Preusche, "Time domain passivity control for position-position
teleoperation architectures", Presence 19(5), 2010, and J. Artigas, J.-H. Ryu,
C. Preusche, G. Hirzinger, "Network representation and passivity of delayed teleoperation
systems", IROS 2011 (position-based PC, drift); A. Coelho et al., "Multi-DoF time domain
passivity approach based drift compensation for telemanipulation", ICAR 2019.

Architecture: position–force (P-F). The master sends its tool-tip position and the energy
that entered the channel at its port; the slave's servo tracks that position and sends its
measured contact force and the energy that entered at its port; the master renders the
received force. Forces follow DESIGN.md (``f_env_N``: force on the tool, world axes).

Power flows, per axis, measured *where they happen*::

    master port: P_m(k) = f_m(k) ẋ_m(k)          power from the channel into the master
    slave port:  P_s(k) = −f_s(k) Δx_sd(k) / dt   power from the channel into the slave
                                                  (Δx_sd: this tick's position command step)

(pressing into an object, ẋ < 0 and f > 0: the master feeds the channel, P_m < 0, and the
channel feeds the slave, P_s > 0.) Each port splits its flow into input and output energy::

    E_in(k)  = E_in(k−1)  + max(−P(k), 0) dt                          (T1)
    E_out(k) = E_out(k−1) + max( P(k), 0) dt                          (T2)

TDPN passivity condition (Ryu et al. 2010): energy cannot leave the channel at one port
before it entered at the other, i.e. with the energies received over the delay::

    E_obs,s(k) = E_in,m(k − d_ms) − E_out,s(k) ≥ 0                    (T3)
    E_obs,m(k) = E_in,s(k − d_sm) − E_out,m(k) ≥ 0                    (T4)

(cumulative energies are monotone, so a late, lost or reordered message only makes the
observer more conservative; the newest received value is used). Then the channel's
generated energy ``E_out,m + E_out,s − E_in,m − E_in,s`` ≤ 0 at every tick.

**Master PC** (impedance port, force out): variable damper, acting only on the tick that
would violate (T4), dissipating exactly the excess::

    α(k) = (E_out,m(k−1) + P_m dt − E_in,s) / (ẋ_m² dt)  if that is > 0, else 0   (T5)
    f_m'(k) = f_m(k) − α(k) ẋ_m(k)                                    (T6)

so ``P_m' dt = E_in,s − E_out,m(k−1)`` and (T4) holds with equality. Since the observer
was ≥ 0 before this tick, ``α ẋ²dt ≤ P_m dt`` and ``|α ẋ| ≤ |f_m|``: the PC never more than
cancels the rendered force on that tick.

**Slave PC** (admittance port, position out): *position modulation* (Artigas et al.). The
nominal step follows the master's delayed displacement, ``Δx_ref = x_m,rx(k) − x_m,rx(k−1)``;
if its output energy ``−f_s Δx_ref`` exceeds the available ``E_in,m − E_out,s(k−1)`` the
step is scaled down to deliver exactly that energy (T7). A velocity-only PC (series
damper) would need ẋ_sd; modulating the position step acts on what the position-controlled
slave actually receives, and the energy it withholds is a known position deficit.

**Drift compensation.** The withheld steps leave the slave command behind the master:
drift ``e = x_m,rx − x_sd``. Each tick a correction ``Δx_c = clip(k_c e dt, ±v_c dt)`` is
added (T8) as far as the observer allows: a correction that absorbs energy
(``−f_s Δx_c ≤ 0``, e.g. backing out of an object, or any correction in free space where
f_s = 0) is always applied; one that would deliver energy is scaled to the remaining
margin ``E_in,m − E_out,s − (−f_s Δx_ref')``. Passivity is kept by construction; drift
returns to 0 whenever the slave is free or energy is available (Artigas 2010; Coelho 2019).

**Energy bound** (Ryu & Preusche's energy bounding, applied to the observers). Each
observer may hold at most E_max per axis (``observer_cap_J`` at the slave,
``master_observer_cap_J`` at the master); what exceeds it is taken out of the observer::

    C(k) = C(k−1) + max(E_obs(k) − C(k−1) − E_max, 0),  E_obs' = E_obs − C ≤ E_max   (T9)

so energy banked in free space (e.g. the master moving against wrist-sensor artefacts
while the slave arm saturates, f_true = 0) cannot be spent later as a press. At the
master C is dissipated (added to the PC's energy). At the slave it is *reflected*: sent
back to the master with the slave's input energy, ``E_in,s' = E_in,s + C_s`` (T10), so
the master can render force on its outward strokes with energy the slave could not use
(the channel total is unchanged, so passivity holds); ``reflect_surplus=False``
dissipates it instead.

``passivity_control=False`` switches both PCs off (observers still run): the slave command
is then the received master position, the master renders the received force, i.e. the plain
P-F architecture over the delay.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from mmt.core.admittance import VecLike
from mmt.core.configio import require_nonnegative, require_positive

__all__ = [
    "TdpaConfig",
    "TdpaMaster",
    "TdpaMasterOut",
    "TdpaSlave",
    "TdpaSlaveOut",
]

Vec3 = tuple[float, float, float]

_INF = float("inf")
_ZERO = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class TdpaConfig:
    """TDPA parameters.

    - ``passivity_control``: master variable damper (T5)-(T6) and slave position
      modulation (T7); observers always run.
    - ``drift_gain_per_s`` k_c and ``drift_max_speed_m_per_s`` v_c of (T8).

    - ``observer_cap_J`` E_max of (T9): the energy an observer may hold per axis.
    - ``reflect_surplus``: the slave returns its surplus above E_max to the master (T10)
      instead of dissipating it.
    """

    passivity_control: bool = True
    drift_gain_per_s: float = 5.0
    drift_max_speed_m_per_s: float = 0.05
    observer_cap_J: float = 0.005
    master_observer_cap_J: float = 0.01
    reflect_surplus: bool = True

    def __post_init__(self) -> None:
        require_nonnegative("drift_gain_per_s", self.drift_gain_per_s)
        require_positive("drift_max_speed_m_per_s", self.drift_max_speed_m_per_s)
        require_positive("observer_cap_J", self.observer_cap_J)
        require_positive("master_observer_cap_J", self.master_observer_cap_J)


class TdpaMasterOut(NamedTuple):
    """One master tick. Send ``energy_in_J`` (with the master's position) to the slave."""

    f_env_N: Vec3  # force to render on the master, after the PC (T6)
    energy_in_J: Vec3  # E_in,m (T1), cumulative
    energy_out_J: Vec3  # E_out,m (T2), cumulative
    observer_J: Vec3  # E_obs,m (T4) after the PC (≥ 0 with the PC on)
    damping_N_s_per_m: Vec3  # α of (T5) this tick
    dissipated_J: Vec3  # cumulative energy removed by the PC


class TdpaMaster:
    """Master side of TDPA (3 axes, plain floats)."""

    def __init__(self, config: TdpaConfig | None = None, dt_s: float = 0.001) -> None:
        self.config = config if config is not None else TdpaConfig()
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        self.dt_s = float(dt_s)
        self.last_tick = -1
        self._f_rx = [0.0, 0.0, 0.0]
        self._e_in_remote = [0.0, 0.0, 0.0]
        self._e_in = [0.0, 0.0, 0.0]
        self._e_out = [0.0, 0.0, 0.0]
        self._e_pc = [0.0, 0.0, 0.0]
        self._e_cut = [0.0, 0.0, 0.0]  # energy above E_max dissipated (T9)

    def receive(self, tick: int, f_env_N: VecLike, energy_in_J: VecLike) -> bool:
        """Latch the slave's message of ``tick``: its measured force and E_in,s."""
        if tick <= self.last_tick:
            return False
        self.last_tick = tick
        for i in range(3):
            self._f_rx[i] = float(f_env_N[i])
            e = float(energy_in_J[i])
            if e > self._e_in_remote[i]:  # cumulative: never move backwards
                self._e_in_remote[i] = e
        return True

    def fade_remote(self, factor: float) -> None:
        """Scale the held remote force (link loss: the unit fades it; PO still applies)."""
        for i in range(3):
            self._f_rx[i] *= factor

    def step(self, v_W_master_m_per_s: VecLike) -> TdpaMasterOut:
        """One tick with the master's current velocity (before applying the force)."""
        dt = self.dt_s
        pc = self.config.passivity_control
        cap = self.config.master_observer_cap_J
        e_in, e_out, e_rem, e_pc = self._e_in, self._e_out, self._e_in_remote, self._e_pc
        cut = self._e_cut
        f = [0.0, 0.0, 0.0]
        alpha = [0.0, 0.0, 0.0]
        for i in range(3):
            v = float(v_W_master_m_per_s[i])
            fi = self._f_rx[i]
            if pc:
                over = e_rem[i] - e_out[i] - cut[i] - cap
                if over > 0.0:  # eq. (T9): hold at most E_max, dissipate the rest
                    cut[i] += over
                    e_pc[i] += over
            de = fi * v * dt  # P_m dt
            if de > 0.0:
                excess = e_out[i] + cut[i] + de - e_rem[i]  # −E_obs,m if negative (T4)
                if pc and excess > 0.0:
                    a = excess / (v * v * dt)  # eq. (T5)
                    fi -= a * v  # eq. (T6)
                    alpha[i] = a
                    e_pc[i] += excess
                    de -= excess
                e_out[i] += de  # eq. (T2)
            else:
                e_in[i] -= de  # eq. (T1)
            f[i] = fi
        return TdpaMasterOut(
            (f[0], f[1], f[2]),
            (e_in[0], e_in[1], e_in[2]),
            (e_out[0], e_out[1], e_out[2]),
            (
                e_rem[0] - e_out[0] - cut[0],
                e_rem[1] - e_out[1] - cut[1],
                e_rem[2] - e_out[2] - cut[2],
            ),
            (alpha[0], alpha[1], alpha[2]),
            (e_pc[0], e_pc[1], e_pc[2]),
        )


class TdpaSlaveOut(NamedTuple):
    """One slave tick. Send the measured force used here and ``energy_in_J`` to the master."""

    p_W_tip_des_m: Vec3  # position command x_sd
    v_W_tip_des_m_per_s: Vec3  # Δx_sd / dt (velocity feed-forward)
    energy_in_J: Vec3  # E_in,s (T1), cumulative
    energy_out_J: Vec3  # E_out,s (T2), cumulative
    observer_J: Vec3  # E_obs,s (T3) (≥ 0 with the PC on)
    drift_m: Vec3  # x_m,rx − x_sd after this tick
    withheld_m: Vec3  # cumulative |Δx_ref − Δx_ref'| the PC withheld (T7)


class TdpaSlave:
    """Slave side of TDPA (3 axes, plain floats).

    ``p_W_tip0_m`` is the slave's initial tool-tip position; until the first master message
    the command stays there, then the drift compensator (T8) joins the master's position.
    """

    def __init__(
        self,
        config: TdpaConfig | None = None,
        dt_s: float = 0.001,
        p_W_tip0_m: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.config = config if config is not None else TdpaConfig()
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        self.dt_s = float(dt_s)
        self.last_tick = -1
        self._xd = [float(c) for c in p_W_tip0_m]
        self._xm_rx: list[float] | None = None  # newest master position
        self._xm_used = [0.0, 0.0, 0.0]  # master position the last nominal step reached
        self._e_in_remote = [0.0, 0.0, 0.0]
        self._e_in = [0.0, 0.0, 0.0]
        self._e_out = [0.0, 0.0, 0.0]
        self._withheld = [0.0, 0.0, 0.0]
        self._e_cut = [0.0, 0.0, 0.0]  # surplus above E_max, reflected or dissipated (T9)

    def receive(self, tick: int, p_W_master_m: VecLike, energy_in_J: VecLike) -> bool:
        """Latch the master's message of ``tick``: its tool-tip position and E_in,m."""
        if tick <= self.last_tick:
            return False
        self.last_tick = tick
        x = [float(p_W_master_m[0]), float(p_W_master_m[1]), float(p_W_master_m[2])]
        if self._xm_rx is None:
            self._xm_used = list(x)  # the first position is a reference, not a step
        self._xm_rx = x
        for i in range(3):
            e = float(energy_in_J[i])
            if e > self._e_in_remote[i]:
                self._e_in_remote[i] = e
        return True

    def step(self, f_env_N: VecLike) -> TdpaSlaveOut:
        """One tick with the measured contact force (force on the tool, world axes)."""
        dt = self.dt_s
        cfg = self.config
        pc = cfg.passivity_control
        kc_dt = cfg.drift_gain_per_s * dt
        c_max = cfg.drift_max_speed_m_per_s * dt
        xd, e_in, e_out, e_rem = self._xd, self._e_in, self._e_out, self._e_in_remote
        xm, used, wh, cut = self._xm_rx, self._xm_used, self._withheld, self._e_cut
        cap = cfg.observer_cap_J
        vd = [0.0, 0.0, 0.0]
        drift = [0.0, 0.0, 0.0]
        for i in range(3):
            if xm is None:
                continue
            fs = float(f_env_N[i])
            if pc:
                avail = e_rem[i] - e_out[i] - cut[i]  # E_obs,s before this tick (T3)
                if avail > cap:  # eq. (T9): hold at most E_max
                    cut[i] += avail - cap
                    avail = cap
            else:
                avail = _INF
            d_ref = xm[i] - used[i]
            used[i] = xm[i]
            de1 = -fs * d_ref  # output energy of the nominal step
            if de1 > avail:  # eq. (T7): deliver exactly the available energy
                scaled = d_ref * (avail / de1) if avail > 0.0 else 0.0
                wh[i] += abs(d_ref - scaled)
                d_ref = scaled
                de1 = -fs * d_ref
            e = xm[i] - (xd[i] + d_ref)  # drift after the nominal step
            if not pc:
                dc = e  # plain P-F: the command is the received master position
            else:
                dc = kc_dt * e  # eq. (T8), rate-limited
                if dc > c_max:
                    dc = c_max
                elif dc < -c_max:
                    dc = -c_max
            de2 = -fs * dc
            margin = avail - de1
            if de2 > margin:  # eq. (T8): only as far as the observer allows
                dc = dc * (margin / de2) if margin > 0.0 else 0.0
                de2 = -fs * dc
            step = d_ref + dc
            xd[i] += step
            de = de1 + de2  # −f_s Δx_sd = P_s dt
            if de > 0.0:
                e_out[i] += de  # eq. (T2)
            else:
                e_in[i] -= de  # eq. (T1)
            vd[i] = step / dt
            drift[i] = xm[i] - xd[i]
        r = cut if cfg.reflect_surplus else _ZERO
        return TdpaSlaveOut(
            (xd[0], xd[1], xd[2]),
            (vd[0], vd[1], vd[2]),
            (e_in[0] + r[0], e_in[1] + r[1], e_in[2] + r[2]),  # eq. (T10)
            (e_out[0], e_out[1], e_out[2]),
            (
                e_rem[0] - e_out[0] - cut[0],
                e_rem[1] - e_out[1] - cut[1],
                e_rem[2] - e_out[2] - cut[2],
            ),
            (drift[0], drift[1], drift[2]),
            (wh[0], wh[1], wh[2]),
        )
