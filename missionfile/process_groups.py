"""The ``A ::: B`` grammar of a process holding several boats (``python -m vehicle_sim.multi A
::: B``, ``fleetctl agent A ::: B``): each group the argument list of one boat.

It lives in missionfile, the package every other one imports, because both sides use it and
vehicle_sim never imports fleetctl: the emulator's command line, and fleetctl's launcher, plan
and agent host.
"""

from __future__ import annotations

from collections.abc import Sequence

SEPARATOR = ":::"


def split_groups(argv: Sequence[str]) -> list[list[str]]:
    """``a b ::: c d`` → ``[[a, b], [c, d]]`` (empty groups refused)."""
    groups: list[list[str]] = [[]]
    for a in argv:
        if a == SEPARATOR:
            groups.append([])
        else:
            groups[-1].append(a)
    if any(not g for g in groups):
        raise ValueError(f"empty boat between '{SEPARATOR}' separators")
    return groups


def group_command(cmds: Sequence[list[str]], head: list[str], new_head: list[str]) -> list[str]:
    """One process's command for several boats: each one-boat command with its ``head``
    (interpreter and module) dropped, joined by ``:::`` after ``new_head``."""
    out = list(new_head)
    for k, c in enumerate(cmds):
        if c[: len(head)] != head:
            raise ValueError(f"unexpected command head {c[:len(head)]}, wanted {head}")
        out += ([SEPARATOR] if k else []) + c[len(head) :]
    return out
