"""Wall time of the whole default ``delay_sweep`` (issue 15: target ≤ 5 min here).

Runs ``mmt sweep delay_sweep`` (the default grid: MMT on 3 objects × round trips
0–2000 ms, every other registered controller on the plate and the cube at 0 and 2000 ms,
3 seeds; each point a full two-process lockstep run, no recording, no per-point plots) and
prints sweep.md, the wall time, the CPU seconds of this process and its node processes,
the simulated seconds and the load average (the machine is shared: CPU seconds / 2 cores
is what the grid costs on a quiet 2-core machine).

    python benchmarks/bench_sweep.py [--jobs 2] [--full-grid] [--out DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import tempfile
import time
from pathlib import Path

from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.sweep import plan_points, run_sweep


def _cpu_s() -> float:
    me = resource.getrusage(resource.RUSAGE_SELF)
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + ch.ru_utime + ch.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--full-grid", action="store_true", help="every controller everywhere")
    ap.add_argument("--out", type=Path, default=None, help="keep the sweep folder here")
    args = ap.parse_args()
    scn = resolve_scenario("delay_sweep")
    if args.full_grid and scn.sweep is not None:
        scn = dataclasses.replace(scn, sweep=scn.sweep.full_grid())
    sim_s = sum(p.scenario.run_duration_s for p in plan_points(scn))
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "sweep"
        t0 = time.monotonic()
        cpu0 = _cpu_s()
        res = run_sweep(scn, out, jobs=args.jobs)
        wall = time.monotonic() - t0
        cpu = _cpu_s() - cpu0
        print((out / "sweep.md").read_text())
    n = len(res["points"])
    print(
        f"delay_sweep: {n} runs in {wall:.1f} s wall ({wall / n:.1f} s per run, jobs={args.jobs});"
        f" {sim_s:.1f} simulated s; CPU {cpu:.1f} s ({cpu / 2:.1f} s on 2 cores);"
        f" load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    )


if __name__ == "__main__":
    main()
