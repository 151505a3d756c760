"""Whole-record channels kept out of memory (issue 10: a 20-minute record in 1 GB).

The batch reconstruction's whole-record steps (core/record.prepare_store) see each
channel whole, one at a time, and the chunked passes read rows; neither needs the record
in memory at once. `ColumnStore` holds the k float64 channels of a record of n samples:
in memory (`ColumnStore(k)`), or one raw little-endian float64 file per channel in a
directory (`ColumnStore(k, directory)`: the `reconstruct` command's scratch directory),
read and written with explicit reads (numpy.fromfile at an offset), never mapped, so the
process holds only what it reads: one channel (8 bytes a sample) or a block of rows.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rollover_kinematics.errors import ScratchError

ITEM = np.dtype('<f8')


class ColumnStore:
    """k float64 channels of equal length n (m/s^2, rad/s, whatever they hold)."""

    def __init__(self, width: int, directory: Path | str | None = None,
                 name: str = 'channel') -> None:
        self.width = int(width)
        self.directory = None if directory is None else Path(directory)
        self._paths = ([] if self.directory is None else
                       [self.directory / f'{name}-{j}.f8' for j in range(self.width)])
        self._memory: list[list[np.ndarray]] = [[] for _ in range(self.width)]
        self._lengths = [0] * self.width
        for path in self._paths:
            path.write_bytes(b'')

    @classmethod
    def of(cls, values: np.ndarray) -> ColumnStore:
        """An in-memory store of the columns of `values` (n, k) (copies)."""
        data = np.asarray(values, dtype=float)
        store = cls(data.shape[1])
        store.append(data)
        return store

    @property
    def n(self) -> int:
        """Samples in the record (every channel holds as many)."""
        if len(set(self._lengths)) > 1:
            raise AssertionError(f'channels of unequal length {self._lengths}')  # a bug
        return self._lengths[0] if self._lengths else 0

    def append(self, values: np.ndarray) -> None:
        """Append rows (m, k)."""
        data = np.asarray(values, dtype=float).reshape(-1, self.width)
        for j in range(self.width):
            self._write(j, data[:, j], append=True)

    def column(self, j: int) -> np.ndarray:
        """Channel j whole (n,), a new array the caller may change."""
        if self.directory is None:
            parts = self._memory[j]
            if not parts:
                return np.empty(0)
            return np.concatenate(parts) if len(parts) > 1 else parts[0].copy()
        return np.fromfile(self._paths[j], dtype=ITEM).astype(float, copy=False)

    def set_column(self, j: int, values: np.ndarray) -> None:
        """Replace channel j (every channel must end up as long as the others)."""
        self._write(j, np.asarray(values, dtype=float).reshape(-1), append=False)

    def rows(self, start: int, stop: int, columns: Sequence[int] | None = None) -> np.ndarray:
        """Rows start..stop (m, k) of every channel, or of `columns`, C order."""
        stop = min(stop, self.n)
        start = min(max(start, 0), stop)
        count = stop - start
        chosen = range(self.width) if columns is None else columns
        out = np.empty((count, len(chosen)))
        for i, j in enumerate(chosen):
            if self.directory is None:
                out[:, i] = self._slice(j, start, stop)
            elif count:
                out[:, i] = np.fromfile(self._paths[j], dtype=ITEM, count=count,
                                        offset=start * ITEM.itemsize)
        return out

    def columns(self) -> list[np.ndarray]:
        """Every channel whole, in memory ((n,) each: for small records and tests)."""
        return [self.column(j) for j in range(self.width)]

    def _slice(self, j: int, start: int, stop: int) -> np.ndarray:
        parts = self._memory[j]
        if len(parts) > 1:                       # join once, then slice
            self._memory[j] = parts = [np.concatenate(parts)]
        return parts[0][start:stop] if parts else np.empty(0)

    def _write(self, j: int, values: np.ndarray, append: bool) -> None:
        if self.directory is None:
            copy = np.array(values, dtype=float)
            self._memory[j] = self._memory[j] + [copy] if append else [copy]
        else:
            try:
                with open(self._paths[j], 'ab' if append else 'wb') as file:
                    np.ascontiguousarray(values, dtype=ITEM).tofile(file)
            except OSError as error:     # the file system filled up meanwhile, or went away
                raise ScratchError(f'{self._paths[j]}: cannot write the scratch file: '
                                   f'{error.strerror or error}; set TMPDIR to a file system '
                                   f'with room') from None
        self._lengths[j] = self._lengths[j] + values.size if append else values.size


class Channels:
    """The channels of a store as a sequence of whole (n,) arrays, each read when indexed
    (core/plausibility.check_channels), reduced to the rows in `keep` if given."""

    def __init__(self, store: ColumnStore, keep: np.ndarray | None = None) -> None:
        self.store, self.keep = store, keep

    def __len__(self) -> int:
        return self.store.width

    def __getitem__(self, j: int) -> np.ndarray:
        channel = self.store.column(j)
        return channel if self.keep is None else channel[self.keep]


class RowSlices:
    """Some channels of a store as an (n, len(columns)) array that is only ever sliced:
    `rows[a:b]` reads those rows (core/rest's end-window functions, the offsets)."""

    def __init__(self, store: ColumnStore, columns: Sequence[int]) -> None:
        self.store, self.columns = store, tuple(columns)

    def __len__(self) -> int:
        return self.store.n

    def __getitem__(self, rows: slice) -> np.ndarray:
        if not isinstance(rows, slice) or rows.step not in (None, 1):
            raise TypeError('RowSlices take a slice of rows')   # a caller's bug
        start, stop, _ = rows.indices(self.store.n)
        return self.store.rows(start, stop, self.columns)

    @property
    def shape(self) -> tuple[int, int]:
        return self.store.n, len(self.columns)
