"""The bare loop beside a realtime node (mmt.runtime.bare_probe): it counts the stalls of
the run's own time window, and it never outlives its node."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mmt.runtime.bare_probe import BareProbe, ProbeWindow

ROOT = Path(__file__).resolve().parents[1]


def test_window_scaling() -> None:
    assert ProbeWindow(10, 4.0).scaled_to(8.0) == 20
    assert ProbeWindow(3, 8.0).scaled_to(8.0) == 3
    assert ProbeWindow(3, 8.0).scaled_to(4.0) == 3  # never scaled down
    assert ProbeWindow(0, 0.0).scaled_to(8.0) is None


def test_a_stall_inside_the_window_is_counted_and_one_outside_is_not() -> None:
    """SIGSTOP the probe for 80 ms: its clock comes back ≈ 80 ticks behind and runs them
    late. Counted when the window holds the stall; not when the window ends before it."""
    probe = BareProbe("master", 0.001)
    pid = probe._proc.pid
    time.sleep(1.0)  # past its start-up
    t_before = time.monotonic()
    time.sleep(0.3)
    os.kill(pid, signal.SIGSTOP)
    time.sleep(0.08)
    os.kill(pid, signal.SIGCONT)
    time.sleep(0.3)
    t_end = time.monotonic()
    before = BareProbe("master", 0.001)  # a second probe, for the window without the stall
    time.sleep(0.5)
    w_all = probe.stop(t_before, t_end)
    assert w_all is not None and w_all.covered_s == pytest.approx(t_end - t_before, abs=0.05)
    assert w_all.late_ticks >= 50, w_all  # ≈ 80 catch-up ticks, each > 1 ms late
    w_other = before.stop(time.monotonic() - 0.4, time.monotonic())
    assert w_other is not None and w_other.late_ticks < 20, w_other


def test_the_probe_exits_with_its_node() -> None:
    """A node killed with SIGKILL leaves no probe behind (it checks its parent every tick)."""
    code = (
        "import sys, time\n"
        "from mmt.runtime.bare_probe import BareProbe\n"
        "p = BareProbe('slave', 0.001)\n"
        "print(p._proc.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    node = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env=env)
    assert node.stdout is not None
    pid = int(node.stdout.readline())
    time.sleep(0.5)
    os.kill(pid, 0)  # running
    node.kill()
    node.wait()
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        try:  # reap it if it became our child's orphan re-parented to us (it is not)
            os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            pass
        time.sleep(0.05)
    pytest.fail(f"probe {pid} still running 5 s after its node was killed")
