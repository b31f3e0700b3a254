"""One log format for every process (agents, emulators, the supervisor), for every package
(missionfile is the lowest one): a record a line, flushed as written."""

from __future__ import annotations

import logging
import sys

__all__ = ["LOG_FORMAT", "configure_logging"]

LOG_FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"


def configure_logging(level: int = logging.INFO) -> None:
    """Log records to stderr, one line each (a process's entry point calls it; twice is harmless)."""
    root = logging.getLogger()
    if not any(getattr(h, "_usvfleet", False) for h in root.handlers):
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter(LOG_FORMAT))
        h._usvfleet = True  # type: ignore[attr-defined]  # configured once per process
        root.addHandler(h)
    root.setLevel(level)
