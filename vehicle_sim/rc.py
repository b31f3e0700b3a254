"""The boat's RC input, imitating ArduPilot's RC_Channels fed by RC_CHANNELS_OVERRIDE (the only
radio an emulated boat has): the override rules, the mode switch and the sticks.

- Overrides (GCS_MAVLINK::handle_rc_channels_override): accepted only from SYSID_MYGCS;
  channels 1–8: UINT16_MAX leaves a channel as it is, 0 releases it; channels 9–18: 0 or
  UINT16_MAX leave it, UINT16_MAX − 1 releases it. A value lasts RC_OVERRIDE_TIME s (−1: for
  ever) without a new message. A released or expired channel reads 0 (no radio here).
- Mode switch (RC_Channel::read_mode_switch, debounce_completed): channel MODE_CH; a pulse
  outside (900, 2200) µs is no reading; six bands (< 1231, < 1361, < 1491, < 1621, < 1750,
  else) are positions 1..6 selecting MODE1..MODE6; a new position counts once it has held
  for 200 ms, and only a *change* of position changes the mode (the first valid position
  after start-up counts as one, as Rover's switch starts at "unknown").
- Sticks: steering on RCMAP_ROLL, throttle on RCMAP_THROTTLE, both centred channels (Rover
  sets the throttle as an angle channel: 1500 stop, ahead above, astern below) with RCn_MIN
  1100, RCn_TRIM 1500, RCn_MAX 1900 and a dead zone of 30 µs, scaled to −1..1.
"""

from __future__ import annotations

__all__ = ["SWITCH_DEBOUNCE_S", "RcInput", "mode_switch_position", "stick"]

UINT16_MAX = 65535
SWITCH_DEBOUNCE_S = 0.2  # RC_Channel.cpp SWITCH_DEBOUNCE_TIME_MS
RC_MIN, RC_TRIM, RC_MAX, RC_DZ = 1100, 1500, 1900, 30  # RCn_MIN/TRIM/MAX defaults, RCn_DZ of a Rover stick
N_CHANNELS = 18


def mode_switch_position(pwm: int) -> int | None:
    """Switch position 0..5 of a pulse width (RC_Channel::read_mode_switch), None when invalid."""
    if pwm <= 900 or pwm >= 2200:
        return None
    for pos, edge in enumerate((1231, 1361, 1491, 1621, 1750)):
        if pwm < edge:
            return pos
    return 5


def stick(pwm: int) -> float:
    """A centred channel scaled to −1..1 with the dead zone about the trim (RC_Channel::pwm_to_angle); 0 without a pulse."""
    if pwm <= 0:
        return 0.0
    if pwm > RC_TRIM + RC_DZ:
        return min((pwm - RC_TRIM - RC_DZ) / (RC_MAX - RC_TRIM - RC_DZ), 1.0)
    if pwm < RC_TRIM - RC_DZ:
        return max((pwm - RC_TRIM + RC_DZ) / (RC_TRIM - RC_DZ - RC_MIN), -1.0)
    return 0.0


class RcInput:
    """The overridden channels and the mode switch's state, on emulated time."""

    def __init__(self) -> None:
        self._value = [0] * N_CHANNELS
        self._since = [0.0] * N_CHANNELS
        self.switch_position: int | None = None  # the established position (None: unknown)
        self._debounce: tuple[int, float] | None = None  # the candidate position and since when
        self.overrides_received = 0

    def override(self, chans: list[int] | tuple[int, ...], t_s: float) -> None:
        """One RC_CHANNELS_OVERRIDE's chan1_raw..chan18_raw (already checked to come from SYSID_MYGCS)."""
        self.overrides_received += 1
        for i, v in enumerate(chans[:N_CHANNELS]):
            if i < 8:
                if v == UINT16_MAX:
                    continue
            elif v in (0, UINT16_MAX):
                continue
            else:
                v = 0 if v == UINT16_MAX - 1 else v
            self._value[i], self._since[i] = int(v), t_s

    def clear(self) -> None:
        """RC_Channels::clear_overrides (a failsafe does it)."""
        self._value = [0] * N_CHANNELS

    def pwm(self, channel: int, t_s: float, timeout_s: float) -> int:
        """The pulse width on ``channel`` (1-based) now: the override while it lasts, else 0."""
        i = channel - 1
        if not 0 <= i < N_CHANNELS or self._value[i] == 0:
            return 0
        if timeout_s >= 0 and t_s - self._since[i] >= timeout_s:
            return 0
        return self._value[i]

    def mode_switch(self, channel: int, t_s: float, timeout_s: float) -> int | None:
        """The new switch position (0..5) when the debounced position has just changed, else None."""
        if channel <= 0:
            return None
        pos = mode_switch_position(self.pwm(channel, t_s, timeout_s))
        if pos is None:
            return None
        if pos == self.switch_position:
            self._debounce = None
            return None
        if self._debounce is None or self._debounce[0] != pos:
            self._debounce = (pos, t_s)
            return None
        if t_s - self._debounce[1] < SWITCH_DEBOUNCE_S:
            return None
        self.switch_position, self._debounce = pos, None
        return pos
