"""A slice of the default ``delay_sweep`` grid, as the suite's sweep tests run it.

The default sweep (3 objects x every scheme x 3 seeds, ``benchmarks/bench_sweep.py``) is
too long for the suite; each module runs the part it judges. A slice starts from the full
grid (every controller at every round trip it names: ``mmt sweep delay_sweep --full-grid``)
and keeps the scripts, controllers, round trips and seeds given (None: the grid's own).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from mmt.scenarios.config import ScenarioConfig
from mmt.scenarios.registry import resolve_scenario


def delay_sweep_slice(
    *,
    scripts: Sequence[str] | None = None,
    controllers: Sequence[str] | None = None,
    round_trip_delays_ms: Sequence[float] | None = None,
    seeds: Sequence[int] | None = None,
) -> ScenarioConfig:
    """``delay_sweep`` with its full grid cut to the given values."""
    scn = resolve_scenario("delay_sweep")
    assert scn.sweep is not None
    grid = scn.sweep.full_grid()
    if scripts is not None:
        known = {s.name for s in grid.scripts}
        assert set(scripts) <= known, (scripts, known)
        kept = tuple(s for s in grid.scripts if s.name in scripts)
        grid = dataclasses.replace(grid, scripts=kept)
    if controllers is not None:
        grid = dataclasses.replace(grid, controllers=tuple(controllers))
    if round_trip_delays_ms is not None:
        grid = dataclasses.replace(grid, round_trip_delays_ms=tuple(round_trip_delays_ms))
    if seeds is not None:
        grid = dataclasses.replace(grid, seeds=tuple(seeds))
    return dataclasses.replace(scn, sweep=grid)
