"""The project's one error base (missionfile is the lowest package: comms, vehicle_sim and
fleetctl all import it). Every error a user can cause or meet derives from
:class:`UsvfleetError` and carries the exit code the command line ends with, so each entry
point maps errors in one ``except UsvfleetError`` instead of a list of unrelated classes:

- :class:`BadInput` (exit 2): the input is wrong (a file, a key, an argument, a key file);
  ``str(err)`` is the one line for the user, naming what and where;
- :class:`RunFailed` (exit 1): the command started and could not finish.

Library code raises the specific subclass (``ConfigError``, ``SigningError``, ...); those that
predate this base keep ``ValueError`` as a second base, so ``except ValueError`` still works.
"""

from __future__ import annotations

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_OK", "BadInput", "RunFailed", "UsvfleetError"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class UsvfleetError(Exception):
    """Base of every error the project raises on purpose; ``exit_code`` is the process's."""

    exit_code: int = EXIT_FAILED


class BadInput(UsvfleetError, ValueError):
    """A one-line message for the user about their input; exit code 2."""

    exit_code = EXIT_BAD_INPUT


class RunFailed(UsvfleetError, RuntimeError):
    """The command started but could not finish (a one-line message); exit code 1."""

    exit_code = EXIT_FAILED
