"""`fleetctl identify`: the closed loops of one's own boat from its logs (docs/identification.md).

- :mod:`.logs`: tlogs (both directions: the setpoints sent to the boat and its
  GLOBAL_POSITION_INT / ATTITUDE / VFR_HUD) and DataFlash ``.bin`` logs, through pymavlink;
- :mod:`.fit`: the steered segments, the fits of eq. 5's σ, ωn and eq. 7's pole (scipy), the
  turn-rate and speed limits, variance accounted for on held-out segments, −3 dB bandwidths;
- :mod:`.plan`: the manoeuvre to fly for it (speed steps and a heading zig-zag) as mission files.
"""
