"""Runs `fleetctl COMMAND FILE` for many hostile mission files in one interpreter (tests/missionfile/test_hostile_missions.py).

    python tests/_hostile_runner.py simulate|check-path|mission OUT_ROOT FILE...

Each file goes through ``fleetctl.cli.main`` exactly as the console script calls it, with its
stdout and stderr captured and a 30 s alarm; one JSON line per file: exit code, stderr, wall
time, whether an exception escaped main (a traceback), whether the run folder was created and
how many child processes this interpreter had afterwards (mission must fail before launching).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import sys
import time
import traceback
from pathlib import Path

LIMIT_S = 30


class Hang(Exception):
    pass


def _alarm(*_: object) -> None:
    raise Hang()


def children() -> int:
    me, n = os.getpid(), 0
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            n += ppid == me
    return n


def main() -> None:
    from fleetctl.cli import main as fleetctl

    command, root, files = sys.argv[1], Path(sys.argv[2]), sys.argv[3:]
    signal.signal(signal.SIGALRM, _alarm)
    for f in files:
        out = root / Path(f).stem
        argv = [command, f] + ([] if command == "check-path" else ["--out", str(out)]) + (["--speedup", "5"] if command == "mission" else [])
        err, std = io.StringIO(), io.StringIO()
        rc, tb, hang = None, "", False
        t0 = time.perf_counter()
        signal.alarm(LIMIT_S)
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
                rc = fleetctl(argv)
        except Hang:
            hang = True
        except SystemExit as exc:
            rc = exc.code
        except BaseException:  # noqa: BLE001 - that is what the test looks for
            tb = traceback.format_exc()
        finally:
            signal.alarm(0)
        print(json.dumps({"file": f, "rc": rc, "stderr": err.getvalue(), "stdout": std.getvalue()[-2000:], "traceback": tb,
                          "hang": hang, "wall_s": round(time.perf_counter() - t0, 3), "out_exists": out.exists(),
                          "children": children()}), flush=True)


if __name__ == "__main__":
    main()
