"""Wall time of the default ``delay_sweep`` on the Ray backend vs the local pool (issue 18:
target within 15 %).

Runs the whole grid (18 two-process lockstep runs) with the local pool (``--jobs`` points
at a time) and with ``--ray`` on a local Ray instance of ``2 × jobs`` logical CPUs (the
same number of points at a time), alternating the two ``--repeat`` times so a change in
the machine's load hits both; prints each wall time (Ray's includes starting and stopping
its instance, as a user of ``mmt sweep --ray`` waits for them) and the ratio of the
medians.

    python benchmarks/bench_sweep_ray.py [--jobs 2] [--repeat 1] [--scenario delay_sweep]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.sweep import run_sweep
from mmt.scenarios.sweep_backends import RayBackend


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--scenario", default="delay_sweep")
    args = ap.parse_args()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    scn = resolve_scenario(args.scenario)
    local_s: list[float] = []
    ray_s: list[float] = []
    for i in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.monotonic()
            res = run_sweep(scn, Path(tmp) / "local", jobs=args.jobs, rerun=["off"])
            local_s.append(time.monotonic() - t0)
            n = len(res["points"])
            print(f"[{i}] local pool: {n} points in {local_s[-1]:.1f} s")

            t0 = time.monotonic()  # a bare --ray: start a local instance, run, stop it
            res = run_sweep(
                scn, Path(tmp) / "ray", jobs=args.jobs, rerun=["off"], backend=RayBackend()
            )
            ray_s.append(time.monotonic() - t0)
            bad = [p["run_dir"] for p in res["points"] if p["outcome"] != "completed"]
            print(
                f"[{i}] ray: {len(res['points'])} points in {ray_s[-1]:.1f} s"
                " (Ray's start and stop included)" + (f"; not completed: {bad}" if bad else "")
            )
    lm, rm = statistics.median(local_s), statistics.median(ray_s)
    print(
        f"{args.scenario}: local pool {lm:.1f} s, ray {rm:.1f} s (median of {args.repeat},"
        f" jobs={args.jobs}): ray / local = {rm / lm:.3f} ({100 * (rm / lm - 1):+.1f} %)"
    )


if __name__ == "__main__":
    main()
