"""The binary state message: round trip, layout, and rejection of anything malformed."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from comms.payload import BASE_SIZE, FLAG_ARMED, FLAG_GUIDED, VERSION, PayloadError, StateMsg, decode, encode


def sample(**kw) -> StateMsg:
    base = dict(vehicle_id=3, seq=41, t_s=12.5, wall_s=1.7e9, x_m=-12.25, y_m=40.5, vn_mps=0.5, ve_mps=-1.25,
                heading_rad=1.5, s_m=33.0, s_dot_mps=0.9, flags=FLAG_ARMED | FLAG_GUIDED)
    return StateMsg(**{**base, **kw})


def test_round_trip_and_documented_layout():
    msg = sample()
    raw = encode(msg)
    assert len(raw) == BASE_SIZE == 68
    assert raw[0] == VERSION and raw[1] == FLAG_ARMED | FLAG_GUIDED
    assert struct.unpack_from("<HI", raw, 2) == (3, 41)
    assert struct.unpack_from("<d", raw, 24)[0] == -12.25  # x_m at offset 24 (docs/network.md)
    assert decode(raw) == (msg, b"")


def test_trailer_is_kept_for_later_extensions():
    raw = encode(sample(), trailer=b"\x01MAC-goes-here")
    msg, trailer = decode(raw)
    assert msg == sample() and trailer == b"\x01MAC-goes-here"


@pytest.mark.parametrize(
    "raw, reason",
    [
        (b"", "short"),
        (encode(sample())[:40], "short"),
        (bytes([2]) + encode(sample())[1:], "version"),
        (encode(sample(x_m=math.nan)), "nonfinite"),
        (encode(sample(s_dot_mps=math.inf)), "nonfinite"),
        (encode(sample(vehicle_id=0)), "impossible"),
        (encode(sample(vn_mps=300.0)), "impossible"),
        (encode(sample(heading_rad=7.0)), "impossible"),
        (encode(sample(t_s=-1.0)), "impossible"),
        (encode(sample(y_m=1e9)), "impossible"),
    ],
)
def test_bad_payloads_raise_payload_error_with_reason(raw, reason):
    with pytest.raises(PayloadError) as err:
        decode(raw)
    assert err.value.reason == reason


@given(st.binary(max_size=200))
def test_decode_never_raises_anything_but_payload_error(raw):
    try:
        msg, _ = decode(raw)
    except PayloadError:
        return
    assert all(math.isfinite(v) for v in (msg.t_s, msg.x_m, msg.y_m, msg.vn_mps, msg.ve_mps, msg.s_m))
