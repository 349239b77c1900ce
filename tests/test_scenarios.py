"""Scenario acceptance (issue 6), each a real two-process lockstep run over Zenoh.

Ground truth comes from the scenario itself: the materials the slave's simulated world
is made of, and the series stiffness k_r·k_o/(k_r + k_o) where a compliant tool is used.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mmt.scenarios.config import ScenarioConfig
from mmt.scenarios.registry import registered, resolve_scenario
from mmt.scenarios.runner import RunOutcome, run_scenario
from tests._runs import LockstepRuns

pytestmark = pytest.mark.slow


def _run(scn: ScenarioConfig, out: Path, **kw: Any) -> RunOutcome:
    outcome = run_scenario(scn, run_dir=out, clock="lockstep", rerun=["off"], quiet=True, **kw)
    assert outcome.ok, f"{outcome.failure}: see {out}"
    return outcome


def _ok(outcome: RunOutcome) -> RunOutcome:
    assert outcome.ok, f"{outcome.failure}: see {outcome.run_dir}"
    return outcome


def _contact(rep: dict[str, Any], obj: str) -> dict[str, Any]:
    found = [c for c in rep["contacts"] if c["object"] == obj]
    assert len(found) == 1, [c["object"] for c in rep["contacts"]]
    return found[0]


# paper_session, estimation_limit: session fixtures in conftest.py (shared with
# test_published_figures.py)


def test_every_registered_scenario_loads_and_runs_briefly(tmp_path: Path) -> None:
    names = registered()
    assert {"paper_session", "steel_plate", "silicone_cube", "controller_comparison"} <= set(names)
    assert {"estimation_limit", "delay_sweep", "lossy_link", "mismatch"} <= set(names)
    for name in names:
        scn = resolve_scenario(name).with_overrides(duration_s=0.3)
        rep = _run(scn, tmp_path / name).report
        assert rep["timing"]["sim_s"] == pytest.approx(0.3)
        with np.load(tmp_path / name / "telemetry_slave.npz") as z:
            for key in ("p_tip_m", "f_meas_N", "est_theta_kv", "est_theta_hc"):
                assert np.all(np.isfinite(z[key])), (name, key)
        with np.load(tmp_path / name / "telemetry_master.npz") as z:
            assert np.all(np.isfinite(z["p_handle_m"])) and np.all(np.isfinite(z["f_ve_N"]))


def test_paper_session_mmt_reproduces_and_beats_the_paper(paper_session: dict[str, Any]) -> None:
    rep = paper_session
    plate = _contact(rep, "steel_plate")
    cube = _contact(rep, "silicone_cube")
    assert plate["model"] == "kv" and cube["model"] == "hc"
    # the paper: 1.16 % and 1.67 %
    assert plate["nrmse_pct"] <= 1.0 and cube["nrmse_pct"] <= 1.0
    assert plate["convergence_s"] <= 0.5 and cube["convergence_s"] <= 1.0
    # half the force JND
    assert plate["force_error_ss_pct"] <= 5.0 and cube["force_error_ss_pct"] <= 5.0
    assert rep["stable"] and plate["stable"] and cube["stable"]
    # robot-limited stiffness on steel (paper: ≈ 17 kN/m): the series stiffness
    k_series = plate["truth"]["K_series"]
    assert abs(plate["estimate"]["K"] - k_series) / k_series <= 0.05


def test_paper_session_parameters_match_the_simulated_truth(paper_session: dict[str, Any]) -> None:
    """Estimates against what the kinematics can identify (series truth, see evaluation)."""
    plate = _contact(paper_session, "steel_plate")
    cube = _contact(paper_session, "silicone_cube")
    assert abs(plate["estimate_error"]["K_pct"]) <= 1.0
    # HC: K and n trade off (K δⁿ at δ ≈ 7 mm: Δn = 0.02 moves K by ≈ 10 %)
    assert abs(cube["estimate_error"]["n_abs"]) <= 0.03
    assert abs(cube["estimate_error"]["K_pct"]) <= 10.0
    # the predicted force against the true one (the paper can only use the measured one)
    assert plate["nrmse_truth_pct"] <= 1.0 and cube["nrmse_truth_pct"] <= 1.0


def test_paper_session_run_folder_is_complete(paper_session: dict[str, Any]) -> None:
    assert paper_session["outcome"] == "completed"
    plots = paper_session["plots"]
    assert any("parameters" in p for p in plots) and any("forces" in p for p in plots)
    for key in ("scenario", "controller", "clock", "delay_ms", "stable", "contacts"):
        assert key in paper_session
    for key in ("position_error_mm", "timing"):
        assert set(paper_session[key]) >= ({"median", "max"} if key[0] == "p" else {"wall_s"})
    c = paper_session["contacts"][0]
    for key in ("object", "axis", "model", "stable", "truth", "estimate", "nrmse_pct"):
        assert key in c
    for key in ("convergence_s", "force_error_ss_pct", "onset_force_peak_N"):
        assert key in c
    assert set(c["estimate"]) == {"K", "B", "n"}
    json.dumps(paper_session, allow_nan=False)  # valid JSON: no NaN or inf anywhere


def test_controller_comparison_shows_what_the_paper_found(lockstep_runs: LockstepRuns) -> None:
    """MMT stable on both objects; the force-exchange baseline at the paper's gains stable
    on silicone and not on the steel plate."""
    holds: dict[str, dict[str, bool]] = {}
    for controller in ("mmt", "admittance_ff"):
        rep = _ok(lockstep_runs.get("controller_comparison", controller)).report
        by_object: dict[str, bool] = {}
        for h in rep["holds"]:
            name = h["object"] or "none"
            by_object[name] = by_object.get(name, True) and h["stable"]
        holds[controller] = by_object
    assert holds["mmt"] == {"steel_plate": True, "silicone_cube": True}
    assert holds["admittance_ff"] == {"steel_plate": False, "silicone_cube": True}


#: Issue 13's acceptance: "the existing fidelity figures do not get worse". The figures
#: measured before the persistence test's confirmation (docs/phantom_baseline.md, "After
#: the fix, and the fidelity cost of the confirmation", row "before"), as ``report.md``
#: prints them (2 decimals): NRMSE %, NRMSE vs truth %, convergence s (vs end), force
#: error ss %, peak / steady.
_BEFORE_CONFIRMATION: dict[tuple[str, str], tuple[float, float, float, float, float]] = {
    ("paper_session", "steel_plate"): (0.77, 0.76, 0.50, 2.85, 1.20),
    ("paper_session", "silicone_cube"): (0.64, 0.22, 0.42, 0.67, 1.03),
    ("controller_comparison", "steel_plate"): (0.73, 0.69, 0.26, 2.89, 1.19),
    ("controller_comparison", "silicone_cube"): (0.65, 0.21, 0.62, 0.68, 1.03),
}


@pytest.mark.parametrize(("scenario", "obj"), list(_BEFORE_CONFIRMATION), ids="-".join)
def test_fidelity_figures_not_worse_than_before_the_confirmation(
    lockstep_runs: LockstepRuns, scenario: str, obj: str
) -> None:
    """Lockstep, default seed. On 166f0e6 two steel figures were worse: the controller
    comparison's convergence 0.50 s (the 0.35 s origin refit fitted the hand-over's taps
    deep: mmt.core.estimator, eq. E5) and the paper session's force error 2.94 %."""
    c = _contact(_ok(lockstep_runs.get(scenario)).report, obj)
    keys = (
        "nrmse_pct",
        "nrmse_truth_pct",
        "convergence_s",
        "force_error_ss_pct",
        "peak_over_steady",
    )
    for key, before in zip(keys, _BEFORE_CONFIRMATION[scenario, obj], strict=True):
        got = round(float(c[key]), 2)
        assert got <= before, f"{scenario} {obj} {key}: {got} (before the confirmation: {before})"


def test_estimation_limit_identifies_the_series_stiffness(estimation_limit: dict[str, Any]) -> None:
    scn = resolve_scenario("estimation_limit")
    k_r = scn.slave.tool.mount_stiffness_N_per_m
    k_o = scn.slave.scene.materials["wall"].stiffness
    k_max = k_r * k_o / (k_r + k_o)
    rep = estimation_limit
    wall = _contact(rep, "wall")
    assert wall["model"] == "kv"
    assert abs(wall["estimate"]["K"] - k_max) / k_max <= 0.05
    # and it is far from the wall's own stiffness: the limit is real
    assert wall["estimate"]["K"] < 0.5 * k_o


def test_mismatch_law_stays_finite_and_reports_its_error(lockstep_runs: LockstepRuns) -> None:
    rep = _ok(lockstep_runs.get("mismatch")).report
    foam = _contact(rep, "foam_block")
    assert foam["nrmse_pct"] is not None and np.isfinite(foam["nrmse_pct"])
    assert all(np.isfinite(v) for v in foam["estimate"].values())


def test_same_seed_gives_bit_identical_telemetry(tmp_path: Path) -> None:
    """Issue 3: a two-process lockstep run over Zenoh, twice, same seed: identical."""
    base = resolve_scenario("lossy_link")  # jitter, loss, reordering and duplicates too
    scn = base.with_overrides(duration_s=2.5)
    a = _run(scn, tmp_path / "a")
    b = _run(scn, tmp_path / "b")
    c = _run(dataclasses.replace(scn, seed=scn.seed + 1), tmp_path / "c")
    differs = False
    for role in ("slave", "master"):
        with (
            np.load(a.run_dir / f"telemetry_{role}.npz") as za,
            np.load(b.run_dir / f"telemetry_{role}.npz") as zb,
            np.load(c.run_dir / f"telemetry_{role}.npz") as zc,
        ):
            keys = [k for k in za.files if k not in ("compute_s",)]  # wall-clock timing
            assert set(za.files) == set(zb.files)
            for k in keys:
                np.testing.assert_array_equal(za[k], zb[k], err_msg=f"{role}.{k}")
            differs = differs or any(not np.array_equal(za[k], zc[k]) for k in keys)
    assert differs, "another seed must give another run"
