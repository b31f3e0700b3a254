"""The fleet's clock as a stranger on its network reads it (tests/_security_rogue.py,
tests/_command_stranger.py): from the run folder's ``fleet.json``.

- ``real time``: the wall's fleet clock, ``(time.time() - epoch_wall_s) * speedup``;
- ``lockstep``: the supervisor's last step, which it publishes in the open
  (comms.stepclock: steps are unauthenticated, docs/architecture.md "The clock"), so a
  stranger's attack lands at a time of the boats' clock whatever the machine's load.

:meth:`FleetClock.wait` paces a stranger's loop: a wall period in real time, the next step in
lockstep (one action a guidance period of fleet time either way).
"""

from __future__ import annotations

import threading
import time

import zenoh

from comms.stepclock import Step, step_key


class FleetClock:
    def __init__(self, session: zenoh.Session, fleet: dict) -> None:
        self.lockstep = fleet.get("clock") == "lockstep"
        self.epoch, self.speedup = float(fleet["epoch_wall_s"]), float(fleet["speedup"])
        self._cond = threading.Condition()
        self._t_s = 0.0
        self._k = -1
        self._step_wall = time.time()
        self._sub = session.declare_subscriber(step_key(fleet["fleet"]), self._on_step) if self.lockstep else None

    def _on_step(self, sample: zenoh.Sample) -> None:
        st = Step.decode(sample.payload.to_bytes())
        if st is None:
            return
        with self._cond:
            if st.k > self._k:  # a step is re-published until everyone answers: count it once
                self._k, self._t_s, self._step_wall = st.k, st.t_s, time.time()
                self._cond.notify_all()

    def now(self) -> float:
        """Fleet time [s]."""
        if not self.lockstep:
            return (time.time() - self.epoch) * self.speedup
        with self._cond:
            return self._t_s

    def wait(self, period_s: float, timeout_wall_s: float = 0.5) -> None:
        """Until ``period_s`` of fleet time has passed: a sleep in real time; in lockstep the
        first step at least that far on (bounded by ``timeout_wall_s``: the steps stop when the
        flight does)."""
        if not self.lockstep:
            time.sleep(period_s / self.speedup)
            return
        end = time.time() + timeout_wall_s
        with self._cond:
            target = self._t_s + period_s - 1e-6
            while self._t_s < target and time.time() < end:
                self._cond.wait(max(0.0, end - time.time()))

    def stalled_wall_s(self) -> float:
        """Wall seconds since the last new step (0 in real time: the wall clock never stops)."""
        if not self.lockstep:
            return 0.0
        with self._cond:
            return time.time() - self._step_wall

    def close(self) -> None:
        if self._sub is not None:
            self._sub.undeclare()
