"""FlightWriter: one flight's MCAP file, a :class:`RawLogWriter` plus what the library serves
while it grows: the byte length of the valid prefix (everything up to the last flush, so a
download of a recording flight is a readable MCAP prefix) and running statistics.

Only the recorder's writer thread calls it.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path

from agent.rawlog import RawLogWriter
from server.flights.stats import RunningStats

FLUSH_INTERVAL_S = 0.5
"""The valid prefix is pushed to disk at least this often (RawLogWriter flushes ≤ 1 s too)."""


class FlightWriter:
    """Writes one flight (bytes as given) and tracks :attr:`flushed_bytes`."""

    def __init__(
        self,
        path: Path,
        start_ns: int,
        metadata: Mapping[str, Mapping[str, str]],
        flush_interval_s: float = FLUSH_INTERVAL_S,
    ) -> None:
        self.path = path
        self.stats = RunningStats(start_ns=start_ns)
        self._raw = RawLogWriter(path, metadata=metadata)
        self._flush_interval_s = flush_interval_s
        self._last_flush_s = time.monotonic()
        self.flushed_bytes = 0
        self.flush()

    def write(self, topic: str, type_name: str, log_time_ns: int, payload: bytes) -> None:
        self._raw.write_raw(topic, type_name, payload, log_time_ns)
        self.stats.add(topic, log_time_ns, payload)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._raw.add_metadata(name, data)

    def maybe_flush(self) -> None:
        """Flush if the last flush is older than the flush interval."""
        if time.monotonic() - self._last_flush_s >= self._flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress; everything before :attr:`flushed_bytes` is complete."""
        self._raw.flush()
        self.flushed_bytes = self.path.stat().st_size
        self._last_flush_s = time.monotonic()

    def close(self) -> None:
        """Write the summary and the footer; the file is then a complete MCAP."""
        self._raw.close()
        self.flushed_bytes = self.path.stat().st_size
