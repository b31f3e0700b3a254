"""The decentralised batch simulator: every boat of every run steers on its own view of the fleet,
as its agent does (docs/agent.md, docs/link-degradation.md "Own views in the batch").

Per run and boat, exactly the agent's inputs:

- its **own tick phase**: agents are not synchronised; each boat's guidance tick falls on its own
  physics step within the guidance period (drawn per run and boat), and its setpoint is held
  until its next tick;
- its **own position as GLOBAL_POSITION_INT** carries it: latitude and longitude in 1e-7 deg
  (≈ 1.1 cm North, 0.8 cm East here), velocities in cm/s, through the emulator's and the
  agent's pymap3d conversions (:class:`GlobalPositionInt`);
- **who hears whom, per directed link and message**: every state a boat publishes (at its tick,
  at most ``network.state_rate_hz``) goes through the mission's link model,
  :meth:`comms.degradation.BatchLinkModel.send` (partitions at the send time, range from the
  receiver's last published position, Gilbert–Elliott bursts one transition per message,
  dropout), the same causes in the same order as the HIL receiver's :class:`LinkModel`;
- a **delay line**: a delivered message arrives ``latency + jitter·N(0, 1)`` (≥ 0) later; at its
  tick a boat holds, per neighbour, the newest message that has arrived (an older one arriving
  late is discarded, as on receipt); a message published at the same physics step as the
  receiver's tick is not yet there (on the HIL fleet it is still on the wire);
- the **stale timeout**: a state older than ``network.stale_after_s`` is not used;
- then the agent's per-tick decision itself, :func:`fleetctl.guidance.decision.decide`: dead
  reckoning by age, its own centroid of itself and those it hears, its own s with the agent's
  reconciliation rule, the law, its own s advanced.

Before the start every boat has published its state at rest once (not flying: its s does not
count), as the agents do while they wait for ``go``. The plant, disturbances, collision count
and recording are the full-information simulator's (:mod:`fleetctl.sim.batch`).

Arrays: runs B, boats n, in-flight slots D per link; link arrays are ``(B, receiver, sender)``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pymap3d

from comms.degradation import BatchLinkModel
from fleetctl.guidance.decision import Decision, View, decide
from missionfile import Home, Mission

_PHASE_KEY = 0x9A5E  # the per-run stream of tick phases
# a state message's row: position N, E; velocity N, E; s; ṡ; send time; guided (0/1); message
# number (a float holds it exactly)
_POS, _VEL, _S, _SDOT, _T, _GUIDED, _NUM, _FIELDS = slice(0, 2), slice(2, 4), 4, 5, 6, 7, 8, 9

Probe = Callable[[int, np.ndarray, np.ndarray, View, np.ndarray, Decision], None]


class GlobalPositionInt:
    """What an agent reads of positions and velocities sent as GLOBAL_POSITION_INT, by the
    emulator's and the agent's own conversions: pymap3d's ned2geodetic, lat/lon rounded to
    1e-7 deg (≈ 1.1 cm North, 0.8 cm East here), geodetic2ned at the home's altitude; vx/vy
    rounded to cm/s (``msg.vx / 100``).

    pymap3d is called through a quartic fit of each of its two maps around ``home`` within
    :attr:`RADIUS_M`, made from pymap3d itself at construction and checked there: the fit's
    error is below 1e-6 of a 1e-7 deg step and 1e-6 m (so a rounding differs from pymap3d's
    only for a value within 1e-6 of a half step: ≈ 2 in a million), at a tenth of the cost (a
    decentralised batch converts every boat's position at every tick). A position beyond the
    radius goes through pymap3d itself. (An affine map would not do: 100 m from home its
    rounding differs from pymap3d's for 2–5 % of positions.)"""

    RADIUS_M = 2000.0
    FIT_TOL_E7 = 1e-6  # forward fit error bound [1e-7 deg]
    FIT_TOL_M = 1e-6  # inverse fit error bound [m]

    def __init__(self, home: Home) -> None:
        self.home = home
        self.lat0_e7, self.lon0_e7 = home.lat * 1e7, home.lon * 1e7
        g = np.linspace(-self.RADIUS_M, self.RADIUS_M, 41)
        x, y = (a.ravel() for a in np.meshgrid(g, g))
        lat, lon, _ = pymap3d.ned2geodetic(x, y, 0.0, home.lat, home.lon, home.alt_m)
        dlat, dlon = np.asarray(lat) * 1e7 - self.lat0_e7, np.asarray(lon) * 1e7 - self.lon0_e7
        self._fwd = self._fit(x / self.RADIUS_M, y / self.RADIUS_M, dlat, dlon, self.FIT_TOL_E7)
        # the inverse on the 1e-7 deg grid values the agent converts back
        self._sl, self._so = float(np.abs(dlat).max()), float(np.abs(dlon).max())
        n, e, _ = pymap3d.geodetic2ned((self.lat0_e7 + dlat) * 1e-7, (self.lon0_e7 + dlon) * 1e-7, home.alt_m, home.lat, home.lon, home.alt_m)
        self._inv = self._fit(dlat / self._sl, dlon / self._so, np.asarray(n), np.asarray(e), self.FIT_TOL_M)

    @staticmethod
    def _terms(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The monomials u^i v^j, i + j ≤ 4, ``(15, ...)`` (stacked first: contiguous copies,
        and the fit is then one ``coef @ terms``)."""
        u2, v2 = u * u, v * v
        one = np.ones_like(u)
        pu = [one, u, u2, u2 * u, u2 * u2]  # [0] unused: the i = 0 terms are pv's
        pv = [one, v, v2, v2 * v, v2 * v2]
        terms = [one] + pv[1:]  # i = 0
        for i in range(1, 5):
            terms += [pu[i]] + [pu[i] * pv[j] for j in range(1, 5 - i)]
        return np.stack(terms)

    def _fit(self, u, v, a, b, tol):
        A = self._terms(u, v).T
        ca, *_ = np.linalg.lstsq(A, a, rcond=None)
        cb, *_ = np.linalg.lstsq(A, b, rcond=None)
        err = max(np.abs(A @ ca - a).max(), np.abs(A @ cb - b).max())
        return (ca, cb) if err < tol else None

    def __call__(self, position_m: np.ndarray, velocity_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions ``(..., 2)`` and velocities ``(..., 2)`` as the agent reads them."""
        vel = np.round(velocity_mps * 100.0) / 100.0
        x, y = position_m[..., 0], position_m[..., 1]
        h = self.home
        if self._fwd is None or self._inv is None or np.abs(position_m).max(initial=0.0) > self.RADIUS_M:
            lat, lon, _ = pymap3d.ned2geodetic(x, y, 0.0, h.lat, h.lon, h.alt_m)
            lat_q = np.round(np.asarray(lat) * 1e7) * 1e-7  # the agent: msg.lat * 1e-7
            lon_q = np.round(np.asarray(lon) * 1e7) * 1e-7
            n, e, _ = pymap3d.geodetic2ned(lat_q, lon_q, h.alt_m, h.lat, h.lon, h.alt_m)
            return np.stack([np.asarray(n, float), np.asarray(e, float)], axis=-1), vel
        A = self._terms(x / self.RADIUS_M, y / self.RADIUS_M)
        lat_i = np.round(self.lat0_e7 + _apply(self._fwd[0], A))  # the emulator: int(round(lat * 1e7))
        lon_i = np.round(self.lon0_e7 + _apply(self._fwd[1], A))
        B = self._terms((lat_i - self.lat0_e7) / self._sl, (lon_i - self.lon0_e7) / self._so)
        return np.stack([_apply(self._inv[0], B), _apply(self._inv[1], B)], axis=-1), vel


def _apply(coef: np.ndarray, terms: np.ndarray) -> np.ndarray:
    """Σ_k coef_k terms_k: a fit ``(15,)`` on its terms ``(15, ...)``, ``(...)`` (one matmul)."""
    return (coef @ terms.reshape(len(coef), -1)).reshape(terms.shape[1:])


def tick_phases(run_seeds: np.ndarray, n: int, steps_per_tick: int) -> np.ndarray:
    """Each boat's guidance tick phase, in physics steps within the period, ``(B, n)`` int: drawn
    from the run's seed alone (a run's phases do not depend on the batch)."""
    return np.array([np.random.default_rng([int(s), _PHASE_KEY]).integers(0, steps_per_tick, n) for s in run_seeds], dtype=np.int64)


class OwnViews:
    """The fleet network and every boat's guidance state for B runs of n boats (module doc).

    :meth:`tick` runs the ticks due at one physics step and returns the boats that ticked with
    their new setpoints; the caller holds the setpoints between ticks and steps the plant."""

    def __init__(self, mission: Mission, run_seeds: np.ndarray, path, follow: bool, dt_s: float, probe: Probe | None = None) -> None:
        n, gd, net = mission.count, mission.guidance, mission.network
        B = len(run_seeds)
        self.m, self.path, self.follow, self.dt, self.probe = mission, path, follow, dt_s, probe
        self.B, self.n = B, n
        self.steps_per_tick = max(1, round(1.0 / (gd.rate_hz * dt_s)))
        self.period_s = self.steps_per_tick * dt_s
        self.publish_every_s = 1.0 / net.state_rate_hz
        phase = tick_phases(run_seeds, n, self.steps_per_tick)
        self.gpi = GlobalPositionInt(mission.home)
        self.ticking = [np.nonzero(phase == r) for r in range(self.steps_per_tick)]  # (run, boat) per residue
        # the links' random stream: the network's seed and this batch's runs, so that two units
        # of one sweep cell (other runs, the same mission) do not replay each other's draws
        base = net.seed if net.seed is not None else mission.seed
        seed = int(np.random.SeedSequence([int(base), int(run_seeds[0]), B]).generate_state(1)[0])
        self.model = BatchLinkModel(net, n, seed=seed, batch_shape=(B,))
        # the guidance state of every boat
        self.s = np.full((B, n), np.nan)  # NaN: no value yet (adopt the neighbours' median)
        self.s_dot = np.zeros((B, n))
        self.last_publish_s = np.full((B, n), -np.inf)
        self.published_m = np.zeros((B, n, 2))  # each boat's last published position (range model)
        self.count = np.zeros((B, n), np.int64)  # messages published per boat
        # the delay line: deliveries by the physics step from which they are there, each the
        # links' flat (run, receiver, sender) indices into ``link`` and the messages' rows (K, _FIELDS)
        self.pending: dict[int, list[tuple[np.ndarray, ...]]] = {}
        # per link (B, receiver, sender): the newest state delivered so far, one row of _FIELDS
        # (one gather per tick and one scatter per delivery, not one per field)
        self.link = np.zeros((B, n, n, _FIELDS))
        self.link[..., _T] = -np.inf  # never delivered
        self.link[..., _NUM] = -1.0
        self.sent = np.zeros(B, np.int64)  # messages on links (sender, receiver ≠ sender)
        self.delivered = np.zeros(B, np.int64)

    def start(self, positions_m: np.ndarray, velocities_mps: np.ndarray) -> None:
        """Every boat's state at rest, published once a period before the start (not flying)."""
        rb, ri = np.nonzero(np.ones((self.B, self.n), bool))
        pos, vel = self.gpi(positions_m[rb, ri], velocities_mps[rb, ri])
        self._publish(-self.period_s, rb, ri, pos, vel, np.zeros(len(rb)), np.zeros(len(rb)), guided=False)

    def tick(
        self, k: int, positions_m: np.ndarray, velocities_mps: np.ndarray, headings_rad: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, Decision] | None:
        """The ticks due at physics step ``k`` (true states ``(B, n, 2)``): the boats that ticked
        ``(run (M,), boat (M,))`` and their decisions, or None when no boat ticks."""
        self._deliver(k)
        rb, ri = self.ticking[k % self.steps_per_tick]
        if len(rb) == 0:
            return None
        t = k * self.dt
        pos, vel = self.gpi(positions_m[rb, ri], velocities_mps[rb, ri])
        own_s = self.s[rb, ri]
        held = self.link[rb, ri]  # (M, n, _FIELDS), a copy
        age = t - held[..., _T]  # (M, n): the boat's own slot was never delivered (-inf: not heard)
        view = View(
            own_position_m=pos, own_velocity_mps=vel, own_age_s=np.zeros(len(rb)),
            position_m=held[..., _POS], velocity_mps=held[..., _VEL], age_s=np.where(np.isfinite(age), age, 0.0),
            s_m=held[..., _S], s_dot_mps=held[..., _SDOT],
            heard=age <= self.m.network.stale_after_s, guided=held[..., _GUIDED] > 0.5,
            known=np.isfinite(age),  # ever delivered: a remembered obstacle once stale (eq. L3)
            # the compass heading GLOBAL_POSITION_INT reports (cdeg), for course control
            own_heading_rad=None if headings_rad is None else np.radians(np.round(np.degrees(headings_rad[rb, ri]) * 100) / 100),
        )
        # the agent publishes before it decides: its s of the previous tick, advanced (0 before any);
        # the view above holds copies, so what this step's publishers send is on the wire, not in it
        due = t - self.last_publish_s[rb, ri] >= self.publish_every_s - 1e-9
        if due.any():
            pb, pi = rb[due], ri[due]
            self._publish(t, pb, pi, pos[due], vel[due], np.nan_to_num(own_s[due]), self.s_dot[pb, pi], guided=True)
        d = decide(view, own_s, self.path, self.m.swarm, self.m.guidance, period_s=self.period_s, follow=self.follow)
        if self.probe is not None:
            self.probe(k, rb, ri, view, own_s, d)
        self.s[rb, ri] = d.s_next_m
        self.s_dot[rb, ri] = d.s_dot_mps
        return rb, ri, d

    def _publish(self, t: float, rb, ri, pos, vel, s, s_dot, *, guided: bool) -> None:
        """Boats ``(rb, ri)`` publish their state at ``t``: each receiver's link model decides
        (its distance from its own last published position, as the agent's FleetLink does),
        and each delivered copy joins the delay line."""
        rows = np.empty((len(rb), _FIELDS))
        rows[:, _POS], rows[:, _VEL], rows[:, _S], rows[:, _SDOT] = pos, vel, s, s_dot
        rows[:, _T], rows[:, _GUIDED], rows[:, _NUM] = t, float(guided), self.count[rb, ri]
        self.count[rb, ri] += 1
        self.last_publish_s[rb, ri] = t
        self.published_m[rb, ri] = pos
        dx = self.published_m[rb] - pos[:, None, :]  # (M, n, 2)
        dist = np.sqrt(dx[..., 0] * dx[..., 0] + dx[..., 1] * dx[..., 1])  # ‖·‖ as np.linalg.norm, its bits, 3× faster
        step = self.model.send(t, rb, ri, dist)
        ok = step.mask
        self.sent += np.bincount(rb, minlength=self.B) * (self.n - 1)
        self.delivered += np.bincount(rb, weights=ok.sum(axis=1), minlength=self.B).astype(np.int64)
        m_idx, i = np.nonzero(ok)
        if len(m_idx) == 0:
            return
        # there from the first physics step at or after its arrival, and never at the step it
        # was sent: the receivers ticking now built their views before anyone published
        k_sent = round(t / self.dt)
        due = np.maximum(np.ceil((t + step.delay_ms[m_idx, i] / 1000.0) / self.dt - 1e-9).astype(np.int64), k_sent + 1)
        link = (rb[m_idx] * self.n + i) * self.n + ri[m_idx]  # the flat (run, receiver, sender) index
        msg = (link, rows[m_idx])
        first, last = int(due.min()), int(due.max())
        if first == last:  # no jitter: every copy is due at the same step
            self.pending.setdefault(first, []).append(msg)
            return
        for k in np.unique(due).tolist():
            sel = due == k
            self.pending.setdefault(k, []).append(tuple(a[sel] for a in msg))

    def _deliver(self, k: int) -> None:
        """Every message due by step ``k`` becomes its link's state unless a newer one is already
        there (an older one arriving late is discarded, as on receipt)."""
        flat = self.link.reshape(-1, _FIELDS)  # a view: (B n n, _FIELDS)
        for kd in [x for x in self.pending if x <= k]:
            for link, rows in self.pending.pop(kd):
                newer = rows[:, _NUM] > flat[link, _NUM]
                if not newer.all():
                    link, rows = link[newer], rows[newer]
                flat[link] = rows

    def fleet_s(self) -> np.ndarray:
        """The furthest target any boat of each run holds, ``(B,)`` (the supervisor's 'done')."""
        return np.nan_to_num(np.nanmax(np.where(np.isnan(self.s), -np.inf, self.s), axis=1), neginf=0.0)

    def mean_s(self) -> np.ndarray:
        """The boats' mean target s per run, ``(B,)`` (0 before any tick)."""
        return np.where(np.isnan(self.s), 0.0, self.s).mean(axis=1)
