"""What the two passivity-based schemes (``wave``, ``tdpa``) share: a master half that
renders a force computed from the handle's velocity at a port, and the orientation.

Master, per tick (pure; the node supplies the inputs and publishes the outputs)::

    ẋ_m      = the handle's velocity at the start of the tick (the port velocity)
    f_m      = port law of the scheme (ẋ_m, what arrived)      wave (W5) / TDPA (T6)
    τ_m      = r × f_m,  r = R_W_tool r_tool                    as the VE's eq. (13)
    admittance(f_h + f_m, τ_h + τ_m)                            eq. (10)-(11)

The port power ``f_m · ẋ_m`` is what the scheme's own energy bookkeeping uses, and the
master node logs exactly that product (``p_port_W``), so the evaluation's passivity
observer sees the scheme's ports.

**Orientation** (both schemes act on the three translational axes only): as the MMT
baseline handles it, the slave tracks the handle's orientation and angular velocity from
the command (position–position in rotation), and the master renders the wrist torque of
the rendered tip force, ``τ = r × f`` (the VE's eq. 13). With the tool pressing along its
own axis ``r ∥ f`` and this torque is zero.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from mmt.core.admittance import Admittance, AdmittanceConfig, VecLike
from mmt.master.virtual_env import rotate_wxyz
from mmt.schemes.base import AdmittanceHandle, MasterOutput, MasterSetup, Vec3

__all__ = ["PRESET", "PortMaster"]

#: the handle's admittance: the MMT gains (M_c = 5 kg, B_c = 1 N·s/m, ...), a light
#: device whose feel is the scheme's, not the admittance's
PRESET = AdmittanceConfig.mmt()
_ZERO: Vec3 = (0.0, 0.0, 0.0)


class PortMaster(AdmittanceHandle):
    """Admittance + a scheme's port law (module doc). Subclasses implement
    :meth:`_force` (and the ``command`` of the :class:`~mmt.schemes.base.MasterHalf`)."""

    def __init__(self, setup: MasterSetup) -> None:
        self.dt_s = setup.dt_s
        adm_cfg = setup.admittance if setup.admittance is not None else PRESET
        super().__init__(Admittance(adm_cfg, setup.p_W_tip_m, setup.quat_W_tool_wxyz))
        self.r_tool_m = setup.virtual_env.r_tool_m
        self.v_port_m_per_s: Vec3 = _ZERO  # ẋ_m the last force was computed at

    @property
    def settled(self) -> bool:
        return True  # nothing blends in: the brake lets go when the link is back

    def link_lost(self) -> None:
        """Nothing here: each scheme's port law handles a silent link (see ``_force``)."""

    def _force(self, latest: Any | None, arrived: Sequence[Any], v: Vec3) -> Vec3:
        raise NotImplementedError

    def step(
        self,
        latest: Any | None,
        arrived: Sequence[Any],
        f_operator_N: VecLike,
        tau_operator_Nm: VecLike,
    ) -> MasterOutput:
        s = self.admittance.state
        v = s[2]
        self.v_port_m_per_s = v
        f = self._force(latest, arrived, v)
        rx, ry, rz = rotate_wxyz(s[1], self.r_tool_m)
        fx, fy, fz = f
        t = (ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx)  # τ = r × f, eq. (13)
        fh, th = f_operator_N, tau_operator_Nm
        n = self.admittance.step(
            (fh[0] + fx, fh[1] + fy, fh[2] + fz),
            (th[0] + t[0], th[1] + t[1], th[2] + t[2]),
            self.dt_s,
        )  # eq. (10)-(11)
        self._last = MasterOutput(n[0], n[1], n[2], n[3], f, t, _ZERO, (0, 0, 0))
        return self._last
