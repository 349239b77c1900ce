"""The slave node's command handling: extrapolation only across gaps since arrival; the
catch-up after a hold or a restart slows down before it reaches the master's pose."""

from __future__ import annotations

import numpy as np

from mmt.scenarios.registry import resolve_scenario
from mmt.slave.command_shaper import EXTRAPOLATE_S
from mmt.slave.node import SlaveNode
from mmt.slave.reengage import (
    REENGAGE_MIN_SPEED_M_PER_S,
    REENGAGE_SLOWDOWN_S,
    REENGAGE_SPEED_M_PER_S,
    approach,
)
from mmt.transport.messages import PoseCommand


def _cmd(tick: int, p: np.ndarray, q: np.ndarray, v: np.ndarray) -> PoseCommand:
    return PoseCommand(
        seq=tick, tick=tick, t_s=tick * 1e-3, p_W_tip_m=p, quat_W_tool_wxyz=q,
        v_W_tip_m_per_s=v, omega_W_rad_per_s=np.zeros(3),
    )  # fmt: skip


def test_constant_delay_is_tracked_as_sent_and_gaps_are_bridged() -> None:
    scn = resolve_scenario("steel_plate")
    node = SlaveNode(scn.slave_node_config(), np.random.default_rng(0), None)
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
    a_max = node.shaper.config.max_accel_m_per_s2
    p_prev, v_prev = node._step.p_W_tip_cmd_m, v
    for gap in range(1, 80):  # no command: follow its velocity from its arrival, ≤ 50 ms
        node.tick(k + gap, [], True)
        p_cmd = node._step.p_W_tip_cmd_m
        if gap * 1e-3 <= EXTRAPOLATE_S:
            want = last.p_W_tip_m + v * gap * 1e-3
            assert np.allclose(p_cmd, want, atol=1e-12, rtol=0.0), gap
        else:  # then the reference comes to rest within the acceleration limit
            v_now = (p_cmd - p_prev) / 1e-3
            assert np.all(np.abs(v_now - v_prev) <= a_max * 1e-3 + 1e-9), gap
            end = last.p_W_tip_m + v * EXTRAPOLATE_S
            assert np.all(np.abs(p_cmd - end) <= v @ v / (2 * a_max) + 1e-3 * 1e-3 * a_max)
            p_prev, v_prev = p_cmd, v_now
        if gap * 1e-3 <= EXTRAPOLATE_S:
            v_prev = (p_cmd - p_prev) / 1e-3
            p_prev = p_cmd
    assert np.allclose(v_prev, 0.0, atol=1e-12)  # at rest at the end


def test_catch_up_runs_at_speed_then_slows_to_the_target() -> None:
    dt = 1e-3
    q = np.array([0.0, 1.0, 0.0, 0.0])
    p, target = np.zeros(3), np.array([0.0, 0.0, -0.1])  # 10 cm away
    speeds, dists, reached = [], [], False
    while not reached:
        dists.append(float(np.linalg.norm(target - p)))
        p_next, _, reached = approach(
            p, q, target, q, REENGAGE_SPEED_M_PER_S * dt, 0.5 * dt,
            REENGAGE_SLOWDOWN_S / dt, REENGAGE_MIN_SPEED_M_PER_S * dt,
        )  # fmt: skip
        speeds.append(float(np.linalg.norm(p_next - p)) / dt)
        p = p_next
        assert len(speeds) < 10_000
    assert np.allclose(p, target, atol=1e-4)
    speed, dist = np.array(speeds), np.array(dists)
    assert speed.max() <= REENGAGE_SPEED_M_PER_S + 1e-12
    assert np.allclose(speed[dist > 0.006], REENGAGE_SPEED_M_PER_S)  # far: full speed
    # within 1 mm of the target (where an object the master presses on may start) at most
    # 1 mm / 0.1 s = 10 mm/s instead of 50, and never below the 2 mm/s floor but at the end
    near = (dist <= 0.001) & (dist > 1e-4)
    assert near.any() and np.all(speed[near] <= 0.010 + 1e-9)
    assert np.all(speed[:-1] >= REENGAGE_MIN_SPEED_M_PER_S - 1e-12)
    assert len(speeds) < 0.1 / REENGAGE_SPEED_M_PER_S / dt + 4 * REENGAGE_SLOWDOWN_S / dt


def test_a_new_master_gets_no_stale_model() -> None:
    """Pressing on the steel plate with a model identified; a new master joins (a restarted
    process): the estimator and the guard restart their contact handling. The contact is
    still on, so it is detected again from the force, at or after the restart (not the old
    onset), and the first estimate after the restart carries no identified model."""
    scn = resolve_scenario("steel_plate")
    node = SlaveNode(scn.slave_node_config(), np.random.default_rng(0), None)
    q0 = np.array(scn.slave.initial_quat_wxyz)
    plate = scn.slave.scene.object("steel_plate")
    x, y, top = plate.center_m[0], plate.center_m[1], plate.top_z_m
    p_press = np.array([x, y, top - 0.0005])  # ≈ 10 N through the compliant mount
    k = 0
    out = []
    for k in range(4000):  # approach (rate-limited first engagement), press, identify
        out = node.tick(k, [_cmd(k, p_press, q0, np.zeros(3))], True)
    before = node._step.estimate  # type: ignore[union-attr]
    prior = np.array(scn.slave.estimator.theta0_kv)
    assert before.contact[2] and before.model[2] != 0, "no model identified before the restart"
    assert before.theta_kv[2, 0] > 1.5 * prior[0]  # identified: ≈ 19.6 kN/m (series)
    onset_before = int(before.onset_tick[2])
    node.on_peer_restart()
    k_restart = k + 1
    first = None
    for j in range(400):  # the new master's ticks start again at 0, same pose
        out = node.tick(k_restart + j, [_cmd(j, p_press, q0, np.zeros(3))], True)
        if first is None:
            first = out[0]
    assert first is not None
    assert np.array_equal(first.theta_kv[2], prior), "the old model was sent to the new master"
    after = node._step.estimate  # type: ignore[union-attr]
    assert after.contact[2], "the contact that is still on is detected again"
    # the estimator's tick restarted with it: the new onset lies in the new count (≤ 400),
    # the old one was thousands of ticks in
    assert 0 <= int(after.onset_tick[2]) < 400 < onset_before
    assert node.peer_restarts == 1
