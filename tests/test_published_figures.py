"""Every figure of the README's results table, held by a test (issue 15).

The table is printed by ``python -m mmt.scenarios.report_table`` from measured runs
(medians over seeds); ``docs/results.json`` keeps each figure's per-seed values. Here the
runs of seed 1 are regenerated (lockstep: the same seed gives the same run) and every
published figure is asserted within its stated margin (``Figure.margin``,
``DELAY_FIGURES``; the table's "test margin" column) of the value published for seed 1.
A figure that drifts by more than its margin fails here until the table is regenerated.
The README's table must be the one ``docs/results.json`` prints.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.report_table import (
    BEGIN,
    DELAY_FIGURES,
    END,
    FIGURES,
    Figure,
    delay_figure_values,
    delay_key,
    markdown,
)
from mmt.scenarios.sweep import plan_points, run_point

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED: dict[str, Any] = json.loads((ROOT / "docs" / "results.json").read_text())
SEED = "1"
#: the delay-sweep points regenerated here (MMT, seed 1): the issue's acceptance ends
DELAY_POINTS = (
    # below 1000 ms the steel plate's touch bounces (the estimator's re-touch and refit
    # fixes, mmt.core.estimator 4a. and eq. E2, are held here)
    ("steel_plate", 0.0),
    ("steel_plate", 100.0),
    ("steel_plate", 500.0),
    ("steel_plate", 1000.0),
    ("silicone_cube", 1000.0),
    ("steel_plate", 2000.0),
    ("silicone_cube", 2000.0),
    ("foam_block", 500.0),  # its residual ran into millions of % before the P⁻¹ projection
)


def _published(fig: Figure) -> Any:
    return PUBLISHED["figures"][fig.key]["per_seed"][SEED]


def _check(got: Any, want: Any, margin: float | None, what: str) -> None:
    if margin is None or isinstance(want, (bool, str)) or want is None:
        assert got == want, f"{what}: measured {got!r}, published {want!r}"
        return
    assert got is not None, f"{what}: not measured (published {want})"
    assert abs(got - want) <= margin, f"{what}: measured {got}, published {want} ± {margin}"


@pytest.mark.parametrize(
    "fig", [f for f in FIGURES if f.source == "paper_session"], ids=lambda f: f.key
)
def test_paper_session_figure(paper_session: dict[str, Any], fig: Figure) -> None:
    _check(fig.get(paper_session), _published(fig), fig.margin, fig.key)


@pytest.mark.parametrize(
    "fig", [f for f in FIGURES if f.source == "estimation_limit"], ids=lambda f: f.key
)
def test_estimation_limit_figure(estimation_limit: dict[str, Any], fig: Figure) -> None:
    _check(fig.get(estimation_limit), _published(fig), fig.margin, fig.key)


@pytest.fixture(scope="module")
def delay_points(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """The regenerated delay-sweep points (MMT, seed 1), two at a time."""
    out = tmp_path_factory.mktemp("delay")
    want = {(sc, rtt) for sc, rtt in DELAY_POINTS}
    pts = [
        p
        for p in plan_points(resolve_scenario("delay_sweep"))
        if p.controller == "mmt" and p.seed == int(SEED) and (p.script, p.round_trip_ms) in want
    ]
    assert len(pts) == len(DELAY_POINTS)
    with ThreadPoolExecutor(max_workers=2) as pool:
        figs = list(pool.map(lambda p: run_point(p, out / p.label), pts))
    return {delay_key(p.script or "", p.round_trip_ms): f for p, f in zip(pts, figs, strict=True)}


@pytest.mark.parametrize(
    ("script", "rtt", "figure"),
    [(sc, rtt, k) for sc, rtt in DELAY_POINTS for k, *_ in DELAY_FIGURES],
)
def test_delay_figure(
    delay_points: dict[str, dict[str, Any]], script: str, rtt: float, figure: str
) -> None:
    key = delay_key(script, rtt)
    margin = {k: m for k, _, _, _, m in DELAY_FIGURES}[figure]
    got = delay_figure_values(delay_points[key])[figure]
    want = PUBLISHED["delay"][key][figure]["per_seed"][SEED]
    _check(got, want, margin, f"{key} {figure}")


#: issue 15's acceptance at the regenerated points, (script, rtt, figure) -> bound; the
#: ones measured out of bounds today are strict expected failures (README: "What the
#: delay table shows against issue 15's acceptance"), so a fix turns them into failures
#: until the mark is removed
ACCEPTANCE: dict[tuple[str, float, str], float] = {
    # steel below 1000 ms (seed 1, before the estimator's re-touch resumption and settled
    # refits: convergence vs truth 0.64 / 1.07 / 0.82 s, NRMSE vs truth 0.96 / 1.78 /
    # 0.85 % at 0 / 100 / 500 ms)
    **{("steel_plate", rtt, "convergence_truth_s"): 0.5 for rtt in (0.0, 100.0, 500.0)},
    **{("steel_plate", rtt, "nrmse_truth_pct"): 1.0 for rtt in (0.0, 100.0, 500.0)},
    **{(sc, 1000.0, "force_error_ss_pct"): 5.0 for sc in ("steel_plate", "silicone_cube")},
    **{(sc, 1000.0, "peak_over_steady"): 1.2 for sc in ("steel_plate", "silicone_cube")},
    **{(sc, 1000.0, "nrmse_truth_pct"): 1.0 for sc in ("steel_plate", "silicone_cube")},
    ("steel_plate", 1000.0, "convergence_truth_s"): 0.5,  # Kelvin-Voigt
    ("silicone_cube", 1000.0, "convergence_truth_s"): 1.0,  # Hunt-Crossley
    ("steel_plate", 1000.0, "K_err_pct"): 2.0,
    ("silicone_cube", 1000.0, "n_err_abs"): 0.03,
    **{(sc, 2000.0, "force_error_ss_pct"): 10.0 for sc in ("steel_plate", "silicone_cube")},
    **{
        (sc, 2000.0, "position_error_settled_mm_median"): 0.1
        for sc in ("steel_plate", "silicone_cube")
    },
}
#: measured out of bounds today (seed 1): the cube's convergence vs truth at 1000 ms,
#: 1.05 s (median 0.50 s): since it counts the contact time from the object's first touch
#: (mmt.scenarios.evaluation), seed 1's first tap of the cube (0.14 s, an HC estimate the
#: re-touch restarts: R1 resumes KV only) counts before the 0.91 s the re-touch needs to
#: bring n within 0.03 (it read 0.91 s from the re-touch).
#: Before the delay work (README, "What the
#: delay table shows against issue 15's acceptance") these were: steel 1000 ms force error
#: 5.30 %, peak / steady 4.99, NRMSE vs truth 1.99 %, convergence 2.38 s, |K err| 3.9 %;
#: cube 1000 ms peak / steady 1.34; steel 2000 ms force error 49.3 %; cube 2000 ms force
#: error 10.9 % and settled position error 12.1 mm; steel 100 ms NRMSE vs truth 2.01 %
#: (1.47 / 1.92 % seeds 2 / 3: the slave's chatter on the plate while the master rendered
#: 0 N, mmt.slave.contact_guard G5-G8). A figure that drifts out of its bound goes back in
#: here (a strict expected failure) with its measured cause.
MISSED_TODAY = {("silicone_cube", 1000.0, "convergence_truth_s")}


def _bounded_cases(
    bounds: dict[tuple[str, float, str], float], missed: set[tuple[str, float, str]], why: str
) -> list[Any]:
    """(script, rtt, figure) cases of ``bounds``; the ``missed`` ones strict xfails."""
    xfail = pytest.mark.xfail(strict=True, reason=why)
    return [pytest.param(*k, marks=[xfail] if k in missed else []) for k in bounds]


@pytest.mark.parametrize(
    ("script", "rtt", "figure"),
    _bounded_cases(ACCEPTANCE, MISSED_TODAY, "issue 15 acceptance, missed today"),
)
def test_delay_point_meets_the_acceptance(
    delay_points: dict[str, dict[str, Any]], script: str, rtt: float, figure: str
) -> None:
    """Issue 15's acceptance (stated per seed here, at seed 1): stable with contact, and
    each figure within its bound."""
    p = delay_points[delay_key(script, rtt)]
    assert p["stable"] and p["contact_made"], p
    assert p[figure] is not None and abs(p[figure]) <= ACCEPTANCE[(script, rtt, figure)], p


def test_readme_table_is_the_published_one() -> None:
    """The README shows what docs/results.json prints (one command made both)."""
    text = (ROOT / "README.md").read_text()
    assert BEGIN in text and END in text
    shown = text.split(BEGIN, 1)[1].split(END, 1)[0].strip()
    assert shown == markdown(PUBLISHED).strip()


def test_every_published_figure_has_seeds_and_a_median() -> None:
    for fig in FIGURES:
        st = PUBLISHED["figures"][fig.key]
        assert st["n"] >= 3, fig.key
        assert SEED in st["per_seed"], fig.key
        if fig.margin is not None:
            assert st["min"] <= st["median"] <= st["max"], fig.key


def test_foam_mismatch_is_stable_and_reports_model_and_residual(
    delay_points: dict[str, dict[str, Any]],
) -> None:
    """Issue 15, foam (outside both model families): stable with contact, the model chosen
    and the residual reported (the residual's value is held by ``test_delay_figure``)."""
    p = delay_points[delay_key("foam_block", 500.0)]
    assert p["stable"] and p["contact_made"], p
    assert (
        p["models"]
        == PUBLISHED["delay"][delay_key("foam_block", 500.0)]["models"]["per_seed"][SEED]
    )
    assert p["residual_pct"] is not None and p["residual_pct"] == p["nrmse_pct"], p


def _median_acceptance() -> dict[tuple[str, float, str], float]:
    """Issue 15's acceptance as the issue states it: on the median over the sweep's seeds."""
    out: dict[tuple[str, float, str], float] = {}
    for sc, conv_s, param in (
        ("steel_plate", 0.5, "K_err_pct"),  # Kelvin-Voigt: K within 2 %
        ("silicone_cube", 1.0, "n_err_abs"),  # Hunt-Crossley: n within 0.03
    ):
        for rtt in (0.0, 100.0, 500.0, 1000.0):
            out[(sc, rtt, "nrmse_truth_pct")] = 1.0
            out[(sc, rtt, "convergence_truth_s")] = conv_s
            out[(sc, rtt, "force_error_ss_pct")] = 5.0
            out[(sc, rtt, "peak_over_steady")] = 1.2
            out[(sc, rtt, param)] = 2.0 if param == "K_err_pct" else 0.03
        out[(sc, 2000.0, "force_error_ss_pct")] = 10.0
        out[(sc, 2000.0, "position_error_settled_mm_median")] = 0.1
    return out


MEDIAN_ACCEPTANCE = _median_acceptance()
#: published medians out of bounds (docs/results.json, seeds 1-3): none. The last one, the
#: silicone cube's contact force peak over steady at 1000 ms, was 1.206 [1.192-1.214]: its
#: shifted surface moved out from 26 mm below the cube at V4's former 15 mm/s minimum rate
#: (mmt.master.virtual_env) instead of 26 mm / 2.5 s, and the force-regulating hand pressed
#: the rendered force to 9.03-9.10 N over its settled 8.0 N; with the minimum at 10 mm/s it
#: cruises at 10.4 mm/s, 8.89-8.93 N, 1.185 [1.183-1.185]. The steel plate at 0 ms was here
#: (1.212 [1.193-1.224]) while the steady force was the steady window's mean, which counted
#: a force still closing in on the hold's 10 N as steady; now 1.120 [1.109-1.132].
MEDIAN_MISSED: set[tuple[str, float, str]] = set()


@pytest.mark.parametrize(
    ("script", "rtt", "figure"),
    _bounded_cases(MEDIAN_ACCEPTANCE, MEDIAN_MISSED, "issue 15: published median missed"),
)
def test_published_median_meets_the_acceptance(script: str, rtt: float, figure: str) -> None:
    """The medians the README publishes (docs/results.json, held to the runs of seed 1 by
    ``test_delay_figure`` and to the README by ``test_readme_table_is_the_published_one``)
    within issue 15's bounds, every seed stable with the material's model."""
    point = PUBLISHED["delay"][delay_key(script, rtt)]
    assert point["stable"]["values"] == ["true"], point["stable"]
    law = "kv" if script == "steel_plate" else "hc"
    assert point["models"]["values"] == [f'["{law}"]'], point["models"]
    st = point[figure]
    assert st["n"] >= 3 and st["median"] is not None, st
    assert abs(st["median"]) <= MEDIAN_ACCEPTANCE[(script, rtt, figure)], st


@pytest.mark.parametrize("rtt", [0.0, 100.0, 500.0, 1000.0, 2000.0])
def test_published_foam_points_are_stable(rtt: float) -> None:
    """Issue 15, foam (mismatch): stable at every delay in every seed, a model chosen."""
    point = PUBLISHED["delay"][delay_key("foam_block", rtt)]
    assert point["stable"]["values"] == ["true"], point["stable"]
    assert point["models"]["values"], point["models"]
