"""The agent's log: each line to :mod:`logging` as it happens (``fleetctl mission`` sends a
process's stderr to ``RUN_DIR/logs/``, so a crash loses nothing already said), and the last
lines kept for the stats file the agent writes at exit."""

from __future__ import annotations

import logging
from collections import deque

__all__ = ["KEPT_LINES", "RecentLog"]

KEPT_LINES = 200  # the agent's last log lines in its stats file


class RecentLog:
    """``append(line)`` logs ``line`` at INFO on ``logger`` and keeps the last :data:`KEPT_LINES`."""

    def __init__(self, logger: logging.Logger, keep: int = KEPT_LINES) -> None:
        self.logger = logger
        self._lines: deque[str] = deque(maxlen=keep)

    def append(self, line: str) -> None:
        self._lines.append(line)
        self.logger.info(line)

    def lines(self) -> list[str]:
        return list(self._lines)

    def __iter__(self):  # noqa: ANN204 - an iterator of str
        return iter(self._lines)

    def __len__(self) -> int:
        return len(self._lines)
