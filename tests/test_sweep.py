"""Delay sweep acceptance (issue 6): MMT stable at every round trip up to 2000 ms with a
steady-state force error ≤ 10 % up to 1000 ms; the baseline's stability limit found.

The silicone-cube slice of the default ``delay_sweep`` (both original controllers × 9
round trips, one seed, each a real two-process lockstep run) is shared by the run-based
assertions; the whole grid (3 objects × every registered scheme × 3 seeds) is
benchmarks/bench_sweep.py.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import pytest

from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.sweep import run_sweep, stability_limit_ms
from tests._sweep_slice import delay_sweep_slice

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("sweep") / "delay_sweep"
    # the suite's slice of the default grid (the whole grid, 3 objects x every scheme x
    # 3 seeds, is benchmarks/bench_sweep.py): the cube, both original schemes, the issue-6
    # delays, one seed
    scn = delay_sweep_slice(
        scripts=("silicone_cube",),
        controllers=("mmt", "admittance_ff"),
        round_trip_delays_ms=(0.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0),
        seeds=(8,),
    )
    res = run_sweep(scn, out, jobs=2, rerun=["off"])
    assert (out / "sweep.json").is_file() and (out / "sweep.md").is_file()
    assert (out / "sweep.png").is_file()
    assert json.loads((out / "sweep.json").read_text())["points"] == res["points"]
    return res


def _points(res: dict[str, Any], controller: str) -> list[dict[str, Any]]:
    return sorted(
        (p for p in res["points"] if p["controller"] == controller),
        key=lambda p: p["round_trip_ms"],
    )


def test_grid_is_the_issue_grid(sweep: dict[str, Any]) -> None:
    for c in ("mmt", "admittance_ff"):
        rtts = [p["round_trip_ms"] for p in _points(sweep, c)]
        assert rtts == [0, 10, 20, 50, 100, 200, 500, 1000, 2000]
        assert all(p["outcome"] == "completed" for p in _points(sweep, c))


def test_mmt_is_stable_at_every_delay(sweep: dict[str, Any]) -> None:
    bad = [p["round_trip_ms"] for p in _points(sweep, "mmt") if not p["stable"]]
    assert bad == []


def test_mmt_force_error_within_the_jnd_up_to_one_second(sweep: dict[str, Any]) -> None:
    for p in _points(sweep, "mmt"):
        if p["round_trip_ms"] <= 1000:
            assert p["force_error_ss_pct"] is not None
            assert p["force_error_ss_pct"] <= 10.0, p


def test_mmt_force_overshoot_is_small_up_to_one_second(sweep: dict[str, Any]) -> None:
    """The slave's force peak over a contact stays within 20 % of its steady force up to
    500 ms round trip. At 1 s the master sinks into the too-soft model learned from the
    guarded first touch and its own rendered force overshoots; the guard keeps the slave
    within a JND of that (``f_rendered_N``), so the peak stays under 1.5x (it was 2.4x
    when the slave followed the master's position alone)."""
    for p in _points(sweep, "mmt"):
        if p["round_trip_ms"] <= 1000:
            bound = 1.2 if p["round_trip_ms"] <= 500 else 1.5
            assert p["peak_over_steady"] is not None and p["peak_over_steady"] <= bound, p


def test_baseline_stability_limit_is_found_and_reported(sweep: dict[str, Any]) -> None:
    limit = sweep["stability_limit_round_trip_ms"]["silicone_cube"]["admittance_ff"]
    computed = stability_limit_ms(_points(sweep, "admittance_ff"))
    assert limit == (None if computed is None else ("inf" if math.isinf(computed) else computed))
    # the force-exchange loop closes over the network: it breaks down inside the grid,
    # at a small delay (the paper's gains), while MMT is stable everywhere
    assert isinstance(limit, float) and 10.0 <= limit <= 100.0, limit
    assert any(not p["stable"] for p in _points(sweep, "admittance_ff"))


def test_stability_limit_definition() -> None:
    pts = [
        {"round_trip_ms": 0.0, "stable": True},
        {"round_trip_ms": 50.0, "stable": True},
        {"round_trip_ms": 100.0, "stable": False},
        {"round_trip_ms": 200.0, "stable": True},
    ]
    assert stability_limit_ms(pts) == 50.0
    assert stability_limit_ms(pts[2:3]) is None
    assert math.isinf(stability_limit_ms(pts[:2]) or 0.0)
    # a point without contact tested nothing: it ends the stable range
    assert stability_limit_ms([{**pts[0], "contact_made": False}, pts[1]]) is None


def test_plan_covers_every_registered_controller_and_stretches_holds() -> None:
    from mmt import schemes
    from mmt.scenarios.sweep import plan_points

    scn = resolve_scenario("delay_sweep")
    grid = scn.sweep
    assert grid is not None and grid.controllers == ()  # unset: the registry decides
    pts = plan_points(scn)
    names = {p.controller for p in pts}
    assert names == set(schemes.names())
    assert {p.script for p in pts} == {"steel_plate", "silicone_cube", "foam_block"}
    assert len(grid.seeds) >= 3 and {p.seed for p in pts} == set(grid.seeds)
    assert max(p.round_trip_ms for p in pts) == 2000.0 and min(p.round_trip_ms for p in pts) == 0
    # the reduced default grid: MMT everywhere; every other controller on the paper's two
    # objects at both ends of the range, every seed
    n_seeds, n_rtt = len(grid.seeds), len(grid.round_trip_delays_ms)
    assert grid.full_controllers == ("mmt",)
    for c in names:
        mine = [p for p in pts if p.controller == c]
        if c == "mmt":
            assert len(mine) == 3 * n_rtt * n_seeds
        else:
            assert {p.script for p in mine} == {"steel_plate", "silicone_cube"}
            assert {p.round_trip_ms for p in mine} == {0.0, 2000.0}
            assert len(mine) == 2 * 2 * n_seeds
    full = plan_points(dataclasses.replace(scn, sweep=grid.full_grid()))
    assert len(full) == 3 * len(names) * n_rtt * n_seeds
    assert len({p.label for p in pts}) == len(pts)
    for p in full:
        holds = [g for g in p.scenario.master.operator.segments if g.kind == "hold"]
        assert holds and all(g.duration_s >= 2.0 + 2 * p.round_trip_ms / 1e3 - 1e-9 for g in holds)
        assert p.scenario.seed == p.seed and p.scenario.controller == p.controller
        assert p.scenario.link.m2s.delay_ms == p.scenario.link.s2m.delay_ms == p.round_trip_ms / 2


def test_cells_are_medians_over_seeds_and_no_contact_fails() -> None:
    from mmt.scenarios.sweep_stats import summarise_cells

    def pt(seed: int, err: float | None, contact: bool = True) -> dict[str, Any]:
        return {
            "script": "x", "controller": "mmt", "round_trip_ms": 10.0, "seed": seed,
            "stable": True, "contact_made": contact, "outcome": "completed",
            "force_error_ss_pct": err, "models": ["kv"] if contact else [],
        }  # fmt: skip

    (c,) = summarise_cells([pt(1, 3.0), pt(2, 1.0), pt(3, 10.0)])
    assert c["force_error_ss_pct"] == {"median": 3.0, "min": 1.0, "max": 10.0, "n": 3}
    assert c["n_seeds"] == 3 and c["stable"] and c["stable_seeds"] == 3
    (c,) = summarise_cells([pt(1, 3.0), pt(2, None, contact=False), pt(3, 5.0)])
    assert not c["stable"] and c["stable_seeds"] == 2 and c["contact_seeds"] == 2
    assert c["force_error_ss_pct"]["n"] == 2 and c["force_error_ss_pct"]["median"] == 4.0


# ------------------------------------------------------- phantom figures (issue 13)
RTTS = (0, 10, 20, 50, 100, 200, 500, 1000, 2000)
#: points that break issue 13's acceptance today (docs/phantom_baseline.md): the
#: force-exchange baseline renders the slave's delayed measured force after it left contact
PHANTOM_TODAY = {("admittance_ff", r) for r in (50, 100, 200, 500, 1000, 2000)}
RENDERS_LATE_FORCE = pytest.mark.xfail(
    strict=True,
    reason="the force-exchange baseline renders the slave's measured force one s2m delay "
    "late, so for a round trip after each release it renders force while the slave is in "
    "free space, by construction (no model, nothing to confirm)",
)


def test_every_point_has_phantom_figures(sweep: dict[str, Any]) -> None:
    for p in sweep["points"]:
        ph = json.loads((Path(p["run_dir"]) / "report.json").read_text())["phantom"]
        assert p["phantom_max_N"] == ph["max_force_N"] >= 0.0, p
        assert p["phantom_impulse_Ns"] == ph["impulse_Ns"] >= 0.0, p
        assert p["false_contacts"] == ph["false_contact_count"], p
        assert p["false_contacts_over_20ms"] == ph["false_contacts_over_20ms"], p
        assert p["detection_latency_ms"] == ph["detection_latency_ms"], p
        assert ph["true_contacts"], p  # the cube is touched at every point


@pytest.mark.parametrize(
    ("controller", "rtt"),
    [
        pytest.param(c, r, marks=[RENDERS_LATE_FORCE] if (c, r) in PHANTOM_TODAY else [])
        for c in ("mmt", "admittance_ff")
        for r in RTTS
    ],
)
def test_issue13_acceptance(sweep: dict[str, Any], controller: str, rtt: int) -> None:
    """Largest phantom force ≤ 0.5 N, no false declaration > 20 ms, contacts seen ≤ 50 ms."""
    (p,) = [q for q in _points(sweep, controller) if q["round_trip_ms"] == rtt]
    assert p["phantom_max_N"] <= 0.5, p
    assert p["false_contacts_over_20ms"] == 0, p
    assert p["contacts_undetected"] == 0 and p["detection_latency_max_ms"] <= 50.0, p


def test_points_run_longest_first_and_results_keep_grid_order(tmp_path: Path) -> None:
    """The pool gets the longest points first; sweep.json keeps grid order."""
    from mmt.scenarios.sweep import longest_first, plan_points

    scn = resolve_scenario("delay_sweep")
    pts = plan_points(scn)
    order = longest_first([(p, tmp_path) for p in pts])
    lengths = [pts[i].scenario.run_duration_s for i in order]
    assert sorted(order) == list(range(len(pts)))
    assert lengths == sorted(lengths, reverse=True) and lengths[0] > lengths[-1]


def test_reduced_grid_is_checked() -> None:
    from mmt.core.errors import ConfigError
    from mmt.scenarios.config import SweepConfig

    with pytest.raises(ConfigError, match="reduced_round_trip_delays_ms"):
        SweepConfig(round_trip_delays_ms=(0.0, 100.0), reduced_round_trip_delays_ms=(-5.0,))
    with pytest.raises(ConfigError, match="controller"):
        SweepConfig(full_controllers=("nope",))  # type: ignore[arg-type]
    g = SweepConfig(
        round_trip_delays_ms=(0.0, 100.0), full_controllers=("mmt",),
        reduced_round_trip_delays_ms=(100.0,),
    )  # fmt: skip
    assert g.delays_for("mmt") == (0.0, 100.0) and g.delays_for("tdpa") == (100.0,)
    assert g.full_grid().delays_for("tdpa") == (0.0, 100.0)


def test_traffic_counts_come_from_the_ticks() -> None:
    """msgs/s: what the sender's ticks emitted (deterministic in lockstep); the link's
    end-of-run counter beside it; estimates: the slave's per-tick count."""
    from mmt.scenarios.report import traffic

    node_m = {"outbound": {"sent": 4900}, "link_stats": {"msgs_tx": 4880, "msg_bytes_tx": 1000}}
    node_s = {
        "outbound": {"sent": 4900},
        "link_stats": {"msgs_tx": 4894, "msg_bytes_tx": 2000},
        "extra": {"estimates_sent": 490},
    }
    t = traffic(node_m, node_s, 4.9)
    assert t["m2s"]["msgs"] == 4900 and t["m2s"]["msgs_per_s"] == pytest.approx(1000.0)
    assert t["m2s"]["link_msgs_per_s"] == pytest.approx(4880 / 4.9)
    assert t["s2m"]["estimates_per_s"] == pytest.approx(100.0)


def test_reduced_grid_limits_name_only_what_ran() -> None:
    """A controller that did not run a script has no stability limit there (not ``inf``);
    one that ran fewer round trips says which."""
    from mmt.scenarios.config import SweepConfig
    from mmt.scenarios.sweep import _markdown, summarise_sweep

    def pt(ctl: str, script: str, rtt: float) -> dict[str, Any]:
        return {
            "script": script, "controller": ctl, "round_trip_ms": rtt, "seed": 1,
            "stable": True, "contact_made": True, "outcome": "completed", "models": ["kv"],
        }  # fmt: skip

    pts = [pt("mmt", s, r) for s in ("a", "b") for r in (0.0, 100.0)] + [pt("tdpa", "a", 0.0)]
    grid = SweepConfig(round_trip_delays_ms=(0.0, 100.0), controllers=("mmt", "tdpa"))
    res = summarise_sweep("x", pts, grid)
    lim = res["stability_limit_round_trip_ms"]
    assert lim["a"] == {"mmt": "inf", "tdpa": "inf"} and lim["b"] == {"mmt": "inf"}
    md = _markdown({**res, "wall_s": 1.0})
    assert "- a / tdpa: inf ms (ran at 0 ms only)" in md and "b / tdpa" not in md


def test_points_carry_every_controllers_comparison_figures(tmp_path: Path) -> None:
    """Issue 14: perceived stiffness, drift and channel energy (the evaluation's "metrics")
    reach each sweep point, its cell's median [min–max] and a column of sweep.md."""
    from mmt.scenarios.config import SweepConfig
    from mmt.scenarios.sweep import SweepPoint, _markdown, point_figures, summarise_sweep

    def rep(frac: float, drift: float, energy: float) -> dict[str, Any]:
        return {
            "outcome": "completed", "stable": True, "contacts": [{"model": "kv"}],
            "metrics": {
                "perceived_stiffness_frac": frac, "drift_median_mm": drift,
                "drift_max_mm": 2 * drift, "channel_energy_generated_J": energy,
            },
        }  # fmt: skip

    scn = resolve_scenario("steel_plate")
    pts = [
        point_figures(SweepPoint("a", "wave", 100.0, seed, scn), rep(f, d, e), tmp_path)
        for seed, (f, d, e) in enumerate([(0.08, 4.9, 0.0), (0.10, 5.1, 0.0), (0.09, 5.0, 0.0)])
    ]
    assert pts[0]["perceived_stiffness_pct"] == pytest.approx(8.0)
    assert (pts[0]["drift_median_mm"], pts[0]["drift_max_mm"]) == (4.9, 9.8)
    grid = SweepConfig(round_trip_delays_ms=(100.0,), controllers=("wave",))
    res = summarise_sweep("x", pts, grid)
    cell = res["cells"][0]
    assert cell["perceived_stiffness_pct"]["median"] == pytest.approx(9.0)
    assert cell["perceived_stiffness_pct"]["min"] == pytest.approx(8.0)
    md = _markdown({**res, "wall_s": 1.0})
    assert "| perceived K % | drift median / max mm | channel energy J |" in md
    assert "| 9 [8–10] | 5.00 [4.90–5.10] / 10.00 [9.80–10.20] | 0.000 |" in md
