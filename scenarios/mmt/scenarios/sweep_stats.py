"""Statistics of a sweep over seeds (pure: point dicts in, summary dicts out).

A sweep *cell* is one (script, controller, round trip); it holds one run per seed. Each
numeric figure of a cell is reported as ``{"median", "min", "max", "n"}`` over the seeds
whose run gave that figure (``n`` may be below the seed count: a run without a steady
window has no steady-state error). Verdicts are conservative: a cell is *stable* only if
every seed's run completed, made contact and was stable; a run without contact is a
failed point, not a stable one (nothing was tested).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Sequence
from typing import Any

__all__ = ["FIGURES", "cell_key", "stability_limit_ms", "summarise", "summarise_cells"]

#: the per-run figures summarised over seeds (the point dict's keys)
FIGURES: tuple[str, ...] = (
    "force_error_ss_pct",
    "onset_force_peak_N",
    "peak_over_steady",
    "position_error_mm_median",
    "position_error_settled_mm_median",
    "nrmse_pct",
    "nrmse_truth_pct",
    "nrmse_prior_truth_pct",
    "convergence_truth_s",
    "convergence_end_s",
    "K_err_pct",
    "n_err_abs",
    "perceived_stiffness_pct",
    "drift_median_mm",
    "drift_max_mm",
    "channel_energy_J",
    "phantom_max_N",
    "s2m_msgs_per_s",
    "s2m_bytes_per_s",
    "s2m_estimates_per_s",
    "m2s_msgs_per_s",
    "m2s_bytes_per_s",
    "wall_s",
)


def summarise(values: Iterable[float | None]) -> dict[str, float | int] | None:
    """Median and min–max of the finite values (None when there is none)."""
    xs = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not xs:
        return None
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def cell_key(p: dict[str, Any]) -> tuple[str, str, float]:
    return (str(p.get("script") or ""), str(p["controller"]), float(p["round_trip_ms"]))


def summarise_cells(points: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One summary per cell, sorted by script, controller, round trip."""
    cells: dict[tuple[str, str, float], list[dict[str, Any]]] = {}
    for p in points:
        cells.setdefault(cell_key(p), []).append(p)
    out = []
    for (script, controller, rtt), ps in sorted(cells.items()):
        ps = sorted(ps, key=lambda p: p.get("seed", 0))
        ok = [bool(p["stable"]) and bool(p["contact_made"]) for p in ps]
        models = sorted({str(m) for p in ps for m in p.get("models", [])})
        out.append(
            {
                "script": script or None,
                "controller": controller,
                "round_trip_ms": rtt,
                "seeds": [p.get("seed") for p in ps],
                "n_seeds": len(ps),
                "stable": all(ok) and bool(ok),
                "stable_seeds": sum(ok),
                "contact_seeds": sum(bool(p["contact_made"]) for p in ps),
                "completed_seeds": sum(p.get("outcome") == "completed" for p in ps),
                "models": models,
                **{k: summarise(p.get(k) for p in ps) for k in FIGURES},
            }
        )
    return out


def stability_limit_ms(points: list[dict[str, Any]]) -> float | None:
    """Largest round-trip delay before the first unstable one (None: unstable at the
    smallest delay; ``inf`` when stable everywhere). A point without contact counts as
    unstable (``contact_made`` False; points without the key are taken as touching)."""
    last_ok: float | None = None
    for p in sorted(points, key=lambda p: p["round_trip_ms"]):
        if not p["stable"] or not p.get("contact_made", True):
            return last_ok
        last_ok = p["round_trip_ms"]
    return math.inf
