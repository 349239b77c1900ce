"""What a controller scheme is: two halves, the messages they exchange, and its policies.

A scheme is one module of :mod:`mmt.schemes` that builds a :class:`Scheme` and registers
it (:func:`mmt.schemes.registry.register`). The nodes compose it per tick::

    master node, tick k                         slave node, tick k
    ─────────────────────────────────────       ─────────────────────────────────────
    replies = messages of scheme.reply_type     commands = messages of scheme.command_type
    latest  = newest reply by its ``tick``      (newest by ``tick`` → the command shaper)
    out = half.step(latest, arrived, f_h, τ_h)  d = half.desired(k, cmd, prev_step)
      (handle pose/twist, wrench to render)       (pose to track; re-engage limits it)
    node: brake, workspace → half.constrain()   st = robot tick toward half.servo(d')
    send half.command(seq, k, t_s, out, f_h,      (d' = d after re-engage; MMT: the
                      τ_h)                          command shaper's limiter)
                                                send half.reply(seq, k, t_s, st)
    link lost: half.link_lost(), the brake;     link lost: half.hold() every held tick
                                                  (the pose to hold, or None: the last)
    release when half.settled (and, if
    scheme.brake_waits_for_slave, after the
    slave reported its tip back at the braked pose)

The messages are the scheme's own types (``command_type``, ``reply_type``; today both
schemes use :class:`~mmt.transport.messages.PoseCommand` and
:class:`~mmt.transport.messages.EnvironmentEstimate`). The nodes read only the fields of
:class:`SlaveReport` from a reply (``tick``, and the slave's tip pose for the join and the
brake, ``None`` when the scheme does not send it) and ``tick`` from a command; every other
field is the scheme's business, e.g. wave variables or energies of a passivity scheme.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from mmt.core.admittance import Admittance, AdmittanceConfig, AdmittanceState, VecLike
from mmt.core.deadband import DeadbandConfig
from mmt.core.estimator import EstimatorOutput
from mmt.master.virtual_env import VirtualEnvConfig
from mmt.transport.messages import EnvironmentEstimate, Message

if TYPE_CHECKING:  # the slave's robot stack (MuJoCo) is not loaded for a type
    from mmt.slave.contact_guard import ContactGuard
    from mmt.slave.teleoperator import SlaveStep

__all__ = [
    "NO_ACTIVITY",
    "Activity",
    "AdmittanceHandle",
    "ControllerKind",
    "Desired",
    "MasterHalf",
    "MasterOutput",
    "MasterSetup",
    "Scheme",
    "SlaveHalf",
    "SlaveReport",
    "SlaveSetup",
    "at_rest",
    "estimate_message",
]

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
F64 = npt.NDArray[np.float64]

#: the name of a registered scheme (validated against :func:`mmt.schemes.registry.names`)
ControllerKind = str


class MasterOutput(NamedTuple):
    """Everything the master node publishes/logs after one tick (world axes, tool tip)."""

    p_W_tip_m: Vec3
    quat_W_tool_wxyz: Quat
    v_W_tip_m_per_s: Vec3
    omega_W_rad_per_s: Vec3
    f_env_N: Vec3  # the force rendered on the handle (mmt: f̂; ff: the slave's measured)
    tau_env_Nm: Vec3  # the torque rendered (mmt: τ̂ = r × f̂; ff: the slave's measured)
    penetration_m: Vec3  # VE penetration per axis (zeros for a scheme without a VE)
    model: tuple[int, int, int]  # VE model rendered per axis (zeros without a VE)


def at_rest(state: AdmittanceState) -> MasterOutput:
    """A handle at ``state``, nothing rendered."""
    s = state
    z = (0.0, 0.0, 0.0)
    return MasterOutput(s[0], s[1], s[2], s[3], z, z, z, (0, 0, 0))


class AdmittanceHandle:
    """The handle part every master half shares: an :class:`Admittance` whose state is
    the handle, the last output, and the node's overrides of both (the
    :class:`MasterHalf` members :attr:`last`, :attr:`handle`, :meth:`reset_pose`,
    :meth:`constrain`). A scheme's master derives from it and adds its rendering."""

    def __init__(self, admittance: Admittance) -> None:
        self.admittance = admittance
        self._last = at_rest(admittance.state)

    @property
    def last(self) -> MasterOutput:
        return self._last

    @property
    def handle(self) -> AdmittanceState:
        return self.admittance.state

    def reset_pose(self, p_W_tip_m: Sequence[float], quat_W_tool_wxyz: Sequence[float]) -> None:
        self.admittance.reset(p_W_tip_m, quat_W_tool_wxyz)
        self._last = at_rest(self.admittance.state)

    def constrain(self, out: MasterOutput, v_W_m_per_s: Vec3, omega_W_rad_per_s: Vec3) -> None:
        self.admittance.reset(out.p_W_tip_m, out.quat_W_tool_wxyz, v_W_m_per_s, omega_W_rad_per_s)
        self._last = out


class SlaveReport(Protocol):
    """The fields of a reply the master node reads (join, brake); the rest is the scheme's."""

    @property
    def tick(self) -> int: ...

    @property
    def p_W_tip_m(self) -> F64 | None: ...

    @property
    def quat_W_tool_wxyz(self) -> F64 | None: ...


@dataclass(frozen=True)
class MasterSetup:
    """What a master half is built from (the master node's config)."""

    dt_s: float
    admittance: AdmittanceConfig | None  # None: the scheme's preset
    virtual_env: VirtualEnvConfig
    p_W_tip_m: Vec3
    quat_W_tool_wxyz: Quat
    params: Any = None  # the scheme's parameters (``Scheme.params_type``), None: defaults


@dataclass(frozen=True)
class SlaveSetup:
    """What a slave half is built from (the slave node's config and state machines).

    ``guard`` and ``shaper`` are the slave node's (it logs them); a scheme that does not
    use them leaves them alone. ``shaper``: :class:`mmt.slave.command_shaper.CommandShaper`.
    """

    dt_s: float
    admittance: AdmittanceConfig | None  # None: the scheme's preset
    p_W_tip_m: Vec3
    quat_W_tool_wxyz: Quat
    guard: ContactGuard
    shaper: Any
    deadband: DeadbandConfig = field(default_factory=DeadbandConfig)  # the reply stream
    params: Any = None  # the scheme's parameters (``Scheme.params_type``), None: defaults


class Desired(NamedTuple):
    """The pose (and twist) the slave's position controller is asked to track."""

    p_W_tip_m: F64
    quat_W_tool_wxyz: F64
    v_W_tip_m_per_s: F64
    omega_W_rad_per_s: F64


class MasterHalf(Protocol):
    """The master side of a scheme: the handle's admittance and what it renders."""

    @property
    def last(self) -> MasterOutput:
        """The output of the last tick (the initial pose at rest before the first)."""
        ...

    @property
    def handle(self) -> AdmittanceState:
        """The handle's admittance state (the twist a VE renders at this tick)."""
        ...

    @property
    def settled(self) -> bool:
        """Whether the rendered force has caught up with the model (the brake may let go)."""
        ...

    def step(
        self,
        latest: Any | None,
        arrived: Sequence[Any],
        f_operator_N: VecLike,
        tau_operator_Nm: VecLike,
    ) -> MasterOutput:
        """One tick. ``latest``: the newest reply by the slave's tick (None while the link
        is down); ``arrived``: this tick's replies in arrival order."""
        ...

    def link_lost(self) -> None:
        """The link went down: fade what is rendered out (no step above the JND)."""
        ...

    def reset_pose(self, p_W_tip_m: Sequence[float], quat_W_tool_wxyz: Sequence[float]) -> None:
        """Put the handle at rest at a pose (a master joining a slave elsewhere)."""
        ...

    def constrain(self, out: MasterOutput, v_W_m_per_s: Vec3, omega_W_rad_per_s: Vec3) -> None:
        """The node overrides the handle (brake, workspace wall): ``out`` becomes
        :attr:`last`, and the admittance goes on from its pose with this twist."""
        ...

    def command(
        self, seq: int, tick: int, t_s: float, out: MasterOutput, f_h: VecLike, tau_h: VecLike
    ) -> Message:
        """The message sent to the slave this tick (of the scheme's ``command_type``)."""
        ...


class SlaveHalf(Protocol):
    """The slave side of a scheme: what to track, and what to send back."""

    def desired(self, k: int, cmd: Any, prev: SlaveStep | None) -> Desired:
        """The pose to track at tick ``k`` from the newest command ``cmd`` (link up)."""
        ...

    def servo(self, d: Desired) -> Desired:
        """The reference's last stage, after re-engagement: what the robot tracks this
        tick (MMT: the command shaper's limiter; a scheme without one returns ``d``)."""
        ...

    def hold(self) -> Desired | None:
        """A tick with the link down (after the first step): the pose to track while
        holding (MMT: the limiter coming to rest), None: the robot holds its last one."""
        ...

    def reply(self, seq: int, tick: int, t_s: float, st: SlaveStep) -> Message | None:
        """The message sent to the master this tick (of the scheme's ``reply_type``)."""
        ...


@dataclass(frozen=True)
class Scheme:
    """One registered controller scheme.

    ``brake_waits_for_slave``: after a link loss the master's handle brake is released only
    once the slave reported its tip back at the braked pose (MMT: the VE is the slave's
    model, handle and slave must agree before the operator moves on); False: as soon as the
    link is back and :attr:`MasterHalf.settled` (the force-exchange baseline).

    ``params_type``: the frozen dataclass of the scheme's parameters, read from the
    scenario's ``[schemes.<name>]`` table (:func:`mmt.core.configio.from_dict`, strict);
    None: the scheme has none (a table for it is refused).
    """

    name: str
    summary: str
    admittance_preset: AdmittanceConfig
    command_type: type[Any]
    reply_type: type[Any]
    brake_waits_for_slave: bool
    master: Callable[[MasterSetup], MasterHalf]
    slave: Callable[[SlaveSetup], SlaveHalf]
    params_type: type[Any] | None = None


class Activity(NamedTuple):
    """A passivity scheme's own observer and controller action at one port, one tick
    (per world axis; the nodes log it as ``scheme_observer_J`` / ``scheme_pc``)."""

    observer_J: Vec3  # the scheme's passivity observer at this port (≥ 0: passive)
    pc: Vec3  # the passivity controller's action (master: damping N·s/m; slave: m withheld)


#: what a half without a passivity observer/controller reports (NaN: "has none")
NO_ACTIVITY = Activity((math.nan, math.nan, math.nan), (math.nan, math.nan, math.nan))


def estimate_message(
    seq: int, tick: int, t_s: float, e: EstimatorOutput, **optional: Any
) -> EnvironmentEstimate:
    """The EnvironmentEstimate of one estimator output; ``optional``: the message's
    optional fields (measured wrench, tip pose)."""
    return EnvironmentEstimate(
        seq=seq,
        tick=tick,
        t_s=t_s,
        model=e.model,
        theta_kv=e.theta_kv,
        theta_hc=e.theta_hc,
        contact=e.contact,
        origin_m=e.origin_m,
        direction=e.direction,
        confirmed=e.confirmed,
        **optional,
    )
