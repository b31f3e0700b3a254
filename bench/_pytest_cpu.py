"""A pytest plugin: each test's wall time and CPU time (this process's and its reaped children's,
so the processes a flight starts count), for deciding which tests may share the machine
(docs/benchmarks.md, "The test suite"; tests/conftest.py ``HEAVY_WALL_CLOCK_*``).

    PYTHONPATH=bench .venv/bin/python -m pytest -q -m wall_clock -p _pytest_cpu

prints the totals and the tests by wall time with their CPU over wall at the end; with
``CPU_LOG=FILE`` also one JSON line a test there. A child still running when its test ends (a
process a module's fixture keeps) is counted when it is reaped, in a later test.
"""

from __future__ import annotations

import json
import os
import resource
import time
from collections.abc import Generator

import pytest

_rows: list[tuple[str, float, float]] = []  # (test, wall s, CPU s)


def _cpu_s() -> float:
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Generator[None, None, None]:
    wall, cpu = time.monotonic(), _cpu_s()
    yield
    row = (item.nodeid, time.monotonic() - wall, _cpu_s() - cpu)
    _rows.append(row)
    if log := os.environ.get("CPU_LOG"):
        with open(log, "a") as fh:
            fh.write(json.dumps({"id": row[0], "wall": round(row[1], 2), "cpu": round(row[2], 2)}) + "\n")


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if not _rows:
        return
    wall, cpu = sum(r[1] for r in _rows), sum(r[2] for r in _rows)
    tr = terminalreporter
    tr.section("CPU per test")
    tr.write_line(f"{len(_rows)} tests: {wall:.0f} s of wall, {cpu:.0f} s of CPU")
    for test, w, c in sorted(_rows, key=lambda r: -r[1])[:40]:
        tr.write_line(f"{w:7.1f} s {c:7.1f} s CPU  {c / w if w > 0 else 0.0:4.2f}  {test}")
