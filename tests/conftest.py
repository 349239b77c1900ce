"""Test-session settings: no Rerun analytics, a headless matplotlib backend; the lockstep
runs more than one test module reads (session fixtures)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("RERUN_ANALYTICS", "false")
os.environ.setdefault("MPLBACKEND", "Agg")


def _lockstep_report(name: str, out: Path, seed: int | None = None) -> dict[str, Any]:
    from mmt.scenarios.registry import resolve_scenario
    from mmt.scenarios.runner import run_scenario

    scn = resolve_scenario(name)
    if seed is not None:
        scn = scn.with_overrides(seed=seed)
    outcome = run_scenario(scn, run_dir=out, clock="lockstep", rerun=["off"], quiet=True)
    assert outcome.ok, f"{outcome.failure}: see {out}"
    return outcome.report


@pytest.fixture(scope="session")
def paper_session(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The paper session at its default seed (1), lockstep (test_scenarios.py and
    test_published_figures.py read the same run)."""
    return _lockstep_report("paper_session", tmp_path_factory.mktemp("paper") / "run")


@pytest.fixture(scope="session")
def estimation_limit(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """``estimation_limit`` at seed 1 (the first published seed), lockstep."""
    return _lockstep_report("estimation_limit", tmp_path_factory.mktemp("limit") / "run", 1)
