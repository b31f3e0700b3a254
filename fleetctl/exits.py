"""One mapping of errors to exit codes and one-line messages, for every entry point
(``fleetctl``, ``fleetctl agent``): 0 done, 1 the run failed (each reason named), 2 bad input.
Every error is one line on stderr, never a traceback (``USVFLEET_TRACEBACK=1`` prints it too)."""

from __future__ import annotations

import errno
import os
import sys
from collections.abc import Callable

from missionfile.errors import EXIT_BAD_INPUT, EXIT_FAILED, UsvfleetError

__all__ = ["run_guarded"]


def run_guarded(run: Callable[[], int]) -> int:
    """``run()``'s exit code, or the one of the error it raised (the message on stderr)."""
    try:
        return int(run())
    except UsvfleetError as exc:  # every error of ours carries its exit code (missionfile.errors)
        print(str(exc) if exc.exit_code == EXIT_BAD_INPUT else f"FAILED: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        # the disk filled up, a folder became unwritable, a port was refused... while running
        _traceback()
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        full = " (disk full)" if exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT) else ""
        print(f"FAILED: {where}{exc.strerror or exc}{full}", file=sys.stderr)
        return EXIT_FAILED
    except (MemoryError, RecursionError) as exc:
        _traceback()
        print(f"FAILED: {type(exc).__name__}: the input is too big or too deep to handle", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:  # noqa: BLE001 - a bug still ends in one line and exit 1
        _traceback()
        text = str(exc).splitlines()[0][:300] if str(exc) else ""
        print(f"FAILED: internal error {type(exc).__name__}: {text} (USVFLEET_TRACEBACK=1 shows where)", file=sys.stderr)
        return EXIT_FAILED


def _traceback() -> None:
    if os.environ.get("USVFLEET_TRACEBACK"):
        import traceback

        traceback.print_exc()
