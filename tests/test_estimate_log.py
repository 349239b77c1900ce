"""``mmt estimate`` on synthetic logs with known laws (issue 19): many contacts, rates
50 Hz–10 kHz, noise 0.01–0.5 N, jittered timestamps, re-presses, units, a scan."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from mmt.estimate import estimate_arrays, run_estimate
from mmt.runtime.log_csv import resample_uniform
from tests.synth_logs import Press, hc, kv, make_log, write_csv

K_HC = 8.0 / 0.006**1.4


def _presses() -> list[Press]:
    return [
        Press(kv(20000.0, 30.0), 0.0025),
        Press(hc(K_HC, 0.03 * K_HC, 1.4), 0.006, speed_m_per_s=0.006),
        Press(kv(12000.0, 20.0), 0.003, repress_next=True),  # no release before the next
        Press(kv(12000.0, 20.0), 0.003),
        Press(hc(K_HC, 0.03 * K_HC, 1.7), 0.006, speed_m_per_s=0.006),
    ]


TRUTH = [("kv", 20000.0, None), ("hc", None, 1.4), ("kv", 12000.0, None),
         ("kv", 12000.0, None), ("hc", None, 1.7)]  # fmt: skip


def _check(est, truth, split_index: int | None) -> None:  # type: ignore[no-untyped-def]
    cs = est.contacts
    assert [c.span.axis for c in cs] == [2] * len(truth), [c.as_dict() for c in cs]
    for j, (c, (model, k, n)) in enumerate(zip(cs, truth, strict=True)):
        d = c.as_dict()
        assert d["verdict"] in ("ok", "warning"), d
        assert d["model"] == model, d
        if k is not None:
            assert abs(d["kv"]["K"] / k - 1.0) <= 0.02, d
        if n is not None:
            assert abs(d["hc"]["n"] - n) <= 0.03, d
        assert d["split_from_previous"] == (j == split_index)
        assert d["nrmse_pct"] <= 1.5 * d["batch"]["nrmse_pct"] + 1.0, d  # split ones too
        assert d["nrmse_a_priori_pct"] is not None


@pytest.mark.parametrize(
    ("dt_s", "sigma_N", "jitter"),
    [(0.001, 0.05, 0.3), (0.02, 0.01, 0.2)],
    ids=["1kHz-0.05N-jitter", "50Hz-0.01N-jitter"],
)
def test_many_contacts_known_laws(dt_s: float, sigma_N: float, jitter: float) -> None:
    log = make_log(np.random.default_rng(5), _presses(), dt_s, sigma_N, jitter=jitter)
    t, p, f, rs = resample_uniform(log.t_s, log.p_m, log.f_N)
    assert rs.resampled and rs.max_interval_ratio > 1.5  # the 1.6× interval is reported
    est = estimate_arrays(t, p, f, rs)
    assert abs(max(est.noise.sigma_N) / sigma_N - 1.0) < 0.5  # resampling smooths a bit
    _check(est, TRUTH, split_index=3)


@pytest.mark.parametrize(("dt_s", "jitter"), [(0.0001, 0.3), (0.001, 0.0)], ids=["10kHz", "1kHz"])
def test_high_noise_stiff_contacts(dt_s: float, jitter: float) -> None:
    presses = [
        Press(kv(20000.0, 30.0), 0.0025),
        Press(kv(40000.0, 30.0), 0.002, repress_next=True),
        Press(kv(40000.0, 30.0), 0.002),
    ]
    log = make_log(np.random.default_rng(6), presses, dt_s, 0.5, jitter=jitter)
    t, p, f, rs = resample_uniform(log.t_s, log.p_m, log.f_N)
    est = estimate_arrays(t, p, f, rs)
    _check(est, [("kv", 20000.0, None), ("kv", 40000.0, None), ("kv", 40000.0, None)], 2)


def test_repress_not_split_without_retraction() -> None:
    """Splitting needs the tool to retract: a material change under a held position
    (force drops, position does not) stays one contact."""
    rng = np.random.default_rng(8)
    log = make_log(rng, [Press(kv(20000.0, 30.0), 0.0025, hold_s=2.0)], 0.001, 0.05)
    t, p, f, rs = resample_uniform(log.t_s, log.p_m, log.f_N)
    on = f[:, 2] > 1.0
    mid = np.flatnonzero(on)[on.sum() // 2]
    f[mid:, 2] = np.where(on[mid:], 0.3 * f[mid:, 2], f[mid:, 2])  # softer from here
    est = estimate_arrays(t, p, f, rs)
    assert len(est.contacts) == 1


@pytest.mark.parametrize("seed", [7, 8])
def test_scan_tracks_the_surface(seed: int) -> None:
    """A 10 s scan over a surface whose height changes by 20 mm: the online origin is
    tracked, the result meets the acceptance against the windowed batch optimum, and
    it is flagged as a moving-surface contact (its parameters are not constants)."""
    rng = np.random.default_rng(seed)
    log = make_log(
        rng, [Press(hc(K_HC, 0.03 * K_HC, 1.4), 0.006, hold_s=10.0)], 0.001, 0.05,
        surface_amp_m=0.01, surface_period_s=20.0, scan_speed_m_per_s=0.005,
    )  # fmt: skip
    t, p, f, rs = resample_uniform(log.t_s, log.p_m, log.f_N)
    est = estimate_arrays(t, p, f, rs)
    assert len(est.contacts) == 1
    d = est.contacts[0].as_dict()
    ms = d["moving_surface"]
    assert ms is not None and ms["windows"] >= 10
    true_travel = np.ptp(0.01 * np.sin(2 * np.pi * t[est.contacts[0].idx] / 20.0))
    assert abs(ms["surface_travel_m"] / true_travel - 1.0) < 0.3, ms
    assert d["batch"]["nrmse_pct"] < 5.0  # the windowed batch reference fits the scan
    assert d["nrmse_pct"] <= 1.5 * d["batch"]["nrmse_pct"] + 1.0, d
    assert d["nrmse_a_priori_pct"] <= 1.5 * d["batch"]["nrmse_pct"] + 1.0, d
    codes = {x["code"]: x["severity"] for x in d["flags"]}
    assert codes.get("moving_surface") == "warning" and d["verdict"] != "ok"


def test_scan_without_tracking_is_flagged_not_reported() -> None:
    """The same scan with tracking left off (track_after_s beyond the contact): the
    fixed-origin online result is far off; it must be flagged, never an absurd figure."""
    from mmt.core.log_estimate import LogEstimateConfig

    rng = np.random.default_rng(7)
    log = make_log(
        rng, [Press(hc(K_HC, 0.03 * K_HC, 1.4), 0.006, hold_s=10.0)], 0.001, 0.05,
        surface_amp_m=0.01, surface_period_s=20.0, scan_speed_m_per_s=0.005,
    )  # fmt: skip
    t, p, f, rs = resample_uniform(log.t_s, log.p_m, log.f_N)
    est = estimate_arrays(t, p, f, rs, cfg=LogEstimateConfig(track_after_s=100.0))
    d = est.contacts[0].as_dict()
    assert d["verdict"] != "ok"
    for v in (d["nrmse_pct"], d["nrmse_a_priori_pct"]):
        assert v is None or v <= 1000.0
    bad = {"far_from_batch", "nrmse_high", "diverged", "at_bound"}
    assert bad & {x["code"] for x in d["flags"]}, d["flags"]


def test_cli_units_columns_csv_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = make_log(np.random.default_rng(9), _presses()[:2], 0.001, 0.05, jitter=0.3)
    log.t_s = log.t_s * 1e3  # ms
    log.p_m = log.p_m * 1e3  # mm
    log.f_N = log.f_N * 1e3  # mN
    path = tmp_path / "log.csv"
    write_csv(str(path), log, header="time,px,py,pz,Fx,Fy,Fz")
    out, ccsv, plots = tmp_path / "r.json", tmp_path / "c.csv", tmp_path / "plots"
    argv = [str(path), "--columns", "time,px,py,pz,Fx,Fy,Fz", "--time-unit", "ms",
            "--position-unit", "mm", "--force-unit", "mN", "--out", str(out),
            "--contacts-csv", str(ccsv), "--plot", str(plots)]  # fmt: skip
    assert run_estimate(argv) == 0
    res = json.loads(out.read_text())
    assert res["input"]["resampling"]["resampled"] is True
    assert len(res["contacts"]) == 2
    assert abs(res["contacts"][0]["kv"]["K"] / 20000.0 - 1) <= 0.02
    assert res["summary"]["z"]["contacts"] == 2 and res["summary"]["z"]["kv_K"]["n"] >= 1
    rows = list(csv.DictReader(ccsv.open()))
    assert [r["model"] for r in rows] == ["kv", "hc"] and all(r["verdict"] for r in rows)
    assert len(list(plots.glob("contact_*.png"))) == 2
    table = capsys.readouterr().out
    assert "2 contacts" in table


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--columns", "a,b"], "--columns"),
        (["--position-unit", "inch"], "unknown unit"),
        (["--force-on", "-1"], "--force-on"),
        (["--force-on", "0.01", "--force-off", "0.5"], "force_off_N"),
    ],
)
def test_bad_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    log = make_log(np.random.default_rng(1), _presses()[:1], 0.001, 0.05)
    path = tmp_path / "log.csv"
    write_csv(str(path), log)
    assert run_estimate([str(path), *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err


def test_fast_csv_reader_matches_row_reader(tmp_path: Path) -> None:
    """The numpy fast path and the row-by-row reader give the same arrays and line
    numbers; a file the fast path cannot take (blank line, quotes) falls back."""
    from mmt.runtime import log_csv

    log = make_log(np.random.default_rng(2), _presses()[:1], 0.001, 0.05, jitter=0.3)
    plain = tmp_path / "plain.csv"
    write_csv(str(plain), log)
    lines = plain.read_text().splitlines()
    odd = tmp_path / "odd.csv"
    odd.write_text("\n".join([lines[0], lines[1], "", f'"{lines[2].split(",")[0]}"'
                              + lines[2][lines[2].index(","):], *lines[3:]]) + "\n")  # fmt: skip
    for path in (plain, odd):
        fast = log_csv.read_log_columns(path)
        rows = log_csv._read_rows(path)
        for x, y in zip(fast[:3], rows[:3], strict=True):
            assert np.array_equal(x, y)
        assert fast[3] == rows[3]
    assert log_csv._read_fast(plain, log_csv.LogColumns()) is not None
    assert log_csv._read_fast(odd, log_csv.LogColumns()) is None
    assert log_csv.read_log_columns(odd)[3][:3] == [2, 4, 5]


@pytest.mark.parametrize("dt_s", [0.001, 0.02], ids=["1kHz", "50Hz"])
def test_repress_of_another_material_is_flagged(dt_s: float) -> None:
    """A re-press onto a stiffer material without release: the online estimate carries
    over from the first press (as on the robot), so it lags the batch optimum; that
    must show as a flag naming the reason, and the stiffness still ends near the truth."""
    presses = [Press(kv(12000.0, 20.0), 0.003, repress_next=True), Press(kv(30000.0, 20.0), 0.002)]
    log = make_log(np.random.default_rng(5), presses, dt_s, 0.05, jitter=0.2)
    t, p, f, rs = resample_uniform(log.t_s, log.p_m, log.f_N)
    est = estimate_arrays(t, p, f, rs)
    assert [c.span.split_from_previous for c in est.contacts] == [False, True]
    first, second = (c.as_dict() for c in est.contacts)
    assert first["verdict"] == "ok" and abs(first["kv"]["K"] / 12000.0 - 1) <= 0.02
    assert abs(second["kv"]["K"] / 30000.0 - 1) <= 0.02
    assert second["nrmse_pct"] > 1.5 * second["batch"]["nrmse_pct"] + 1.0  # it lags
    far = [x for x in second["flags"] if x["code"] == "far_from_batch"]
    assert second["verdict"] != "ok" and far and "re-press" in far[0]["message"]
