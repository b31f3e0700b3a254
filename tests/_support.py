"""Shared test helpers (imported as _support). Tests run against the real package, real files and processes."""

from __future__ import annotations

import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TESTS = REPO / "tests"  # the shared helpers and the strangers' scripts (tests/_*.py), the data
CONFIGS = REPO / "configs"




def cli_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


PYTHON = sys.executable
