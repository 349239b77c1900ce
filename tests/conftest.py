"""Test-session settings: no Rerun analytics, a headless matplotlib backend; the lockstep
runs more than one test module reads (session fixtures)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from tests._runs import LockstepRuns

os.environ.setdefault("RERUN_ANALYTICS", "false")
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def lockstep_runs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LockstepRuns]:
    """Every fixed-seed lockstep run the session reads, each run once (tests/_runs.py)."""
    from tests._runs import LockstepRuns  # after the environment above is set

    runs = LockstepRuns(tmp_path_factory.mktemp("lockstep_runs"))
    yield runs
    runs.close()


def _report(runs: LockstepRuns, name: str, seed: int | None = None) -> dict[str, Any]:
    outcome = runs.get(name, seed=seed)
    assert outcome.ok, f"{outcome.failure}: see {outcome.run_dir}"
    return outcome.report


@pytest.fixture(scope="session")
def paper_session(lockstep_runs: LockstepRuns) -> dict[str, Any]:
    """The paper session at its default seed (1), lockstep (test_scenarios.py,
    test_published_figures.py, the digests and the phantom acceptance read the same run)."""
    return _report(lockstep_runs, "paper_session")


@pytest.fixture(scope="session")
def estimation_limit(lockstep_runs: LockstepRuns) -> dict[str, Any]:
    """``estimation_limit`` at seed 1 (the first published seed), lockstep."""
    return _report(lockstep_runs, "estimation_limit", 1)
