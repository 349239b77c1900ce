"""``admittance_ff``: position-based admittance with force–force exchange (paper sec. V-B3),
the baseline, both halves.

Both sides integrate *the same* admittance (eq. 10-11) with the baseline gains
(``AdmittanceConfig.baseline()``: M_c = 10 kg, B_c = 10 Ns/m, M_o = 0.2 kg·m²,
B_o = 0.5 N·m·s/rad) from the same two wrenches, each using what it has locally and what
it last received::

    master:  M_c ẍ_m + B_c ẋ_m = f_h(local)     + f_e(received from the slave)
    slave:   M_c ẍ_s + B_c ẋ_s = f_h(received)  + f_e(measured locally)
    (same for τ, ω with M_o, B_o)

(``f_e``: force the environment exerts on the tool, docs/DESIGN.md sign convention, so this
is the paper's ``f_h − f_e``.) The master sends its pose (for display/telemetry) and the
operator wrench ``f_operator_N``/``tau_operator_Nm`` in its ``PoseCommand``; the slave
sends its measured wrench in ``EnvironmentEstimate.f_measured_N``/``tau_measured_Nm``.
The slave's position controller tracks the pose of *its own* admittance
(:class:`BaselineSlave`), not the master's pose: with delay both integrators drift apart
by the delayed force difference, which is exactly the baseline's known weakness. The
torque exchanged is about the same point on both sides (the wrist, like τ̂ of the VE).

Missing input (a late or lost packet) holds the last received value; on link loss
:meth:`ForceExchangeSide.fade_remote` fades the held remote wrench to zero
exponentially (no step above the force JND).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from mmt.core.admittance import Admittance, AdmittanceConfig, AdmittanceState, VecLike
from mmt.schemes.base import (
    AdmittanceHandle,
    Desired,
    MasterOutput,
    MasterSetup,
    Scheme,
    SlaveSetup,
    Vec3,
    estimate_message,
)
from mmt.schemes.mmt import pose_command
from mmt.schemes.registry import register
from mmt.transport.messages import EnvironmentEstimate, PoseCommand

if TYPE_CHECKING:  # the slave's robot stack (MuJoCo) is not loaded for a type
    from mmt.slave.teleoperator import SlaveStep

__all__ = [
    "SCHEME",
    "BaselineMaster",
    "BaselineSlave",
    "ForceExchangeMaster",
    "ForceExchangeSide",
    "ForceExchangeSlave",
]

PRESET = AdmittanceConfig.baseline()
_ZERO: Vec3 = (0.0, 0.0, 0.0)
_NO_CONTACT = (False, False, False)


class ForceExchangeSide:
    """One side of the force-exchange baseline: admittance on local + remote wrench."""

    def __init__(
        self,
        config: AdmittanceConfig | None = None,
        p_W_tip_m: VecLike = (0.0, 0.0, 0.0),
        quat_W_tool_wxyz: VecLike = (1.0, 0.0, 0.0, 0.0),
        fade_tau_s: float = 0.05,
    ) -> None:
        self.config = config if config is not None else AdmittanceConfig.baseline()
        self.admittance = Admittance(self.config, p_W_tip_m, quat_W_tool_wxyz)
        self.fade_tau_s = fade_tau_s
        self._remote_f: list[float] = [0.0, 0.0, 0.0]
        self._remote_t: list[float] = [0.0, 0.0, 0.0]
        self._fading = False

    @property
    def remote_wrench(self) -> tuple[Vec3, Vec3]:
        f, t = self._remote_f, self._remote_t
        return (f[0], f[1], f[2]), (t[0], t[1], t[2])

    def receive(self, f_N: VecLike | None, tau_Nm: VecLike | None) -> None:
        """Latch the remote wrench (None: keep the last one); ends a fade."""
        if f_N is not None:
            self._remote_f = [float(c) for c in f_N]
            self._fading = False
        if tau_Nm is not None:
            self._remote_t = [float(c) for c in tau_Nm]

    def fade_remote(self) -> None:
        """Link lost: fade the held remote wrench to zero (exp, ``fade_tau_s``)."""
        self._fading = True

    def _step(self, f_local: VecLike, t_local: VecLike, dt_s: float) -> AdmittanceState:
        rf, rt = self._remote_f, self._remote_t
        if self._fading:
            k = math.exp(-dt_s / self.fade_tau_s)
            for i in range(3):
                rf[i] *= k
                rt[i] *= k
        f = (f_local[0] + rf[0], f_local[1] + rf[1], f_local[2] + rf[2])
        t = (t_local[0] + rt[0], t_local[1] + rt[1], t_local[2] + rt[2])
        return self.admittance.step(f, t, dt_s)


class BaselineMaster(ForceExchangeSide):
    """Master half: local operator wrench + the slave's (received) measured wrench."""

    def step(
        self,
        f_operator_N: VecLike,
        tau_operator_Nm: VecLike,
        dt_s: float,
        f_slave_N: VecLike | None = None,
        tau_slave_Nm: VecLike | None = None,
    ) -> AdmittanceState:
        """``M ẍ_m + B ẋ_m = f_h + f_e,slave`` (None: hold the last received)."""
        self.receive(f_slave_N, tau_slave_Nm)
        return self._step(f_operator_N, tau_operator_Nm, dt_s)


class BaselineSlave(ForceExchangeSide):
    """Slave half: received operator wrench + the locally measured wrench.

    The slave calls :meth:`step` once per tick and sends the returned pose to its
    position controller as the desired tool-tip pose. The measured wrench is low-passed
    first (two cascaded first-order stages at ``force_cutoff_hz``), as position-based
    admittance controllers do to keep sensor noise out of the motion; the slave sends
    this filtered wrench (:attr:`local_wrench`) to the master, so both sides integrate
    the same signal. The filter's phase lag is what makes this controller unstable on
    stiff objects (paper sec. V-B3): at M_c = 10 kg on ≈ 20 kN/m the contact mode sits
    at ≈ 7 Hz with ζ ≈ 0.01 of virtual damping.
    """

    def __init__(
        self,
        config: AdmittanceConfig | None = None,
        p_W_tip_m: VecLike = (0.0, 0.0, 0.0),
        quat_W_tool_wxyz: VecLike = (1.0, 0.0, 0.0, 0.0),
        fade_tau_s: float = 0.05,
        force_cutoff_hz: float = 20.0,
        dt_s: float = 0.001,
    ) -> None:
        super().__init__(config, p_W_tip_m, quat_W_tool_wxyz, fade_tau_s)
        if not (force_cutoff_hz > 0 and math.isfinite(force_cutoff_hz)):
            raise ValueError(f"force_cutoff_hz: must be > 0, got {force_cutoff_hz!r}")
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * force_cutoff_hz * dt_s)
        self._f1 = [0.0] * 6
        self._f2 = [0.0] * 6

    @property
    def local_wrench(self) -> tuple[Vec3, Vec3]:
        """The filtered measured (force, torque) the admittance uses."""
        f = self._f2
        return (f[0], f[1], f[2]), (f[3], f[4], f[5])

    def _filter(self, f_N: VecLike, tau_Nm: VecLike) -> tuple[Vec3, Vec3]:
        a, f1, f2 = self._alpha, self._f1, self._f2
        raw = (*(float(c) for c in f_N), *(float(c) for c in tau_Nm))
        for j in range(6):
            f1[j] += a * (raw[j] - f1[j])
            f2[j] += a * (f1[j] - f2[j])
        return self.local_wrench

    def step(
        self,
        f_measured_N: VecLike,
        tau_measured_Nm: VecLike,
        dt_s: float,
        f_operator_N: VecLike | None = None,
        tau_operator_Nm: VecLike | None = None,
    ) -> AdmittanceState:
        """``M ẍ_s + B ẋ_s = f_h,received + LP(f_e,measured)`` (None: hold the last)."""
        self.receive(f_operator_N, tau_operator_Nm)
        f_lp, tau_lp = self._filter(f_measured_N, tau_measured_Nm)
        return self._step(f_lp, tau_lp, dt_s)


class ForceExchangeMaster(AdmittanceHandle):
    """The master half (a :class:`~mmt.schemes.base.MasterHalf`): renders the slave's
    measured wrench, taken from each *new* estimate (held in between, faded on loss)."""

    def __init__(self, setup: MasterSetup) -> None:
        self.dt_s = setup.dt_s
        adm_cfg = setup.admittance if setup.admittance is not None else PRESET
        self._ff = BaselineMaster(adm_cfg, setup.p_W_tip_m, setup.quat_W_tool_wxyz)
        super().__init__(self._ff.admittance)
        self._last_est: object | None = None

    @property
    def settled(self) -> bool:
        return True  # nothing blends in: the brake lets go when the link is back

    def link_lost(self) -> None:
        self._ff.fade_remote()

    def step(
        self,
        latest: Any | None,
        arrived: Sequence[Any],
        f_operator_N: VecLike,
        tau_operator_Nm: VecLike,
    ) -> MasterOutput:
        f_s = tau_s = None
        if latest is not None and latest is not self._last_est:
            self._last_est = latest
            f_s = getattr(latest, "f_measured_N", None)
            tau_s = getattr(latest, "tau_measured_Nm", None)
        n = self._ff.step(f_operator_N, tau_operator_Nm, self.dt_s, f_s, tau_s)
        f_e, t_e = self._ff.remote_wrench
        self._last = MasterOutput(n[0], n[1], n[2], n[3], f_e, t_e, _ZERO, (0, 0, 0))
        return self._last

    def command(
        self, seq: int, tick: int, t_s: float, out: MasterOutput, f_h: VecLike, tau_h: VecLike
    ) -> PoseCommand:
        return pose_command(seq, tick, t_s, out, f_h, tau_h, np.array(_NO_CONTACT))


class ForceExchangeSlave:
    """The slave half (a :class:`~mmt.schemes.base.SlaveHalf`): tracks its own admittance
    driven by the received operator wrench and the (filtered) measured one."""

    def __init__(self, setup: SlaveSetup) -> None:
        self.dt_s = setup.dt_s
        adm = setup.admittance if setup.admittance is not None else PRESET
        self._ff = BaselineSlave(adm, setup.p_W_tip_m, setup.quat_W_tool_wxyz, dt_s=setup.dt_s)

    def desired(self, k: int, cmd: PoseCommand, prev: SlaveStep | None) -> Desired:
        f_meas = prev.f_measured_N if prev is not None else np.zeros(3)
        tau_meas = prev.tau_measured_Nm if prev is not None else np.zeros(3)
        s = self._ff.step(f_meas, tau_meas, self.dt_s, cmd.f_operator_N, cmd.tau_operator_Nm)
        return Desired(np.asarray(s[0]), np.asarray(s[1]), np.asarray(s[2]), np.asarray(s[3]))

    def servo(self, d: Desired) -> Desired:
        """Unshaped: the admittance state is smooth already (its own integrator)."""
        return d

    def hold(self) -> None:
        self._ff.fade_remote()
        return None

    def reply(self, seq: int, tick: int, t_s: float, st: SlaveStep) -> EnvironmentEstimate:
        f_lp, tau_lp = self._ff.local_wrench  # both sides integrate the same filtered wrench
        return estimate_message(
            seq,
            tick,
            t_s,
            st.estimate,
            f_measured_N=np.asarray(f_lp),
            tau_measured_Nm=np.asarray(tau_lp),
            p_W_tip_m=st.p_W_tip_m,
            quat_W_tool_wxyz=st.quat_W_tool_wxyz,
        )


SCHEME = register(
    Scheme(
        name="admittance_ff",
        summary="baseline: both sides integrate one admittance, force-force exchange",
        admittance_preset=PRESET,
        command_type=PoseCommand,
        reply_type=EnvironmentEstimate,
        brake_waits_for_slave=False,
        master=ForceExchangeMaster,
        slave=ForceExchangeSlave,
    )
)
