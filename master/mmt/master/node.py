"""The master process: operator → the scheme's master half → its command, once per tick.

I/O lives here and in :mod:`mmt.runtime.loop`; the algorithms (the scheme's master half in
:mod:`mmt.schemes`, :mod:`mmt.master.join`, :mod:`mmt.master.brake`,
:mod:`mmt.master.operators`) are pure.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from mmt import schemes
from mmt.core.admittance import AdmittanceConfig
from mmt.master.brake import HandleBrake, SlaveSeen
from mmt.master.join import Join
from mmt.master.keyboard import TerminalKeys
from mmt.master.operators import KeyboardOperator, OperatorScript, SimulatedOperator, render_status
from mmt.master.virtual_env import VirtualEnvConfig
from mmt.runtime.loop import LoopResult, NodeRun, run_node_loop
from mmt.runtime.viz import VizLogger
from mmt.schemes.base import NO_ACTIVITY, MasterOutput, MasterSetup
from mmt.transport.messages import Heartbeat, Message

__all__ = ["MasterNode", "MasterNodeConfig", "run_master"]


@dataclasses.dataclass(frozen=True)
class MasterNodeConfig:
    """What one master process needs (the scenario layer composes it).

    ``controller``: a registered scheme (:mod:`mmt.schemes`). ``virtual_env.r_tool_m`` is
    the slave's wrist → tool-tip offset (eq. 13); the workspace bounds are the slave's, so
    the handle's excursions outside them are counted.
    """

    controller: str
    dt_s: float
    admittance: AdmittanceConfig | None
    virtual_env: VirtualEnvConfig
    operator: OperatorScript
    initial_tip_m: tuple[float, float, float]
    initial_quat_wxyz: tuple[float, float, float, float]
    workspace_lower_m: tuple[float, float, float]
    workspace_upper_m: tuple[float, float, float]
    params: Any = None  # the scheme's parameters (``[schemes.<controller>]``), None: defaults


class MasterNode:
    """One master tick (see :class:`mmt.runtime.loop.NodeAlgorithm`), a composition of:

    the scheme's master half (:mod:`mmt.schemes`: what is rendered, what is sent), the
    join at the slave's pose (:mod:`mmt.master.join`), the handle brake on link loss
    (:mod:`mmt.master.brake`), the operator and the workspace wall. A restarted slave
    (realtime re-join) is accepted through :meth:`on_peer_restart`.
    """

    def __init__(
        self,
        cfg: MasterNodeConfig,
        rng: np.random.Generator,
        viz: VizLogger | None = None,
        keyboard: KeyboardOperator | None = None,
    ) -> None:
        self.cfg = cfg
        self.dt_s = cfg.dt_s
        p0 = cfg.initial_tip_m
        q0 = cfg.initial_quat_wxyz
        self.scheme = schemes.get(cfg.controller)
        self.half = self.scheme.master(
            MasterSetup(cfg.dt_s, cfg.admittance, cfg.virtual_env, p0, q0, cfg.params)
        )
        self.join = Join()
        self.brake = HandleBrake(
            cfg.dt_s, cfg.virtual_env.fade_tau_s, self.scheme.brake_waits_for_slave
        )
        self.keyboard = keyboard
        self.operator = SimulatedOperator(cfg.operator, rng, self.dt_s)
        self.operator.reset(p0, q0)
        self.viz = viz
        self._ws_lo, self._ws_hi = cfg.workspace_lower_m, cfg.workspace_upper_m
        self.workspace_ticks = 0
        self.seq = 0
        self.k = 0
        self.estimate: Any | None = None  # the newest reply (the scheme's reply_type)
        self.est_tick = -1
        self.link_up = False
        self.rejected = 0
        self._f_h = (0.0, 0.0, 0.0)
        self._tau_h = (0.0, 0.0, 0.0)
        self._est_rx_k = -1  # tick at which the newest reply arrived
        self.peer_restarts = 0
        self._row: dict[str, Any] = {}
        self._activity = getattr(self.half, "activity", None)  # passivity schemes only
        self._viz_scalars = getattr(self.half, "viz_scalars", None)

    @property
    def braked(self) -> bool:
        return self.brake.braked

    @property
    def brake_ticks(self) -> int:
        return self.brake.ticks

    @property
    def joined_elsewhere(self) -> bool:
        return self.join.joined_elsewhere

    def on_peer_restart(self) -> None:
        """A new slave process: its ticks start again at 0, accept its replies."""
        self.peer_restarts += 1
        self.est_tick = -1
        self.estimate = None

    def _intake(self, k: int, messages: list[Message]) -> list[Any]:
        """The scheme's replies of this tick; the newest by the slave's tick is kept
        (reordering); anything else but heartbeats is counted as rejected."""
        reply_type = self.scheme.reply_type
        arrived = []
        for m in messages:
            if isinstance(m, reply_type):
                arrived.append(m)
                if m.tick >= self.est_tick:
                    self.estimate, self.est_tick, self._est_rx_k = m, m.tick, k
            elif not isinstance(m, Heartbeat):
                self.rejected += 1
        return arrived

    def tick(self, k: int, messages: list[Message], link_up: bool) -> list[Message]:
        self.k = k
        half, brake, est = self.half, self.brake, None
        arrived = self._intake(k, messages)
        if not self.join.joined and self.estimate is not None:
            e = self.estimate
            start = self.join.on_reply(
                k, e.tick, e.p_W_tip_m, e.quat_W_tool_wxyz, half.last.p_W_tip_m
            )
            if start is not None:
                half.reset_pose(*start)
                if self.keyboard is None:
                    self.operator.reset(*start)
        if brake.lost_now(link_up):
            half.link_lost()
            s = half.handle  # the twist the VE renders this tick at
            brake.engage(half.last.p_W_tip_m, half.last.quat_W_tool_wxyz, s[2], s[3])
        if self.estimate is not None:
            est = SlaveSeen(self.estimate.p_W_tip_m, self._est_rx_k)
        brake.update(k, link_up, est, lambda: half.settled)
        self.link_up = link_up
        out = half.last
        f_felt = brake.felt(out.f_env_N, self._f_h)
        if self.keyboard is not None:
            f_h, tau_h = self.keyboard.step(out.v_W_tip_m_per_s, out.omega_W_rad_per_s, self.dt_s)
        else:
            f_h, tau_h = self.operator.step(
                out.p_W_tip_m,
                out.quat_W_tool_wxyz,
                out.v_W_tip_m_per_s,
                out.omega_W_rad_per_s,
                f_felt,
            )
        latest = self.estimate if link_up else None
        v_port = half.handle[2]  # the velocity the rendered force acts on this tick
        out = half.step(latest, arrived if link_up else [], f_h, tau_h)
        f_r = out.f_env_N
        p_port = (f_r[0] * v_port[0], f_r[1] * v_port[1], f_r[2] * v_port[2])
        act = self._activity() if self._activity is not None else NO_ACTIVITY
        held = brake.hold()
        if held is not None:
            zero = (0.0, 0.0, 0.0)
            out = out._replace(
                p_W_tip_m=held.p_W_tip_m,
                quat_W_tool_wxyz=held.quat_W_tool_wxyz,
                v_W_tip_m_per_s=zero,
                omega_W_rad_per_s=zero,
            )
            half.constrain(out, held.v_render_m_per_s, held.omega_render_rad_per_s)
        out = self._keep_in_workspace(out)
        self._f_h, self._tau_h = f_h, tau_h
        t_s = k * self.dt_s
        cmd = half.command(self.seq, k, t_s, out, f_h, tau_h)
        self.seq += 1
        est_age = (k - self.est_tick) * self.dt_s if self.est_tick >= 0 else math.nan
        self._row = {
            "t_s": t_s,
            "tick": k,
            "p_handle_m": out.p_W_tip_m,
            "quat_handle_wxyz": out.quat_W_tool_wxyz,
            "v_handle_m_per_s": out.v_W_tip_m_per_s,
            "f_h_N": f_h,
            "tau_h_Nm": tau_h,
            "f_ve_N": out.f_env_N,
            "tau_ve_Nm": out.tau_env_Nm,
            "ve_pen_m": out.penetration_m,
            "ve_model": np.asarray(out.model, dtype=np.int8),
            "link_up": link_up,
            "braked": brake.braked,
            "est_age_s": est_age,
            "phase": self.operator.segment_index,
            "p_port_W": p_port,
            "scheme_observer_J": act.observer_J,
            "scheme_pc": act.pc,
        }
        if self.viz is not None:
            self._log(t_s, out, est_age)
        return [cmd]

    def _keep_in_workspace(self, out: MasterOutput) -> MasterOutput:
        """The handle stays inside the slave's workspace box: at a wall of the box the
        position is held and the outward velocity zeroed (a virtual wall, no command the
        slave would have to clamp)."""
        lo, hi = self._ws_lo, self._ws_hi
        p = out.p_W_tip_m
        if all(lo[i] <= p[i] <= hi[i] for i in range(3)):
            return out
        pc = tuple(min(max(p[i], lo[i]), hi[i]) for i in range(3))
        v = tuple(0.0 if pc[i] != p[i] else out.v_W_tip_m_per_s[i] for i in range(3))
        out = out._replace(p_W_tip_m=pc, v_W_tip_m_per_s=v)  # type: ignore[arg-type]
        self.half.constrain(out, v, out.omega_W_rad_per_s)  # type: ignore[arg-type]
        self.workspace_ticks += 1
        return out

    def _log(self, t_s: float, out: MasterOutput, est_age_s: float) -> None:
        """Entity paths: docs/DESIGN.md "Rerun" (the default blueprint shows these)."""
        viz = self.viz
        assert viz is not None
        viz.log_pose(t_s, "scene/handle", out.p_W_tip_m, out.quat_W_tool_wxyz, axis_length=0.1)
        viz.log_force_arrow(  # a translucent sleeve around the slave's measured arrow
            t_s,
            "scene/f_rendered",
            out.p_W_tip_m,
            out.f_env_N,
            color=(80, 200, 255, 110),
            radius=0.011,
        )
        est = self.estimate
        if est is not None and hasattr(est, "origin_m"):  # a scheme that sends a model
            viz.log_ve_surfaces(
                t_s, est.origin_m, est.direction, est.contact, center_m=out.p_W_tip_m
            )
        if not viz.scalars_due(t_s):  # decimated: skip building the dict
            return
        viz.scalars(
            t_s,
            {
                "force/rendered_N": out.f_env_N,
                "force/operator_N": self._f_h,
                "penetration_m": out.penetration_m,
                "ve/model": np.asarray(out.model, dtype=np.float64),
                "link/up": 1.0 if self.link_up else 0.0,
                "link/estimate_age_ms": est_age_s * 1e3 if math.isfinite(est_age_s) else 0.0,
            },
        )
        if self._viz_scalars is not None:  # the scheme's observers and controller activity
            viz.scalars(t_s, {f"scheme/{k}": v for k, v in self._viz_scalars().items()})
        f_meas = getattr(est, "f_measured_N", None)
        if f_meas is not None:
            viz.log_force_error(t_s, out.f_env_N, f_meas)

    def row(self) -> Mapping[str, Any]:
        return self._row

    def status(self) -> str:
        o = self.half.last
        pushing = self.keyboard.pushing if self.keyboard is not None else self.operator.phase
        return render_status(
            self.k * self.dt_s,
            o.p_W_tip_m,
            o.f_env_N,
            o.model,
            "up" if self.link_up else "LOST",
            pushing,
            self.cfg.controller,
        )


def run_master(run: NodeRun, cfg: MasterNodeConfig, seed: int, operator: str = "scripted") -> int:
    """The ``mmt master`` process (``operator``: ``scripted`` or ``keyboard``)."""
    seeds = np.random.SeedSequence([seed, 1]).spawn(2)
    rng_link, rng_op = (np.random.default_rng(s) for s in seeds)
    views = hasattr(schemes.get(cfg.controller).master, "viz_scalars")
    viz = VizLogger("master", "mmt", run.recording_id, run.run_dir, run.rerun, scheme_views=views)
    keys: TerminalKeys | None = None
    try:  # the recording and the terminal are restored whatever fails from here on
        keyboard: KeyboardOperator | None = None
        if operator == "keyboard":
            keyboard = KeyboardOperator()
            keys = TerminalKeys(keyboard.on_key)
        node = MasterNode(cfg, rng_op, viz if viz.enabled else None, keyboard)

        def finish(res: LoopResult) -> None:
            res.extra["rejected_messages"] = node.rejected
            res.extra["brake_ticks"] = node.brake_ticks
            res.extra["peer_restarts"] = node.peer_restarts
            res.rejected += node.rejected

        if keys is not None:
            keys.start()
        return run_node_loop(run, node, viz, rng_link, finish)
    finally:
        if keys is not None:
            keys.stop()
        viz.close()
