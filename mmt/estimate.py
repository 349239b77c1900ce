"""``mmt estimate LOG.csv [--out result.json] [--contacts-csv c.csv] [--plot DIR] ...``.

Identifies the contacted materials from a logged run, contact by contact. Pipeline
(log-specific processing lives in :mod:`mmt.runtime.log_csv`, :mod:`mmt.core.log_segments`,
:mod:`mmt.core.log_estimate`, :mod:`mmt.core.batch_fit`; the online estimator is the slave's,
unchanged):

1. read the columns (``--columns``, ``--time-unit``, ``--position-unit``,
   ``--force-unit``), resample irregular timestamps onto a uniform grid (reported);
2. estimate the force bias and noise floor from the free-space segments and derive the
   contact thresholds from them (``--force-on`` etc. override; ``--keep-bias``);
3. find the contacts per axis, splitting re-presses whose force never fell below the
   off-threshold;
4. per contact: a fresh online run of the hybrid estimator, the batch least-squares
   optimum of each family, moving-surface re-estimation, quality flags and a verdict;
5. report: ``contacts`` (one entry per contact), ``summary`` (per axis: median and IQR
   over the usable contacts), ``axes`` (per axis, the longest contact: the format of
   earlier versions), ``input`` (resampling, noise floor, thresholds).

LOG.csv: a header row, then one row per sample; time in s (strictly increasing),
tool-tip position in m, force the environment exerts on the tool in N (or the units
given). Bad input → one line on stderr naming the problem and the row, exit code 2.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mmt.core.errors import ConfigError, InputDataError, MmtError
from mmt.core.estimator import EstimatorConfig, HybridEstimator
from mmt.core.log_estimate import (
    ContactResult,
    LogEstimateConfig,
    estimate_contact,
    run_start,
    summarise_contacts,
)
from mmt.core.log_segments import (
    NoiseFloor,
    Thresholds,
    estimate_noise_floor,
    find_contacts,
    thresholds_from_noise,
)
from mmt.runtime.argparser import OneLineArgumentParser
from mmt.runtime.log_csv import LogColumns, Resampling, read_log_columns, resample_uniform

__all__ = ["EstimateRun", "estimate_file", "estimate_log", "read_log", "run_estimate"]

AXES = ("x", "y", "z")


def read_log(
    path: str | Path, columns: LogColumns | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Read LOG.csv and resample it to a constant rate → ``(t (N,), p (N,3), f (N,3))``."""
    t, p, f, lines = read_log_columns(path, columns)
    t, p, f, _ = resample_uniform(t, p, f, lines, where=str(path))
    return t, p, f


@dataclass
class EstimateRun:
    """Per-tick trajectories of one run over a whole log (for ``--params``)."""

    t_s: NDArray[np.float64]
    f_N: NDArray[np.float64]
    contact: NDArray[np.bool_]
    model: NDArray[np.int8]
    direction: NDArray[np.int8]
    onset_tick: NDArray[np.int64]
    theta_kv: NDArray[np.float64]
    theta_hc: NDArray[np.float64]
    f_pred_N: NDArray[np.float64]
    dt_s: float


def estimate_log(
    t_s: NDArray[np.float64],
    p_m: NDArray[np.float64],
    f_N: NDArray[np.float64],
    config: EstimatorConfig | None = None,
) -> EstimateRun:
    """Run the estimator over a whole log as the slave would (dt = median interval)."""
    n = t_s.size
    dt = float(np.median(np.diff(t_s))) if n > 1 else 0.001
    est = HybridEstimator(config or EstimatorConfig(), n_axes=3, dt_s=dt)
    contact = np.zeros((n, 3), dtype=bool)
    model = np.zeros((n, 3), dtype=np.int8)
    direction = np.zeros((n, 3), dtype=np.int8)
    onset = np.zeros((n, 3), dtype=np.int64)
    th_kv = np.zeros((n, 3, 2))
    th_hc = np.zeros((n, 3, 3))
    f_pred = np.zeros((n, 3))
    for k in range(n):
        out = est.update(p_m[k], f_N[k])
        contact[k] = out.contact
        model[k] = out.model
        direction[k] = out.direction
        onset[k] = out.onset_tick
        th_kv[k] = out.theta_kv
        th_hc[k] = out.theta_hc
        f_pred[k] = out.f_pred_N
    return EstimateRun(t_s, f_N, contact, model, direction, onset, th_kv, th_hc, f_pred, dt)


@dataclass
class LogEstimate:
    """Everything ``mmt estimate`` computed for one log."""

    t_s: NDArray[np.float64]
    p_m: NDArray[np.float64]
    f_N: NDArray[np.float64]
    resampling: Resampling
    noise: NoiseFloor
    thresholds: Thresholds
    bias_removed: bool
    config: EstimatorConfig
    contacts: list[ContactResult]

    def result(self) -> dict[str, Any]:
        """The result JSON (see module doc)."""
        return {
            "input": {
                "resampling": self.resampling.as_dict(),
                "noise": {
                    "bias_N": list(self.noise.bias_N),
                    "sigma_N": [_finite(s) for s in self.noise.sigma_N],
                    "free_space_fraction": self.noise.free_fraction,
                    "bias_removed": self.bias_removed,
                },
                "thresholds": dataclasses.asdict(self.thresholds),
            },
            "contacts": [c.as_dict() for c in self.contacts],
            "summary": summarise_contacts(self.contacts),
            "axes": _axes_longest(self.contacts),
        }


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _axes_longest(contacts: list[ContactResult]) -> dict[str, Any]:
    """Per axis the longest contact in the earlier one-line-per-axis format."""
    axes: dict[str, Any] = {}
    for i, name in enumerate(AXES):
        rs = [c for c in contacts if c.span.axis == i]
        if not rs:
            axes[name] = {
                "model": None,
                "kv": None,
                "hc": None,
                "nrmse_pct": None,
                "convergence_s": None,
                "contact_onset_s": None,
            }
            continue
        r = max(rs, key=lambda c: c.end_s - c.onset_s)
        axes[name] = {
            "model": r.model,
            "kv": r.kv,
            "hc": r.hc,
            "nrmse_pct": _finite(r.nrmse_pct),
            "convergence_s": _finite(r.convergence_s),
            "contact_onset_s": r.onset_s,
        }
    return axes


@dataclass(frozen=True)
class ThresholdOverrides:
    """User-given thresholds (N) and noise σ (N); ``None`` = estimate from the log."""

    noise_sigma_N: float | None = None
    force_on_N: float | None = None
    force_off_N: float | None = None
    force_floor_N: float | None = None


def estimate_file(
    path: str | Path,
    columns: LogColumns | None = None,
    preset: str = "default",
    overrides: ThresholdOverrides | None = None,
    remove_bias: bool = True,
    cfg: LogEstimateConfig | None = None,
) -> LogEstimate:
    """The whole ``mmt estimate`` pipeline on one file (see module doc)."""
    t_raw, p_raw, f_raw, lines = read_log_columns(path, columns)
    t, p, f, rs = resample_uniform(t_raw, p_raw, f_raw, lines, where=str(path))
    return estimate_arrays(t, p, f, rs, preset, overrides, remove_bias, cfg)


def estimate_arrays(
    t: NDArray[np.float64],
    p: NDArray[np.float64],
    f: NDArray[np.float64],
    rs: Resampling,
    preset: str = "default",
    overrides: ThresholdOverrides | None = None,
    remove_bias: bool = True,
    cfg: LogEstimateConfig | None = None,
) -> LogEstimate:
    """Steps 2–4 of the pipeline on a uniform-rate log."""
    ov = overrides or ThresholdOverrides()
    base = EstimatorConfig.preset(preset)
    dt = rs.dt_s
    noise = estimate_noise_floor(f, dt)
    bias = np.array(noise.bias_N) if remove_bias and noise.free_fraction > 0 else np.zeros(3)
    f = f - bias
    sig = ov.noise_sigma_N
    if sig is None:
        finite = [s for s in noise.sigma_N if math.isfinite(s)]
        sig = max(finite) if finite and noise.free_fraction > 0 else None
    if sig is not None and sig > 0:
        th = thresholds_from_noise(sig, base.signal_cutoff_hz, dt)
        if ov.noise_sigma_N is not None:
            th = dataclasses.replace(th, source="user noise sigma")
    else:
        th = Thresholds(
            base.force_on_N, base.force_off_N, base.force_floor_N, base.hc_min_force_N,
            math.nan, "default (no free space found in the log)",
        )  # fmt: skip
    if ov.force_on_N is not None or ov.force_off_N is not None or ov.force_floor_N is not None:
        th = dataclasses.replace(
            th,
            force_on_N=ov.force_on_N if ov.force_on_N is not None else th.force_on_N,
            force_off_N=ov.force_off_N if ov.force_off_N is not None else th.force_off_N,
            force_floor_N=ov.force_floor_N if ov.force_floor_N is not None else th.force_floor_N,
            source=th.source + " + user overrides",
        )
    try:
        ecfg = dataclasses.replace(
            base,
            force_on_N=th.force_on_N,
            force_off_N=th.force_off_N,
            force_floor_N=th.force_floor_N,
            hc_min_force_N=th.hc_min_force_N,
            hc_origin_min_force_N=th.hc_min_force_N,
        )
    except ConfigError as err:
        raise InputDataError(f"thresholds: {err}") from None
    lcfg = dataclasses.replace(cfg or LogEstimateConfig(), estimator=ecfg)
    spans = find_contacts(
        p, f, dt, th, ecfg.signal_cutoff_hz, ecfg.release_time_s, ecfg.backtrack_time_s
    )
    results: list[ContactResult] = []
    prev_end = [0, 0, 0]
    group_lo = [0, 0, 0]  # run start of the last unsplit contact per axis
    for k, span in enumerate(spans):
        if not span.split_from_previous:
            group_lo[span.axis] = run_start(span, prev_end[span.axis], lcfg, dt)
        r = estimate_contact(k, span, t, p, f, dt, lcfg, prev_end[span.axis], group_lo[span.axis])
        prev_end[span.axis] = span.end
        results.append(r)
    return LogEstimate(t, p, f, rs, noise, th, bool(bias.any()), ecfg, results)


CSV_FIELDS = (
    "index", "axis", "direction", "onset_s", "end_s", "duration_s", "split_from_previous",
    "model", "K_kv", "B_kv", "K_hc", "B_hc", "n_hc", "nrmse_pct", "nrmse_a_priori_pct",
    "convergence_s", "batch_best", "batch_nrmse_pct", "batch_K_kv", "batch_B_kv",
    "batch_nrmse_kv_pct", "batch_K_hc", "batch_n_hc", "batch_nrmse_hc_pct",
    "moving_surface", "verdict", "flags",
)  # fmt: skip


def write_contacts_csv(path: str | Path, contacts: list[ContactResult]) -> None:
    """One row per contact (the ``contacts`` list flattened; flags as ``code:severity``)."""

    def g(d: dict[str, Any] | None, k: str) -> Any:
        return "" if d is None or d.get(k) is None else f"{d[k]:.6g}"

    try:
        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(CSV_FIELDS)
            for c in contacts:
                r = c.as_dict()
                b = r["batch"]
                w.writerow(
                    [
                        r["index"], r["axis"], r["direction"], f"{r['onset_s']:.6f}",
                        f"{r['end_s']:.6f}", f"{r['duration_s']:.6f}",
                        int(r["split_from_previous"]), r["model"] or "",
                        g(r["kv"], "K"), g(r["kv"], "B"), g(r["hc"], "K"), g(r["hc"], "B"),
                        g(r["hc"], "n"), g(r, "nrmse_pct"), g(r, "nrmse_a_priori_pct"),
                        g(r, "convergence_s"), b["best"] or "", g(b, "nrmse_pct"),
                        g(b["kv"], "K"), g(b["kv"], "B"), g(b["kv"], "nrmse_pct"),
                        g(b["hc"], "K"), g(b["hc"], "n"), g(b["hc"], "nrmse_pct"),
                        int(r["moving_surface"] is not None), r["verdict"],
                        ";".join(f"{f['code']}:{f['severity']}" for f in r["flags"]),
                    ]
                )  # fmt: skip
    except OSError as err:
        raise InputDataError(f"{path}: cannot write: {err}") from None


def write_params(path: str | Path, run: EstimateRun) -> None:
    """Parameter trajectories as CSV: t, then per axis contact, model, K/B (kv), K/B/n (hc)."""
    header = ["t"]
    for a in AXES:
        header += [f"contact_{a}", f"model_{a}", f"K_kv_{a}", f"B_kv_{a}"]
        header += [f"K_hc_{a}", f"B_hc_{a}", f"n_hc_{a}", f"f_pred_{a}"]
    try:
        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            k_hc = np.exp(run.theta_hc[:, :, 0])
            for k in range(run.t_s.size):
                row: list[Any] = [f"{run.t_s[k]:.6f}"]
                for i in range(3):
                    row += [int(run.contact[k, i]), int(run.model[k, i])]
                    row += [f"{run.theta_kv[k, i, 0]:.6g}", f"{run.theta_kv[k, i, 1]:.6g}"]
                    row += [f"{k_hc[k, i]:.6g}", f"{run.theta_hc[k, i, 1] * k_hc[k, i]:.6g}"]
                    row += [f"{run.theta_hc[k, i, 2]:.6g}", f"{run.f_pred_N[k, i]:.6g}"]
                w.writerow(row)
    except OSError as err:
        raise InputDataError(f"{path}: cannot write: {err}") from None


def write_plots(directory: str | Path, est: LogEstimate, max_plots: int = 200) -> list[Path]:
    """``--plot``: one PNG per contact, measured vs online-predicted vs batch force over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(directory)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputDataError(f"{out_dir}: cannot create: {err}") from None
    paths: list[Path] = []
    for c in est.contacts[:max_plots]:
        if c.idx.size == 0:
            continue
        t = est.t_s[c.idx]
        fig, ax = plt.subplots(figsize=(7, 3.5), dpi=100)
        ax.plot(t, c.f_meas_N, color="0.5", lw=0.8, label="measured")
        ax.plot(t, c.f_pred_N, color="C0", lw=1.2, label=f"online ({c.model or 'none'})")
        ax.plot(t, c.f_batch_N, color="C1", lw=1.0, ls="--", label="batch optimum")
        nr = "n/a" if not math.isfinite(c.nrmse_pct) else f"{c.nrmse_pct:.2f} %"
        ax.set_title(
            f"contact {c.index} ({AXES[c.span.axis]}): NRMSE {nr}, verdict {c.verdict}",
            fontsize=9,
        )
        ax.set_xlabel("t [s]")
        ax.set_ylabel("force into the surface [N]")
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out_dir / f"contact_{c.index:04d}.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def format_table(result: dict[str, Any], max_rows: int = 40) -> str:
    """Human-readable report: input, per-contact rows (flags spelled out), per-axis summary."""
    inp = result["input"]
    rs = inp["resampling"]
    th = inp["thresholds"]
    lines = [
        f"input: {rs['n_samples_in']} samples at {rs['rate_hz']:.1f} Hz"
        + (
            f", resampled to {rs['n_samples_out']} (largest interval {rs['max_interval_ratio']:.2f}"
            "× the median)"
            if rs["resampled"]
            else ""
        ),
        f"thresholds ({th['source']}): on {th['force_on_N']:.3g} N, off "
        f"{th['force_off_N']:.3g} N, floor {th['force_floor_N']:.3g} N",
        "",
        f"{'#':>4} {'axis':<4} {'onset s':>9} {'dur s':>7} {'model':<5} {'K_kv N/m':>10} "
        f"{'K_hc':>10} {'n':>6} {'NRMSE%':>7} {'batch%':>7} {'verdict':<9}",
    ]

    def num(v: float | None, fmt: str) -> str:
        return format(v, fmt) if v is not None else "-"

    contacts = result["contacts"]
    for c in contacts[:max_rows]:
        kv, hc = c["kv"] or {}, c["hc"] or {}
        lines.append(
            f"{c['index']:>4} {c['axis']:<4} {c['onset_s']:>9.3f} {c['duration_s']:>7.3f} "
            f"{c['model'] or '-':<5} {num(kv.get('K'), '.4g'):>10} {num(hc.get('K'), '.4g'):>10} "
            f"{num(hc.get('n'), '.3f'):>6} {num(c['nrmse_pct'], '.2f'):>7} "
            f"{num(c['batch']['nrmse_pct'], '.2f'):>7} {c['verdict'].upper():<9}"
        )
        for f in c["flags"]:
            if f["severity"] != "info":
                lines.append(f"{'':>6}! {f['severity']}: {f['message']}")
    if len(contacts) > max_rows:
        lines.append(f"... {len(contacts) - max_rows} more contacts (see --out / --contacts-csv)")
    if not contacts:
        lines.append("  no contact found")
    lines.append("")
    for name, s in result["summary"].items():
        if not s["contacts"]:
            lines.append(f"{name}: no contact")
            continue
        v = s["verdicts"]

        def med(key: str, fmt: str, s: dict[str, Any] = s) -> str:
            st = s[key]
            return (
                "-" if st is None else f"{format(st['median'], fmt)} (IQR {format(st['iqr'], fmt)})"
            )

        lines.append(
            f"{name}: {s['contacts']} contacts ({v['ok']} ok, {v['warning']} warning, "
            f"{v['unusable']} UNUSABLE); models kv {s['models']['kv']}, hc {s['models']['hc']}; "
            f"K_kv {med('kv_K', '.4g')}, n_hc {med('hc_n', '.3f')}, "
            f"NRMSE% {med('nrmse_pct', '.2f')}"
        )
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    p = OneLineArgumentParser(prog="mmt estimate", description=__doc__.splitlines()[0])
    p.add_argument("log", help="LOG.csv (default columns t,x,y,z,fx,fy,fz)")
    p.add_argument("--out", help="write the result JSON here")
    p.add_argument("--contacts-csv", help="write one row per contact here")
    p.add_argument("--plot", metavar="DIR", help="write measured vs predicted force per contact")
    p.add_argument("--params", help="write whole-log parameter trajectories as CSV here")
    p.add_argument(
        "--preset", default="default", choices=["default", "paper"], help="estimator preset"
    )
    p.add_argument(
        "--columns",
        metavar="T,X,Y,Z,FX,FY,FZ",
        help="names of the time, position and force columns in the header",
    )
    p.add_argument("--time-unit", default="s", help="s | ms | us")
    p.add_argument("--position-unit", default="m", help="m | mm | um")
    p.add_argument("--force-unit", default="N", help="N | mN | kN")
    p.add_argument("--noise", type=float, metavar="N", help="force noise σ (default: estimated)")
    p.add_argument("--force-on", type=float, metavar="N", help="contact-on threshold")
    p.add_argument("--force-off", type=float, metavar="N", help="contact-off threshold")
    p.add_argument("--force-floor", type=float, metavar="N", help="onset noise floor")
    p.add_argument(
        "--keep-bias", action="store_true", help="do not subtract the free-space force bias"
    )
    p.add_argument(
        "--max-nrmse", type=float, default=10.0, metavar="PCT", help="quality limit (default 10)"
    )
    return p


def run_estimate(argv: list[str]) -> int:
    """Entry point of ``mmt estimate``; returns the exit code (2 on bad input)."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # --help
        return int(exc.code) if isinstance(exc.code, int) else 2
    except MmtError as err:  # a usage error: one line, as ``mmt`` prints them
        print(f"mmt: error: {err}", file=sys.stderr)
        return 2
    try:
        for name in ("noise", "force_on", "force_off", "force_floor", "max_nrmse"):
            v = getattr(args, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise InputDataError(f"--{name.replace('_', '-')}: must be > 0, got {v!r}")
        cols = LogColumns.parse(args.columns, args.time_unit, args.position_unit, args.force_unit)
        ov = ThresholdOverrides(args.noise, args.force_on, args.force_off, args.force_floor)
        lcfg = LogEstimateConfig(max_nrmse_pct=args.max_nrmse)
        est = estimate_file(args.log, cols, args.preset, ov, not args.keep_bias, lcfg)
        result = est.result()
        if args.out:
            try:
                Path(args.out).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
            except OSError as err:
                raise InputDataError(f"{args.out}: cannot write: {err}") from None
        if args.contacts_csv:
            write_contacts_csv(args.contacts_csv, est.contacts)
        if args.plot:
            write_plots(args.plot, est)
        if args.params:
            write_params(args.params, estimate_log(est.t_s, est.p_m, est.f_N, est.config))
    except MmtError as err:
        print(f"mmt estimate: {err}", file=sys.stderr)
        return 2
    print(format_table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_estimate(sys.argv[1:]))
