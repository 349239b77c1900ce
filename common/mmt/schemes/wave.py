"""``wave``: wave-variable teleoperation (Niemeyer & Slotine) over the link, both halves.

The algorithm is :mod:`mmt.core.wave` (equations W1-W12 there); this module wires it to
the nodes. Per tick::

    master: latch every arrived WaveReply (v, Σv) → WaveMaster.step(ẋ_m)
            render f_m (W5) on the handle; send WaveCommand(pose, u, Σu)
    slave:  latch the newest WaveCommand (u, Σu) → WaveSlave.step(f_measured(k−1))
            track x_sd (W7, integrals), ẋ_sd; send WaveReply(v, Σv, measured tip pose)

Parameters: ``[schemes.wave]`` of the scenario (:class:`mmt.core.wave.WaveConfig`:
``impedance_N_s_per_m`` per axis, ``filter_cutoff_hz``, ``match_master``,
``master_matching_N_s_per_m``, ``match_slave``). Orientation: :mod:`mmt.schemes.bilateral`.
A slave tick without a new step (link down, before the first command) sends ``v = 0``
with the unchanged integral: no wave energy is claimed that was not produced.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from mmt.core.wave import WaveConfig, WaveMaster, WaveMasterOut, WaveSlave, WaveSlaveOut
from mmt.schemes.base import (
    NO_ACTIVITY,
    Activity,
    Desired,
    MasterOutput,
    MasterSetup,
    Scheme,
    SlaveSetup,
    Vec3,
)
from mmt.schemes.bilateral import PRESET, PortMaster
from mmt.schemes.registry import register
from mmt.transport.messages import WaveCommand, WaveReply

if TYPE_CHECKING:  # the slave's robot stack (MuJoCo) is not loaded for a type
    from mmt.core.admittance import VecLike
    from mmt.slave.teleoperator import SlaveStep

__all__ = ["SCHEME", "WaveMasterHalf", "WaveSlaveHalf"]

_ZERO3 = np.zeros(3)


class WaveMasterHalf(PortMaster):
    """The master half (a :class:`~mmt.schemes.base.MasterHalf`, module doc)."""

    def __init__(self, setup: MasterSetup) -> None:
        super().__init__(setup)
        cfg = setup.params if setup.params is not None else WaveConfig()
        self.core = WaveMaster(cfg, setup.dt_s)
        z = (0.0, 0.0, 0.0)
        self.out = WaveMasterOut(z, z, z, z, z, z)  # at rest: no wave sent yet

    def _force(self, latest: Any | None, arrived: Sequence[Any], v: Vec3) -> Vec3:
        for m in arrived:  # in arrival order; older ticks than the newest are ignored
            self.core.receive(m.tick, m.v_wave, m.v_integral)
        self.out = self.core.step(v)  # link down: the backlog drains, then v_in = 0
        return self.out.f_env_N

    def activity(self) -> Activity:
        return NO_ACTIVITY

    def viz_scalars(self) -> dict[str, Any]:
        o = self.out
        return {"wave/u": o.u, "wave/v_in": o.v_in, "wave/port_energy_J": o.energy_in_J}

    def command(
        self, seq: int, tick: int, t_s: float, out: MasterOutput, f_h: VecLike, tau_h: VecLike
    ) -> WaveCommand:
        return WaveCommand(
            seq=seq,
            tick=tick,
            t_s=t_s,
            p_W_tip_m=np.asarray(out.p_W_tip_m),
            quat_W_tool_wxyz=np.asarray(out.quat_W_tool_wxyz),
            v_W_tip_m_per_s=np.asarray(out.v_W_tip_m_per_s),
            omega_W_rad_per_s=np.asarray(out.omega_W_rad_per_s),
            u_wave=np.asarray(self.out.u),
            u_integral=np.asarray(self.out.u_integral),
        )


class WaveSlaveHalf:
    """The slave half (a :class:`~mmt.schemes.base.SlaveHalf`, module doc)."""

    def __init__(self, setup: SlaveSetup) -> None:
        cfg = setup.params if setup.params is not None else WaveConfig()
        self.core = WaveSlave(cfg, setup.dt_s, setup.p_W_tip_m)
        self._v: Vec3 = (0.0, 0.0, 0.0)
        self._V: Vec3 = (0.0, 0.0, 0.0)
        self._fresh = False
        self.out: WaveSlaveOut | None = None

    def desired(self, k: int, cmd: WaveCommand, prev: SlaveStep | None) -> Desired:
        self.core.receive(cmd.tick, cmd.u_wave, cmd.u_integral)  # a repeat is ignored
        f = prev.f_measured_N if prev is not None else _ZERO3
        o = self.core.step(f)
        self.out = o
        self._v, self._V, self._fresh = o.v, o.v_integral, True
        return Desired(
            np.array(o.p_W_tip_des_m),
            cmd.quat_W_tool_wxyz,
            np.array(o.v_W_tip_des_m_per_s),
            cmd.omega_W_rad_per_s,
        )

    def servo(self, d: Desired) -> Desired:
        """Unshaped: the scheme's own reconstruction is its reference (the velocity and
        acceleration limiter of MMT would add lag inside the passive channel)."""
        return d

    def hold(self) -> None:
        """The robot holds; the wave integrator stands still (nothing is stepped)."""

    def activity(self) -> Activity:
        return NO_ACTIVITY

    def viz_scalars(self) -> dict[str, Any]:
        o = self.out
        if o is None:
            return {}
        return {"wave/v": o.v, "wave/u_in": o.u_in, "wave/port_energy_J": o.energy_out_J}

    def reply(self, seq: int, tick: int, t_s: float, st: SlaveStep) -> WaveReply:
        v = self._v if self._fresh else (0.0, 0.0, 0.0)
        self._fresh = False
        return WaveReply(
            seq=seq,
            tick=tick,
            t_s=t_s,
            v_wave=np.asarray(v),
            v_integral=np.asarray(self._V),
            p_W_tip_m=st.p_W_tip_m,
            quat_W_tool_wxyz=st.quat_W_tool_wxyz,
        )


SCHEME = register(
    Scheme(
        name="wave",
        summary="wave variables (Niemeyer & Slotine): matched, wave integrals, passive",
        admittance_preset=PRESET,
        command_type=WaveCommand,
        reply_type=WaveReply,
        brake_waits_for_slave=False,
        master=WaveMasterHalf,
        slave=WaveSlaveHalf,
        params_type=WaveConfig,
    )
)
