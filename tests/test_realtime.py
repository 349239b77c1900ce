"""Issue 3, realtime clock: 1 kHz mean rate over 60 s with both processes, late ticks
reported next to a bare sleep loop's measured on the same machine in the same run, and
the injected delay measured as configured."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.runner import run_scenario

pytestmark = pytest.mark.slow


def test_realtime_holds_1khz_for_60_s_and_measures_its_delay(tmp_path: Path) -> None:
    scn = resolve_scenario("paper_session").with_overrides(duration_s=60.0, delay_ms=(10, 10))
    out = run_scenario(scn, run_dir=tmp_path / "rt", clock="realtime", rerun=["off"], quiet=True)
    assert out.ok, out.failure
    rep = out.report
    assert rep["clock"] == "realtime" and rep["timing"]["sim_s"] == pytest.approx(60.0)
    for role in ("slave", "master"):
        rt = rep["realtime"][role]
        # absolute deadlines: a stall is caught up, so the mean rate stays 1 kHz
        assert rt["mean_rate_hz"] == pytest.approx(1000.0, rel=0.005), (role, rt)
        assert isinstance(rt["late_ticks"], int) and isinstance(rt["bare_loop_late_ticks"], int)
        assert rt["bare_loop"] == "beside the run", (role, rt)
        # the probe was ready before the handshake: it covers the whole tick loop (its
        # start-up overlapped the master's first ticks before, 23 ms of them, and stalled
        # its tick 2 by 11-22 ms)
        node = json.loads((tmp_path / "rt" / f"node_{role}.json").read_text())
        assert node["extra"]["bare_loop_measured_s"] >= node["loop_s"] - 1e-3, (role, node)
    md = (tmp_path / "rt" / "report.md").read_text()
    assert "a bare loop beside the run, same duration" in md
    # actual vs configured delay, one host (common clock): within ±1 ms (median)
    assert rep["delay_measured_ms"]["m2s"] == pytest.approx(10.0, abs=1.0)
    assert rep["delay_measured_ms"]["s2m"] == pytest.approx(10.0, abs=1.0)
