"""The fleet's time base: the wall clock in real time, the supervisor's step in lockstep.

Every reading of time that decides anything in a boat's processes (a heartbeat's period, a
state's or a position's age, a failsafe timer, the dead-man) goes through :func:`wall_s` and
:func:`fleet_s`; bounds on how long to *wait* for something (an ACK, a reply) stay on the real
clock, since they only stop a wait, they decide nothing about the flight.

- **Real time** (the default, and what a real boat runs): :func:`wall_s` is ``time.time()``;
  fleet time is ``(wall − epoch) · speedup`` (comms.link.EmulatedClock).
- **Lockstep** (``fleetctl mission --lockstep``, docs/architecture.md "The clock"): the
  supervisor drives fleet time one step at a time (comms.stepclock); the process calls
  :func:`enter_lockstep` once with the fleet's epoch and :func:`set_step` at every step, and
  from then on the wall clock *is* the step: ``wall_s() = epoch + t_k``, so the same formulas
  (ages as wall differences × speedup, with speedup 1) give fleet-time answers whatever the
  load. Fleet time itself is returned exactly (``t_k``, not ``(epoch + t_k) − epoch``), so two
  flights with different epochs compare their times bit for bit.

One time base per process (a module state): a process belongs to one fleet.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

__all__ = ["enter_lockstep", "fleet_s", "in_lockstep", "leave_lockstep", "set_step", "step_s", "wall_s"]


@dataclass
class _Lockstep:
    epoch_wall_s: float
    t_s: float = 0.0  # the current step's fleet time [emulated s]


_state: _Lockstep | None = None


def enter_lockstep(epoch_wall_s: float, t_s: float = 0.0) -> None:
    """From now on this process's time is the supervisor's step (fleet time ``t_s`` until the next)."""
    global _state
    _state = _Lockstep(float(epoch_wall_s), float(t_s))


def leave_lockstep() -> None:
    """Back to the wall clock (tests that run both modes in one process)."""
    global _state
    _state = None


def in_lockstep() -> bool:
    return _state is not None


def set_step(t_s: float) -> None:
    """The supervisor's step: fleet time is ``t_s`` [emulated s] until the next one."""
    if _state is None:
        raise RuntimeError("set_step outside lockstep (enter_lockstep first)")
    _state.t_s = float(t_s)


def step_s() -> float | None:
    """The current step's fleet time, or None in real time."""
    return None if _state is None else _state.t_s


def wall_s() -> float:
    """Unix seconds as this process's logic sees them: ``time.time()``, or ``epoch + t_k`` in lockstep."""
    s = _state
    return time.time() if s is None else s.epoch_wall_s + s.t_s


def fleet_s(epoch_wall_s: float, speedup: float) -> float:
    """Fleet time of a clock with this epoch and speedup [emulated s]; exactly the step's in
    lockstep when the clock is the fleet's (its epoch, speedup 1)."""
    s = _state
    if s is None:
        return (time.time() - epoch_wall_s) * speedup
    if epoch_wall_s == s.epoch_wall_s and speedup == 1.0:
        return s.t_s
    return (s.epoch_wall_s + s.t_s - epoch_wall_s) * speedup
