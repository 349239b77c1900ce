"""The points of the default ``mmt sweep delay_sweep`` where a passivity-based scheme
was reported unstable on the steel plate (issue 14), each run exactly as the sweep plans
and runs it (:func:`mmt.scenarios.sweep.plan_points`, :func:`~mmt.scenarios.sweep.run_point`:
a real two-process lockstep run; the sweep's steel script, its holds stretched by the
sweep), with the ground truth of the run's own telemetry.

- ``wave`` at 0 ms, seed 1: the matching dampers' drag (``(b + b_M) ẋ``) slows the
  approach to 31 mm/s, so the first touch comes 0.53 s into the operator's hold; the
  tool rebounds off the plate for one tick there (in-out-in: three contact transitions,
  more than the chatter limit of two) and the onset's force step band-passes to 7.8 N.
  Both were judged as a bouncing hold; the contact itself was steady (0.9 N). The hold is
  now judged from ``settle`` after its first touch, as a contact segment is.
- ``tdpa`` at 2000 ms, seed 1: the slave presses about 76-80 N (the operator 10 N; the
  P-F channel delivers the energy the operator puts in while the handle sinks without
  feedback for a round trip) and reached the slave's force limiter, whose release crept
  the force back to f_max and backed off again: a 64-79 N saw-tooth at 5.7 Hz (hold
  oscillation 7.9 N). With the limiter's release band (L2 in ``mmt.slave.controller``)
  it rests below f_max.
- ``mmt`` at 100 ms, seed 2 (issue 15): the estimator's contact ended in the slave's
  chatter on the plate 0.4 s after the onset; the re-detected contact met a master that
  flagged its kept model, the first-contact guard stood aside for the re-touch, and the
  slave followed the master's handle, which its shifted surface held 1 mm inside the
  plate at 0 N rendered: 26 N, peak / steady 2.92 (``mmt.slave.contact_guard`` G5-G8).
- ``tdpa`` at 4 and 10 ms, seed 1 (2026-12-15: unstable at 4 / 6 ms in all 3 seeds, 10 ms
  in seeds 1 and 3, 14 ms in seeds 1 and 2; stable at 20 and 30 ms): the contact began
  with full energy stores (10.5 + 5.5 mJ banked at the move's overshoot impact), so the
  master PC never acted and its damping memory stayed at 0; the undamped P-F loop on the
  steel grew into an 11 Hz bounce (0-19 N, the tool leaving the plate each cycle; 4 ms:
  hold oscillation 10.6 N, 20 transitions; 10 ms: 5.5 N, 3 transitions), paid from the
  stores (the channel's net output at both ports 13 mJ over the hold), until they were
  empty 0.7 s later. The memory now also rises towards a smaller damper when the
  contact's net output at the master exceeds 1 mJ (T14 in ``mmt.core.tdpa``).
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import pytest

from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.sweep import SweepPoint, plan_points, run_point
from tests._sweep_slice import delay_sweep_slice

pytestmark = pytest.mark.slow

#: J: float rounding of the per-tick power sums (as tests/test_passivity_schemes.py)
ENERGY_TOL_J = 1e-6

POINTS = {
    "wave_0": ("wave", 0.0, 1),
    "tdpa_2000": ("tdpa", 2000.0, 1),
    "tdpa_4": ("tdpa", 4.0, 1),
    "tdpa_10": ("tdpa", 10.0, 1),
}
#: MMT points (no passivity channel to check)
MMT_POINTS = {"mmt_100_s2": ("mmt", 100.0, 2)}


def _point(controller: str, rt_ms: float, seed: int) -> SweepPoint:
    """The sweep's point; a round trip the default grid does not run (4, 10 ms) is
    planned from the full grid at that round trip (``mmt sweep delay_sweep --full-grid``
    with ``round_trip_delays_ms`` set to it)."""
    scn = resolve_scenario("delay_sweep")
    assert scn.sweep is not None
    if rt_ms not in scn.sweep.round_trip_delays_ms:
        scn = delay_sweep_slice(round_trip_delays_ms=(rt_ms,))
    pts = [
        p
        for p in plan_points(scn)
        if p.script == "steel_plate"
        and p.controller == controller
        and p.round_trip_ms == rt_ms
        and p.seed == seed
    ]
    assert len(pts) == 1, pts
    return pts[0]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    tmp = tmp_path_factory.mktemp("sweep_points")

    def one(name: str) -> dict[str, Any]:
        p = _point(*{**POINTS, **MMT_POINTS}[name])
        fig = run_point(p, tmp / p.label)
        rep = json.loads((tmp / p.label / "report.json").read_text())
        return {"fig": fig, "rep": rep, "dir": tmp / p.label}

    with ThreadPoolExecutor(2) as ex:
        futs = {k: ex.submit(one, k) for k in {**POINTS, **MMT_POINTS}}
        return {k: f.result() for k, f in futs.items()}


@pytest.mark.parametrize("name", list(POINTS))
def test_sweep_point_stable_and_passive(runs: dict[str, dict[str, Any]], name: str) -> None:
    fig, rep = runs[name]["fig"], runs[name]["rep"]
    assert fig["contact_made"] and fig["outcome"] == "completed", fig
    assert fig["stable"], (rep["contacts"], rep["holds"])
    assert all(h["stable"] for h in rep["holds"]), rep["holds"]
    assert fig["channel_energy_J"] <= ENERGY_TOL_J, rep["channel_energy"]


def test_wave_point_touches_inside_the_hold_with_the_impact_rebound(
    runs: dict[str, dict[str, Any]],
) -> None:
    """The condition that made the hold look unstable is still there (the test reproduces
    it, not a gentler run): the first touch lies inside the operator's hold and starts
    with a one-tick rebound; after it the contact does not leave the plate again."""
    r = runs["wave_0"]
    s = np.load(r["dir"] / "telemetry_slave.npz")
    (hold,) = r["rep"]["holds"]
    c = np.asarray(s["contact_object"]) >= 0
    k = np.flatnonzero(c[1:] != c[:-1]) + 1  # transition ticks
    t0 = round(hold["t_start_s"] / 1e-3)
    t1 = round(hold["t_end_s"] / 1e-3)
    inside = k[(k > t0) & (k < t1)]
    assert inside.size == 3 and inside[2] - inside[0] <= 3, inside  # in, out (a tick), in
    assert hold["chatter_transitions"] == 0 and hold["oscillation_N"] < 2.0, hold


def test_tdpa_point_rests_at_the_force_limit_without_a_saw_tooth(
    runs: dict[str, dict[str, Any]],
) -> None:
    """The slave's force limiter is what this run reaches (the test can tell: it latches
    for thousands of ticks), and the plate force over the last 2 s of the hold stays
    within 2 N (it was a 64-79 N saw-tooth)."""
    r = runs["tdpa_2000"]
    s = np.load(r["dir"] / "telemetry_slave.npz")
    assert int(np.sum(s["force_limited"])) > 1000
    (hold,) = r["rep"]["holds"]
    t1 = round(hold["t_end_s"] / 1e-3)
    f = np.asarray(s["f_true_N"])[t1 - 2000 : t1, 2]
    assert np.ptp(f) < 2.0, (f.min(), f.max())
    assert hold["oscillation_N"] < 4.0, hold


def test_mmt_re_touch_does_not_follow_a_handle_inside_the_plate(
    runs: dict[str, dict[str, Any]],
) -> None:
    """Seed 2 at 100 ms (module doc): from the impact window's end (50 ms) to 0.5 s after
    the first touch the slave presses no harder than the guard's 3 N latch and its
    overshoot (it was 26 N: the re-touch followed the handle 1 mm into the plate), and
    the contact's peak / steady stays below 1.5 (was 2.92; issue 15's bound, 1.2, is on
    the median over seeds)."""
    r = runs["mmt_100_s2"]
    fig = r["fig"]
    assert fig["stable"] and fig["contact_made"], fig
    s = np.load(r["dir"] / "telemetry_slave.npz")
    t = np.asarray(s["t_s"])
    t_on = float(t[np.argmax(np.asarray(s["pen_true_m"]) > 0.0)])
    w = (t >= t_on + 0.05) & (t <= t_on + 0.5)
    f = np.abs(np.asarray(s["f_meas_N"])[w, 2])
    assert f.max() < 5.0, f.max()
    assert fig["peak_over_steady"] < 1.5, fig["peak_over_steady"]


@pytest.mark.parametrize("name", ["tdpa_4", "tdpa_10"])
def test_tdpa_short_round_trip_hold_stays_on_the_plate(
    runs: dict[str, dict[str, Any]], name: str
) -> None:
    """The condition is still there (the contact starts with banked energy: the master's
    store above 5 mJ at the hold's start) and the hold no longer bounces: the tool stays
    on the plate and the force's peak-to-peak over the hold's last second is below 4 N
    (it was 19-20 N at 4 ms)."""
    r = runs[name]
    m = np.load(r["dir"] / "telemetry_master.npz")
    s = np.load(r["dir"] / "telemetry_slave.npz")
    (hold,) = r["rep"]["holds"]
    t0 = round(hold["t_start_s"] / 1e-3)
    t1 = round(hold["t_end_s"] / 1e-3)
    assert float(np.asarray(m["scheme_observer_J"])[t0, 2]) > 5e-3
    assert hold["in_contact_fraction"] == 1.0, hold
    f = np.asarray(s["f_meas_N"])[t1 - 1000 : t1, 2]
    assert np.ptp(f) < 4.0, (f.min(), f.max())
