"""`make test`'s two passes, run side by side (docs/architecture.md, "Tests").

The suite has two kinds of tests (tests/conftest.py): those whose answer does not hang on the
wall clock (unit tests, batches, command-line checks, lockstep flights: the *logic* pass, CPU-bound,
both cores busy) and those marked ``wall_clock`` (real-time flights, rates, latencies, timeouts:
bound by the wall clock, ≈ half a core on average). One after the other, the second left a core
idle for its whole length. So both run at once: the wall-clock pass at normal priority, the logic
pass at a lower one (``nice``), so the real-time tests get the CPU whenever they want it (they
wake, run briefly, sleep: the scheduler lets a woken task of higher weight in at once) and the
logic pass takes what they leave. A lockstep flight or a batch gives the same answer however
little CPU it gets (tests/ground/test_lockstep.py flies one beside two CPU hogs); what a real-time
test meets is a load of lower priority than the two hogs at normal priority the suite is also
run beside (bench/beside_hogs.sh, docs/benchmarks.md "The test suite").

Once the wall-clock pass is done the logic pass is put back at normal priority (it then meets
only the machine's other work, against which it should have its fair share). The logic pass
writes to the terminal as it goes; the wall-clock pass to ``--log`` (both at once
on one terminal would interleave their progress), printed whole when both are done. The exit
status is 0 only if both passes passed. Ctrl-C reaches both (one process group), each pytest
ends its tests as it does alone, and this waits for them.

    python tests/run_passes.py [--fast] [-n 2] [--log runs/tests/wall-clock.log] [-- pytest args]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
# The logic pass's niceness: a weight about a third of the wall-clock pass's (CFS: 1024 at 0,
# 335 at 5), so a woken real-time test wins the CPU; beside two CPU hogs at normal priority the
# logic pass still gets a core's worth (its flights' timeouts are minutes, docs/benchmarks.md)
LOGIC_NICE = 5


def _pytest(marker: str, workers: int, extra: list[str], cache: str) -> list[str]:
    return [sys.executable, "-m", "pytest", "-q", "-m", marker, "-n", str(workers), "--dist", "loadgroup",
            "-o", f"cache_dir={cache}", *extra]


def _nice() -> None:
    os.nice(LOGIC_NICE)


def _renice(pid: int) -> None:
    """The logic pass back at normal priority once the wall-clock pass is done: from then on it
    only meets the machine's other work (another session's suite, two CPU hogs), and against
    that it should have its fair share, not a third of one. Every process of it, parents first
    (a child started meanwhile inherits its parent's), twice for those started while this ran;
    without the privilege to raise a priority (not root) it stays niced."""
    import psutil

    for _ in range(2):
        try:
            procs = [psutil.Process(pid), *psutil.Process(pid).children(recursive=True)]
        except psutil.NoSuchProcess:
            return
        for p in procs:
            try:
                if p.nice() > 0:
                    p.nice(0)
            except psutil.NoSuchProcess:
                continue
            except psutil.AccessDenied:
                return


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fast", action="store_true", help="leave out the tests marked slow (make test-fast)")
    ap.add_argument("-n", type=int, default=2, help="pytest-xdist workers of each pass (default 2)")
    ap.add_argument("--log", type=Path, default=REPO / "runs" / "tests" / "wall-clock.log",
                    help="where the wall-clock pass writes (printed at the end)")
    ap.add_argument("pytest_args", nargs="*", help="after --: passed to both pytest runs")
    a = ap.parse_args(argv)
    more = " and not slow" if a.fast else ""
    a.log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with a.log.open("w") as log:
        wall = subprocess.Popen(_pytest(f"wall_clock{more}", a.n, a.pytest_args, ".pytest_cache/wall_clock"),
                                cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
        print(f"the wall-clock pass runs beside this one, its output in {a.log} (printed at the end)", flush=True)
        logic = subprocess.Popen(_pytest(f"not wall_clock{more}", a.n, a.pytest_args, ".pytest_cache/logic"),
                                 cwd=REPO, preexec_fn=_nice)

        def _terminated(*_: object) -> None:
            # a TERM for the runner (a CI's timeout) is an interruption of both: each ends as at Ctrl-C
            for p in (logic, wall):
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            raise KeyboardInterrupt

        signal.signal(signal.SIGTERM, _terminated)
        reniced = announced = False
        try:
            # both polled each round (each poll sets that pass's returncode)
            while (running := [q.poll() is None for q in (logic, wall)]) != [False, False]:
                logic_runs, wall_runs = running
                if logic_runs and not wall_runs and not reniced:
                    _renice(logic.pid)
                    reniced = True
                if wall_runs and not logic_runs and not announced:
                    print(f"logic pass: exit {logic.returncode} after {time.monotonic() - t0:.0f} s; "
                          "waiting for the wall-clock pass", flush=True)
                    announced = True
                time.sleep(0.5)
        except KeyboardInterrupt:
            # the terminal's Ctrl-C reached both pytests too: let them end their tests, then say so
            for p in (logic, wall):
                try:
                    p.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    p.send_signal(signal.SIGKILL)
                    p.wait()
    print(f"\n---- the wall-clock pass ({a.log}) ----", flush=True)
    sys.stdout.write(a.log.read_text(errors="replace"))
    print(f"---- both passes in {time.monotonic() - t0:.0f} s: logic exit {logic.returncode}, "
          f"wall-clock exit {wall.returncode} ----", flush=True)
    return 0 if logic.returncode == 0 and wall.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
