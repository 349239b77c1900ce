"""The telemetry column store (TelemetryStore): append, shapes, atomic save, flush on signal."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from mmt.runtime.telemetry import TelemetryStore


def test_append_and_save(tmp_path: Path) -> None:
    t = TelemetryStore()
    for k in range(5):
        t.append(tick=k, t_s=k * 0.001, p_m=np.arange(3) + k, contact=k % 2 == 0)
    p = t.save(tmp_path / "telemetry_slave.npz", meta=np.array("x"))
    assert not (tmp_path / "telemetry_slave.npz.tmp").exists()
    with np.load(p) as z:
        assert z["tick"].tolist() == [0, 1, 2, 3, 4]
        assert z["p_m"].shape == (5, 3) and z["p_m"][4, 2] == 6
        assert z["contact"].dtype == bool
        assert str(z["meta"]) == "x"
    assert len(t) == 5


def test_row_mismatch() -> None:
    t = TelemetryStore()
    t.append(a=1, b=np.zeros(3))
    with pytest.raises(ValueError, match="keys"):
        t.append(a=1)
    with pytest.raises(ValueError, match="shape"):
        t.append(a=1, b=np.zeros(2))
    t.append(a=1, b=[1.0, 2.0, 3.0])  # a list of the right length is fine ...
    with pytest.raises(ValueError, match="shape"):
        t.append(a=1, b=[1.0])  # ... one that numpy would broadcast is not
    assert len(t) == 2


def test_flush_on_sigterm(tmp_path: Path) -> None:
    out = tmp_path / "t.npz"
    code = textwrap.dedent(
        f"""
        import time
        from mmt.runtime.telemetry import TelemetryStore
        t = TelemetryStore()
        t.flush_on_signals({str(out)!r})
        k = 0
        while True:
            t.append(tick=k)
            k += 1
            if k == 100:
                print("ready", flush=True)
            time.sleep(0.0005)
        """
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout is not None
        assert p.stdout.readline().strip() == "ready"
        time.sleep(0.05)
        p.send_signal(signal.SIGTERM)
        assert p.wait(10) == 128 + signal.SIGTERM
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    with np.load(out) as z:
        ticks = z["tick"]
    assert ticks.size >= 100 and np.array_equal(ticks, np.arange(ticks.size))
    assert not os.path.exists(str(out) + ".tmp")


def test_checkpoints_survive_a_kill_and_a_clean_save_removes_them(tmp_path: Path) -> None:
    from mmt.runtime.telemetry import load_telemetry

    t = TelemetryStore()
    final = tmp_path / "telemetry_slave.npz"
    for k in range(2500):
        t.append(tick=k, f=np.array([k, 0.0, 1.0]))
        if (k + 1) % 1000 == 0:
            t.checkpoint(final)
    # "killed" here: no final file, two parts with the first 2000 rows
    cols = load_telemetry(final)
    assert cols is not None
    np.testing.assert_array_equal(cols["tick"], np.arange(2000))
    assert cols["f"].shape == (2000, 3)
    t.save(final)
    t.remove_checkpoints(final)
    assert not list(tmp_path.glob("*.part*"))
    cols = load_telemetry(final)
    assert cols is not None and len(cols["tick"]) == 2500


def test_blocks_widening_and_checkpoints_across_block_edges(tmp_path: Path) -> None:
    """Rows span several preallocated blocks; a column widens like np.stack would; every
    checkpoint part holds exactly its rows, also across a block edge."""
    from mmt.runtime.telemetry import CHUNK_ROWS, load_telemetry

    t = TelemetryStore()
    n = 2 * CHUNK_ROWS + 123
    final = tmp_path / "telemetry_x.npz"
    cut = CHUNK_ROWS - 7  # the first checkpoint ends inside block 0, the next spans blocks
    for k in range(n):
        # `level` starts int and gets floats later; `flag` starts bool and gets ints
        level: float | int = k if k < 10 else k + 0.5
        flag: bool | int = (k % 2 == 0) if k < 20 else 3
        t.append(tick=k, level=level, flag=flag, p=np.full(3, float(k)), m=np.eye(2) * k)
        if k + 1 in (cut, n - 5):
            t.checkpoint(final)
    cols = t.columns()
    assert cols["tick"].dtype == np.int64 and np.array_equal(cols["tick"], np.arange(n))
    assert cols["level"].dtype == np.float64 and cols["level"][9] == 9 and cols["level"][10] == 10.5
    assert cols["flag"].dtype == np.int64 and cols["flag"][0] == 1 and cols["flag"][25] == 3
    assert cols["p"].shape == (n, 3) and cols["p"][n - 1, 2] == n - 1
    assert cols["m"].shape == (n, 2, 2) and cols["m"][CHUNK_ROWS, 1, 1] == CHUNK_ROWS
    parts = load_telemetry(final)  # the two parts: rows 0 .. n-6
    assert parts is not None and np.array_equal(parts["tick"], np.arange(n - 5))
    assert np.array_equal(parts["p"], cols["p"][: n - 5])


def test_idle_time_checkpoints_match_the_rows(tmp_path: Path) -> None:
    """The realtime loop's checkpoint writer (one piece per tick's slack): a part appears only
    once complete, holds exactly the rows up to its request, and a half-written part is
    finished by ``close``."""
    from mmt.runtime.loop import _IdleCheckpoint
    from mmt.runtime.telemetry import load_telemetry

    t = TelemetryStore()
    final = tmp_path / "telemetry_master.npz"
    w = _IdleCheckpoint(t, final)
    for k in range(2500):
        t.append(tick=k, f=np.array([k, 0.0, 1.0]), ok=bool(k % 2))
        if (k + 1) % 1000 == 0:
            w.request()
        if k in (1001, 2001):  # mid-part (3 columns: 5 steps a part): only the .tmp exists
            assert len(list(tmp_path.glob("*.part*.npz"))) == (k > 2000)
        w.step()  # the slack after tick k
    cols = load_telemetry(final)
    assert cols is not None
    np.testing.assert_array_equal(cols["tick"], np.arange(2000))
    np.testing.assert_array_equal(cols["f"][:, 0], np.arange(2000.0))
    np.testing.assert_array_equal(cols["ok"], np.arange(2000) % 2 == 1)
    w.request()
    w.step()  # begun: the rows up to 2500 taken
    w.close()
    cols = load_telemetry(final)
    assert cols is not None and len(cols["tick"]) == 2500
    assert not list(tmp_path.glob("*.tmp"))


def test_tuples_of_floats_are_stored_directly_and_others_as_before(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A float64 vector column takes a tuple of floats without the checked path (the nodes'
    NaN placeholders, the master's handle pose); a tuple that needs a check still gets it:
    the wrong length raises, ints stay exact, a complex value widens."""
    t = TelemetryStore()
    t.append(v=(1.0, 2.0, 3.0), w=(0.5, 0.5))
    checked: list[object] = []
    slow = TelemetryStore._store_slow

    def spy(self: TelemetryStore, c: object, b: int, i: int, value: object) -> None:
        checked.append(value)
        slow(self, c, b, i, value)

    monkeypatch.setattr(TelemetryStore, "_store_slow", spy)
    t.append(v=(4.0, float("nan"), 6.0), w=(1.5, 2.5))
    assert checked == []  # both stored directly
    t.append(v=(7, 8, 9), w=(1.0, 2j))  # ints and a complex: the checked path
    assert len(checked) == 2
    with pytest.raises(ValueError, match="shape"):
        t.append(v=(1.0, 2.0), w=(1.0, 2.0))
    cols = t.columns()
    assert cols["v"].dtype == np.float64
    np.testing.assert_array_equal(cols["v"], [[1, 2, 3], [4, np.nan, 6], [7, 8, 9]])
    assert cols["w"].dtype == np.complex128 and cols["w"][2, 1] == 2j


def test_idle_checkpoint_copies_one_column_per_slack_and_only_its_rows(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Realtime checkpoints are bounded work per slack: the first step only marks the rows
    (copying all columns there took 0.4–2.4 ms of the slave's slack, and the next tick started
    late), each later step copies one column, and a part across a block edge copies its own
    rows, not the whole blocks it spans."""
    from mmt.runtime import telemetry as tel
    from mmt.runtime.loop import _IdleCheckpoint

    copied: list[int] = []  # rows copied per ``_Column.rows`` call
    joined: list[int] = []  # rows handed to np.concatenate per call
    rows, concat = tel._Column.rows, np.concatenate

    def counting_rows(self: tel._Column, start: int, stop: int) -> np.ndarray:
        out = rows(self, start, stop)
        copied.append(len(out))
        return out

    def counting_concat(parts: list[np.ndarray]) -> np.ndarray:
        joined.append(sum(len(p) for p in parts))
        return concat(parts)

    monkeypatch.setattr(tel._Column, "rows", counting_rows)
    monkeypatch.setattr(tel.np, "concatenate", counting_concat)
    t = TelemetryStore()
    final = tmp_path / "telemetry_slave.npz"
    w = _IdleCheckpoint(t, final)
    start = tel.CHUNK_ROWS - 100  # the part spans the edge of blocks 0 and 1
    for k in range(start + 200):
        t.append(tick=k, p=np.full(3, float(k)), ok=bool(k % 2))
        if k + 1 == start:
            w.request()
            while w._zip is not None or w._pending:  # the first part, written at once
                w.step()
    copied.clear()
    joined.clear()
    w.request()
    per_step = []
    for _ in range(5):  # begin, 3 columns, close
        n = len(copied)
        w.step()
        per_step.append(len(copied) - n)
    assert per_step == [0, 1, 1, 1, 0], per_step
    assert copied == [200, 200, 200] and joined == [200, 200, 200], (copied, joined)
    cols = tel.load_telemetry(final)
    assert cols is not None
    np.testing.assert_array_equal(cols["tick"], np.arange(start + 200))
    np.testing.assert_array_equal(cols["p"][:, 1], np.arange(start + 200.0))
