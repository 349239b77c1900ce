"""Reading a user's robot log for ``mmt estimate``: columns, units, irregular timestamps.

A log is a CSV with a header row; the user names the columns that hold time, the three
tool-tip position components and the three components of the force the environment
exerts on the tool (defaults ``t,x,y,z,fx,fy,fz``), and their units. Everything is
converted to SI (s, m, N) on reading.

**Resampling.** A PC logger's timestamps jitter (one interval 1.6× the median is common);
the estimator needs a constant rate. Intervals within ``max_gap_factor`` × the median
are resampled onto the uniform grid ``t₀ + k·Δ`` (Δ = median interval) by linear
interpolation of every column; the report says how far the input was from uniform.
A longer interval is a *gap* (the logger stopped): interpolating across it would invent
a straight-line motion the robot never made, so it is refused with its line number.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mmt.core.errors import InputDataError

__all__ = [
    "FORCE_UNITS",
    "POSITION_UNITS",
    "TIME_UNITS",
    "LogColumns",
    "Resampling",
    "read_log_columns",
    "resample_uniform",
]

F = NDArray[np.float64]

#: unit name → factor to SI
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
POSITION_UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3, "um": 1e-6}
FORCE_UNITS: dict[str, float] = {"N": 1.0, "mN": 1e-3, "kN": 1e3}

#: accepted median sample interval (s, after unit conversion): 100 kHz … 10 Hz
MIN_DT_S, MAX_DT_S = 1e-5, 0.1


@dataclass(frozen=True)
class LogColumns:
    """Column names (in the order t, x, y, z, fx, fy, fz) and units of a log."""

    names: tuple[str, str, str, str, str, str, str] = ("t", "x", "y", "z", "fx", "fy", "fz")
    time_unit: str = "s"
    position_unit: str = "m"
    force_unit: str = "N"

    @classmethod
    def parse(
        cls, spec: str | None, time_unit: str, position_unit: str, force_unit: str
    ) -> LogColumns:
        """``spec`` = 7 comma-separated names (``None``: the defaults); units checked."""
        names = cls().names
        if spec is not None:
            parts = tuple(s.strip() for s in spec.split(","))
            if len(parts) != 7 or not all(parts):
                raise InputDataError(
                    f"--columns: need 7 comma-separated names (t,x,y,z,fx,fy,fz), got {spec!r}"
                )
            if len(set(parts)) != 7:
                raise InputDataError(f"--columns: names must differ, got {spec!r}")
            names = (parts[0], parts[1], parts[2], parts[3], parts[4], parts[5], parts[6])
        for opt, unit, table in (
            ("--time-unit", time_unit, TIME_UNITS),
            ("--position-unit", position_unit, POSITION_UNITS),
            ("--force-unit", force_unit, FORCE_UNITS),
        ):
            if unit not in table:
                raise InputDataError(f"{opt}: unknown unit {unit!r} (known: {', '.join(table)})")
        return cls(names, time_unit, position_unit, force_unit)


def read_log_columns(
    path: str | Path, columns: LogColumns | None = None
) -> tuple[F, F, F, list[int]]:
    """Read the log → ``(t_s (N,), p_m (N,3), f_N (N,3), line_numbers)`` in SI units.

    Validates every cell (one :class:`InputDataError` naming the file line on bad input)
    and that time strictly increases; does *not* require a constant rate.

    Fast path: a plain numeric CSV (no quotes, no blank lines) is parsed by numpy's
    C reader and validated on whole arrays; anything it cannot take, or any invalid
    value, falls back to the row-by-row reader below, which names the offending line.
    """
    fast = _read_fast(path, columns or LogColumns())
    if fast is not None:
        return fast
    return _read_rows(path, columns)


def _read_fast(path: str | Path, cols: LogColumns) -> tuple[F, F, F, list[int]] | None:
    """numpy path of :func:`read_log_columns`; ``None``: use the row-by-row reader."""
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError):
        return None
    head, sep, body = text.partition("\n")
    if not sep or '"' in text or "\r" in text:
        return None
    header = [h.strip() for h in head.split(",")]
    if any(name not in header for name in cols.names):
        return None
    body = body.rstrip("\n")
    if not body or "\n\n" in body:
        return None
    index = [header.index(name) for name in cols.names]
    try:
        arr = np.loadtxt(
            body.splitlines(),
            delimiter=",",
            usecols=index,
            dtype=np.float64,
            ndmin=2,
            comments=None,
        )
    except ValueError:
        return None
    n = arr.shape[0]
    if n == 0 or not np.isfinite(arr).all() or not (np.diff(arr[:, 0]) > 0).all():
        return None
    t = arr[:, 0] * TIME_UNITS[cols.time_unit]
    p = arr[:, 1:4] * POSITION_UNITS[cols.position_unit]
    f = arr[:, 4:7] * FORCE_UNITS[cols.force_unit]
    return t, p, f, list(range(2, n + 2))


def _read_rows(path: str | Path, columns: LogColumns | None = None) -> tuple[F, F, F, list[int]]:
    """Row-by-row reader of :func:`read_log_columns` (exact error messages)."""
    cols = columns or LogColumns()
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as err:
        raise InputDataError(f"{path}: cannot read file: {err}") from None
    except csv.Error as err:
        raise InputDataError(f"{path}: malformed CSV: {err}") from None
    if not rows or all(not "".join(r).strip() for r in rows):
        raise InputDataError(f"{path}: empty file (expected header {','.join(cols.names)})")
    header = [h.strip() for h in rows[0]]
    index: list[int] = []
    for name in cols.names:
        if name not in header:
            raise InputDataError(f"{path}: line 1: missing column {name!r} in header")
        index.append(header.index(name))
    data: list[list[float]] = []
    lines: list[int] = []
    for line_no, row in enumerate(rows[1:], start=2):
        if not row or not "".join(row).strip():
            continue
        values: list[float] = []
        for name, j in zip(cols.names, index, strict=True):
            if j >= len(row):
                raise InputDataError(f"{path}: line {line_no}: missing value for column {name!r}")
            cell = row[j].strip()
            try:
                v = float(cell)
            except ValueError:
                raise InputDataError(
                    f"{path}: line {line_no}: column {name!r}: not a number: {cell!r}"
                ) from None
            if not math.isfinite(v):
                raise InputDataError(
                    f"{path}: line {line_no}: column {name!r}: {cell!r} is not finite"
                )
            values.append(v)
        if data and not values[0] > data[-1][0]:
            raise InputDataError(
                f"{path}: line {line_no}: time not increasing ({values[0]!r} after {data[-1][0]!r})"
            )
        data.append(values)
        lines.append(line_no)
    if not data:
        raise InputDataError(f"{path}: no data rows after the header")
    arr = np.asarray(data, dtype=np.float64)
    t = arr[:, 0] * TIME_UNITS[cols.time_unit]
    p = arr[:, 1:4] * POSITION_UNITS[cols.position_unit]
    f = arr[:, 4:7] * FORCE_UNITS[cols.force_unit]
    return t, p, f, lines


@dataclass(frozen=True)
class Resampling:
    """What :func:`resample_uniform` did (reported in the result JSON)."""

    n_in: int
    n_out: int
    dt_s: float
    max_interval_ratio: float
    """Largest input interval / median interval (1.0 for a perfectly uniform log)."""
    resampled: bool

    def as_dict(self) -> dict[str, Any]:
        return {
            "n_samples_in": self.n_in,
            "n_samples_out": self.n_out,
            "dt_s": self.dt_s,
            "rate_hz": 1.0 / self.dt_s,
            "max_interval_ratio": self.max_interval_ratio,
            "resampled": self.resampled,
            "method": "linear interpolation onto t0 + k*dt" if self.resampled else "none",
        }


def resample_uniform(
    t_s: F,
    p_m: F,
    f_N: F,
    lines: list[int] | None = None,
    max_gap_factor: float = 10.0,
    uniform_tol: float = 0.01,
    where: str = "log",
) -> tuple[F, F, F, Resampling]:
    """Uniform-rate copy of a log (see module doc); InputDataError on a gap or bad rate.

    Logs whose intervals all lie within ``uniform_tol`` of the median are returned as
    they are (no interpolation smoothing of a clean log).
    """
    n = t_s.size
    if n < 2:
        return t_s, p_m, f_N, Resampling(n, n, 0.001, 1.0, False)
    dt = np.diff(t_s)
    med = float(np.median(dt))
    if not MIN_DT_S <= med <= MAX_DT_S:
        raise InputDataError(
            f"{where}: sample interval {med:g} s outside [{MIN_DT_S:g}, {MAX_DT_S:g}] s "
            "(time must be in seconds, or give --time-unit)"
        )
    ratio = dt / med
    bad = np.flatnonzero(ratio > max_gap_factor)
    if bad.size:
        k = int(bad[0])
        line = lines[k + 1] if lines is not None else k + 3
        raise InputDataError(
            f"{where}: line {line}: sample interval {dt[k]:g} s is {ratio[k]:.1f}× the median "
            f"{med:g} s: a gap in the recording (at most {max_gap_factor:g}× is resampled)"
        )
    max_ratio = float(ratio.max())
    if float(np.abs(ratio - 1.0).max()) <= uniform_tol:
        return t_s, p_m, f_N, Resampling(n, n, med, max_ratio, False)
    n_out = math.floor((t_s[-1] - t_s[0]) / med + 1e-9) + 1
    t_u = t_s[0] + med * np.arange(n_out)
    p_u = np.stack([np.interp(t_u, t_s, p_m[:, i]) for i in range(3)], axis=1)
    f_u = np.stack([np.interp(t_u, t_s, f_N[:, i]) for i in range(3)], axis=1)
    return t_u, p_u, f_u, Resampling(n, n_out, med, max_ratio, True)
