"""Run-level figures from the two telemetry files (pure: arrays in, numbers out).

Definitions (also in scenarios/README.md):

- **Contact segment**: a maximal run of ticks where the slave's ground truth says the
  tool touches object j (``contact_object == j``), at least ``min_contact_s`` long.
  Its *axis* is the one carrying the largest mean |true force|.
- **NRMSE** (paper sec. V-B): ``sqrt(mean((f − f̂)²)) / (f_max − f_min)`` of the slave's
  measured force against the estimator's selected-model prediction along the axis,
  over the segment (after its impact window, if any). **NRMSE vs truth**: the same with
  the simulated true contact force (no sensor noise, no inertia) in place of the
  measured one.
- **Truth (series)**: what the kinematics can identify, since the tool mount ``k_r`` is in
  series and unmeasured: KV ``K k_r/(K + k_r)`` (exact); HC the power law fitted to
  ``δ = (f/K)^(1/n) + f/k_r`` over 5–100 % of the contact's peak true force
  (:func:`mmt.core.models.hc_series_equivalent`). ``estimate_error``: K in %, n absolute.
- **Convergence time vs truth** (``convergence_truth_s``): contact time after the object's
  first touch from which the selected model's parameters stay within tolerance of the
  *series truth*: KV K within 5 %; HC n within 0.03 (HC K trades off against n along the
  data's force range and is judged through the NRMSE vs truth instead). None without a
  truth (foam) or when the model chosen is not the material's law. The first touch
  (``t_first_touch_s``) is the segment's onset, or the first tick on the same object
  after the previous segment where touches shorter than a segment came first; their
  ticks in contact count, the free space between them does not (it teaches the
  estimator nothing). Not from the segment's onset alone: the estimator carries a KV
  estimate over a lift-off (``mmt.core.estimator`` R1), and at 100 ms round trip the
  plate's first touch (impact, hold, back-off: 0.26 s) is no segment; the segment starts
  at the re-touch with the estimate learned before it and read 0.00 s, a convergence it
  never saw (0.15-0.18 s of contact from the first touch, seeds 1-3).
  **Convergence vs end** (``convergence_s``, the
  old definition): from when K (and n for HC) stays within 5 % of its end-of-contact value
  (:func:`mmt.core.metrics`); it says the estimate stopped moving, not that it is right.
- **A-priori NRMSE** (``nrmse_prior_pct``, ``nrmse_prior_truth_pct``): the NRMSE of the
  prediction made *before* the sample updates θ,
  ``f̂_k|k−1 = d·f_{m_{k−1}}(θ_{k−1}; δ_k, δ̇_k)`` with the model ``m_{k−1}`` selected
  before the sample (0 where none was: at the detection tick the estimator had no model
  yet; taking tick k's model there put the KV prior θ₀ on a back-tracked δx, 46 N against
  1.5 N on the foam block)
  (δ̇ the backward difference of the penetration at a fixed origin and direction,
  ``d_k·(p_{k−1} − p_k)/dt`` of the logged tip position ``p_tip_m``, from which the
  estimator computes ``δx = d·(origin − p)``), against the measured and the true force.
  The paper-style NRMSE uses θ_k, already updated with the sample it predicts. (The
  difference of the logged penetration itself is no rate where the origin moves, i.e. at
  the detection tick, 0 → δx, and at each origin refit, up to 2 mm in one tick: with the
  damping term those ticks alone gave a-priori NRMSEs of 60–115 % on the foam block.)
- **Steady-state force error master vs slave**: over the operator's holds inside the
  contact, from ``settle`` (0.3 s plus the round trip) after both the hold's and the
  contact's start (without a script: from ``max(1 s, 40 %)`` into the contact until 0.3 s
  before it ends), the RMS of
  ``f_rendered,master(t) − f_measured,slave(t + d_m2s)`` divided by the mean |measured
  force|, in %. The shift by the master→slave delay compares the force the master
  rendered for a pose with the force the slave measured at that same pose. (In realtime
  the two processes' tick counts start a few ticks apart and a stall of either changes
  the lag for a while; there each slave row is paired with the master row of the command
  it tracked, ``master_rows``: :func:`mmt.scenarios.phantom.master_rows_tracked`.)
- **Impact**: a contact whose tip approaches at ``IMPACT_SPEED_M_PER_S`` (50 mm/s) or
  faster (the mean penetration rate over the 5 ticks before the onset, eq. M1) starts
  with a collision: its force peak ``≈ v·sqrt(k·m)`` is set by the approach speed and the
  arm and mount (k the series stiffness, m the moving mass), not by the estimate or the
  delay, and while the mount rings the kinematic tip is not the tool's, so no static law
  predicts it. Its first ``IMPACT_S`` are the *impact window*: reported as
  ``impact_peak_N`` (and inside the onset peak), left out of the NRMSEs and of the force
  peak below. Without it these figures depended on whether the master's bounce at that
  impact split the touch off: with zero delay it does, and a touch shorter than
  ``min_contact_s`` is no segment, so its peak counted nowhere; under delay the slave's
  guard keeps the touch, and the same impact dominated peak / steady and the NRMSE vs
  truth (README, "MMT under delay"). Slower contacts have no impact window.
- **Onset force peak**: the largest |measured force| in the first 0.5 s of contact.
  **Force peak** over the contact after the impact window, and **peak over steady**:
  that peak over the *steady force* ``steady_force_N``, the mean |measured force| over
  the last ``SETTLED_S`` (0.5 s) of the force error's steady window (an overshoot of
  the slave past what the operator settles on, e.g. while a model learned under delay
  is still too soft). The force the operator settles on is the window's end: it starts
  ``settle`` into the hold, where the hand may still be closing in on its force target
  (at 0 ms round trip on the steel plate, 7 of 10 N), and the mean over the whole window
  counted that approach as a lower steady force (peak / steady 1.19-1.22 for a force that
  never overshot, its peak the tremor ripple on the settled force), and an overshoot
  still decaying inside the window as a higher one (the cube at 1000 ms: 1.17 for 1.21).
- **Position error**: |p_master(t) − p_slave_tip(t + d_m2s)| over the whole run
  (the slave tracks the pose the master sent ``d_m2s`` earlier). **Settled**: the same
  over the settled hold rows only (``settle`` into each hold, as for the force error).
- **Stable**: no sustained oscillation of the force on any contact
  (:func:`mmt.core.stability.is_stable`), and no contact chatter, on each contact from
  ``settle`` after its onset and on each of the operator's holds from ``settle`` into
  it (and, for a hold that begins in free space and touches later, from ``settle``
  after that first touch: the measure is defined on steady stretches, and the onset's
  force step and the tool's impact rebound are a transient there as in a contact).
- **Position drift**: the position error above over the slave's settled holds only
  (from ``settle`` into each hold, as the force error): median and max (mm).
- **Perceived stiffness** (per contact): the least-squares slope ``−Δf/Δp`` of the force
  rendered at the master against the handle's position along the contact axis, over the
  operator's settled hold (the steady rows of the force error, on the master's clock:
  shifted back by ``d_m2s``; the hand's tremor and force regulation move the handle
  there), as a fraction of the *reference*: the same slope of the true contact force
  against the slave's kinematic tip over the slave's rows (the series stiffness of
  object and mount that a transparent system would render, measured on the same force
  range).
- **Channel energy** (every controller): the nodes log the power the controller and
  link (the "channel") deliver at each port, ``p_port_W``: master ``f_rendered · ẋ_m``
  (ẋ_m the handle velocity the force acted on), slave ``−f_measured(k−1) · Δp_cmd/dt``
  (into the commanded slave). A passivity observer over both, per tick,
  ``E_gen(k) = Σ_{j≤k} Σ_axes (P_m(j) + P_s(j)) dt``, is the energy the channel has
  generated so far (≤ 0: passive up to that tick); reported: its maximum over the run
  (``generated_max_J``, ≥ 0 by including k = 0), its final value, and each port's
  absorbed and delivered energy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mmt.core.configio import require_positive
from mmt.core.metrics import convergence_time_s, nrmse
from mmt.core.models import MODEL_HC, MODEL_KV, hc_force_N, hc_series_equivalent, kv_force_N
from mmt.core.stability import stability_report

FloatArray = NDArray[np.float64]

__all__ = [
    "Segment",
    "channel_energy",
    "evaluate_run",
    "object_contact_segments",
    "perceived_stiffness",
    "update_force_step",
]

MODEL_NAMES = {0: None, MODEL_KV: "kv", MODEL_HC: "hc"}


@dataclass(frozen=True)
class StabilityConfig:
    """Run-level stability thresholds (see :func:`mmt.core.stability.stability_report`).

    The band starts at 1 Hz because a delayed force-exchange loop oscillates slowly
    (period ≈ 2–4 round trips); the amplitude threshold sits above the force ripple the
    operator's 8–12 Hz tremor produces on a stiff object (≈ 1.5–2.5 N, the paper's
    "1–2 N"), so only a growing or limit-cycle oscillation counts.
    """

    band_low_hz: float = 1.0
    band_high_hz: float = 200.0
    window_s: float = 0.2
    amplitude_threshold_N: float = 4.0
    sustain_s: float = 0.5
    chatter_window_s: float = 0.5
    max_contact_transitions: int = 2
    settle_s: float = 0.3

    def __post_init__(self) -> None:
        require_positive("settle_s", self.settle_s)
        require_positive("band_low_hz", self.band_low_hz)
        require_positive("band_high_hz", self.band_high_hz)
        require_positive("window_s", self.window_s)
        require_positive("amplitude_threshold_N", self.amplitude_threshold_N)
        require_positive("sustain_s", self.sustain_s)
        require_positive("chatter_window_s", self.chatter_window_s)


@dataclass(frozen=True)
class Segment:
    """A contact of the slave's tool with one object: rows [start, stop)."""

    object_index: int
    start: int
    stop: int
    axis: int


def object_contact_segments(
    contact_object: NDArray[Any], f_true_N: FloatArray, dt_s: float, min_contact_s: float = 0.5
) -> list[Segment]:
    """Maximal runs of ``contact_object == j >= 0`` lasting at least ``min_contact_s``.

    Gaps shorter than 0.2 s (a bounce at onset or release) are bridged.
    """
    obj = np.asarray(contact_object, dtype=np.int64)
    n = len(obj)
    segments: list[Segment] = []
    gap_ticks = max(1, round(0.2 / dt_s))
    i = 0
    while i < n:
        if obj[i] < 0:
            i += 1
            continue
        j = int(obj[i])
        k = i
        last_in = i
        while k < n:
            if obj[k] == j:
                last_in = k
            elif obj[k] >= 0 or k - last_in > gap_ticks:
                break
            k += 1
        stop = last_in + 1
        if (stop - i) * dt_s >= min_contact_s:
            f = np.abs(f_true_N[i:stop])
            axis = int(np.argmax(f.mean(axis=0)))
            segments.append(Segment(j, i, stop, axis))
        i = max(stop, i + 1)
    return segments


def _longest_true_run(flags: NDArray[np.bool_]) -> tuple[int, int]:
    """[start, stop) of the longest run of True (0, 0 if none)."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], flags.astype(np.int8), [0]))))
    if edges.size == 0:
        return 0, 0
    starts, stops = edges[::2], edges[1::2]
    j = int(np.argmax(stops - starts))
    return int(starts[j]), int(stops[j])


MIN_STEADY_S = 0.2
"""Steady windows shorter than this give no force error, overshoot ratio or own stability."""
SETTLED_S = 0.5
"""The steady force of peak over steady: the mean |measured force| over the last this of
the steady window (all of it if shorter), the force the operator settled on (module doc).
The window's mean is not: at 0 ms round trip the window starts 0.3 s into the hold, while
the simulated hand's force regulation on the steel plate (τ ≈ 0.55 s through its
300 N/m, 60 N·s/m) is still at 7 of its 10 N, and the mean of that ramp (8.8 N) sat 0.7 N
below the 9.5 N the force settles at by the hold's end. 0.5 s spans 4-6 periods of the
8-12 Hz tremor, which the mean averages out."""

IMPACT_SPEED_M_PER_S = 0.05
"""A contact that starts at this approach speed or faster starts with an impact (module
doc): its first ``IMPACT_S`` are the impact, reported apart from the fidelity figures."""
IMPACT_S = 0.05
"""Length of the impact window (the collision and the tool mount's ringing after it)."""


def impact_rows(p_tip_m: FloatArray, f_true_N: FloatArray, seg: Segment, dt_s: float) -> int:
    """Rows of ``seg`` from its onset that are an impact (0 if none), and see module doc.

    The approach speed is the tip's mean penetration rate over the 5 ticks before the
    onset, ``−sign(f̄)·Δp/dt`` along the contact axis (eq. M1)."""
    a, s0 = seg.axis, seg.start
    if s0 < 6:
        return 0
    sign = 1.0 if float(np.mean(f_true_N[seg.start : seg.stop, a])) >= 0.0 else -1.0
    v = -sign * np.diff(np.asarray(p_tip_m[s0 - 6 : s0, a], dtype=np.float64)) / dt_s
    if float(np.mean(v)) < IMPACT_SPEED_M_PER_S:
        return 0
    return min(seg.stop - seg.start - 1, round(IMPACT_S / dt_s))


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _theta_to_params(model: int, theta_kv: FloatArray, theta_hc: FloatArray) -> dict[str, float]:
    if model == MODEL_HC:
        k = math.exp(float(np.clip(theta_hc[0], -50.0, 50.0)))
        return {"K": k, "B": float(theta_hc[1]) * k, "n": float(theta_hc[2])}
    return {"K": float(theta_kv[0]), "B": float(theta_kv[1]), "n": 1.0}


def _truth_series(truth: dict[str, Any], f_abs_N: FloatArray) -> dict[str, float] | None:
    """What the kinematics can identify: KV's exact series stiffness, or the HC law fitted
    to the material in series with the mount over this contact's force range."""
    law = truth.get("law")
    if law == "kv" and "K_series" in truth:
        return {"K": float(truth["K_series"]), "n": 1.0}
    if law == "hc" and f_abs_N.size:
        f_max = float(np.max(f_abs_N))
        if f_max <= 0.0:
            return None
        k, n = hc_series_equivalent(
            float(truth["K"]), float(truth["n"]), float(truth.get("mount_N_per_m", 0.0)),
            0.05 * f_max, f_max,
        )  # fmt: skip
        return {"K": k, "n": n}
    return None


def _estimate_error(
    est: dict[str, float], truth: dict[str, float] | None
) -> dict[str, float] | None:
    """K error (%) and n error (absolute) of the estimate against the series truth."""
    if truth is None or "K" not in est:
        return None
    out = {"K_pct": (est["K"] / truth["K"] - 1.0) * 100.0}
    if "n" in est:
        out["n_abs"] = est["n"] - truth["n"]
    return out


CONV_K_TOL = 0.05
"""Convergence vs truth: KV K within this fraction of the series truth."""
CONV_N_TOL = 0.03
"""Convergence vs truth: HC n within this (absolute) of the series truth."""


def _converged_after_s(t_s: FloatArray, ok: NDArray[np.bool_], onset_s: float) -> float:
    """Time after ``onset_s`` from which ``ok`` holds to the end (NaN if not at the end)."""
    if t_s.size == 0 or not bool(ok[-1]):
        return math.nan
    bad = np.flatnonzero(~ok)
    t_ok = float(t_s[bad[-1] + 1]) if bad.size else float(t_s[0])
    return max(0.0, t_ok - onset_s)


def _convergence_truth_s(
    t_s: FloatArray,
    model_code: int,
    law: str | None,
    k_traj: FloatArray,
    n_traj: FloatArray | None,
    truth: dict[str, float] | None,
    onset_s: float,
) -> float:
    """See module doc (convergence vs truth)."""
    if truth is None or MODEL_NAMES.get(model_code) != law:
        return math.nan
    if model_code == MODEL_KV:
        ok = np.abs(k_traj / truth["K"] - 1.0) <= CONV_K_TOL
    elif n_traj is not None:
        ok = np.abs(n_traj - truth["n"]) <= CONV_N_TOL
    else:
        return math.nan
    return _converged_after_s(t_s, ok & np.isfinite(k_traj), onset_s)


def _prior_prediction_N(
    slave: dict[str, NDArray[Any]], s0: int, s1: int, a: int, dt_s: float
) -> FloatArray:
    """``f̂_k|k−1`` over rows [s0 + 1, s1) (module doc: a-priori NRMSE)."""
    pen = np.asarray(slave["est_pen_m"][s0 + 1 : s1, a], dtype=np.float64)
    d = np.asarray(slave["est_direction"][s0 + 1 : s1, a], dtype=np.float64)
    p_m = np.asarray(slave["p_tip_m"][s0:s1, a], dtype=np.float64)
    rate = d * -np.diff(p_m) / dt_s  # δ̇ at a fixed origin: d·(p_{k−1} − p_k)/dt
    model = np.asarray(slave["est_model"][s0 : s1 - 1, a])  # m_{k−1}: the model before the sample
    kv = np.asarray(slave["est_theta_kv"][s0 : s1 - 1, a], dtype=np.float64)
    hc = np.asarray(slave["est_theta_hc"][s0 : s1 - 1, a], dtype=np.float64)
    k_hc = np.exp(np.clip(hc[:, 0], -50.0, 50.0))
    f_kv = kv_force_N(pen, rate, kv[:, 0], kv[:, 1])
    f_hc = hc_force_N(pen, rate, k_hc, hc[:, 1] * k_hc, hc[:, 2])
    f = np.where(model == MODEL_HC, f_hc, np.where(model == MODEL_KV, f_kv, 0.0))
    return np.asarray(d * f, dtype=np.float64)


def update_force_step(master: dict[str, NDArray[Any]], f_min_N: float = 2.0) -> float | None:
    """The largest force step at the master caused by a newly arrived estimate, as a
    fraction of the rendered force: at each tick k where a newer estimate arrived (its age
    did not grow), ``|(f_{k+1} − f_k) − (f_k − f_{k−1})| / |f_k|`` (the change beyond the
    trend of the handle's motion), over ticks rendering more than ``f_min_N`` (below it
    Weber's law does not hold). Compared with the JND: a perceptual-deadband update must
    not be felt as a step. None without such ticks."""
    age = np.asarray(master["est_age_s"], dtype=np.float64)
    f_ve = np.asarray(master["f_ve_N"], dtype=np.float64)
    n = len(age)
    if n < 4:
        return None
    k = np.flatnonzero(np.diff(age) <= 0.0) + 1
    k = k[(k >= 2) & (k < n - 1)]
    jump = np.linalg.norm((f_ve[k + 1] - f_ve[k]) - (f_ve[k] - f_ve[k - 1]), axis=1)
    f = np.linalg.norm(f_ve[k], axis=1)
    sel = f > f_min_N
    return float(np.max(jump[sel] / f[sel])) if np.any(sel) else None


def _shift(rows: int, n: int) -> NDArray[np.int64]:
    return np.clip(np.arange(n) + rows, 0, n - 1)


def evaluate_run(
    slave: dict[str, NDArray[Any]],
    master: dict[str, NDArray[Any]],
    *,
    dt_s: float,
    delay_m2s_s: float,
    objects: list[dict[str, Any]],
    delay_s2m_s: float = 0.0,
    stability: StabilityConfig | None = None,
    hold_mask: NDArray[np.bool_] | None = None,
    master_rows: NDArray[np.int64] | None = None,
) -> dict[str, Any]:
    """Figures of one run (see module doc). ``objects[j]`` describes object j: at least
    ``name`` and ``truth`` (dict with K, B, n and, where a compliant tool is used, the
    series stiffness ``K_series`` that the estimator can identify).

    ``hold_mask`` (N,): ticks where the operator holds a constant force (the script's
    ``hold`` segments, on the master's clock). The steady state is evaluated there; without
    it, the middle of each contact is used.

    ``master_rows`` (N,), realtime: for each slave row the master row whose command it
    tracks (:func:`mmt.scenarios.phantom.master_rows_tracked`, −1 if none); the steady-state
    force error then pairs each slave row with that master row (module doc). None: the
    fixed shift by d_m2s (lockstep, where both tick counts advance together)."""
    stab_cfg = stability or StabilityConfig()
    n = min(len(slave["t_s"]), len(master["t_s"]))
    f_meas = np.asarray(slave["f_meas_N"][:n], dtype=np.float64)
    f_true = np.asarray(slave["f_true_N"][:n], dtype=np.float64)
    f_pred = np.asarray(slave["est_f_pred_N"][:n], dtype=np.float64)
    f_ve = np.asarray(master["f_ve_N"][:n], dtype=np.float64)
    d_ticks = round(delay_m2s_s / dt_s)
    later = _shift(d_ticks, n)
    # steady state begins a round trip after the hold starts (before that the master
    # cannot know what the slave felt) plus settle_s
    settle = round((stab_cfg.settle_s + delay_m2s_s + delay_s2m_s) / dt_s)
    min_rows = round(MIN_STEADY_S / dt_s)  # shortest steady window that yields a figure
    # the slave holds d_m2s after the master does
    hold_s = np.zeros(n, dtype=bool)
    if hold_mask is not None:
        hm = np.asarray(hold_mask[:n], dtype=bool)
        hold_s[d_ticks:] = hm[: n - d_ticks] if d_ticks < n else False
    in_contact = np.asarray(slave["contact_object"][:n]) >= 0
    # the slave's hold rows at least `settle` after their hold began
    run_start = np.maximum.accumulate(
        np.where(hold_s & ~np.r_[False, hold_s[:-1]], np.arange(n), 0)
    )
    hold_settled = hold_s & (np.arange(n) - run_start >= settle)

    def stab_of(rows: NDArray[np.int64], axis: int) -> Any:
        return stability_report(
            f_meas[rows, axis],
            dt_s,
            in_contact[rows],
            band_hz=(stab_cfg.band_low_hz, stab_cfg.band_high_hz),
            window_s=stab_cfg.window_s,
            amplitude_threshold_N=stab_cfg.amplitude_threshold_N,
            sustain_s=stab_cfg.sustain_s,
            chatter_window_s=stab_cfg.chatter_window_s,
            max_contact_transitions=stab_cfg.max_contact_transitions,
        )

    contacts: list[dict[str, Any]] = []
    obj_col = np.asarray(slave["contact_object"][:n], dtype=np.int64)
    prev_stop = 0
    for seg in object_contact_segments(slave["contact_object"][:n], f_true, dt_s):
        a, s0, s1 = seg.axis, seg.start, seg.stop
        t = np.asarray(slave["t_s"][s0:s1], dtype=np.float64)
        # the estimator's own contact inside this segment: its longest run (a bounce at
        # release may start a short new one, which must not replace the result)
        _e0, e1 = _longest_true_run(np.asarray(slave["est_contact"][s0:s1, a], dtype=bool))
        last = s0 + max(e1 - 1, 0)
        model_code = int(slave["est_model"][last, a])
        # the object's first touch since the previous segment (module doc: convergence)
        touch = np.flatnonzero(obj_col[prev_stop:s0] == seg.object_index)
        c0 = prev_stop + int(touch[0]) if touch.size else s0
        prev_stop, pre = s1, s0 - c0
        th_kv = np.asarray(slave["est_theta_kv"][c0 : last + 1, a], dtype=np.float64)
        th_hc = np.asarray(slave["est_theta_hc"][c0 : last + 1, a], dtype=np.float64)
        est = _theta_to_params(model_code, th_kv[-1], th_hc[-1])
        if model_code == MODEL_HC:
            k_traj = np.exp(np.clip(th_hc[:, 0], -50.0, 50.0))
            trajs = [k_traj, th_hc[:, 2]]
        else:
            trajs = [th_kv[:, 0]]
        seg_trajs = np.stack(trajs, axis=1)[pre:]
        conv = convergence_time_s(t[: last + 1 - s0], seg_trajs, float(t[0]), 0.05)
        info = objects[seg.object_index] if seg.object_index < len(objects) else {}
        truth_series = _truth_series(info.get("truth", {}), np.abs(f_true[s0:s1, a]))
        # the clock of convergence vs truth: the segment's rows, and before them only the
        # rows that touch the object (free space teaches the estimator nothing)
        live = np.ones(last + 1 - c0, dtype=bool)
        live[:pre] = obj_col[c0:s0] == seg.object_index
        clock = (np.cumsum(live) - 1) * dt_s
        conv_truth = _convergence_truth_s(
            clock, model_code, info.get("truth", {}).get("law"), trajs[0],
            trajs[1] if len(trajs) > 1 else None, truth_series, 0.0,
        )  # fmt: skip
        # the fidelity figures start after an impact (module doc); s_f = s0 without one
        n_imp = impact_rows(np.asarray(slave["p_tip_m"][:n]), f_true, seg, dt_s)
        s_f = s0 + n_imp
        if s1 - s_f > 2:
            f_prior = _prior_prediction_N(slave, s_f, s1, a, dt_s)
            err_prior = nrmse(f_meas[s_f + 1 : s1, a], f_prior) * 100.0
            err_prior_truth = nrmse(f_true[s_f + 1 : s1, a], f_prior) * 100.0
        else:
            err_prior = err_prior_truth = math.nan
        fm = f_meas[s_f:s1, a]
        err_nrmse = nrmse(fm, f_pred[s_f:s1, a]) * 100.0
        err_truth = nrmse(f_true[s_f:s1, a], f_pred[s_f:s1, a]) * 100.0
        # steady window: the slave-side hold inside this contact, after settling;
        # master force vs the slave force d_m2s later (same pose)
        rows = np.arange(s0 + settle, s1)
        if hold_mask is not None:  # and `settle` into the hold too (as for the holds below)
            rows = rows[hold_settled[rows]]
        else:
            dur = s1 - s0
            rows = np.arange(s0 + max(round(1.0 / dt_s), int(0.4 * dur)), s1 - round(0.3 / dt_s))
        rows = rows[rows + d_ticks < n]
        if master_rows is None:
            rows_m = rows - d_ticks  # the master's rows whose poses the slave holds at `rows`
            rows_s = rows_m[rows_m >= 0] + d_ticks
            rows_m = rows_m[rows_m >= 0]
        else:  # realtime: the master row of the command each slave row tracks
            rows_m = np.asarray(master_rows[:n][rows], dtype=np.int64)
            keep = (rows_m >= 0) & (rows_m < n)
            rows_s, rows_m = rows[keep], rows_m[keep]
        if rows_m.size >= min_rows:
            fs = f_meas[rows_s, a]
            diff = f_ve[rows_m, a] - fs
            ss_err = float(np.sqrt(np.mean(diff**2)) / max(np.mean(np.abs(fs)), 1e-9) * 100.0)
        else:
            ss_err = float("nan")
        onset_rows = slice(s0, min(s1, s0 + round(0.5 / dt_s)))
        onset_peak = float(np.max(np.abs(f_meas[onset_rows, a])))
        peak = float(np.max(np.abs(f_meas[s_f:s1, a])))
        impact_peak = float(np.max(np.abs(f_meas[s0:s_f, a]))) if n_imp else None
        steady = rows.size >= min_rows
        settled_rows = rows[-round(SETTLED_S / dt_s) :]  # the window's last SETTLED_S
        steady_force = float(np.mean(np.abs(f_meas[settled_rows, a]))) if steady else math.nan
        stab_rows = rows if steady else np.arange(s0, s1)
        stab = stab_of(stab_rows, a)
        contacts.append(
            {
                "object": info.get("name", f"object{seg.object_index}"),
                "axis": "xyz"[a],
                "model": MODEL_NAMES.get(model_code),
                "stable": bool(stab.stable),
                "truth": info.get("truth", {}),
                "truth_series": truth_series,
                "estimate": est,
                "estimate_error": _estimate_error(est, truth_series),
                "nrmse_pct": _finite_or_none(err_nrmse),
                "nrmse_truth_pct": _finite_or_none(err_truth),
                "nrmse_prior_pct": _finite_or_none(err_prior),
                "nrmse_prior_truth_pct": _finite_or_none(err_prior_truth),
                "convergence_s": _finite_or_none(conv),
                "convergence_truth_s": _finite_or_none(conv_truth),
                "force_error_ss_pct": _finite_or_none(ss_err),
                "onset_force_peak_N": onset_peak,
                "impact_peak_N": impact_peak,
                "impact_s": n_imp * dt_s,
                "force_peak_N": peak,
                "steady_force_N": _finite_or_none(steady_force),
                "peak_over_steady": _finite_or_none(peak / steady_force)
                if steady_force > 0
                else None,
                "t_onset_s": float(t[0]),
                "t_first_touch_s": float(slave["t_s"][c0]),
                "t_end_s": float(t[-1]),
                "oscillation_N": float(stab.max_amplitude_N),
                "chatter_transitions": int(stab.max_transitions_in_window),
            }
        )

    p_handle_m = np.asarray(master["p_handle_m"][:n], dtype=np.float64)
    p_s = np.asarray(slave["p_tip_m"][:n], dtype=np.float64)
    valid = np.arange(n) + d_ticks < n
    pos_err_mm = np.linalg.norm(p_handle_m[valid] - p_s[later[valid]], axis=1) * 1e3
    settled_rows = np.flatnonzero(hold_settled[later] & valid)  # master rows, slave settled
    pos_settled_mm = (
        np.linalg.norm(p_handle_m[settled_rows] - p_s[later[settled_rows]], axis=1) * 1e3
    )
    # every hold of the operator, touching or not: a bouncing contact that never
    # settles into a contact segment is caught here
    holds: list[dict[str, Any]] = []
    if hold_mask is not None:
        edges = np.flatnonzero(np.diff(np.concatenate(([0], hold_s.astype(np.int8), [0]))))
        for h0, h1 in zip(edges[::2], edges[1::2], strict=True):
            rows = np.arange(h0 + settle, h1)
            # a hold that begins in free space and reaches the object later (a slow,
            # heavily damped approach) starts its steady window `settle` after that
            # first touch, as a contact segment does (rows from `settle` after its
            # onset): the onset force step and the tool's impact rebound (one tick off
            # the surface, in-out-in: three transitions) are a transient, not a
            # bouncing hold; a hold that keeps bouncing is still caught after it
            touch = np.flatnonzero(in_contact[h0:h1])
            if touch.size and touch[0] > 0:
                rows = rows[rows >= h0 + touch[0] + settle]
            if rows.size < min_rows:
                continue
            axis = int(np.argmax(np.abs(f_meas[rows]).mean(axis=0)))
            st = stab_of(rows, axis)
            touched = np.asarray(slave["contact_object"][h0:h1], dtype=np.int64)
            touched = touched[touched >= 0]
            obj_name = None
            if touched.size:
                j = int(np.bincount(touched).argmax())
                obj_name = objects[j]["name"] if j < len(objects) else f"object{j}"
            holds.append(
                {
                    "object": obj_name,
                    "t_start_s": float(h0 * dt_s),
                    "t_end_s": float(h1 * dt_s),
                    "stable": bool(st.stable),
                    "oscillation_N": float(st.max_amplitude_N),
                    "chatter_transitions": int(st.max_transitions_in_window),
                    "in_contact_fraction": float(in_contact[rows].mean()),
                }
            )
    # drift: the same error over the slave's settled hold rows only
    drift_rows = np.flatnonzero(hold_settled & (np.arange(n) >= d_ticks))
    drift_mm = np.linalg.norm(p_handle_m[drift_rows - d_ticks] - p_s[drift_rows], axis=1) * 1e3
    steady_rows = hold_settled if hold_mask is not None else None
    segments = object_contact_segments(slave["contact_object"][:n], f_true, dt_s)
    for c, seg in zip(contacts, segments, strict=True):
        c.update(perceived_stiffness(f_ve, p_handle_m, f_true, p_s, seg, d_ticks, steady_rows))
    stable = all(c["stable"] for c in contacts) and all(h["stable"] for h in holds)
    energy = channel_energy(slave, master, n, dt_s)
    fe = [c["force_error_ss_pct"] for c in contacts if c["force_error_ss_pct"] is not None]
    ps = [c["perceived_stiffness_frac"] for c in contacts if c["perceived_stiffness_frac"]]
    drift = {
        "median": float(np.median(drift_mm)) if drift_mm.size else None,
        "max": float(np.max(drift_mm)) if drift_mm.size else None,
    }
    return {
        "stable": stable,
        "holds": holds,
        "contacts": contacts,
        "position_error_mm": {
            "median": float(np.median(pos_err_mm)) if pos_err_mm.size else None,
            "max": float(np.max(pos_err_mm)) if pos_err_mm.size else None,
        },
        "position_error_settled_mm": {
            "median": float(np.median(pos_settled_mm)) if pos_settled_mm.size else None,
            "max": float(np.max(pos_settled_mm)) if pos_settled_mm.size else None,
        },
        "position_drift_mm": drift,
        "channel_energy": energy,
        # the figures every controller is compared by (the sweep collects these)
        "metrics": {
            "stable": stable,
            "force_error_ss_pct": max(fe) if fe else None,
            "drift_median_mm": drift["median"],
            "drift_max_mm": drift["max"],
            "perceived_stiffness_frac": min(ps) if ps else None,
            "channel_energy_generated_J": energy["generated_max_J"] if energy else None,
        },
    }


def _slope_N_per_m(f_N: FloatArray, p_m: FloatArray) -> float:
    """Least-squares ``−df/dp`` (a stiffness: force rises as the tool goes in, along −p
    for a contact from above; the sign of the contact direction is applied by the caller)."""
    if f_N.size < 3:
        return math.nan
    dp = p_m - p_m.mean()
    var = float(np.dot(dp, dp))
    if var <= 0.0:
        return math.nan
    return -float(np.dot(dp, f_N - f_N.mean())) / var


def perceived_stiffness(
    f_ve_N: FloatArray,
    p_handle_m: FloatArray,
    f_true_N: FloatArray,
    p_tip_m: FloatArray,
    seg: Segment,
    d_ticks: int,
    steady: NDArray[np.bool_] | None,
) -> dict[str, float | None]:
    """Perceived stiffness of one contact (module doc): master slope, reference, ratio.

    ``steady`` (N,): the slave's settled hold rows; None (no operator script): the middle
    of the contact as for the force error."""
    a, s0, s1 = seg.axis, seg.start, seg.stop
    if steady is not None:
        rows = s0 + np.flatnonzero(steady[s0:s1])
    else:
        dur = s1 - s0
        rows = np.arange(s0 + int(0.4 * dur), s1 - int(0.1 * dur))
    rows = rows[rows >= d_ticks]
    out: dict[str, float | None] = {
        "perceived_stiffness_N_per_m": None,
        "reference_stiffness_N_per_m": None,
        "perceived_stiffness_frac": None,
    }
    if rows.size < 3:
        return out
    ft = f_true_N[rows, a]
    sign = 1.0 if float(np.mean(ft)) >= 0.0 else -1.0  # force on the tool along +axis
    k_ref = _slope_N_per_m(sign * ft, sign * p_tip_m[rows, a])
    rm = rows - d_ticks  # the master's rows whose poses the slave holds at `rows`
    k_m = _slope_N_per_m(sign * f_ve_N[rm, a], sign * p_handle_m[rm, a])
    out["perceived_stiffness_N_per_m"] = _finite_or_none(k_m)
    out["reference_stiffness_N_per_m"] = _finite_or_none(k_ref)
    if math.isfinite(k_m) and math.isfinite(k_ref) and k_ref > 0:
        out["perceived_stiffness_frac"] = k_m / k_ref
    return out


def channel_energy(
    slave: dict[str, NDArray[Any]], master: dict[str, NDArray[Any]], n: int, dt_s: float
) -> dict[str, Any] | None:
    """The passivity observer over the logged port powers (module doc); None for telemetry
    without ``p_port_W`` (runs recorded before it existed)."""
    if "p_port_W" not in slave or "p_port_W" not in master:
        return None
    pm = np.nan_to_num(np.asarray(master["p_port_W"][:n], dtype=np.float64))
    ps = np.nan_to_num(np.asarray(slave["p_port_W"][:n], dtype=np.float64))
    per_axis = np.cumsum(pm + ps, axis=0) * dt_s  # (n, 3)
    total = per_axis.sum(axis=1)
    return {
        "generated_max_J": float(max(0.0, float(np.max(total)))) if total.size else 0.0,
        "generated_final_J": float(total[-1]) if total.size else 0.0,
        "generated_max_per_axis_J": [float(max(0.0, x)) for x in per_axis.max(axis=0)],
        "master_absorbed_J": float(np.sum(np.clip(-pm, 0.0, None)) * dt_s),
        "master_delivered_J": float(np.sum(np.clip(pm, 0.0, None)) * dt_s),
        "slave_absorbed_J": float(np.sum(np.clip(-ps, 0.0, None)) * dt_s),
        "slave_delivered_J": float(np.sum(np.clip(ps, 0.0, None)) * dt_s),
    }
