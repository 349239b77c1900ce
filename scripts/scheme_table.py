"""Comparison table of the controller schemes: objects × controllers × round trips.

Runs each point as a real two-process lockstep run (``mmt.scenarios.runner``), reads the
run's report ``metrics`` (:func:`mmt.scenarios.evaluation.evaluate_run`) and prints a
markdown table (stable, steady-state force error, drift median/max, perceived stiffness,
channel energy). Results are cached as JSON lines in ``--out`` so an interrupted grid
resumes. The full sweep (seeds, statistics) is ``mmt sweep``; this is the README table::

    .venv/bin/python scripts/scheme_table.py --out runs/scheme_table
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.runner import run_scenario


def run_point(obj: str, controller: str, rt_ms: float, out: Path) -> dict[str, Any]:
    scn = resolve_scenario(obj).with_overrides(
        controller=controller, delay_ms=(rt_ms / 2.0, rt_ms / 2.0)
    )
    run_dir = out / f"{obj}-{controller}-{rt_ms:g}"
    o = run_scenario(scn, run_dir=run_dir, clock="lockstep", rerun=["off"], quiet=True)
    m = dict(o.report.get("metrics") or {})
    return {"object": obj, "controller": controller, "rt_ms": rt_ms, "ok": o.ok, **m}


def _f(x: Any, fmt: str) -> str:
    return "–" if x is None else format(x, fmt)


def table(rows: list[dict[str, Any]]) -> str:
    head = (
        "| object | controller | RT ms | stable | force err % | drift med/max mm "
        "| perceived K % | channel energy J |\n|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        ps = r.get("perceived_stiffness_frac")
        lines.append(
            f"| {r['object']} | {r['controller']} | {r['rt_ms']:g} "
            f"| {'yes' if r.get('stable') else 'NO'} | {_f(r.get('force_error_ss_pct'), '.1f')} "
            f"| {_f(r.get('drift_median_mm'), '.2f')} / {_f(r.get('drift_max_mm'), '.2f')} "
            f"| {_f(None if ps is None else ps * 100, '.0f')} "
            f"| {_f(r.get('channel_energy_generated_J'), '.3g')} |"
        )
    return head + "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="+", default=["steel_plate", "silicone_cube"])
    ap.add_argument("--controllers", nargs="+", default=["wave", "tdpa", "mmt", "admittance_ff"])
    ap.add_argument("--rt-ms", nargs="+", type=float, default=[0, 100, 500, 1000, 2000])
    ap.add_argument("--out", type=Path, default=Path("runs/scheme_table"))
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    cache = a.out / "results.jsonl"
    done: dict[tuple[str, str, float], dict[str, Any]] = {}
    if cache.exists():
        for line in cache.read_text().splitlines():
            r = json.loads(line)
            done[(r["object"], r["controller"], r["rt_ms"])] = r
    rows = []
    for c in a.controllers:
        for obj in a.objects:
            for rt in a.rt_ms:
                key = (obj, c, float(rt))
                if key not in done:
                    done[key] = run_point(obj, c, float(rt), a.out)
                    with cache.open("a") as fh:
                        fh.write(json.dumps(done[key]) + "\n")
                    print(json.dumps(done[key]), file=sys.stderr, flush=True)
                rows.append(done[key])
    text = table(rows)
    (a.out / "table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
