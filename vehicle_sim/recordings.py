"""The emulator's recordings beside its stats: the ``.tlog`` (every valid MAVLink message in and
out, for MAVProxy, MAVExplorer, pymavlink) and the physics-rate truth track (``.truth``), the
one definition of its format: written here, read by :func:`read_truth` (fleetctl.evaluation.truth).
A write failure (disk full) is one line on stderr and the recording stops, never the boat."""

from __future__ import annotations

import logging
import struct
import time
from pathlib import Path
from typing import IO

import numpy as np

log = logging.getLogger("vehicle_sim")
__all__ = ["Tlog", "TruthTrack", "read_truth"]


class Tlog:
    """A MAVLink telemetry log: each record is a big-endian uint64 time in µs since the Unix
    epoch followed by the raw frame (what MAVProxy writes and ``mavlogdump.py`` reads).

    Time stamps are wall start + emulated time, so with ``--speedup`` they stay consistent with
    ``time_boot_ms``. Flushed at least every ``flush_every_s`` wall seconds, so ``kill -9``
    loses at most that much. A failing write or flush (ENOSPC, EIO) prints one line on stderr
    and stops the recording; the boat goes on obeying its link."""

    def __init__(self, path: str | Path, wall_start_s: float, flush_every_s: float = 0.25) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[bytes] = open(self.path, "wb")
        self.truth: TruthTrack | None = None  # the true track beside it (``--truth``), flushed with it
        self._t0 = wall_start_s
        self._flush_every = flush_every_s
        self._last_flush = time.monotonic()
        self.records = 0
        self.failed: str | None = None
        self.errors = 0

    def _fail(self, exc: OSError) -> None:
        self.errors += 1
        if self.failed is None:
            self.failed = exc.strerror or str(exc)
            log.error("tlog %s: %s; recording stopped, the boat goes on", self.path, self.failed)

    def write(self, frame: bytes, t_s: float) -> None:
        if self.failed is not None:
            return
        usec = int((self._t0 + t_s) * 1e6) & ~3  # MAVProxy clears the low bits too
        try:
            self._f.write(struct.pack(">Q", usec) + bytes(frame))
        except OSError as exc:
            self._fail(exc)
            return
        self.records += 1

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self._flush_every:
            self._last_flush = now
            self.flush()
            if self.truth is not None:
                self.truth.flush()

    def flush(self) -> None:
        if self.failed is None and not self._f.closed:
            try:
                self._f.flush()
            except OSError as exc:
                self._fail(exc)

    def close(self) -> None:
        if self.truth is not None:
            self.truth.close()
        if self._f.closed:
            return
        self.flush()
        try:
            self._f.close()
        except OSError as exc:  # the buffer could not be written: already said, if at all
            if self.failed is None:
                self._fail(exc)


class TruthTrack:
    """The boat's true position at every physics step, beside its tlog (``vehicle_<i>.truth``):
    what a fleet's collisions are counted from (fleetctl/evaluation/truth.py), at the physics rate the
    batch simulator checks, where the tlog's fixes come at the guidance rate.

    Layout: the 8 bytes ``USVTRUTH``, the wall start [Unix s, float64 little-endian] (the tlog's
    stamps are wall start + emulated time), then one record a step: emulated time [s], North,
    East [m], three float64 little-endian (24 bytes; 1.2 kB/s at 50 Hz). Written in blocks with
    the tlog's flushes, so ``kill -9`` keeps all but the last quarter second; a failed write
    stops it with one line, like the tlog."""

    MAGIC = b"USVTRUTH"
    RECORD_BYTES = 24  # emulated time, North, East: three float64

    def __init__(self, path: str | Path, wall_start_s: float) -> None:
        self.path = Path(path)
        self._rows: list[tuple[float, float, float]] = []
        self.failed: str | None = None
        try:
            self._f: IO[bytes] | None = open(self.path, "wb")
            self._f.write(self.MAGIC + struct.pack("<d", wall_start_s))
        except OSError as exc:
            self._f = None
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        if self.failed is None:
            self.failed = exc.strerror or str(exc)
            log.error("truth track %s: %s; recording stopped, the boat goes on", self.path, self.failed)
        self._rows.clear()

    def add(self, t_s: float, north_m: float, east_m: float) -> None:
        if self.failed is None:
            self._rows.append((t_s, north_m, east_m))

    def flush(self) -> None:
        if self._f is None or self.failed is not None or not self._rows:
            return
        rows, self._rows = self._rows, []
        try:
            self._f.write(struct.pack(f"<{3 * len(rows)}d", *(v for row in rows for v in row)))
            self._f.flush()
        except OSError as exc:
            self._fail(exc)

    def close(self) -> None:
        if self._f is None or self._f.closed:
            return
        self.flush()
        try:
            self._f.close()
        except OSError as exc:
            self._fail(exc)


def read_truth(data: bytes) -> tuple[float, np.ndarray] | None:
    """A truth track's bytes (as :class:`TruthTrack` writes them) → (wall start [Unix s],
    ``(k, 3)`` rows of emulated time [s], North, East [m]); a cut-short last record is dropped.
    None: not a truth track."""
    head = len(TruthTrack.MAGIC) + 8
    if len(data) < head or data[: len(TruthTrack.MAGIC)] != TruthTrack.MAGIC:
        return None
    (wall_start,) = struct.unpack_from("<d", data, len(TruthTrack.MAGIC))
    body = data[head : head + (len(data) - head) // TruthTrack.RECORD_BYTES * TruthTrack.RECORD_BYTES]
    return wall_start, np.frombuffer(body, "<f8").reshape(-1, 3)
