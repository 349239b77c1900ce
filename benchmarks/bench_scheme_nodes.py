"""Median cost of one whole node tick per controller scheme: master ≤ 100 µs, slave ≤ 300 µs.

Run: ``python benchmarks/bench_scheme_nodes.py [n_ticks] [controller ...]`` (default: the
passivity schemes ``wave`` and ``tdpa``, plus ``mmt`` as the reference). Both nodes of the
steel-plate scenario are built in this process (:class:`mmt.master.node.MasterNode`,
:class:`mmt.slave.node.SlaveNode` with the real MuJoCo slave) and driven tick by tick,
each one's messages handed to the other one tick later (no transport: the loop's own cost
is :mod:`benchmarks.bench_link`). The operator presses the plate, so the contact part of
each scheme runs. Timed: each ``node.tick`` (the scheme's half, the node's state machines,
the telemetry row; the slave includes the robot's physics substeps).
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from mmt.master.node import MasterNode
from mmt.scenarios.registry import resolve_scenario
from mmt.slave.node import SlaveNode


def bench(controller: str, n: int) -> tuple[float, float, float, float]:
    scn = resolve_scenario("steel_plate").with_overrides(controller=controller)
    master = MasterNode(scn.master_node_config(), np.random.default_rng(1))
    slave = SlaveNode(scn.slave_node_config(), np.random.default_rng(2), None)
    to_slave: list = []
    to_master: list = []
    tm, ts = [], []
    clock = time.perf_counter_ns
    for k in range(n):
        t0 = clock()
        out_m = master.tick(k, to_master, True)
        t1 = clock()
        out_s = slave.tick(k, to_slave, True)
        t2 = clock()
        to_slave, to_master = out_m, out_s
        tm.append(t1 - t0)
        ts.append(t2 - t1)
    skip = n // 10  # warm-up
    med_m = statistics.median(tm[skip:]) / 1e3
    med_s = statistics.median(ts[skip:]) / 1e3
    p99_m = float(np.percentile(tm[skip:], 99)) / 1e3
    p99_s = float(np.percentile(ts[skip:], 99)) / 1e3
    return med_m, p99_m, med_s, p99_s


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 6000
    controllers = sys.argv[2:] or ["wave", "tdpa", "mmt"]
    print(f"{n} ticks of the steel-plate press (contact from ~3 s), median / p99 µs")
    for c in controllers:
        mm, pm, ms, ps = bench(c, n)
        ok = "ok" if mm <= 100 and ms <= 300 else "OVER"
        print(
            f"{c:14s} master {mm:7.1f} / {pm:7.1f}   slave {ms:7.1f} / {ps:7.1f}   "
            f"(targets 100 / 300: {ok})"
        )


if __name__ == "__main__":
    main()
