"""Two-process lockstep speed (issue 3: ≥ 4× real time; issue 16: ≥ 1.6× at 0 ms, ≥ 5× at 25 ms).

Runs ``steel_plate`` (slave with MuJoCo physics, IK, estimator; master with admittance
and VE; Zenoh between two OS processes) in lockstep for each one-way delay given and
prints simulated seconds per wall second of the slave's tick loop (``loop_s`` in
``node_slave.json``: first tick to last, no start-up, no files) and, for reference, of the
whole ``mmt run`` (process start-up, imports, MuJoCo model build, Zenoh handshake and the
run folder included). Medians over ``--repeat`` runs. Beside them, the CPU both node
processes used per simulated second in their tick loops (``loop_cpu_s``, all threads): a
figure the machine's load changes far less than the wall-clock ones (on a shared machine a
process waits for a core; it does not use more CPU for it).

    python benchmarks/bench_lockstep.py [--delays-ms 0,5,25,50] [--duration 6]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

import numpy as np

from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.runner import run_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delays-ms", default="0,5,25,50")
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    base = resolve_scenario("steel_plate")
    print(
        f"{'one-way delay':>14} {'sim s':>6} {'run s':>6} {'loop s':>7}"
        f" {'× real time (loop)':>19} {'(whole run)':>12} {'CPU s/sim s slave+master':>25}"
        f" {'tick compute median slave / master':>35}"
    )
    for d in (float(x) for x in args.delays_ms.split(",")):
        factors, walls, loops, whole, cpus, c_s, c_m = [], [], [], [], [], [], []
        for _ in range(args.repeat):
            scn = base.with_overrides(delay_ms=(d, d), duration_s=args.duration)
            with tempfile.TemporaryDirectory() as tmp:
                out = run_scenario(scn, run_dir=Path(tmp) / "run", rerun=["off"], quiet=True)
                node = json.loads((Path(tmp) / "run" / "node_slave.json").read_text())
                node_m = json.loads((Path(tmp) / "run" / "node_master.json").read_text())
                for role, acc in (("slave", c_s), ("master", c_m)):
                    with np.load(Path(tmp) / "run" / f"telemetry_{role}.npz") as tel:
                        acc.append(float(np.median(tel["compute_s"])) * 1e6)
            assert out.ok, out.failure
            sim = out.report["timing"]["sim_s"]
            loop = float(node["loop_s"])  # the slave's tick loop alone: no start-up, no files
            walls.append(out.report["timing"]["wall_s"])
            loops.append(loop)
            factors.append(sim / loop)
            whole.append(sim / out.report["timing"]["wall_s"])
            cpu = [n.get("extra", {}).get("loop_cpu_s") for n in (node, node_m)]
            cpus.append(sum(cpu) / sim if None not in cpu else float("nan"))
        print(
            f"{d:>11.0f} ms {args.duration:>6.1f} {statistics.median(walls):>6.2f}"
            f" {statistics.median(loops):>7.2f} {statistics.median(factors):>18.2f}×"
            f" {statistics.median(whole):>11.2f}× {statistics.median(cpus):>25.2f}"
            f" {statistics.median(c_s):>22.0f} / {statistics.median(c_m):.0f} µs"
        )


if __name__ == "__main__":
    main()
