"""The parameter protocol, as ArduPilot answers it (libraries/GCS_MAVLink/GCS_Param.cpp):
PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET → PARAM_VALUE (index and count). Replies go
to the endpoint the request came from; a change is announced on every endpoint."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # MAVLink 2 framing: before pymavlink is imported

from collections.abc import Sequence
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..params import ParamTable
from .link import Endpoint

__all__ = ["ParamProtocol"]


class ParamHost(Protocol):
    """What the parameter protocol needs of the vehicle."""

    params: ParamTable

    @property
    def endpoints(self) -> Sequence[Endpoint]: ...

    def param_changed(self, name: str, t_s: float) -> None: ...

    def statustext(self, severity: int, text: str, t_s: float) -> None: ...


def _name(param_id: object) -> str:
    s = param_id.decode("ascii", "replace") if isinstance(param_id, (bytes, bytearray)) else str(param_id)
    return s.split("\x00", 1)[0].strip()


class ParamProtocol:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET → PARAM_VALUE (index and count)."""

    def __init__(self, vehicle: ParamHost) -> None:
        self.v = vehicle

    def _value(self, ep: Endpoint, i: int) -> mavlink.MAVLink_message:
        name, value, kind = self.v.params.item(i)
        return ep.mav.param_value_encode(name.encode(), value, kind, len(self.v.params), i)

    def handle(self, msg: mavlink.MAVLink_message, ep: Endpoint, t_s: float) -> bool:
        kind = msg.get_type()
        table = self.v.params
        if kind == "PARAM_REQUEST_LIST":
            for i in range(len(table)):
                ep.send(self._value(ep, i), t_s)
            return True
        if kind == "PARAM_REQUEST_READ":
            i = msg.param_index if msg.param_index >= 0 else table.index.get(_name(msg.param_id), -1)
            if 0 <= i < len(table):
                ep.send(self._value(ep, i), t_s)
            return True  # an unknown name: no answer (ArduPilot's, too)
        if kind == "PARAM_SET":
            name = _name(msg.param_id)
            if table.set(name, float(msg.param_value)) is None:
                # ArduPilot sends nothing for an unknown name; a line tells the operator why
                self.v.statustext(4, f"Param set failed: {name[:16]}", t_s)
                return True
            self.v.param_changed(name, t_s)
            i = table.index[name]
            for e in self.v.endpoints:  # every ground station learns the new value
                e.send(self._value(e, i), t_s)
            return True
        return False
