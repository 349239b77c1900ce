"""Wall time of the whole default ``delay_sweep`` (issue 15: target ≤ 5 min here).

Runs ``mmt sweep delay_sweep`` (3 objects × every registered controller × round trips
0–2000 ms × 3 seeds, each a full two-process lockstep run) and prints sweep.md and the
wall time.

    python benchmarks/bench_sweep.py [--jobs 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.sweep import run_sweep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    scn = resolve_scenario("delay_sweep")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        res = run_sweep(scn, Path(tmp) / "sweep", jobs=args.jobs, rerun=["off"])
        wall = time.monotonic() - t0
        print((Path(tmp) / "sweep" / "sweep.md").read_text())
    n = len(res["points"])
    per_run = wall / n
    print(f"delay_sweep: {n} runs in {wall:.1f} s wall ({per_run:.1f} s per run, jobs={args.jobs})")


if __name__ == "__main__":
    main()
