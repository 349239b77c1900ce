"""Perceptual deadband on the slave → master parameter stream (issue 15).

Pure decisions on synthetic estimator outputs, and the acceptance on the paper session
(two real lockstep runs, deadband off and on, same seed): parameter-carrying replies cut
by ≥ 90 %, steady-state force error within +0.5 percentage points, no force step at the
master above the JND at an update's arrival, heartbeats keep the link up.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mmt.core.deadband import Deadband, DeadbandConfig, Send
from mmt.core.errors import ConfigError
from mmt.core.estimator import EstimatorOutput
from mmt.core.models import MODEL_KV
from mmt.core.perception import JND_FRACTION
from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.runner import run_scenario
from tests._runs import LockstepRuns


def _est(k_N_per_m: float, pen_m: float, contact: bool = True, origin: float = 0.2) -> Any:
    z3 = np.zeros(3)
    c = np.array([False, False, contact])
    model = np.array([0, 0, MODEL_KV if contact else 0], dtype=np.int8)
    th_kv = np.zeros((3, 2))
    th_kv[2] = (k_N_per_m, 0.0)
    f = np.array([0.0, 0.0, k_N_per_m * pen_m if contact else 0.0])
    return EstimatorOutput(
        contact=c, origin_m=np.array([0.0, 0.0, origin]),
        direction=np.array([0, 0, 1 if contact else 0], dtype=np.int8), model=model,
        theta_kv=th_kv, theta_hc=np.zeros((3, 3)), penetration_m=np.array([0.0, 0.0, pen_m]),
        penetration_rate_m_per_s=z3, f_pred_kv_N=f, f_pred_hc_N=z3, f_pred_N=f,
        onset_tick=np.array([-1, -1, 0]), confirmed=c.copy(),
    )  # fmt: skip


def test_weber_threshold_decides() -> None:
    db = Deadband(DeadbandConfig(jnd_fraction=0.1, keepalive_s=10.0, heartbeat_s=0.005), 0.001)
    assert db.decide(0, _est(1000.0, 0.005)) is Send.ESTIMATE  # the first always
    assert db.decide(1, _est(1080.0, 0.005)) is Send.NOTHING  # 8 % < JND
    assert db.decide(5, _est(1080.0, 0.005)) is Send.HEARTBEAT  # liveness
    assert db.decide(6, _est(1120.0, 0.005)) is Send.ESTIMATE  # 10.7 % > JND
    assert db.largest_step_fraction == pytest.approx(120 / 1120)
    assert db.decide(7, _est(1120.0, 0.005, origin=0.2002)) is Send.ESTIMATE  # origin moved
    assert db.decide(8, _est(1120.0, 0.005, contact=False)) is Send.ESTIMATE  # contact lost
    tentative = _est(1120.0, 0.005)
    tentative = tentative._replace(confirmed=np.zeros(3, dtype=bool))
    assert db.decide(9, tentative) is Send.ESTIMATE  # a new contact, not yet confirmed
    assert db.decide(10, _est(1120.0, 0.005)) is Send.ESTIMATE  # its confirmation is sent at once


def test_keepalive_and_off() -> None:
    db = Deadband(DeadbandConfig(jnd_fraction=0.1, keepalive_s=0.05), 0.001)
    sends = [db.decide(k, _est(1000.0, 0.005)) for k in range(200)]
    assert [k for k, s in enumerate(sends) if s is Send.ESTIMATE] == [0, 50, 100, 150]
    off = Deadband(DeadbandConfig(), 0.001)
    assert all(off.decide(k, _est(1000.0, 0.005)) is Send.ESTIMATE for k in range(20))
    with pytest.raises(ConfigError, match="jnd_fraction"):
        DeadbandConfig(jnd_fraction=1.5)


@pytest.fixture(scope="module")
def runs(
    tmp_path_factory: pytest.TempPathFactory, lockstep_runs: LockstepRuns
) -> dict[str, dict[str, Any]]:
    base = resolve_scenario("paper_session")
    out = {}
    assert base.deadband == DeadbandConfig(jnd_fraction=0.0)  # off by default
    scn = dataclasses.replace(base, deadband=DeadbandConfig(jnd_fraction=JND_FRACTION))
    d = Path(tmp_path_factory.mktemp("db_on"))
    with ThreadPoolExecutor(1) as ex:  # beside the reference run: two pairs on two cores
        on = ex.submit(run_scenario, scn, run_dir=d, clock="lockstep", rerun=["off"], quiet=True)
        out["off"] = lockstep_runs.get("paper_session").report  # the session's (tests/_runs.py)
        out["on"] = on.result().report
    return out


@pytest.mark.slow
def test_paper_session_deadband_acceptance(runs: dict[str, dict[str, Any]]) -> None:
    off, on = runs["off"], runs["on"]
    assert off["outcome"] == on["outcome"] == "completed" and on["stable"]
    e_off, e_on = off["traffic"]["s2m"]["estimates"], on["traffic"]["s2m"]["estimates"]
    assert e_off == off["traffic"]["s2m"]["msgs"]  # off: an estimate per tick
    assert e_on <= 0.1 * e_off, (e_on, e_off)  # ≥ 90 % fewer parameter-carrying messages
    assert on["traffic"]["s2m"]["bytes_per_s"] <= 0.1 * off["traffic"]["s2m"]["bytes_per_s"]
    assert len(on["contacts"]) == len(off["contacts"]) == 2
    for c_off, c_on in zip(off["contacts"], on["contacts"], strict=True):
        assert c_on["force_error_ss_pct"] <= c_off["force_error_ss_pct"] + 0.5, (c_on, c_off)
    assert on["traffic"]["update_step_max_fraction"] <= JND_FRACTION
    # liveness: heartbeats between the estimates, the master never saw the link drop
    assert on["nodes"]["master"]["link_down_events"] == 0
    assert on["nodes"]["slave"]["link_down_events"] == 0
