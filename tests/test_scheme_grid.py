"""Issue 14's acceptance over the issue's table delays: ``wave`` and ``tdpa`` stable on
the steel plate and the silicone cube at round trips 0 / 100 / 500 / 1000 / 2000 ms, the
channel energy they generate ≤ :data:`ENERGY_TOL_J` at every point; both stable and
passive over the lossy, jittery link; MMT's perceived stiffness on the steel plate at 0 ms.

The points are the default ``delay_sweep``'s (its steel and silicone scripts, the holds
stretched by the sweep to 2 s plus two round trips), each a real two-process lockstep run
(:func:`mmt.scenarios.sweep.run_sweep`, one seed, rerun off); the ground truth is each
run's own telemetry (the simulated contact, the logged port powers). The default sweep
runs these two schemes only at 0 and 2000 ms (its reduced grid); here they run every
table delay. Perceived stiffness and force error are reported per point (printed), not
bounded: under delay they are the schemes' transparency figures, not a pass mark. At
0 ms the wave scheme reads 61 % on this steel script, whose first touch falls inside the
hold (tests/test_delay_sweep_points.py); the ≥ 80 % item is judged on the
``steel_plate`` scenario's press (wave 87 %; wave and tdpa in
tests/test_passivity_schemes.py, mmt below).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from mmt.scenarios.sweep import run_sweep
from tests._runs import LockstepRuns
from tests._sweep_slice import delay_sweep_slice
from tests.test_passivity_schemes import ENERGY_TOL_J

pytestmark = pytest.mark.slow

SCRIPTS = ("steel_plate", "silicone_cube")
CONTROLLERS = ("wave", "tdpa")
RTTS = (0.0, 100.0, 500.0, 1000.0, 2000.0)  # the issue's table
#: one seed of the sweep's three (seed 1's plate points wave 0 ms and tdpa 2000 ms are
#: tests/test_delay_sweep_points.py)
SEED = 2


@pytest.fixture(scope="module")
def grid(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("scheme_grid") / "delay_sweep"
    scn = delay_sweep_slice(
        scripts=SCRIPTS, controllers=CONTROLLERS, round_trip_delays_ms=RTTS, seeds=(SEED,)
    )
    res = run_sweep(scn, out, jobs=2, rerun=["off"])
    print(f"\nscheme grid: {len(res['points'])} points, {res['wall_s']:.1f} s wall")
    print("| script | controller | rtt ms | stable | energy J | perceived K % | force err % |")
    for p in res["points"]:
        k, e = p["perceived_stiffness_pct"], p["force_error_ss_pct"]
        print(
            f"| {p['script']} | {p['controller']} | {p['round_trip_ms']:.0f} | {p['stable']} "
            f"| {p['channel_energy_J']:.3g} | {'–' if k is None else f'{k:.0f}'} "
            f"| {'–' if e is None else f'{e:.1f}'} |"
        )
    return res


def _point(res: dict[str, Any], script: str, controller: str, rtt: float) -> dict[str, Any]:
    (p,) = [
        q
        for q in res["points"]
        if q["script"] == script and q["controller"] == controller and q["round_trip_ms"] == rtt
    ]
    return p


def test_grid_is_the_issue_table(grid: dict[str, Any]) -> None:
    got = sorted((p["script"], p["controller"], p["round_trip_ms"]) for p in grid["points"])
    assert got == sorted((s, c, r) for s in SCRIPTS for c in CONTROLLERS for r in RTTS)
    assert all(p["seed"] == SEED for p in grid["points"])


@pytest.mark.parametrize("rtt", RTTS)
@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("script", SCRIPTS)
def test_stable_and_passive(grid: dict[str, Any], script: str, controller: str, rtt: float) -> None:
    p = _point(grid, script, controller, rtt)
    assert p["outcome"] == "completed" and p["contact_made"], p
    assert p["stable"], p
    assert p["channel_energy_J"] is not None and p["channel_energy_J"] <= ENERGY_TOL_J, p
    # the observer saw real power flows (it can fail): energy went in at the master
    energy = json.loads((Path(p["run_dir"]) / "report.json").read_text())["channel_energy"]
    assert energy["master_absorbed_J"] > 1e-3, energy


def test_stability_limits_are_the_whole_range(grid: dict[str, Any]) -> None:
    lim = grid["stability_limit_round_trip_ms"]
    assert {s: lim[s] for s in SCRIPTS} == {s: {c: "inf" for c in CONTROLLERS} for s in SCRIPTS}


# ------------------------------------------------------------ perceived stiffness, 0 ms


def test_mmt_perceived_stiffness_at_zero_delay(lockstep_runs: LockstepRuns) -> None:
    """≥ 80 % of the true series stiffness on the steel plate at 0 ms for every scheme
    transparent there: tdpa and wave are tests/test_passivity_schemes.py, this is mmt
    (the session's ``steel_plate`` run, no delay). admittance_ff is not transparent at
    0 ms: unstable on the plate at the paper's gains (tests/test_scenarios.py,
    ``test_controller_comparison_shows_what_the_paper_found``)."""
    out = lockstep_runs.get("steel_plate")
    assert out.ok, out.failure
    m = out.report["metrics"]
    assert out.report["contacts"] and m["stable"], out.report["contacts"]
    frac = m["perceived_stiffness_frac"]
    assert frac is not None and 0.8 <= frac <= 1.2, frac


# ------------------------------------------------------------------- lossy, jittery link

LOSSY = [LockstepRuns.key("lossy_link", c) for c in CONTROLLERS]


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_stable_and_passive_over_the_lossy_link(
    lockstep_runs: LockstepRuns, controller: str
) -> None:
    """``lossy_link`` (20 ± 10 ms, 10 % loss in bursts, reordering, 2 % duplicates; the
    paper session's press on the plate then the cube): both objects touched, stable, the
    channel generates no energy."""
    lockstep_runs.prefetch(LOSSY)  # both at once on the session's two-worker pool
    out = lockstep_runs.get("lossy_link", controller)
    assert out.ok, out.failure
    rep = out.report
    assert {c["object"] for c in rep["contacts"]} == {"steel_plate", "silicone_cube"}, rep
    assert rep["metrics"]["stable"], (rep["contacts"], rep["holds"])
    assert rep["metrics"]["channel_energy_generated_J"] <= ENERGY_TOL_J, rep["channel_energy"]
    assert rep["channel_energy"]["master_absorbed_J"] > 1e-3, rep["channel_energy"]
