"""The slave node's command handling: extrapolation only across gaps since arrival."""

from __future__ import annotations

import numpy as np

from common.messages import PoseCommand
from scenarios.registry import resolve_scenario
from slave.node import EXTRAPOLATE_S, SlaveNode


def _cmd(tick: int, p: np.ndarray, q: np.ndarray, v: np.ndarray) -> PoseCommand:
    return PoseCommand(
        seq=tick, tick=tick, t_s=tick * 1e-3, p_W_tip_m=p, quat_W_tool_wxyz=q,
        v_W_tip_m_per_s=v, omega_W_rad_per_s=np.zeros(3),
    )  # fmt: skip


def test_constant_delay_is_tracked_as_sent_and_gaps_are_bridged() -> None:
    scn = resolve_scenario("steel_plate")
    node = SlaveNode(scn, np.random.default_rng(0), None)
    p0 = np.array(scn.slave.initial_tip_m)
    q0 = np.array(scn.slave.initial_quat_wxyz)
    v = np.array([0.01, 0.0, 0.0])  # 10 mm/s along x, far from every object
    d = 20  # every command arrives 20 ticks after it was sent
    k = d
    for k in range(d, d + 200):  # commands every tick: tracked exactly as sent
        sent = k - d
        c = _cmd(sent, p0 + v * sent * 1e-3, q0, v)
        node.tick(k, [c], True)
        assert node._step is not None
        if k > d + 10:  # after the first command's (rate-limited) engagement
            assert np.array_equal(node._step.p_W_tip_cmd_m, c.p_W_tip_m), k
    last = c
    for gap in range(1, 80):  # no command: follow its velocity from its arrival, ≤ 50 ms
        node.tick(k + gap, [], True)
        age = min(gap * 1e-3, EXTRAPOLATE_S)
        want = last.p_W_tip_m + v * age
        assert np.allclose(node._step.p_W_tip_cmd_m, want, atol=1e-12, rtol=0.0), gap
