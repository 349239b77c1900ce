"""Behaviour lock: per-column digests of the telemetry of fixed-seed lockstep runs.

A change that is meant to be behaviour-neutral (a restructure, a speed-up) keeps every
digest in ``tests/digests.json``. A change that alters behaviour on purpose regenerates
them (``MMT_UPDATE_DIGESTS=1 pytest tests/test_digests.py``) and says so in its commit.
A column that is renamed keeps its digest: rename the key in the JSON file, so the file
shows the values did not move.

Only ``compute_s`` (wall time of a tick) is left out: everything else in lockstep is a
function of the scenario and its seed.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tests._runs import LockstepRuns

pytestmark = pytest.mark.slow

DIGESTS = Path(__file__).with_name("digests.json")
WALL_CLOCK_COLUMNS = frozenset({"compute_s"})
# (case name, scenario, controller override or None); seeds are the scenarios' own
CASES = (
    ("paper_session", "paper_session", None),
    ("lossy_link", "lossy_link", None),
    ("controller_comparison/mmt", "controller_comparison", "mmt"),
    ("controller_comparison/admittance_ff", "controller_comparison", "admittance_ff"),
    ("mismatch", "mismatch", None),
)


def column_digests(path: Path) -> dict[str, str]:
    """sha256 of each column's dtype, shape and bytes (C order), by column name."""
    out: dict[str, str] = {}
    with np.load(path) as z:
        for name in sorted(z.files):
            if name in WALL_CLOCK_COLUMNS:
                continue
            a = np.ascontiguousarray(z[name])
            h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
            out[name] = h.hexdigest()[:24]
    return out


@pytest.fixture(scope="module", autouse=True)
def _runs_two_at_a_time(lockstep_runs: LockstepRuns) -> Iterator[None]:
    lockstep_runs.prefetch([LockstepRuns.key(s, c) for _, s, c in CASES])
    yield
    lockstep_runs.drain()


def run_digests(
    case: str, scenario: str, controller: str | None, runs: LockstepRuns
) -> dict[str, object]:
    outcome = runs.get(scenario, controller)  # the session's one run of it (tests/_runs.py)
    assert outcome.ok, f"{case}: {outcome.failure}: see {outcome.run_dir}"
    out = outcome.run_dir
    return {role: column_digests(out / f"telemetry_{role}.npz") for role in ("master", "slave")}


@pytest.mark.parametrize(("case", "scenario", "controller"), CASES, ids=[c[0] for c in CASES])
def test_telemetry_digest_unchanged(
    case: str, scenario: str, controller: str | None, lockstep_runs: LockstepRuns
) -> None:
    got = run_digests(case, scenario, controller, lockstep_runs)
    if os.environ.get("MMT_UPDATE_DIGESTS") == "1":
        stored = json.loads(DIGESTS.read_text()) if DIGESTS.exists() else {}
        stored[case] = got
        DIGESTS.write_text(json.dumps(stored, indent=1, sort_keys=True) + "\n")
        return
    stored = json.loads(DIGESTS.read_text())
    assert case in stored, f"no stored digest for {case}: run with MMT_UPDATE_DIGESTS=1"
    for role in ("master", "slave"):
        want, have = stored[case][role], got[role]  # type: ignore[index]
        assert sorted(want) == sorted(have), f"{case} {role}: columns differ"
        moved = [c for c in want if want[c] != have[c]]
        assert not moved, f"{case} {role}: columns changed: {moved}"
