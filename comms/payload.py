"""The binary state message a boat publishes to the fleet (docs/network.md, "Payload").

One fixed little-endian block of :data:`BASE_SIZE` bytes, then an optional *trailer*: bytes a
later version of the protocol may append (issue 8 will put a MAC there). A version-1 reader
accepts and returns the trailer untouched, so adding an authenticated trailer does not change
the layout of the block it authenticates.

Byte layout (offsets in bytes, ``<`` = little endian, no padding)::

    0   u8    version        (= VERSION)
    1   u8    flags          (FLAG_ARMED | FLAG_GUIDED | FLAG_PATH_DONE | FLAG_OUT_OF_FORMATION |
                              FLAG_NO_FIX; other bits reserved, 0)
    2   u16   vehicle_id     (1..65535; equals the <id> of the key expression it came on)
    4   u32   seq            (per-sender counter, starts at 0, wraps at 2**32)
    8   f64   t_s            the fleet clock at the sample [s]: Unix time by default (epoch 0,
                                 speedup 1), F × (Unix time − epoch) with --epoch/--speedup
    16  f64   wall_s         sender's wall clock at send, time.time() [s] (one-way latency)
    24  f64   x_m            North, local NED [m]
    32  f64   y_m            East, local NED [m]
    40  f32   vn_mps         velocity North [m/s]
    44  f32   ve_mps         velocity East [m/s]
    48  f32   heading_rad    (-pi, pi], from North towards East
    52  f64   s_m            virtual-target arc length [m]
    60  f64   s_dot_mps      virtual-target rate ds/dt [m/s]
    68  ...   trailer        (optional; empty in version 1)

Degraded states (docs/agent.md, "Who commands a boat"): ``FLAG_OUT_OF_FORMATION`` — the boat is
not flying the formation (its agent yielded to a pilot or an autopilot failsafe, an operator
aborted it, or it fell behind the shared target): its state is its real one, neighbours avoid
it as an obstacle and leave it out of their centroid and target. ``FLAG_NO_FIX`` — its autopilot
has no usable position: x, y are the last good fix, and the velocity fields carry no velocity
but the radius of the disc the boat may be in, :func:`uncertainty_m` (growing with the fix's
age at the boat's top speed); neighbours avoid that disc.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from missionfile.errors import BadInput

__all__ = [
    "BASE_SIZE",
    "FLAG_ARMED",
    "FLAG_GUIDED",
    "FLAG_NO_FIX",
    "FLAG_OUT_OF_FORMATION",
    "FLAG_PATH_DONE",
    "VERSION",
    "MAX_UNCERTAINTY_M",
    "PayloadError",
    "StateMsg",
    "decode",
    "encode",
    "uncertainty_m",
]

VERSION = 1
FLAG_ARMED = 0x01
FLAG_GUIDED = 0x02
FLAG_PATH_DONE = 0x04
FLAG_OUT_OF_FORMATION = 0x08
FLAG_NO_FIX = 0x10

MAX_UNCERTAINTY_M = 99.0  # a no-fix disc is carried in vn_mps: under the speed bound below


def uncertainty_m(fix_age_s: float, max_speed_mps: float) -> float:
    """The radius [m] of the disc a boat without a fix for ``fix_age_s`` may be in: its top
    speed over that age (it may have kept going any way), at most :data:`MAX_UNCERTAINTY_M`."""
    return min(max(fix_age_s, 0.0) * max_speed_mps, MAX_UNCERTAINTY_M)


_STRUCT = struct.Struct("<BBHIdddd fff dd".replace(" ", ""))
BASE_SIZE = _STRUCT.size  # 68

# Plausibility bounds: a value outside them is a corrupt or hostile message, not a boat.
_MAX_ABS_POS_M = 1.0e7  # further than this from home is not a local NED frame any more
_MAX_SPEED_MPS = 100.0  # a USV doing 200 knots is a bug
_MAX_ABS_S_DOT_MPS = 100.0
# The fleet clock is Unix time by default (docs/deployment.md, "The fleet clock"), ≈ 1.8e9 s
# today, and F × Unix time at --speedup F ≤ 100 with epoch 0: 1e12 s leaves centuries of both
# and still refuses garbage (a bound of 1e9 s refused every state of a fleet on Unix time).
_MAX_T_S = 1.0e12


class PayloadError(BadInput):
    """A received payload was rejected; ``reason`` is the statistics key it is counted under.

    Reasons: ``short``, ``version``, ``nonfinite``, ``impossible``.
    """

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True, slots=True)
class StateMsg:
    """One boat's state sample as carried on the fleet network (units in the field names)."""

    vehicle_id: int
    seq: int
    t_s: float
    wall_s: float
    x_m: float
    y_m: float
    vn_mps: float
    ve_mps: float
    heading_rad: float
    s_m: float
    s_dot_mps: float
    flags: int = 0

    @property
    def position_m(self) -> tuple[float, float]:
        """(North, East) [m]."""
        return (self.x_m, self.y_m)

    @property
    def velocity_mps(self) -> tuple[float, float]:
        """(North, East) [m/s]."""
        return (self.vn_mps, self.ve_mps)


def encode(msg: StateMsg, trailer: bytes = b"") -> bytes:
    """Serialise ``msg`` (:data:`BASE_SIZE` bytes) followed by ``trailer``."""
    return (
        _STRUCT.pack(
            VERSION,
            msg.flags & 0xFF,
            msg.vehicle_id,
            msg.seq & 0xFFFFFFFF,
            msg.t_s,
            msg.wall_s,
            msg.x_m,
            msg.y_m,
            msg.vn_mps,
            msg.ve_mps,
            msg.heading_rad,
            msg.s_m,
            msg.s_dot_mps,
        )
        + trailer
    )


def decode(buf: bytes) -> tuple[StateMsg, bytes]:
    """Parse and validate one payload. Returns ``(msg, trailer)``.

    Raises :class:`PayloadError` (never anything else) for a payload that must be dropped.
    """
    if len(buf) < 1:
        raise PayloadError("short", "empty payload")
    if buf[0] != VERSION:
        raise PayloadError("version", f"version {buf[0]}, this reader knows {VERSION}")
    if len(buf) < BASE_SIZE:
        raise PayloadError("short", f"{len(buf)} bytes, need {BASE_SIZE}")
    _, flags, vid, seq, t_s, wall_s, x, y, vn, ve, hdg, s, s_dot = _STRUCT.unpack_from(buf)
    floats = (t_s, wall_s, x, y, vn, ve, hdg, s, s_dot)
    if not all(math.isfinite(v) for v in floats):
        raise PayloadError("nonfinite", "NaN or infinity in a field")
    if (
        vid == 0
        or not 0.0 <= t_s <= _MAX_T_S
        or wall_s < 0.0
        or abs(x) > _MAX_ABS_POS_M
        or abs(y) > _MAX_ABS_POS_M
        or math.hypot(vn, ve) > _MAX_SPEED_MPS
        or abs(hdg) > math.pi + 1e-3  # float32 rounding of ±pi
        or abs(s_dot) > _MAX_ABS_S_DOT_MPS
    ):
        raise PayloadError("impossible", "a field is outside physical bounds")
    msg = StateMsg(vid, seq, t_s, wall_s, x, y, vn, ve, hdg, s, s_dot, flags)
    return msg, bytes(buf[BASE_SIZE:])
