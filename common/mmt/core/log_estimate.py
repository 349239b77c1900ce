"""Per-contact estimation of a logged run: online re-runs, batch reference, quality verdict.

For every contact found by :func:`mmt.core.log_segments.find_contacts` the online
:class:`~mmt.core.estimator.HybridEstimator` (the slave's, through its lean
:meth:`~mmt.core.estimator.HybridEstimator.update_many` path: same values, no per-tick
output objects) is re-run from a fresh state over that contact alone, on its axis alone
(axes are independent in the estimator, so this is what the slave computes on that axis;
it also makes a log's cost proportional to its contact time). The run starts
``preroll_s`` before the onset (filter settling, back-tracking buffer) but never before
the previous contact on the axis ended; its filters are primed
(:meth:`~mmt.core.estimator.HybridEstimator.prime_filters`) with the median of its first
10 ms.

**Presses split off a longer contact** (the force never fell below the off-threshold):
the slave's detector sees one contact, so the re-press is evaluated on the *parent's*
run, continued through the split (the estimator's state, origin and model choice carry
over, as on the robot; a different material shows as ``far_from_batch``). Only without
the parent's run start is a re-press run on its own, its origin seeded
(:meth:`~mmt.core.estimator.HybridEstimator.set_origin`) with the parent's onset position.

**Moving surface (scan).** The online models assume a fixed surface position. A long
contact (≥ 2 windows of ``scan_window_s``) whose tool travels laterally by more than
``scan_lateral_m``, or whose whole-contact fit is poor, is re-run with the origin
*tracked*: after ``track_after_s`` of contact (the estimator's own origin refits before
that are kept, later ones dropped), every ``track_every_s`` the current law is inverted
for the penetration of each sample of the last ``track_window_s`` (KV
``δx = (f − B δẋ⁺)/K``, HC ``δx = (f / (K(1 + λδẋ⁺)))^(1/n)``), the origins
``p + d·δx`` are fitted by a straight line (the surface moves smoothly; a window of two
tremor periods does not absorb the tremor) and its value at the window's end becomes the
origin (θ and P kept). The batch reference is fitted in windows of ``scan_window_s``, each
with its own surface position. If the windowed reference fits clearly better than one
over the whole contact (NRMSE < half), the tracked run is reported, flagged
``moving_surface`` (warning: where the depth hardly varies, origin and law are not
separable, so the parameters describe the local force response, not material constants);
otherwise the fixed-origin run is reported as usual.

**Metrics.** NRMSE (paper) of the selected model's a-posteriori prediction (the
estimator's ``f_pred_N``: θ after this sample's update) and of the a-priori prediction
(θ of the previous sample at this sample's penetration: the error a model-mediated
master would actually see), both against the measured force in the direction of
penetration; convergence time as :func:`mmt.core.metrics.convergence_time_s`.

**Quality flags** (each ``{code, severity, message}``; the verdict is the worst
severity: ``ok`` / ``warning`` / ``unusable``):

- ``at_bound`` — a reported parameter sits on the estimator's θ box (selected model:
  unusable; other model: warning);
- ``nrmse_high`` — online NRMSE above ``max_nrmse_pct`` (unusable);
- ``no_family_fits`` — neither family's *batch optimum* reaches ``max_nrmse_pct``: the
  material is outside both laws, parameters are withheld (unusable);
- ``too_short`` — shorter than ``min_contact_s`` (unusable);
- ``not_converged`` — parameters settled only in the last 10 % of the contact (warning);
- ``far_from_batch`` — online NRMSE > ``batch_ratio`` × batch optimum + ``batch_points``
  (warning);
- ``diverged`` — an online NRMSE above ``max_report_nrmse_pct`` or undefined: the figure
  is reported as null, never as a number (unusable);
- ``moving_surface`` (warning), ``split`` (info) — how the contact was processed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mmt.core.batch_fit import BatchFit, fit_hc, fit_kv
from mmt.core.estimator import EstimatorConfig, EstimatorTrace, HybridEstimator
from mmt.core.log_segments import ContactSpan
from mmt.core.metrics import contact_segments, convergence_time_s, nrmse_pct
from mmt.core.models import MODEL_HC, MODEL_KV

__all__ = [
    "ContactResult",
    "LogEstimateConfig",
    "estimate_contact",
    "run_start",
    "summarise_contacts",
]

F = NDArray[np.float64]
AXES = ("x", "y", "z")


@dataclass(frozen=True)
class LogEstimateConfig:
    """Settings of the offline per-contact pipeline (the estimator's are in ``estimator``)."""

    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    preroll_s: float = 0.3
    max_nrmse_pct: float = 10.0
    min_contact_s: float = 0.1
    scan_window_s: float = 0.5
    scan_lateral_m: float = 0.005
    batch_ratio: float = 1.5
    batch_points: float = 1.0
    track_after_s: float = 0.4
    """Moving surface: origin tracking starts at this contact age (the estimator's own
    origin refits before it are kept, later ones are left out)."""
    track_every_s: float = 0.02
    track_window_s: float = 0.2
    """Tracking: every ``track_every_s`` the origin is re-fitted over the last
    ``track_window_s`` (about two tremor periods, so the tremor is not absorbed)."""
    max_report_nrmse_pct: float = 1000.0
    """An online NRMSE above this is a diverged prediction: reported as null, flagged."""


@dataclass
class _Run:
    """Per-tick outputs of one online run (1 axis), indices relative to ``lo``."""

    lo: int
    contact: NDArray[np.bool_]
    model: NDArray[np.int8]
    direction: NDArray[np.int8]
    theta_kv: F
    theta_hc: F
    f_pred: F
    pen: F
    rate: F
    origin: F


@dataclass(frozen=True)
class _Tracking:
    """Origin tracking of a moving surface during a sustained contact (see module doc)."""

    after_s: float
    every_s: float
    window_s: float


def _track_origin(
    p: F, f: F, rate: F, d: int, model: int, th_kv: F, th_hc: F, min_force_N: float
) -> float | None:
    """Origin that the current law puts under the last samples, extrapolated one step.

    Per sample the law is inverted for the penetration (KV: δx = (f − B δẋ⁺)/K; HC:
    δx = (f / (K (1 + λ δẋ⁺)))^(1/n), eq. (1)/(2)), giving the origin ``p + d·δx``; a
    straight line through these over the window (the surface moves smoothly) is
    evaluated at the window's end, so the origin carries no lag of half a window.
    """
    df = d * f
    rp = np.maximum(rate, 0.0)
    use = df > min_force_N
    if int(use.sum()) < 5:
        return None
    if model == MODEL_HC:
        k = math.exp(float(th_hc[0]))
        n = float(th_hc[2])
        base = df[use] / (k * (1.0 + float(th_hc[1]) * rp[use]))
        pen = base ** (1.0 / n)
    else:
        k_kv = float(th_kv[0])
        if not k_kv > 0.0:
            return None
        pen = (df[use] - float(th_kv[1]) * rp[use]) / k_kv
    o = p[use] + d * pen
    tt = np.flatnonzero(use).astype(np.float64)
    if not np.isfinite(o).all():
        return None
    slope, icpt = np.polyfit(tt, o, 1)
    return float(icpt + slope * (p.size - 1))


def _concat(traces: list[EstimatorTrace]) -> EstimatorTrace:
    return EstimatorTrace(*(np.concatenate(cols, axis=0) for cols in zip(*traces, strict=True)))


def _online_run(
    p: F,
    f: F,
    lo: int,
    hi: int,
    cfg: EstimatorConfig,
    dt_s: float,
    seed: float | None,
    track: _Tracking | None = None,
    d: int = 1,
) -> _Run:
    """One fresh online run over samples [lo, hi) of one axis (lean path, no per-tick
    output objects); ``seed`` replaces the origin after the first sample; ``track``
    follows a moving surface after the contact's early origin refits."""
    if track is not None:
        ages = tuple(a for a in cfg.origin_refit_ages_s if a < track.after_s)
        cfg = dataclasses.replace(cfg, origin_refit_ages_s=ages)
    est = HybridEstimator(cfg, n_axes=1, dt_s=dt_s)
    m = max(1, min(hi - lo, round(0.01 / dt_s)))
    est.prime_filters(0, float(np.median(p[lo : lo + m])), float(np.median(f[lo : lo + m])))
    P = p[lo:hi, None]
    Fv = f[lo:hi, None]
    traces: list[EstimatorTrace] = []
    k = 0
    if seed is not None and hi > lo:
        traces.append(est.update_many(P[:1], Fv[:1]))
        est.set_origin(0, seed)
        k = 1
    if track is None:
        traces.append(est.update_many(P[k:], Fv[k:]))
    else:
        step = max(1, round(track.every_s / dt_s))
        win = max(5, round(track.window_s / dt_s))
        after = round(track.after_s / dt_s)
        onset_k = -1
        rates: list[F] = []
        while k < P.shape[0]:
            tr = est.update_many(P[k : k + step], Fv[k : k + step])
            traces.append(tr)
            rates.append(tr.penetration_rate_m_per_s[:, 0])
            c = tr.contact[:, 0]
            off = np.flatnonzero(~c)
            if not c[-1]:
                onset_k = -1
            elif off.size:
                onset_k = k + int(off[-1]) + 1
            elif onset_k < 0:
                onset_k = k
            k += c.size
            if onset_k < 0 or k - onset_k < after or k < win:
                continue
            rate = np.concatenate(rates[-(win // step + 2) :])[-win:]
            o = _track_origin(
                P[k - win : k, 0], Fv[k - win : k, 0], rate, d, int(tr.model[-1, 0]),
                tr.theta_kv[-1, 0], tr.theta_hc[-1, 0], cfg.hc_min_force_N,
            )  # fmt: skip
            if o is not None:
                est.set_origin(0, o, refit_models=False)
    t = _concat(traces)
    return _Run(
        lo=lo,
        contact=t.contact[:, 0],
        model=t.model[:, 0],
        direction=t.direction[:, 0],
        theta_kv=t.theta_kv[:, 0],
        theta_hc=t.theta_hc[:, 0],
        f_pred=t.f_pred_N[:, 0],
        pen=t.penetration_m[:, 0],
        rate=t.penetration_rate_m_per_s[:, 0],
        origin=t.origin_m[:, 0],
    )


def _a_priori(run: _Run, idx: NDArray[np.int64]) -> F:
    """Prediction at ticks ``idx`` with the previous tick's model and θ (signed, N)."""
    prev = np.maximum(idx - 1, 0)
    d = run.direction[idx].astype(np.float64)
    pen = run.pen[idx]
    rate_pos = np.maximum(run.rate[idx], 0.0)
    pen_pos = np.maximum(pen, 0.0)
    kv = run.theta_kv[prev]
    hc = run.theta_hc[prev]
    f_kv = kv[:, 0] * pen_pos + kv[:, 1] * rate_pos
    with np.errstate(over="ignore", invalid="ignore"):
        f_hc = pen_pos ** hc[:, 2] * np.exp(hc[:, 0]) * (1.0 + hc[:, 1] * rate_pos)
    m = run.model[prev]
    f_sel = np.where(m == MODEL_HC, f_hc, np.where(m == MODEL_KV, f_kv, 0.0))
    f_sel = np.where(pen >= 0.0, f_sel, 0.0)
    return np.asarray(np.nan_to_num(d * f_sel, nan=0.0, posinf=1e30, neginf=-1e30))


@dataclass
class ContactResult:
    """One contact's result (``as_dict`` is the JSON / CSV row)."""

    index: int
    span: ContactSpan
    onset_s: float
    end_s: float
    model: str | None
    kv: dict[str, float] | None
    hc: dict[str, float] | None
    nrmse_pct: float
    nrmse_a_priori_pct: float
    convergence_s: float
    batch: dict[str, Any]
    flags: list[dict[str, str]]
    verdict: str
    moving_surface: dict[str, Any] | None = None
    # per-sample traces for plots (absolute sample indices, signed measured/predicted force)
    idx: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    f_meas_N: F = field(default_factory=lambda: np.zeros(0))
    f_pred_N: F = field(default_factory=lambda: np.zeros(0))
    f_batch_N: F = field(default_factory=lambda: np.zeros(0))

    def as_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "axis": AXES[self.span.axis],
            "direction": self.span.direction,
            "onset_s": self.onset_s,
            "end_s": self.end_s,
            "duration_s": self.end_s - self.onset_s,
            "split_from_previous": self.span.split_from_previous,
            "model": self.model,
            "kv": self.kv,
            "hc": self.hc,
            "nrmse_pct": _fin(self.nrmse_pct),
            "nrmse_a_priori_pct": _fin(self.nrmse_a_priori_pct),
            "convergence_s": _fin(self.convergence_s),
            "batch": self.batch,
            "moving_surface": self.moving_surface,
            "flags": self.flags,
            "verdict": self.verdict,
        }


def _fin(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _batch_dict(kv: BatchFit | None, hc: BatchFit | None) -> dict[str, Any]:
    def one(b: BatchFit | None) -> dict[str, Any] | None:
        if b is None:
            return None
        out: dict[str, Any] = {"K": b.K, "B": b.B}
        if b.family == "hc":
            out["n"] = b.n
        out["surface_m"] = b.x0_m
        out["nrmse_pct"] = _fin(b.nrmse_pct)
        out["at_bound"] = list(b.at_bound)
        return out

    cands = [b for b in (kv, hc) if b is not None and math.isfinite(b.nrmse_pct)]
    best = min(cands, key=lambda b: b.nrmse_pct) if cands else None
    return {
        "kv": one(kv),
        "hc": one(hc),
        "best": best.family if best else None,
        "nrmse_pct": _fin(best.nrmse_pct) if best else None,
    }


def _at_bound(cfg: EstimatorConfig, model: str, th_kv: F, th_hc: F) -> list[str]:
    """Names of parameters of ``model`` on the estimator's θ box (B at 0 is legitimate)."""
    out: list[str] = []

    def on(v: float, lo: float, hi: float) -> bool:
        tol = 1e-6 * (hi - lo)
        return v <= lo + tol or v >= hi - tol

    if model == "kv":
        lo, hi = cfg.kv_stiffness_range_N_per_m
        if on(float(th_kv[0]), lo, hi):
            out.append("K")
        if float(th_kv[1]) >= cfg.kv_damping_range_Ns_per_m[1] * (1 - 1e-6):
            out.append("B")
    else:
        lo, hi = cfg.hc_log_stiffness_range
        if on(float(th_hc[0]), lo, hi):
            out.append("K")
        lo, hi = cfg.hc_exponent_range
        if on(float(th_hc[2]), lo, hi):
            out.append("n")
        if float(th_hc[1]) >= cfg.hc_damping_ratio_range_s[1] * (1 - 1e-6):
            out.append("B")
    return out


@dataclass
class _Segment:
    """Online + batch outcome over one stretch [a, b) of samples (a contact or a window)."""

    idx: NDArray[np.int64]
    f_meas: F
    f_pred: F
    f_prior: F
    t_conv_params: F
    model_code: int
    th_kv: F
    th_hc: F
    origin_m: float
    kv: BatchFit | None
    hc: BatchFit | None
    x_m: F
    rate_m_per_s: F
    origins: F


def _segment(
    t: F,
    p_i: F,
    f_i: F,
    a: int,
    b: int,
    lo: int,
    d: int,
    cfg: EstimatorConfig,
    dt_s: float,
    seed: float | None,
    track: _Tracking | None = None,
) -> _Segment | None:
    lo = min(lo, a)
    if b - a < 2:
        return None
    run = _online_run(p_i, f_i, lo, b, cfg, dt_s, seed, track, d)
    rel = np.arange(a - lo, b - lo)
    rel = rel[run.contact[rel]]
    if rel.size == 0:
        return None
    # last estimator contact inside [a, b): keep only ticks of the final onset
    segs = contact_segments(run.contact[a - lo : b - lo])
    s0, s1 = max(segs, key=lambda s: s[1] - s[0])
    rel = np.arange(a - lo + s0, a - lo + s1)
    idx = rel + lo
    last = int(rel[-1])
    code = int(run.model[last])
    dd = float(d)
    f_meas = dd * f_i[idx]
    f_pred = dd * run.f_pred[rel]
    f_prior = dd * _a_priori(run, rel)
    if code == MODEL_HC:
        params = np.stack((np.exp(run.theta_hc[rel, 0]), run.theta_hc[rel, 2]), axis=1)
    else:
        params = run.theta_kv[rel, 0][:, None]
    x = -dd * p_i[idx]
    rate = run.rate[rel]
    kv = fit_kv(x, rate, f_meas)
    hc = fit_hc(x, rate, f_meas, kv.x0_m if kv is not None else None)
    return _Segment(
        idx=idx,
        f_meas=f_meas,
        f_pred=f_pred,
        f_prior=f_prior,
        t_conv_params=params,
        model_code=code,
        th_kv=run.theta_kv[last].copy(),
        th_hc=run.theta_hc[last].copy(),
        origin_m=float(run.origin[last]),
        kv=kv,
        hc=hc,
        x_m=x,
        rate_m_per_s=rate,
        origins=run.origin[rel],
    )


def _best(seg: _Segment) -> BatchFit | None:
    cands = [b for b in (seg.kv, seg.hc) if b is not None and math.isfinite(b.nrmse_pct)]
    return min(cands, key=lambda b: b.nrmse_pct) if cands else None


def run_start(span: ContactSpan, prev_end: int, cfg: LogEstimateConfig, dt_s: float) -> int:
    """First sample of a contact's online run: ``preroll_s`` before the onset, not
    before the previous contact on the axis ended."""
    return max(prev_end, span.onset - round(cfg.preroll_s / dt_s), 0)


def estimate_contact(
    index: int,
    span: ContactSpan,
    t_s: F,
    p_m: F,
    f_N: F,
    dt_s: float,
    cfg: LogEstimateConfig,
    prev_end: int,
    parent_lo: int | None = None,
) -> ContactResult:
    """Online re-run, batch fits, moving-surface check and verdict of one contact.

    ``prev_end``: end of the previous contact on the axis (the run starts no earlier);
    ``parent_lo``: for a split-off press, where its parent's run started (see
    :func:`run_start`); without it the press is run on its own with a seeded origin.
    """
    ecfg = cfg.estimator
    i, d = span.axis, span.direction
    p_i = np.ascontiguousarray(p_m[:, i])
    f_i = np.ascontiguousarray(f_N[:, i])
    a, b = span.onset, span.end
    seed = None
    if span.split_from_previous and parent_lo is not None:
        lo = parent_lo  # continue the parent's run: what the slave computes (module doc)
    elif span.split_from_previous:
        lo, seed = span.start, span.origin_hint_m
    else:
        lo = run_start(span, prev_end, cfg, dt_s)
    seg = _segment(t_s, p_i, f_i, a, b, lo, d, ecfg, dt_s, seed)
    flags: list[dict[str, str]] = []
    onset_s = float(t_s[a])
    end_s = float(t_s[min(b, t_s.size - 1)])
    if span.split_from_previous:
        flags.append(
            _flag(
                "split",
                "info",
                "split from the previous press: the force stayed above the off-threshold "
                "but the tool retracted between the presses",
            )
        )
    if seg is None:
        flags.append(_flag("too_short", "unusable", "the online detector saw no contact here"))
        return ContactResult(
            index, span, onset_s, end_s, None, None, None, math.nan, math.nan, math.nan,
            _batch_dict(None, None), flags, "unusable",
        )  # fmt: skip
    moving: dict[str, Any] | None = None
    wins: list[_Window] = []
    dur = end_s - onset_s
    lateral = float(max(np.ptp(p_m[a:b, j]) for j in range(3) if j != i) if b > a + 1 else 0.0)
    best_whole = _best(seg)
    whole_nr = best_whole.nrmse_pct if best_whole else math.inf
    n_win = int(dur // cfg.scan_window_s)
    if n_win >= 2 and (lateral > cfg.scan_lateral_m or whole_nr > cfg.max_nrmse_pct):
        track = _Tracking(cfg.track_after_s, cfg.track_every_s, cfg.track_window_s)
        tracked = _segment(t_s, p_i, f_i, a, b, lo, d, ecfg, dt_s, seed, track)
        if tracked is not None:
            wins = _windowed(tracked, n_win)
            bt = _best(tracked)
            tracked_whole_nr = bt.nrmse_pct if bt else math.inf
            if wins:
                win_nr = nrmse_pct(
                    np.concatenate([w.f_meas for w in wins]),
                    np.concatenate([w.f_batch for w in wins]),
                )
                if win_nr < 0.5 * tracked_whole_nr:
                    seg = tracked
                    whole_nr = tracked_whole_nr
                    moving = {
                        "windows": len(wins),
                        "window_s": cfg.scan_window_s,
                        "lateral_travel_m": lateral,
                        "surface_travel_m": float(np.ptp(seg.origins)),
                        "whole_contact_batch_nrmse_pct": _fin(whole_nr),
                    }
                    flags.append(
                        _flag(
                            "moving_surface",
                            "warning",
                            f"the surface moved during the contact (tool travelled "
                            f"{lateral * 1e3:.1f} mm sideways, surface "
                            f"{moving['surface_travel_m'] * 1e3:.1f} mm): the online origin "
                            f"was tracked after {cfg.track_after_s:g} s of contact, the batch "
                            f"reference is fitted in {len(wins)} windows of "
                            f"{cfg.scan_window_s:g} s with their own surface positions. The "
                            "parameters describe the force around the operating point: "
                            "origin and law are not separable where the depth hardly "
                            "varies, so they are not material constants",
                        )
                    )
                else:
                    wins = []
    segs = [seg]
    f_meas = np.concatenate([s.f_meas for s in segs])
    f_pred = np.concatenate([s.f_pred for s in segs])
    f_prior = np.concatenate([s.f_prior for s in segs])
    idx = np.concatenate([s.idx for s in segs])
    nr = nrmse_pct(f_meas, f_pred)
    nr_prior = nrmse_pct(f_meas, f_prior)
    codes = [s.model_code for s in segs]
    code = max(set(codes), key=codes.count)
    model = "hc" if code == MODEL_HC else ("kv" if code == MODEL_KV else None)
    th_kv = np.median(np.stack([s.th_kv for s in segs]), axis=0)
    th_hc = np.median(np.stack([s.th_hc for s in segs]), axis=0)
    kv_d = {"K": float(th_kv[0]), "B": float(th_kv[1])}
    k_hc = math.exp(float(th_hc[0]))
    hc_d = {"K": k_hc, "B": float(th_hc[1]) * k_hc, "n": float(th_hc[2])}
    conv = convergence_time_s(t_s[seg.idx], seg.t_conv_params, float(t_s[seg.idx[0]]))
    # batch reference over the same samples
    if moving is None:
        batch = _batch_dict(seg.kv, seg.hc)
        f_batch = _best_pred(seg)
    else:
        f_batch = np.concatenate([w.f_batch for w in wins])
        f_wmeas = np.concatenate([w.f_meas for w in wins])
        kvs = [w.kv for w in wins if w.kv is not None]
        hcs = [w.hc for w in wins if w.hc is not None]
        # windows cover the online contact's samples (the last < 10 may be left over)
        f_batch = np.concatenate((f_batch, f_meas[f_batch.size :] * 0.0))[: f_meas.size]
        batch = {
            "kv": _median_fit(kvs, "kv"),
            "hc": _median_fit(hcs, "hc"),
            "best": "windowed",
            "nrmse_pct": _fin(nrmse_pct(f_wmeas, f_batch[: f_wmeas.size])),
        }
    batch_nr = batch["nrmse_pct"]
    # --- quality flags
    if model is not None:
        for fam, sev in ((model, "unusable"), ("hc" if model == "kv" else "kv", "warning")):
            names = _at_bound(ecfg, fam, th_kv, th_hc)
            if names:
                flags.append(
                    _flag(
                        "at_bound",
                        sev,
                        f"{fam.upper()} {', '.join(names)} on the estimator's bound"
                        + (" (selected model)" if fam == model else " (not selected)"),
                    )
                )
    fits_ok = [
        bb
        for bb in (batch.get("kv"), batch.get("hc"))
        if bb is not None
        and bb.get("nrmse_pct") is not None
        and bb["nrmse_pct"] <= cfg.max_nrmse_pct
    ]
    if not fits_ok and (batch_nr is None or batch_nr > cfg.max_nrmse_pct):
        flags.append(
            _flag(
                "no_family_fits",
                "unusable",
                f"neither KV nor HC fits this contact (best batch NRMSE "
                f"{_fmt(batch_nr)} % > {cfg.max_nrmse_pct:g} %): the material is outside both "
                "laws; no parameters reported",
            )
        )
        kv_d = hc_d = None  # type: ignore[assignment]
        model = None
    cap = cfg.max_report_nrmse_pct
    if not math.isfinite(nr) or nr > cap or not math.isfinite(nr_prior) or nr_prior > cap:
        flags.append(
            _flag(
                "diverged",
                "unusable",
                f"the online prediction diverged (NRMSE a-posteriori {_fmt(_fin(nr))} %, "
                f"a-priori {_fmt(_fin(nr_prior))} %, above {cap:g} % or undefined): "
                "not reported",
            )
        )
        nr = math.nan if not (math.isfinite(nr) and nr <= cap) else nr
        nr_prior = math.nan if not (math.isfinite(nr_prior) and nr_prior <= cap) else nr_prior
    if math.isfinite(nr) and nr > cfg.max_nrmse_pct:
        flags.append(
            _flag("nrmse_high", "unusable", f"online NRMSE {nr:.2f} % > {cfg.max_nrmse_pct:g} %")
        )
    if dur < cfg.min_contact_s or idx.size < 10:
        flags.append(
            _flag(
                "too_short",
                "unusable",
                f"contact of {dur:.3f} s ({idx.size} samples in contact) is too short to "
                f"converge (need >= {cfg.min_contact_s:g} s and 10 samples)",
            )
        )
    elif math.isfinite(conv) and conv >= 0.9 * dur:
        flags.append(
            _flag("not_converged", "warning", f"parameters settled only at the end ({conv:.3f} s)")
        )
    if batch_nr is not None and math.isfinite(nr):
        limit = cfg.batch_ratio * batch_nr + cfg.batch_points
        if nr > limit:
            flags.append(
                _flag(
                    "far_from_batch",
                    "warning",
                    f"online NRMSE {nr:.2f} % > {cfg.batch_ratio:g} × batch optimum "
                    f"{batch_nr:.2f} % + {cfg.batch_points:g}"
                    + (
                        " (a re-press continues the previous press's online estimate, as "
                        "on the robot: a different material there is adapted to slowly)"
                        if span.split_from_previous and parent_lo is not None
                        else ""
                    ),
                )
            )
    severities = {fl["severity"] for fl in flags}
    verdict = (
        "unusable" if "unusable" in severities else ("warning" if "warning" in severities else "ok")
    )
    return ContactResult(
        index=index,
        span=span,
        onset_s=float(t_s[idx[0]]) if moving is not None else onset_s,
        end_s=end_s,
        model=model,
        kv=kv_d,
        hc=hc_d,
        nrmse_pct=nr,
        nrmse_a_priori_pct=nr_prior,
        convergence_s=conv,
        batch=batch,
        flags=flags,
        verdict=verdict,
        moving_surface=moving,
        idx=idx,
        f_meas_N=f_meas,
        f_pred_N=f_pred,
        f_batch_N=f_batch,
    )


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def _flag(code: str, severity: str, message: str) -> dict[str, str]:
    return {"code": code, "severity": severity, "message": message}


def _best_pred(seg: _Segment) -> F:
    """The better batch family's prediction over the segment's samples (N, penetration
    direction); zeros where neither family could be fitted."""
    bb = _best(seg)
    if bb is None:
        return np.zeros_like(seg.f_meas)
    return bb.predict(seg.x_m, seg.rate_m_per_s)


def _median_fit(fits: list[BatchFit], fam: str) -> Any:
    if not fits:
        return None
    out: dict[str, Any] = {
        "K": float(np.median([b.K for b in fits])),
        "B": float(np.median([b.B for b in fits])),
    }
    if fam == "hc":
        out["n"] = float(np.median([b.n for b in fits]))
    out["nrmse_pct"] = float(np.median([b.nrmse_pct for b in fits]))
    out["at_bound"] = sorted({n for b in fits for n in b.at_bound})
    return out


@dataclass
class _Window:
    """Batch fits of one window of a moving-surface contact (its own surface position)."""

    f_meas: F
    f_batch: F
    kv: BatchFit | None
    hc: BatchFit | None
    best: BatchFit


def _windowed(seg: _Segment, n_win: int) -> list[_Window]:
    """Batch fits of ``seg`` in ``n_win`` consecutive windows, each with its own x₀
    (samples, coordinate and filtered rate of the online run over the contact)."""
    edges = np.linspace(0, seg.idx.size, n_win + 1).astype(int)
    out: list[_Window] = []
    for k in range(n_win):
        wa, wb = int(edges[k]), int(edges[k + 1])
        if wb - wa < 10:
            continue
        x, r, f = seg.x_m[wa:wb], seg.rate_m_per_s[wa:wb], seg.f_meas[wa:wb]
        kv = fit_kv(x, r, f)
        hcf = fit_hc(x, r, f, kv.x0_m if kv is not None else None)
        cands = [bb for bb in (kv, hcf) if bb is not None and math.isfinite(bb.nrmse_pct)]
        if not cands:
            return []  # a window neither family fits: not a moving surface of one law
        best = min(cands, key=lambda bb: bb.nrmse_pct)
        out.append(_Window(f, best.predict(x, r), kv, hcf, best))
    return out


def summarise_contacts(results: list[ContactResult]) -> dict[str, Any]:
    """Per-axis medians and spreads (IQR) over the usable contacts."""
    axes: dict[str, Any] = {}
    for i, name in enumerate(AXES):
        rs = [r for r in results if r.span.axis == i]
        usable = [r for r in rs if r.verdict != "unusable"]
        entry: dict[str, Any] = {
            "contacts": len(rs),
            "usable": len(usable),
            "verdicts": {v: sum(r.verdict == v for r in rs) for v in ("ok", "warning", "unusable")},
            "models": {m: sum(r.model == m for r in usable) for m in ("kv", "hc")},
        }

        def stat(vals: list[float]) -> dict[str, float] | None:
            v = np.array([x for x in vals if x is not None and math.isfinite(x)])
            if v.size == 0:
                return None
            q1, med, q3 = np.percentile(v, [25, 50, 75])
            return {"median": float(med), "iqr": float(q3 - q1), "min": float(v.min()),
                    "max": float(v.max()), "n": int(v.size)}  # fmt: skip

        entry["kv_K"] = stat([r.kv["K"] for r in usable if r.kv])
        entry["kv_B"] = stat([r.kv["B"] for r in usable if r.kv])
        entry["hc_K"] = stat([r.hc["K"] for r in usable if r.hc])
        entry["hc_n"] = stat([r.hc["n"] for r in usable if r.hc])
        entry["nrmse_pct"] = stat([r.nrmse_pct for r in usable])
        entry["batch_nrmse_pct"] = stat([r.batch["nrmse_pct"] for r in usable])
        axes[name] = entry
    return axes
