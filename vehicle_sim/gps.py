"""The boat's position sensor: what the autopilot believes, from a GPS with white noise and a
slowly drifting bias, and a fix that can be lost (the ``SIM_GPS_*`` parameters).

A plain receiver is off by about 1–2 m and wanders over minutes (the bias: a first-order
Gauss–Markov process, correlation time ``BIAS_TAU_S``), an RTK receiver by about 2 cm. The
error is drawn at the receiver's rate (5 Hz) and held in between, from a generator seeded by
the boat's noise key, so a run is reproducible. With both sigmas 0 (the default) the estimate
is the truth and nothing is drawn: the HIL comparison with the batch simulator stays exact.
"""

from __future__ import annotations

import math
import random

from .params import ParamTable

__all__ = ["Gps", "GPS_PRESETS", "BIAS_TAU_S"]

BIAS_TAU_S = 300.0  # correlation time of the bias drift (multipath, ionosphere): minutes
GPS_RATE_HZ = 5.0
# --gps presets: (SIM_GPS_NOISE, SIM_GPS_BIAS) in metres, 1σ per axis, and the fix type shown
GPS_PRESETS: dict[str, tuple[float, float, int]] = {
    "ideal": (0.0, 0.0, 3),  # GPS_FIX_TYPE_3D_FIX
    "plain": (0.4, 1.0, 3),  # ≈ 1.5 m horizontal RMS: a plain single-frequency receiver
    "rtk": (0.008, 0.012, 6),  # ≈ 2 cm: GPS_FIX_TYPE_RTK_FIXED
}


class Gps:
    """Position error (m North, m East) of the boat's GPS at emulated time ``t_s``."""

    def __init__(self, params: ParamTable, seed: int = 0, fix_type: int = 3) -> None:
        self.p = params
        self.fix_type_ok = fix_type
        self._rng = random.Random(seed)
        self._t = -math.inf
        self._bias = [0.0, 0.0]
        self._err = (0.0, 0.0)

    @property
    def has_fix(self) -> bool:
        return self.p["SIM_GPS_DISABLE"] == 0

    @property
    def fix_type(self) -> int:
        return self.fix_type_ok if self.has_fix else 1  # GPS_FIX_TYPE_NO_FIX

    @property
    def eph_cm(self) -> int:
        """GPS_RAW_INT eph (HDOP × 100): a rough match to the noise level."""
        if not self.has_fix:
            return 9999
        return max(50, min(9999, int(round(100 + 50 * math.hypot(self.p["SIM_GPS_NOISE"], self.p["SIM_GPS_BIAS"])))))

    def error(self, t_s: float) -> tuple[float, float]:
        """The position error now: bias + white noise, updated at 5 Hz (emulated)."""
        noise, bias_sigma = self.p["SIM_GPS_NOISE"], self.p["SIM_GPS_BIAS"]
        if noise == 0.0 and bias_sigma == 0.0:
            return (0.0, 0.0)
        dt = t_s - self._t
        if dt < 1.0 / GPS_RATE_HZ:
            return self._err
        g = self._rng.gauss
        if math.isinf(dt):  # first draw: the bias from its stationary distribution
            self._bias = [g(0.0, bias_sigma), g(0.0, bias_sigma)]
        else:
            a = math.exp(-dt / BIAS_TAU_S)
            s = bias_sigma * math.sqrt(max(0.0, 1.0 - a * a))
            self._bias = [a * self._bias[0] + g(0.0, s), a * self._bias[1] + g(0.0, s)]
        self._t = t_s
        self._err = (self._bias[0] + g(0.0, noise), self._bias[1] + g(0.0, noise))
        return self._err
