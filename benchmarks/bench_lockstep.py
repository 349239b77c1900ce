"""Two-process lockstep speed (issue 3: ≥ 4× real time; issue 16: ≥ 1.6× at 0 ms, ≥ 5× at 25 ms).

Runs ``steel_plate`` (slave with MuJoCo physics, IK, estimator; master with admittance
and VE; Zenoh between two OS processes) in lockstep for each one-way delay given and
prints simulated seconds per wall second of the slave's tick loop (``loop_s`` in
``node_slave.json``: first tick to last, no start-up, no files) and, for reference, of the
whole ``mmt run`` (process start-up, imports, MuJoCo model build, Zenoh handshake and the
run folder included). Medians over ``--repeat`` runs. Beside them, the CPU both node
processes used per simulated second in their tick loops (``loop_cpu_s``, all threads): a
figure the machine's load changes far less than the wall-clock ones (on a shared machine a
process waits for a core; it does not use more CPU for it), and the share of wall time the
nodes' threads waited runnable for a CPU (``run_queue_wait_frac``: near 0 on a quiet machine).

``--tick-core both`` runs every point twice, interleaved, with the slave's tick thread on a
core of its own (``mmt.runtime.tick_core``, the default) and with ``MMT_TICK_CORE=0``, and
prints the ratio of the two loop speeds; ``released``: in how many runs the slave dropped its
core because the machine was busy (its threads queued for a CPU, ``CoreWatch``).

    python benchmarks/bench_lockstep.py [--delays-ms 0,5,25,50] [--duration 6] [--tick-core both]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
from pathlib import Path

import numpy as np

from mmt.scenarios.config import ScenarioConfig
from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.runner import run_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delays-ms", default="0,5,25,50")
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--tick-core", choices=["on", "off", "both"], default="on")
    args = ap.parse_args()
    modes = {"on": ["1"], "off": ["0"], "both": ["1", "0"]}[args.tick_core]
    base = resolve_scenario("steel_plate")
    print(
        f"{'one-way delay':>14} {'core':>4} {'sim s':>6} {'run s':>6} {'loop s':>7}"
        f" {'× real time (loop)':>19} {'(whole run)':>12} {'CPU s/sim s slave+master':>25}"
        f" {'tick compute median slave / master':>35} {'queued':>7} {'released':>8}"
    )
    for d in (float(x) for x in args.delays_ms.split(",")):
        acc: dict[str, dict[str, list[float]]] = {m: {} for m in modes}
        for _ in range(args.repeat):
            for mode in modes:  # interleaved: the same stretch of the machine's load
                _one_run(base.with_overrides(delay_ms=(d, d), duration_s=args.duration), mode, acc)
        for mode in modes:
            a = {k: statistics.median(v) for k, v in acc[mode].items()}
            print(
                f"{d:>11.0f} ms {'own' if mode == '1' else 'off':>4} {args.duration:>6.1f}"
                f" {a['wall']:>6.2f} {a['loop']:>7.2f} {a['factor']:>18.2f}×"
                f" {a['whole']:>11.2f}× {a['cpu']:>25.2f}"
                f" {a['c_s']:>22.0f} / {a['c_m']:.0f} µs {a['queued']:>7.2f}"
                f" {sum(acc[mode]['released']):>5.0f}/{len(acc[mode]['released'])}"
            )
        if len(modes) == 2:
            on, off = (statistics.median(acc[m]["factor"]) for m in modes)
            print(f"{d:>11.0f} ms tick core own / off: {on / off:.2f}× the loop speed")


def _one_run(scn: ScenarioConfig, mode: str, acc: dict[str, dict[str, list[float]]]) -> None:
    os.environ["MMT_TICK_CORE"] = mode  # inherited by the two node processes
    with tempfile.TemporaryDirectory() as tmp:
        out = run_scenario(scn, run_dir=Path(tmp) / "run", rerun=["off"], quiet=True)
        node = json.loads((Path(tmp) / "run" / "node_slave.json").read_text())
        node_m = json.loads((Path(tmp) / "run" / "node_master.json").read_text())
        med = {}
        for role in ("slave", "master"):
            with np.load(Path(tmp) / "run" / f"telemetry_{role}.npz") as tel:
                med[role] = float(np.median(tel["compute_s"])) * 1e6
    assert out.ok, out.failure
    sim = out.report["timing"]["sim_s"]
    loop = float(node["loop_s"])  # the slave's tick loop alone: no start-up, no files
    cpu = [n.get("extra", {}).get("loop_cpu_s") for n in (node, node_m)]
    queued = [n.get("extra", {}).get("run_queue_wait_frac") for n in (node, node_m)]
    row = {
        "wall": out.report["timing"]["wall_s"],
        "loop": loop,
        "factor": sim / loop,
        "whole": sim / out.report["timing"]["wall_s"],
        "cpu": sum(cpu) / sim if None not in cpu else float("nan"),
        "c_s": med["slave"],
        "c_m": med["master"],
        "queued": sum(queued) if None not in queued else float("nan"),
        # runs in which the slave dropped its core for load (CoreWatch)
        "released": float(node.get("extra", {}).get("tick_core_unpinned", 0) > 0),
    }
    for k, v in row.items():
        acc[mode].setdefault(k, []).append(v)


if __name__ == "__main__":
    main()
