"""The slave's tick thread on a core of its own (``mmt.runtime.tick_core``): claims,
pinning, the load watch, and a real two-process run (issue 16)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from mmt.runtime import tick_core
from mmt.runtime.tick_core import CoreClaim, CoreWatch, claim_core, claimed_by_others

CPUS = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
needs_two = pytest.mark.skipif(len(CPUS) < 2, reason="needs 2 CPUs")


@pytest.fixture(autouse=True)
def _enabled(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MMT_TICK_CORE", raising=False)


def test_the_last_free_cpu_is_claimed_and_one_stays_for_the_rest(tmp_path: Path) -> None:
    held = [claim_core(tmp_path, allowed=[0, 1, 2, 3]) for _ in range(4)]
    try:
        assert [c.cpu for c in held] == [3, 2, 1, None], [c.notice for c in held]
        assert held[3].notice == "tick core: not claimed (CPU 1,2,3 claimed by other runs)"
        assert claimed_by_others([0, 1, 2, 3], tmp_path) == {1, 2, 3}
    finally:
        for c in held:
            c.release()
    assert claimed_by_others([0, 1, 2, 3], tmp_path) == set()  # released: free again


def test_two_cpus_two_runs_only_the_first_slave_pins(tmp_path: Path) -> None:
    first, second = claim_core(tmp_path, allowed=[0, 1]), claim_core(tmp_path, allowed=[0, 1])
    try:
        assert first.cpu == 1 and second.cpu is None, (first.notice, second.notice)
        assert first.notice == "tick core: CPU 1 claimed"
    finally:
        first.release()
        second.release()


def test_by_default_lockstep_only(monkeypatch: pytest.MonkeyPatch) -> None:
    assert tick_core.wanted("lockstep") and not tick_core.wanted("realtime")
    monkeypatch.setenv("MMT_TICK_CORE", "1")
    assert tick_core.wanted("lockstep") and tick_core.wanted("realtime")
    monkeypatch.setenv("MMT_TICK_CORE", "0")
    assert not tick_core.wanted("lockstep") and not tick_core.wanted("realtime")


def test_one_cpu_and_mmt_tick_core_0_claim_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert claim_core(tmp_path, allowed=[0]).notice == "tick core: not claimed (1 CPU allowed)"
    monkeypatch.setenv("MMT_TICK_CORE", "0")
    c = claim_core(tmp_path, allowed=[0, 1])
    assert c.cpu is None and "MMT_TICK_CORE=0" in c.notice
    assert not list(tmp_path.iterdir())  # not even a lock file


def test_a_killed_slave_leaves_no_claim(tmp_path: Path) -> None:
    code = textwrap.dedent(
        f"""
        import sys, time
        from pathlib import Path
        from mmt.runtime.tick_core import claim_core
        c = claim_core(Path({str(tmp_path)!r}), allowed=[0, 1])
        print(c.cpu, flush=True)
        time.sleep(60)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "1"
        assert claimed_by_others([0, 1], tmp_path) == {1}
        proc.kill()  # SIGKILL: no clean-up code runs
        proc.wait(10)
    finally:
        proc.kill()
    assert claimed_by_others([0, 1], tmp_path) == set()
    again = claim_core(tmp_path, allowed=[0, 1])
    assert again.cpu == 1
    again.release()


@needs_two
def test_pin_threads_puts_the_tick_thread_alone_on_its_core(tmp_path: Path) -> None:
    """In a child process (pinning the test process would slow the rest of the suite)."""
    code = textwrap.dedent(
        f"""
        import json, os, threading
        from pathlib import Path
        from mmt.runtime.tick_core import CoreWatch, claim_core
        ev = threading.Event()
        t = threading.Thread(target=ev.wait, daemon=True)
        t.start()
        c = claim_core(Path({str(tmp_path)!r}))
        note = CoreWatch("slave", c).start()
        print(json.dumps({{
            "note": note, "cpu": c.cpu,
            "main": sorted(os.sched_getaffinity(threading.get_native_id())),
            "other": sorted(os.sched_getaffinity(t.native_id)),
        }}))
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    last = CPUS[-1]
    assert got["cpu"] == last and got["main"] == [last], got
    assert got["other"] == [c for c in CPUS if c != last], got
    assert got["note"].startswith(f"tick core: tick thread on CPU {last}, its "), got


Pins = list[tuple[set[int], set[int]]]


@pytest.fixture
def pins(monkeypatch: pytest.MonkeyPatch) -> Pins:
    """``_pin_all`` recorded instead of run: (tick thread's CPUs, the others' CPUs) per call."""
    calls: Pins = []

    def pin_all(tick_cpus: set[int], other_cpus: set[int]) -> int:
        calls.append((tick_cpus, other_cpus))
        return 0

    monkeypatch.setattr(tick_core, "_pin_all", pin_all)
    return calls


def _fake_wait(values: list[float]) -> object:
    it = iter(values)
    return lambda: next(it)


def test_the_slave_lets_go_when_busy_and_claims_again_when_quiet(
    tmp_path: Path, pins: Pins
) -> None:
    claim = claim_core(tmp_path, allowed=[0, 1])
    assert claim.cpu == 1
    period = tick_core.WATCH_PERIOD_S
    busy = tick_core.UNPIN_WAIT * period * 1.5
    quiet = tick_core.REPIN_WAIT * period * 0.5
    # cumulative run-queue wait (s) read at each period
    steps = [0.0, quiet, busy, quiet, quiet, quiet, quiet]
    cum = [sum(steps[: i + 1]) for i in range(len(steps))]
    w = CoreWatch("slave", claim, root=tmp_path, allowed=[0, 1], wait_s=_fake_wait(cum))
    assert w.start().startswith("tick core: tick thread on CPU 1") and pins[-1] == ({1}, {0})
    assert w.poll(0.0) is None  # the first reading
    assert w.poll(period) is None  # a quiet period
    note = w.poll(2 * period)
    assert note is not None and note.startswith("tick core: released (threads queued"), note
    assert pins[-1] == ({0, 1}, {0, 1}) and claimed_by_others([0, 1], tmp_path) == set()
    assert [w.poll(i * period) for i in (3, 4, 5)] == [None, None, None]  # not 4 quiet yet
    note = w.poll(6 * period)
    assert note is not None and note.endswith("(the machine is quiet again)"), note
    assert claim.cpu == 1 and pins[-1] == ({1}, {0})
    assert claimed_by_others([0, 1], tmp_path) == {1}
    assert (w.unpinned, w.repinned) == (1, 1)
    assert w.poll(6 * period + period / 2) is None  # between periods: nothing read
    claim.release()


def test_the_master_follows_the_claim(tmp_path: Path, pins: Pins) -> None:
    slave = claim_core(tmp_path, allowed=[0, 1, 2])
    w = CoreWatch(
        "master", CoreClaim(None, ""), root=tmp_path, allowed=[0, 1, 2], wait_s=lambda: 0.0
    )
    assert w.start() == "tick core: threads on CPU 0,1, off the claimed CPU 2"
    assert pins == [({0, 1}, {0, 1})]
    assert w.poll(0.0) is None  # unchanged
    slave.release()
    p = tick_core.WATCH_PERIOD_S
    assert w.poll(p) == "tick core: no core claimed now, threads left to the scheduler"
    assert pins[-1] == ({0, 1, 2}, {0, 1, 2})


@needs_two
def test_a_lockstep_run_pins_the_slave_and_keeps_the_master_off_its_core(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The real two processes (``mmt run``), with claims of their own (no other run's)."""
    from mmt.scenarios.registry import resolve_scenario
    from mmt.scenarios.runner import run_scenario

    monkeypatch.setenv("MMT_CORE_CLAIMS", str(tmp_path / "claims"))
    monkeypatch.setenv("MMT_TICK_CORE", "1")
    scn = resolve_scenario("free_space_fast").with_overrides(duration_s=1.0)
    out = run_scenario(scn, run_dir=tmp_path / "run", rerun=["off"], quiet=True)
    assert out.ok, out.failure
    slave = json.loads((tmp_path / "run" / "node_slave.json").read_text())["extra"]
    master = json.loads((tmp_path / "run" / "node_master.json").read_text())["extra"]
    last = CPUS[-1]
    assert slave["tick_core"].startswith(f"tick core: tick thread on CPU {last}"), slave
    assert master["tick_core"].endswith(f"off the claimed CPU {last}"), master
    assert 0.0 <= slave["run_queue_wait_frac"] and 0.0 <= master["run_queue_wait_frac"]
    assert claimed_by_others(CPUS, tmp_path / "claims") == set()  # released at exit


def test_threads_started_before_pinning_are_all_moved(tmp_path: Path) -> None:
    """``_pin_all`` walks /proc/self/task: a thread's own mask is read back (child process)."""
    if len(CPUS) < 2 or not Path("/proc/self/task").is_dir():
        pytest.skip("needs Linux and 2 CPUs")
    code = (
        textwrap.dedent(
            """
        import os, threading
        from mmt.runtime.tick_core import _pin_all
        ev = threading.Event()
        ts = [threading.Thread(target=ev.wait, daemon=True) for _ in range(3)]
        for t in ts:
            t.start()
        n = _pin_all({LAST}, {FIRST})
        print(n, sorted({c for t in ts for c in os.sched_getaffinity(t.native_id)}))
        """
        )
        .replace("LAST", str(CPUS[-1]))
        .replace("FIRST", str(CPUS[0]))
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    n, cpus = out.stdout.split(" ", 1)
    assert int(n) >= 3 and cpus.strip() == f"[{CPUS[0]}]", out.stdout


def test_under_sched_fifo_the_slave_keeps_its_core_whatever_the_queue(
    tmp_path: Path, pins: Pins
) -> None:
    claim = claim_core(tmp_path, allowed=[0, 1])
    p = tick_core.WATCH_PERIOD_S
    cum = [i * p for i in range(5)]  # queued the whole time: 100 %
    w = CoreWatch(
        "slave", claim, root=tmp_path, allowed=[0, 1], wait_s=_fake_wait(cum), watch_load=False
    )
    w.start()
    assert [w.poll(i * p) for i in range(5)] == [None] * 5
    assert claim.cpu == 1 and pins == [({1}, {0})] and w.unpinned == 0
    claim.release()
