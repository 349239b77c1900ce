"""One lockstep run per (scenario, controller, seed) for the whole test session.

Several modules judge the same fixed-seed lockstep run (the behaviour digests, the phantom
acceptance, the scenario and published-figure tests, the deadband's reference run). A
lockstep run is a function of its scenario and seed (that is what ``test_digests.py``
locks), so running it once and letting every module read it loses nothing and saves
minutes. Runs go through a two-worker pool: a zero-delay lockstep pair is a ping-pong that
keeps about one core busy, so two pairs at once use the machine's two cores. A module that
knows what it will read asks for it up front (``prefetch``) and waits for the pool at its
end (``drain``), so no run of one module competes with another module's realtime test.
"""

from __future__ import annotations

import threading
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

from mmt.scenarios.registry import resolve_scenario
from mmt.scenarios.runner import RunOutcome, run_scenario

#: (scenario name, controller, seed), with the scenario's own values filled in
RunKey = tuple[str, str, int]


class LockstepRuns:
    """A session cache of lockstep runs (rerun off, quiet), each run at most once."""

    def __init__(self, root: Path, jobs: int = 2) -> None:
        self._root = root
        self._pool = ThreadPoolExecutor(jobs, thread_name_prefix="lockstep-run")
        self._runs: dict[RunKey, Future[RunOutcome]] = {}
        self._lock = threading.Lock()

    @staticmethod
    def key(scenario: str, controller: str | None = None, seed: int | None = None) -> RunKey:
        scn = resolve_scenario(scenario)
        return (
            scenario,
            scn.controller if controller is None else controller,
            scn.seed if seed is None else seed,
        )

    def _submit(self, key: RunKey) -> Future[RunOutcome]:
        with self._lock:
            fut = self._runs.get(key)
            if fut is None:
                fut = self._pool.submit(self._run, key)
                self._runs[key] = fut
            return fut

    def _run(self, key: RunKey) -> RunOutcome:
        name, controller, seed = key
        scn = resolve_scenario(name).with_overrides(controller=controller, seed=seed)
        run_dir = self._root / f"{name}-{controller}-s{seed}"
        return run_scenario(scn, run_dir=run_dir, clock="lockstep", rerun=["off"], quiet=True)

    def prefetch(self, keys: list[RunKey]) -> None:
        """Start these runs now (two at a time) so a later ``get`` finds them done."""
        for k in keys:
            self._submit(k)

    def get(
        self, scenario: str, controller: str | None = None, seed: int | None = None
    ) -> RunOutcome:
        """The run (started now unless it already was); its folder must not be written to."""
        return self._submit(self.key(scenario, controller, seed)).result()

    def drain(self) -> None:
        """Wait for every run started so far (a module's end: nothing runs on behind it)."""
        with self._lock:
            pending = list(self._runs.values())
        for fut in pending:
            fut.exception()  # waits; a failed run is reported by the test that reads it

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
