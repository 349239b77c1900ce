"""Column store for per-tick telemetry, saved atomically as ``.npz``.

``append(**columns)`` adds one row: scalars become 1-D columns, arrays (n,) become 2-D
columns (rows × n). Every row must carry the same keys with the same shapes. ``save(path)``
writes ``path.tmp`` then renames, so a reader never sees a half-written file; it can be called
repeatedly (e.g. from a SIGTERM/SIGINT handler installed by :meth:`flush_on_signals`).
Load with ``numpy.load(path)``.

Checkpoints: :meth:`TelemetryStore.checkpoint` writes the rows added since the previous
checkpoint as ``<stem>.partNNNNN.npz`` next to the final file, so a process killed with
SIGKILL (which cannot flush) still leaves its telemetry up to the last checkpoint;
:func:`load_telemetry` reads the final file, or else concatenates the parts. A clean
``save`` removes the parts.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["TelemetryStore", "load_telemetry"]


def _parts(path: Path) -> list[Path]:
    return sorted(path.parent.glob(f"{path.stem}.part*.npz"))


def load_telemetry(path: str | os.PathLike[str]) -> dict[str, np.ndarray] | None:
    """Columns of ``path`` (a saved ``.npz``), or of its checkpoint parts; None if neither."""
    p = Path(path)
    try:
        if p.is_file():
            with np.load(p) as z:
                return {k: z[k] for k in z.files}
        parts = _parts(p)
        if not parts:
            return None
        chunks: list[dict[str, np.ndarray]] = []
        for part in parts:
            with np.load(part) as z:
                chunks.append({k: z[k] for k in z.files})
        keys = set(chunks[0])
        chunks = [c for c in chunks if set(c) == keys]
        return {k: np.concatenate([c[k] for c in chunks]) for k in keys}
    except (OSError, ValueError):
        return None


CHUNK_ROWS = 4096
"""Rows per preallocated block: appending writes into place, no per-row allocation."""


_FAST_TYPES = (np.ndarray, np.generic, bool, int, float)
_F64 = np.dtype(np.float64)


class _Column:
    """One column: fixed row shape, a dtype that only widens, rows in preallocated blocks."""

    __slots__ = ("blocks", "cur", "dtype", "fast_type", "float_len", "shape")

    def __init__(self, first: np.ndarray, fast_type: type) -> None:
        self.shape: tuple[int, ...] = first.shape
        self.dtype: np.dtype[Any] = first.dtype
        self.fast_type = fast_type  # values of this type (and dtype/shape) are stored directly
        #: a float64 vector column's length (a tuple of that many floats is stored directly);
        #: −1 for any other column
        self.float_len = first.shape[0] if first.ndim == 1 and first.dtype == np.float64 else -1
        self.blocks: list[np.ndarray] = []
        self.cur = np.empty(0)  # the block rows are written to (the last one)

    def grow(self) -> None:
        self.blocks.append(np.empty((CHUNK_ROWS, *self.shape), dtype=self.dtype))
        self.cur = self.blocks[-1]

    def widen(self, dtype: np.dtype[Any]) -> None:
        self.dtype = dtype
        self.blocks = [b.astype(dtype) for b in self.blocks]
        self.cur = self.blocks[-1] if self.blocks else np.empty(0)

    def rows(self, start: int, stop: int) -> np.ndarray:
        """Rows ``start:stop`` as one new array (only those rows are copied: joining whole
        blocks first copied up to 2 × 4096 rows per column for a 2000-row checkpoint that
        crossed a block boundary)."""
        if stop <= start:
            return np.empty((0, *self.shape), dtype=self.dtype)
        b0, b1 = start // CHUNK_ROWS, (stop - 1) // CHUNK_ROWS
        i0, i1 = start - b0 * CHUNK_ROWS, stop - b1 * CHUNK_ROWS
        if b0 == b1:
            return self.blocks[b0][i0:i1].copy()
        parts = [self.blocks[b0][i0:], *self.blocks[b0 + 1 : b1], self.blocks[b1][:i1]]
        return np.concatenate(parts)


class TelemetryStore:
    """In-memory columns, one row per tick.

    The first row fixes each column's keys and shapes; its dtype widens if a later row needs
    it (an int column that receives a float becomes float, as ``np.stack`` would give).
    Readers (:meth:`columns`, :meth:`save`, :meth:`checkpoint`, also from a signal handler
    that interrupted :meth:`append`) see only complete rows.
    """

    def __init__(self) -> None:
        self._cols: dict[str, _Column] = {}
        self._keys: frozenset[str] = frozenset()
        self._rows = 0
        self._lock = threading.RLock()  # re-entrant: a signal handler may save mid-append
        self._checkpointed = 0
        self._n_parts = 0
        self._order: tuple[str, ...] = ()
        self._seq: list[_Column] = []
        self._names: dict[int, str] = {}

    def __len__(self) -> int:
        return self._rows

    def append(self, **columns: float | int | bool | npt.ArrayLike) -> None:
        """Add one row (values are copied). Raises ValueError on a missing/new key or a
        shape change; the row is then not added."""
        self.append_row(columns)

    def append_row(self, columns: Mapping[str, Any]) -> None:
        """:meth:`append` with the row as a mapping (no keyword expansion)."""
        with self._lock:
            if not self._cols:
                self._start(columns)
            keys = tuple(columns)
            if keys == self._order:  # the first row's keys in its order (identical strings)
                seq = self._seq
            elif columns.keys() != self._keys:
                missing = self._keys ^ set(columns)
                raise ValueError(
                    f"telemetry: row keys differ from the first row: {sorted(missing)}"
                )
            else:
                seq = [self._cols[k] for k in keys]
            i = self._rows % CHUNK_ROWS
            if i == 0:
                for c in self._seq:
                    if len(c.blocks) * CHUNK_ROWS <= self._rows:
                        c.grow()
            nd = np.ndarray
            for c, value in zip(seq, columns.values(), strict=True):
                t = type(value)
                # ``is`` on the dtype: the usual case, one object; an equal other one takes
                # the checked path, which stores it the same way
                if t is c.fast_type and (
                    t is not nd or (value.dtype is c.dtype and value.shape == c.shape)
                ):
                    c.cur[i] = value
                elif (
                    t is tuple
                    and len(value) == c.float_len
                    and c.dtype is _F64
                    and all([type(x) is float for x in value])
                ):  # what the checked path stores (np.asarray of floats: float64, same shape)
                    c.cur[i] = value
                else:
                    self._store_slow(c, self._rows // CHUNK_ROWS, i, value)
            self._rows += 1

    def _start(self, columns: Mapping[str, Any]) -> None:
        for name, value in columns.items():
            arr = np.array(value)
            fast = type(value) if isinstance(value, _FAST_TYPES) else _Column  # never matches
            self._cols[name] = _Column(arr, fast)
        self._keys = frozenset(self._cols)
        self._order = tuple(self._cols)
        self._seq = list(self._cols.values())
        self._names = {id(c): name for name, c in self._cols.items()}

    def _store_slow(self, c: _Column, b: int, i: int, value: Any) -> None:
        arr = np.asarray(value)
        if arr.shape != c.shape:
            name = self._names[id(c)]
            raise ValueError(f"telemetry: {name} shape {arr.shape} != {c.shape}")
        if arr.dtype != c.dtype:
            wide = np.result_type(c.dtype, arr.dtype)
            if wide != c.dtype:
                c.widen(wide)
        if arr.dtype == c.dtype and isinstance(value, _FAST_TYPES):
            c.fast_type = type(value)  # (lists and tuples always take this checked path)
        c.blocks[b][i] = arr

    def columns(self) -> dict[str, np.ndarray]:
        """The columns of all complete rows (copies)."""
        with self._lock:
            n = self._rows
            if not n:
                return {k: np.empty(0) for k in self._cols}
            return {k: c.rows(0, n) for k, c in self._cols.items()}

    def save(self, path: str | os.PathLike[str], **extra: npt.ArrayLike) -> Path:
        """Write all rows (plus ``extra`` arrays, e.g. run metadata) to ``path`` atomically."""
        out = Path(path)
        tmp = out.with_name(out.name + ".tmp")
        data = self.columns()
        data.update({k: np.asarray(v) for k, v in extra.items()})
        with open(tmp, "wb") as fh:
            np.savez(fh, **data)  # type: ignore[arg-type]
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, out)
        return out

    def take_checkpoint(
        self, path: str | os.PathLike[str]
    ) -> tuple[Path, dict[str, np.ndarray]] | None:
        """The next part's file name and the rows since the last checkpoint (copies), marked
        as checkpointed; None when there are none. :meth:`checkpoint` writes them at once."""
        with self._lock:
            taken = self.take_checkpoint_range(path)
            if taken is None:
                return None
            part, start, stop = taken
            return part, {k: c.rows(start, stop) for k, c in self._cols.items()}

    def take_checkpoint_range(self, path: str | os.PathLike[str]) -> tuple[Path, int, int] | None:
        """The next part's file name and its rows ``[start, stop)`` (those since the last
        checkpoint), marked as checkpointed; None when there are none. Nothing is copied: the
        caller takes the columns one at a time (:meth:`column_rows`), e.g. one per slack of a
        realtime loop. Copying all 40 columns of the slave's 2000 rows at once took 0.4–1.2 ms
        (2.1–2.4 ms across a block boundary) in one slack: the tick after it started late."""
        out = Path(path)
        with self._lock:
            start, stop = self._checkpointed, self._rows
            if stop <= start:
                return None
            self._checkpointed = stop
            n = self._n_parts
            self._n_parts += 1
        return out.with_name(f"{out.stem}.part{n:05d}.npz"), start, stop

    def column_names(self) -> tuple[str, ...]:
        """The columns' names, in the first row's order."""
        return self._order

    def column_rows(self, name: str, start: int, stop: int) -> np.ndarray:
        """Rows ``[start, stop)`` of one column (a copy; the rows must be complete)."""
        with self._lock:
            return self._cols[name].rows(start, stop)

    def checkpoint(self, path: str | os.PathLike[str]) -> Path | None:
        """Write the rows since the last checkpoint as the next ``<stem>.partNNNNN.npz``."""
        taken = self.take_checkpoint(path)
        if taken is None:
            return None
        part, data = taken
        tmp = part.with_name(part.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, **data)  # type: ignore[arg-type]
        os.replace(tmp, part)
        return part

    def remove_checkpoints(self, path: str | os.PathLike[str]) -> None:
        """Delete the checkpoint parts of ``path`` (after a complete ``save``)."""
        for part in _parts(Path(path)):
            part.unlink(missing_ok=True)

    def flush_on_signals(
        self,
        path: str | os.PathLike[str],
        signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM),
        then: Callable[[int], None] | None = None,
    ) -> None:
        """Install handlers that save to ``path`` and then call ``then(signum)`` (default:
        raise KeyboardInterrupt for SIGINT, SystemExit(128+signum) otherwise). Main thread only.
        """

        def handler(signum: int, _frame: FrameType | None) -> None:
            self.save(path)
            if then is not None:
                then(signum)
            elif signum == signal.SIGINT:
                raise KeyboardInterrupt
            else:
                raise SystemExit(128 + signum)

        for s in signals:
            signal.signal(s, handler)
