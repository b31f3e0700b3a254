"""One boat on emulated time: the plant with its disturbances (:class:`Plant`), and the
fixed-step loop that runs it ``speedup`` times faster than the wall clock (:func:`run`).

Emulated time is derived from the wall clock, never accumulated: t = (monotonic − start)·F.
The loop steps the physics until it has caught up with t, then sleeps in ``select()`` on the
endpoints' sockets until the wall deadline of the next message due out, so it neither drifts
nor busy-polls (at 1× a boat costs under 2 % of a core: docs/benchmarks.md). A message that
arrives while it sleeps wakes it: the physics catches up to the arrival's emulated time and
the message is handled then.
"""

from __future__ import annotations

import gc
import select
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from missionfile import BoatParams, Disturbance

from .disturbance import draw_disturbance
from .model import BoatState, heading, step

__all__ = ["LoopStats", "Plant", "run"]


class Plant:
    """The boat's plant (vehicle_sim.model) plus its disturbances, stepped at ``physics_dt_s``.

    Disturbances follow the batch simulator's schedule exactly (fleetctl/sim/batch.py): draw
    number ``k // n_noise`` at every step ``k`` that is a multiple of ``n_noise``, held in
    between; the position kick of Table I is applied at the draw. With the key
    ``boat_keys(seed, n)[i-1]`` the emulated boat i sees the batch simulator's noise stream.
    """

    def __init__(
        self,
        params: BoatParams,
        x_m: float,
        y_m: float,
        heading_rad: float,
        disturbance: Disturbance | None = None,
        noise_key: np.uint64 | None = None,
    ) -> None:
        self.p = params
        self.dt_s = params.physics_dt_s
        self.dist = disturbance or Disturbance()
        self.key = np.asarray(np.uint64(0) if noise_key is None else noise_key, dtype=np.uint64)
        self.n_noise = max(1, round(self.dist.noise_period_s / self.dt_s))
        self.current_ne = np.asarray(self.dist.current.velocity_ne, float)
        self.noisy = bool(self.dist.speed_sigma_mps or self.dist.heading_sigma_rad or self.dist.position_sigma_m)
        self.state = BoatState.at_rest(np.float64(x_m), np.float64(y_m), np.float64(heading_rad))
        self.k = 0  # steps taken; emulated time is k·dt
        self._speed_noise = 0.0
        self._heading_noise = 0.0
        # the autopilot's say each step (None: the boat's vehicle.speed_over_ground; False while
        # its speed loop is off: HOLD, MANUAL, disarmed)
        self.speed_over_ground: bool | None = None

    @property
    def t_s(self) -> float:
        return self.k * self.dt_s

    @property
    def position_ne(self) -> tuple[float, float]:
        return float(self.state.x_m), float(self.state.y_m)

    @property
    def heading_rad(self) -> float:
        """Heading wrapped to (−π, π]."""
        return float(heading(self.state))

    def step(self, speed_ref_mps: float, heading_ref_rad: float) -> None:
        """Advance one physics step with the references held over it."""
        if self.noisy and self.k % self.n_noise == 0:
            sn, hn, kick = draw_disturbance(
                self.key, self.k // self.n_noise, self.dist.speed_sigma_mps, self.dist.heading_sigma_rad, self.dist.position_sigma_m
            )
            self._speed_noise, self._heading_noise = float(sn), float(hn)
            if np.any(kick):
                self.state.x_m = self.state.x_m + kick[..., 0]
                self.state.y_m = self.state.y_m + kick[..., 1]
        self.state = step(
            self.state, speed_ref_mps, heading_ref_rad, self.p, self.dt_s, self.current_ne, self._speed_noise, self._heading_noise,
            self.speed_over_ground,
        )
        self.k += 1


@dataclass
class LoopStats:
    """Timing of :func:`run` (wall seconds unless said otherwise)."""

    steps: int = 0
    wakeups: int = 0
    max_lag_s: float = 0.0  # largest emulated-time lag behind the deadline seen (emulated s)
    setpoints_named: int = 0  # lockstep: steps that named a setpoint of some boat of the fleet
    setpoints_waited: int = 0  # lockstep: steps that had to wait for a setpoint they named (vehicle_sim/lockstep.py)
    setpoints_late: int = 0  # lockstep: steps advanced without it (the wait ran out)
    started_wall: float = field(default_factory=time.time)


def run(
    plant: Plant,
    speedup: float,
    control: Callable[[float], tuple[float, float]],
    after_step: Callable[[float], None],
    on_readable: Callable[[Sequence[int]], None],
    fds: Callable[[], Sequence[int]],
    should_stop: Callable[[], bool],
    on_idle: Callable[[], None] = lambda: None,
    next_due: Callable[[float], float] | None = None,
    until_t_s: float | None = None,
    max_catch_up_steps: int = 50,
    stats: LoopStats | None = None,
) -> LoopStats:
    """Step ``plant`` on emulated time until ``should_stop()`` (or emulated ``until_t_s``).

    Each physics step: ``control(t)`` gives the (speed, heading) references at the step's
    emulated time t, the plant steps, then ``after_step(t + dt)`` (telemetry that fell due).
    ``on_readable(fds)`` is called when sockets have data, ``on_idle()`` once per wake-up
    (flushing, stats). ``next_due(t)`` gives the emulated time of the next thing that must
    leave on time (a telemetry message): the loop sleeps until then and runs the physics steps
    in between in one batch, each at its own emulated time, so results do not change but the
    wake-ups drop from 50/s to about the telemetry rate (the CPU cost at 1× is wake-ups, not
    physics). Without it, the loop wakes every physics step. At most ``max_catch_up_steps``
    steps run between two socket polls, so an overloaded machine delays emulated time but never starves the link; the lag behind
    the deadline is recorded in ``max_lag_s``.
    """
    st = stats or LoopStats()
    # everything allocated at start-up (pymavlink's dialect, numpy, the config) lives as long as
    # the process: keep it out of the collector, whose full pass over it stalls every boat of
    # the process at once (docs/benchmarks.md, "Scale and latency")
    gc.freeze()
    dt = plant.dt_s
    k0 = plant.k
    start = time.monotonic()

    def done() -> bool:
        return until_t_s is not None and plant.t_s >= until_t_s - 1e-9

    def catch_up() -> int:
        """Step the physics up to the wall clock's emulated time (bounded); the number of steps."""
        now_e = (time.monotonic() - start) * speedup  # emulated seconds since the loop began
        n = 0
        while (plant.k - k0 + 1) * dt <= now_e and n < max_catch_up_steps and not done():
            speed_ref, heading_ref = control(plant.t_s)
            plant.step(speed_ref, heading_ref)
            after_step(plant.t_s)
            n += 1
        st.steps += n
        st.max_lag_s = max(st.max_lag_s, now_e - (plant.k - k0) * dt)
        return n

    while not should_stop() and not done():
        n = catch_up()
        on_idle()
        wake_e = (plant.k - k0 + 1) * dt
        if next_due is not None:
            wake_e = max(wake_e, next_due(plant.t_s) - k0 * dt)
        deadline = start + wake_e / speedup
        timeout = max(0.0, deadline - time.monotonic()) if n < max_catch_up_steps else 0.0
        readable, _, _ = select.select(list(fds()), [], [], timeout)
        st.wakeups += 1
        if readable:
            catch_up()  # so a message is handled at the emulated time it arrived
            on_readable(readable)
    return st
