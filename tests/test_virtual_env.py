"""VE eq. (12)-(13): model force, τ̂ = r × f̂, origin policies, JND-limited blending, fade."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mmt.core.configio import from_dict
from mmt.core.errors import ConfigError
from mmt.core.models import hc_force_N, kv_force_N
from mmt.core.perception import JND_FLOOR_N, JND_FRACTION
from mmt.master.virtual_env import VeModel, VirtualEnvConfig, VirtualEnvironment
from mmt.transport.messages import EnvironmentEstimate

Q_DOWN = (0.0, 1.0, 0.0, 0.0)  # tool z axis pointing down (world −z)
ORIGIN_Z = 0.30
JND = JND_FRACTION
FLOOR_N = JND_FLOOR_N  # absolute allowance near zero force (below the detection threshold)


def _kv(k: float, b: float, d: int = 1, axis: int = 2, origin: float = ORIGIN_Z) -> VeModel:
    return VeModel.single_axis(axis, 1, kv=(k, b), origin_m=origin, direction=d)


def _hc(k: float, bk: float, n: float, d: int = 1, axis: int = 2) -> VeModel:
    return VeModel.single_axis(axis, 2, hc=(math.log(k), bk, n), origin_m=ORIGIN_Z, direction=d)


def _p(z: float) -> tuple[float, float, float]:
    return (0.5, 0.0, z)


def _max_rel_step(f: np.ndarray) -> float:
    """max |Δf| / (JND·|f_prev| + floor): ≤ 1 means no step above the JND."""
    df = np.abs(np.diff(f))
    return float(np.max(df / (JND * np.abs(f[:-1]) + FLOOR_N)))


@pytest.mark.parametrize("direction", [1, -1])
def test_force_equals_contact_model_at_same_penetration(direction: int) -> None:
    rng = np.random.default_rng(2)
    for est, law in [
        (_kv(20000.0, 150.0, direction), lambda dx, r: kv_force_N(dx, r, 20000.0, 150.0)),
        (
            _hc(3000.0, 1 / 30, 1.3, direction),
            lambda dx, r: hc_force_N(dx, r, 3000.0, 3000.0 / 30, 1.3),
        ),
    ]:
        ve = VirtualEnvironment()
        ve.step(_p(ORIGIN_Z), (0, 0, 0), Q_DOWN, est)  # estimate arrives at the surface
        assert ve.settled
        for _ in range(200):
            dx = rng.uniform(-0.005, 0.006)
            rate = rng.uniform(-0.2, 0.2)
            z = ORIGIN_Z - direction * dx
            v = -direction * rate
            out = ve.step(_p(z), (0.0, 0.0, v), Q_DOWN, est)
            expected = direction * float(law(dx, rate))
            assert out.f_env_N[2] == pytest.approx(expected, rel=1e-12, abs=1e-12)
            assert out.f_env_N[0] == 0.0 and out.f_env_N[1] == 0.0
            assert out.penetration_m[2] == pytest.approx(dx, abs=1e-15)
            if dx < 0:
                assert out.f_env_N[2] == 0.0  # unilateral: no pull outside
            assert direction * out.f_env_N[2] >= 0.0  # never sticky, also while withdrawing


def test_torque_is_r_cross_f_against_independent_computation() -> None:
    rng = np.random.default_rng(7)
    r_tool = (0.01, -0.02, 0.12)
    ve = VirtualEnvironment(VirtualEnvConfig(r_tool_m=r_tool))
    est = VeModel(
        model=np.array([1, 2, 1], np.int8),
        theta_kv=np.array([[8000.0, 50.0], [0.0, 0.0], [20000.0, 100.0]]),
        theta_hc=np.array([[0.0, 0.0, 1.0], [math.log(2500.0), 0.02, 1.4], [0.0, 0.0, 1.0]]),
        contact=np.array([True, True, True]),
        origin_m=np.array([0.5, 0.0, 0.3]),
        direction=np.array([-1, 1, 1], np.int8),
    )
    ve.step((0.5, 0.0, 0.3), (0, 0, 0), Q_DOWN, est)
    for _ in range(50):
        p = np.array([0.5, 0.0, 0.3]) + rng.uniform(-0.004, 0.004, 3)
        q = Rotation.random(random_state=rng.integers(1 << 30)).as_quat(scalar_first=True)
        out = ve.step(p, rng.normal(scale=0.05, size=3), q, est)
        r_w = Rotation.from_quat(q, scalar_first=True).as_matrix() @ np.array(r_tool)
        np.testing.assert_allclose(out.tau_env_Nm, np.cross(r_w, out.f_env_N), atol=1e-12)
        assert np.linalg.norm(out.f_env_N) > 0 or np.all(p[[1, 2]] > [0, 0.3])


def test_slave_origin_policy_uses_reported_origin_paper_policy_zeroes_at_first_estimate() -> None:
    est = _kv(10000.0, 0.0)
    # slave_origin: master already 2 mm below the reported surface; after the blend it
    # renders K·2 mm
    ve = VirtualEnvironment()
    for _ in range(300):
        out = ve.step(_p(ORIGIN_Z - 0.002), (0, 0, 0), Q_DOWN, est)
    assert out.f_env_N[2] == pytest.approx(20.0, rel=1e-9)
    # paper: penetration zero at the first estimate, force grows from there
    ve = VirtualEnvironment(VirtualEnvConfig(origin_policy="paper"))
    out = ve.step(_p(ORIGIN_Z - 0.002), (0, 0, 0), Q_DOWN, est)
    assert out.f_env_N[2] == 0.0 and out.penetration_m[2] == 0.0
    out = ve.step(_p(ORIGIN_Z - 0.003), (0, 0, 0), Q_DOWN, est)
    assert out.f_env_N[2] == pytest.approx(10.0, rel=1e-9)
    # contact ends (slave reports no contact) and restarts: new origin is latched again
    none = VeModel.single_axis(2, 0, contact=False)
    for _ in range(200):
        ve.step(_p(ORIGIN_Z + 0.01), (0, 0, 0), Q_DOWN, none)
    est2 = _kv(10000.0, 0.0)
    ve.step(_p(ORIGIN_Z - 0.001), (0, 0, 0), Q_DOWN, est2)
    out = ve.step(_p(ORIGIN_Z - 0.002), (0, 0, 0), Q_DOWN, est2)
    assert out.f_env_N[2] == pytest.approx(10.0, rel=1e-9)


def _press_and_update(updates: list[tuple[int, VeModel]], n: int, z: float) -> np.ndarray:
    ve = VirtualEnvironment()
    ve.step(_p(ORIGIN_Z), (0, 0, 0), Q_DOWN, updates[0][1])
    f = []
    est = updates[0][1]
    pending = list(updates[1:])
    for k in range(n):
        if pending and k == pending[0][0]:
            est = pending.pop(0)[1]
        # the master approaches and then holds still at z
        zk = max(z, ORIGIN_Z - 1e-5 * k)
        f.append(ve.step(_p(zk), (0, 0, 0), Q_DOWN, est).f_env_N[2])
    return np.array(f)


@pytest.mark.parametrize(
    "new",
    [
        _kv(20000.0, 100.0),  # stiffer
        _kv(2500.0, 10.0),  # much softer
        _hc(3000.0, 1 / 30, 1.3),  # model switch KV → HC
        _kv(10000.0, 0.0, origin=ORIGIN_Z + 0.003),  # origin moved (deeper penetration)
        VeModel.single_axis(2, 0, contact=False),  # slave lost contact
    ],
    ids=["stiffer", "softer", "kv_to_hc", "origin_moved", "contact_lost"],
)
def test_parameter_update_while_pressing_never_steps_above_jnd(new: VeModel) -> None:
    old = _kv(10000.0, 50.0)
    f = _press_and_update([(0, old), (400, new)], 1500, ORIGIN_Z - 0.002)
    assert f[399] == pytest.approx(20.0, rel=1e-6)
    # the master is still from tick 200 on: every change after that is the update's
    assert _max_rel_step(f[300:]) <= 1.0, _max_rel_step(f[300:])
    # ...and it does converge to the new model (the blend is not a freeze)
    dx = -(ORIGIN_Z - 0.002 - float(new.origin_m[2]))
    if new.model[2] == 1:
        target = float(kv_force_N(dx, 0.0, *new.theta_kv[2]))
    elif new.model[2] == 2:
        lnk, bk, n = new.theta_hc[2]
        target = float(hc_force_N(dx, 0.0, math.exp(lnk), bk * math.exp(lnk), n))
    else:
        target = 0.0
    assert f[-1] == pytest.approx(target, rel=1e-9, abs=1e-9)
    # it moved toward the new model within 20 ms; a lost contact is kept for keep_s first
    # (the object is still there), then blended out
    keep_ticks = 0 if new.model[2] != 0 else round(VirtualEnvConfig().keep_s / 1e-3)
    assert abs(f[399 + keep_ticks] - f[399]) < 1e-9
    assert abs(f[420 + keep_ticks] - f[399]) > 0.5


def test_onset_inside_the_object_starts_without_a_step_and_with_full_stiffness() -> None:
    """The first estimate arrives when the master is already 0.5 mm inside (latency)."""
    ve = VirtualEnvironment()
    est = _kv(10000.0, 0.0)
    z_in = ORIGIN_Z - 0.0005
    out = ve.step(_p(z_in), (0, 0, 0), Q_DOWN, est)
    assert abs(out.f_env_N[2]) <= VirtualEnvConfig().blend_floor_N  # no step at onset
    out = ve.step(_p(z_in - 0.0001), (0, 0, 0), Q_DOWN, est)
    # 0.1 mm further in: the full stiffness is felt at once (not a gain ramping from 0)
    assert out.f_env_N[2] == pytest.approx(1.0, abs=0.05)
    f = [ve.step(_p(z_in - 0.0001), (0, 0, 0), Q_DOWN, est).f_env_N[2] for _ in range(2000)]
    assert _max_rel_step(np.array(f)) <= 1.0
    assert f[-1] == pytest.approx(6.0, rel=1e-6)  # converged to the slave's origin: K·0.6 mm


def test_model_is_kept_after_the_slave_leaves_until_the_master_leaves() -> None:
    ve = VirtualEnvironment()
    est = _kv(10000.0, 0.0)
    ve.step(_p(ORIGIN_Z), (0, 0, 0), Q_DOWN, est)  # contact starts at the surface
    for _ in range(50):
        ve.step(_p(ORIGIN_Z - 0.001), (0, 0, 0), Q_DOWN, est)
    assert ve.active_contact == (False, False, True)
    lost = VeModel.single_axis(2, 0, contact=False)
    ve.step(_p(ORIGIN_Z + 0.001), (0, 0, 0), Q_DOWN, lost)  # 1 mm out: within release
    assert ve.active_contact == (False, False, False)  # kept, but not confirmed by the slave
    out = ve.step(_p(ORIGIN_Z - 0.001), (0, 0, 0), Q_DOWN, lost)  # back in before the slave
    assert out.f_env_N[2] == pytest.approx(10.0, rel=1e-9)
    for _ in range(3):
        ve.step(_p(ORIGIN_Z + 0.005), (0, 0, 0), Q_DOWN, lost)  # 5 mm out: forgotten
    out = ve.step(_p(ORIGIN_Z - 0.001), (0, 0, 0), Q_DOWN, lost)
    assert out.f_env_N[2] == 0.0 and out.model[2] == 0


def test_streamed_noisy_updates_every_tick_stay_below_jnd() -> None:
    """SPRLS-like: a new estimate every tick, K jumping ±30 % around a drifting value."""
    rng = np.random.default_rng(11)
    ve = VirtualEnvironment()
    est = _kv(10000.0, 50.0)
    ve.step(_p(ORIGIN_Z), (0, 0, 0), Q_DOWN, est)
    f = []
    for k in range(2000):
        if k > 300:  # the master holds still at 2 mm from tick 200; stream from 300
            k_est = 10000.0 * (1 + 0.5 * k / 2000) * (1 + 0.3 * rng.uniform(-1, 1))
            est = _kv(k_est, 50.0 * rng.uniform(0.5, 1.5))
        z = max(ORIGIN_Z - 0.002, ORIGIN_Z - 1e-5 * k)
        f.append(ve.step(_p(z), (0, 0, 0), Q_DOWN, est).f_env_N[2])
    assert _max_rel_step(np.array(f[250:])) <= 1.0
    assert 10.0 < np.mean(f[-500:]) < 40.0


def test_steps_bounded_without_floor_when_config_is_unsafe_is_rejected() -> None:
    with pytest.raises(ConfigError, match="blend_fraction"):
        VirtualEnvConfig(blend_fraction=0.5)
    with pytest.raises(ConfigError, match="origin_policy"):
        from_dict(VirtualEnvConfig, {"origin_policy": "master"})
    cfg = from_dict(VirtualEnvConfig, {"origin_policy": "paper", "r_tool_m": [0, 0, 0.2]})
    assert cfg.r_tool_m == (0.0, 0.0, 0.2)


def test_fade_out_has_no_step_above_jnd_and_reaches_zero_then_blends_back() -> None:
    est = _kv(15000.0, 80.0)
    ve = VirtualEnvironment()
    ve.step(_p(ORIGIN_Z), (0, 0, 0), Q_DOWN, est)
    f = [ve.step(_p(ORIGIN_Z - 0.002), (0, 0, 0), Q_DOWN, est).f_env_N[2] for _ in range(100)]
    assert f[-1] == pytest.approx(30.0)
    ve.fade_out()
    assert ve.fading
    f += [ve.step(_p(ORIGIN_Z - 0.002), (0, 0, 0), Q_DOWN, est).f_env_N[2] for _ in range(600)]
    arr = np.array(f)
    assert _max_rel_step(arr) <= 1.0
    assert arr[-1] == 0.0 and ve.fade_gain == 0.0  # faded out within 0.6 s
    assert arr[150] < 30.0 * 0.5  # and not glacially (τ = 50 ms)
    # link back: a new estimate blends in from zero without a step
    est2 = _kv(15000.0, 80.0)
    g = [ve.step(_p(ORIGIN_Z - 0.002), (0, 0, 0), Q_DOWN, est2).f_env_N[2] for _ in range(400)]
    assert not ve.fading
    assert _max_rel_step(np.array([0.0, *g])) <= 1.0
    assert g[-1] == pytest.approx(30.0)


def test_release_when_master_leaves_object() -> None:
    est = _kv(20000.0, 200.0)
    ve = VirtualEnvironment()
    ve.step(_p(ORIGIN_Z), (0, 0, 0), Q_DOWN, est)
    # withdraw at 5 cm/s from 2 mm deep: force falls with K δx, damping off, never pulls
    zs = ORIGIN_Z - 0.002 + 0.05 * 0.001 * np.arange(100)
    f = np.array([ve.step(_p(z), (0, 0, 0.05), Q_DOWN, est).f_env_N[2] for z in zs])
    expected = 20000.0 * np.maximum(ORIGIN_Z - zs, 0.0)
    np.testing.assert_allclose(f, np.where(ORIGIN_Z - zs >= 0, expected, 0.0), atol=1e-9)
    assert f[-1] == 0.0 and np.all(f >= 0.0)


def test_garbage_parameters_never_give_nan() -> None:
    est = VeModel.single_axis(2, 2, hc=(float("nan"), 1.0, 1.0), origin_m=ORIGIN_Z)
    ve = VirtualEnvironment()
    out = ve.step(_p(ORIGIN_Z - 0.01), (0, 0, 0), Q_DOWN, est)
    assert np.all(np.isfinite(out.f_env_N)) and out.model == (0, 0, 0)
    est = VeModel.single_axis(2, 1, kv=(-5000.0, -10.0), origin_m=ORIGIN_Z)
    out = ve.step(_p(ORIGIN_Z - 0.01), (0, 0, -0.1), Q_DOWN, est)
    assert out.f_env_N[2] >= 0.0


def _estimate(contact: bool, confirmed: bool, seq: int) -> EnvironmentEstimate:
    """A KV wall (K = 5000 N/m) below z = 0.2 m, force on the tool +z."""
    b = np.array([False, False, contact])
    return EnvironmentEstimate(
        seq=seq, tick=seq, t_s=seq * 1e-3, model=np.array([0, 0, 1 if contact else 0], np.int8),
        theta_kv=np.array([[0.0, 0.0], [0.0, 0.0], [5000.0, 0.0]]), theta_hc=np.zeros((3, 3)),
        contact=b, origin_m=np.array([0.0, 0.0, 0.2]), direction=np.array([0, 0, 1], np.int8),
        confirmed=b & confirmed,
    )  # fmt: skip


def test_only_confirmed_contacts_are_rendered_and_a_retraction_fades_within_the_jnd() -> None:
    ve = VirtualEnvironment(VirtualEnvConfig(tentative_force_N=0.0))  # nothing before confirmed
    p, v, q = (0.45, 0.0, 0.198), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0)  # 2 mm inside
    for k in range(30):  # tentative: nothing rendered
        out = ve.step(p, v, q, _estimate(True, False, k))
        assert out.f_env_N == (0.0, 0.0, 0.0) and out.model == (0, 0, 0)
    assert ve.active_contact == (False, False, False)
    forces = []
    for k in range(30, 400):  # confirmed: rendered, blended in (onset shift)
        forces.append(ve.step(p, v, q, _estimate(True, True, k)).f_env_N[2])
    assert ve.active_contact == (False, False, True)
    assert forces[-1] == pytest.approx(10.0, rel=1e-6)  # K δx = 5000 · 2 mm
    jnd = [0.1 * abs(a) + 0.05 for a in forces[:-1]]
    assert all(abs(b - a) <= j for a, b, j in zip(forces, forces[1:], jnd, strict=False))
    faded = [forces[-1]]
    for k in range(400, 600):  # the slave withdraws its confirmation: fade out, ≤ JND
        faded.append(ve.step(p, v, q, _estimate(True, False, k)).f_env_N[2])
    steps = np.abs(np.diff(faded))
    assert np.all(steps <= 0.1 * np.abs(faded[:-1]) + 0.05 + 1e-12)
    assert faded[-1] == 0.0 and faded[1] > 0.0  # blended, not dropped
    assert ve.active_contact == (False, False, False)


def test_a_tentative_contact_is_capped_forgotten_when_it_ends_and_full_once_confirmed() -> None:
    """Default VE: a tentative contact brakes the master from detection, at most
    ``tentative_force_N``; if it ends unconfirmed its force is blended out and no model is
    kept; confirmed, the full stiffness acts from the capped force, no step above the JND."""
    cap = VirtualEnvConfig().tentative_force_N
    q, v = (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, -0.01)
    # 1) a transient: the master moves 10 mm/s into a tentative wall for 11 ms, then it ends
    ve = VirtualEnvironment(VirtualEnvConfig())
    forces = []
    for k in range(11):
        p = (0.45, 0.0, 0.1995 - 1e-5 * k)
        out = ve.step(p, v, q, _estimate(True, False, k))
        forces.append(out.f_env_N[2])
        assert out.model == (0, 0, 1)
    assert ve.active_contact == (False, False, False)  # the guard is not handed over
    assert max(forces) == pytest.approx(cap) and max(forces) <= 0.5  # sub-threshold
    for k in range(11, 60):  # the estimator dropped it: blended out, nothing kept
        forces.append(ve.step((0.45, 0.0, 0.1994), v, q, _estimate(False, False, k)).f_env_N[2])
    assert forces[-1] == 0.0 and ve.step((0.45, 0.0, 0.1994), v, q).model == (0, 0, 0)
    steps = np.abs(np.diff(forces[10:]))
    assert np.all(steps <= 0.1 * np.abs(forces[10:-1]) + 0.05 + 1e-12)
    # 2) a real contact: tentative for 12 ms, then confirmed; the master keeps pressing
    ve = VirtualEnvironment(VirtualEnvConfig())
    forces = []
    for k in range(80):
        p = (0.45, 0.0, 0.1995 - 1e-5 * k)
        out = ve.step(p, v, q, _estimate(True, k >= 12, k))
        forces.append(out.f_env_N[2])
    assert max(forces[:12]) <= cap + 1e-12 and forces[11] == pytest.approx(cap)
    # from confirmation on at least the full stiffness (+K·10 µm = 0.05 N per tick; the
    # onset shift shrinking within the JND adds to it), not a gain ramping up from the cap
    assert all(b - a >= 5000.0 * 1e-5 - 1e-9 for a, b in itertools.pairwise(forces[13:]))
    assert forces[-1] > 2.0 and ve.active_contact == (False, False, True)
    # what is not the master's own motion (K·10 µm per tick) stays within the JND
    jnd = [0.1 * abs(a) + 0.05 for a in forces[:-1]]
    moved = 5000.0 * 1e-5
    assert all(
        abs(b - a) - moved <= j + 1e-12 for a, b, j in zip(forces, forces[1:], jnd, strict=False)
    )


def test_an_onset_offset_is_taken_out_smoothly_in_the_reconcile_time() -> None:
    """eq. (V1), (V4): a master 20 mm inside a stiff surface when its first model
    arrives: the offset shrinks at a speed that changes by ≤ a·dt per tick, cruises at
    Δ₀/reconcile_s (within the rate bounds) and stops at Δ = 0; the master, held still
    here, ends rendering the model's force at its true penetration."""
    cfg = VirtualEnvConfig()
    ve = VirtualEnvironment(cfg)
    est = _kv(20000.0, 0.0)
    z = ORIGIN_Z - 0.02
    pens = []
    for _ in range(4000):
        out = ve.step(_p(z), (0, 0, 0), Q_DOWN, est)
        pens.append(out.penetration_m[2])
    pen = np.array(pens)  # δx = 20 mm − Δ: the offset's progress
    speed = np.diff(pen) / 1e-3
    cruise = min(
        max(0.02 / cfg.reconcile_s, cfg.min_shift_rate_m_per_s), cfg.max_shift_rate_m_per_s
    )
    assert speed.max() <= cruise + 1e-9
    # it speeds up by ≤ a·dt per tick (slowing down may be at once: the JND budget, the
    # braking curve's last ticks)
    assert np.max(np.diff(speed)) <= cfg.shift_accel_m_per_s2 * 1e-3 * 1.001 + 1e-9
    assert pen[-1] == pytest.approx(0.02, abs=1e-9)  # Δ = 0: the model's own penetration
    # done within the reconcile time plus the speed's ramps (≈ 2 · cruise / a)
    done = int(np.flatnonzero(pen >= 0.02 - 1e-9)[0])
    assert done * 1e-3 <= cfg.reconcile_s + 2 * cruise / cfg.shift_accel_m_per_s2 + 0.05


def test_a_one_second_round_trips_offset_cruises_at_offset_over_reconcile_time() -> None:
    """eq. (V4): the silicone cube's onset offset at 1000 ms round trip (26 mm) is taken
    out at Δ₀/reconcile_s (10.4 mm/s), not hurried by the minimum rate: a force-regulating
    hand pays w / k_f of extra force while the surface moves out, and the former 15 mm/s
    minimum made that the cube's contact force peak over steady 1.21 (issue 15: ≤ 1.2)."""
    cfg = VirtualEnvConfig()
    ve = VirtualEnvironment(cfg)
    est = _kv(20000.0, 0.0)
    z = ORIGIN_Z - 0.026
    pens = [ve.step(_p(z), (0, 0, 0), Q_DOWN, est).penetration_m[2] for _ in range(1500)]
    speed = np.diff(np.array(pens)) / 1e-3
    assert speed.max() == pytest.approx(0.026 / cfg.reconcile_s, rel=1e-3)


def test_a_master_moving_off_the_shifted_surface_takes_it_along() -> None:
    """eq. (V1), (V5): a master that moves 1 mm off the shifted surface (still inside the
    object) is not chased with a force: the surface follows it out to where it is
    (δx = 0, no force), then resumes from rest."""
    ve = VirtualEnvironment()
    est = _kv(20000.0, 0.0)
    for _ in range(300):  # 10 mm inside: the offset starts shrinking
        ve.step(_p(ORIGIN_Z - 0.01), (0, 0, 0), Q_DOWN, est)
    pen_in = ve.step(_p(ORIGIN_Z - 0.01), (0, 0, 0), Q_DOWN, est).penetration_m[2]
    z_out = ORIGIN_Z - 0.01 + pen_in + 0.001  # 1 mm above the shifted surface
    first = ve.step(_p(z_out), (0, 0, 0), Q_DOWN, est)
    assert first.penetration_m[2] == pytest.approx(-0.001, abs=5e-5)  # (one more tick of w)
    assert first.f_env_N[2] <= FLOOR_N + 1e-9  # the blend of the old force only
    nxt = ve.step(_p(z_out), (0, 0, 0), Q_DOWN, est)
    assert abs(nxt.penetration_m[2]) <= 1e-6  # the surface is at the master now
    # and moves on from rest: the k-th tick by at most k·a·dt²
    after = [ve.step(_p(z_out), (0, 0, 0), Q_DOWN, est).penetration_m[2] for _ in range(3)]
    a = VirtualEnvConfig().shift_accel_m_per_s2
    steps = np.diff([nxt.penetration_m[2], *after])
    assert np.all(steps <= (np.arange(3) + 1) * a * 1e-6 + 1e-12)


def test_a_refit_origin_does_not_drop_a_master_pressing_on_the_shifted_surface() -> None:
    """eq. (V3): during an onset offset the slave moves the origin 1 mm deeper while the
    master presses 0.2 mm into the shifted surface: the force it renders stays (no free
    fall), the offset takes the change."""
    ve = VirtualEnvironment()
    z = ORIGIN_Z - 0.005
    est = _kv(20000.0, 0.0)
    for _ in range(3):
        ve.step(_p(z), (0, 0, 0), Q_DOWN, est)
    z -= 0.0002  # the master presses in
    f0 = ve.step(_p(z), (0, 0, 0), Q_DOWN, est).f_env_N[2]
    assert f0 > 3.0
    est2 = _kv(20000.0, 0.0, origin=ORIGIN_Z - 0.001)
    f1 = ve.step(_p(z), (0, 0, 0), Q_DOWN, est2).f_env_N[2]
    assert abs(f1 - f0) <= JND * f0 + FLOOR_N
