"""``mmt doctor``: the realtime self-check (:mod:`mmt.runtime.doctor`) on the real node ticks.

The work is the two nodes' own per-tick algorithms (``MasterNode.tick``, ``SlaveNode.tick``:
operator, admittance, VE, MuJoCo, IK, estimator) of a scenario, back to back in this process,
the slave fed the master's commands and the master the slave's estimates of the tick before
(no link, no delay), as ``benchmarks/bench_viz_nodes.py`` runs them. Paced, the two ticks
share one core, which is stricter than the two processes of a session (one core each when the
machine has them).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from mmt.core.errors import ConfigError
from mmt.master.node import MasterNode
from mmt.runtime.doctor import DoctorReport, Work, format_report, run_doctor
from mmt.scenarios.registry import resolve_scenario
from mmt.slave.node import SlaveNode
from mmt.transport.messages import Message

__all__ = ["doctor_from_args", "node_work"]


def node_work(scenario: str, seed: int = 1) -> tuple[Work, list[str], float]:
    """(work, part names, dt_s) running both nodes of ``scenario``; the scenario's script
    repeats from its start once it ends (a doctor run can outlast it)."""
    scn = resolve_scenario(scenario)
    cfg_m, cfg_s = scn.master_node_config(), scn.slave_node_config()
    ticks_per_run = max(1, round(scn.run_duration_s / scn.dt_s))
    state: dict[str, object] = {}

    def fresh() -> None:
        state["master"] = MasterNode(cfg_m, np.random.default_rng(seed), None)
        state["slave"] = SlaveNode(cfg_s, np.random.default_rng(seed + 1), None)
        state["estimates"] = []

    fresh()
    clock = time.perf_counter

    def work(k: int) -> tuple[float, float]:
        k_run = k % ticks_per_run
        if k_run == 0 and k > 0:
            fresh()  # a new run of the script (not timed as a tick: outside t0..t2)
        master: MasterNode = state["master"]  # type: ignore[assignment]
        slave: SlaveNode = state["slave"]  # type: ignore[assignment]
        estimates: list[Message] = state["estimates"]  # type: ignore[assignment]
        t0 = clock()
        commands = master.tick(k_run, estimates, True)
        t1 = clock()
        state["estimates"] = slave.tick(k_run, commands, True)
        t2 = clock()
        return t1 - t0, t2 - t1

    return work, ["master", "slave"], scn.dt_s


def doctor_from_args(args: argparse.Namespace) -> int:
    """Run the self-check with the CLI's options and print its report; exit 0 when the
    machine holds the rate, 1 when it does not (a finding, not a usage error)."""
    seconds = float(args.seconds)
    if not (math.isfinite(seconds) and 0 < seconds <= 600):
        raise ConfigError(f"--seconds: must be > 0 and <= 600, got {args.seconds}")
    work, names, dt_s = node_work(args.scenario)
    print(
        f"mmt doctor: bare loop and {args.scenario} master + slave ticks, {seconds:g} s each",
        flush=True,
    )
    rep: DoctorReport = run_doctor(work, names, seconds=seconds, dt_s=dt_s, tune=not args.no_tune)
    for line in format_report(rep, f"{args.scenario} master + slave ticks"):
        print(line)
    return 0 if rep.holds else 1
