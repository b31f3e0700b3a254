"""The boat's MAVLink side, imitating ArduPilot Rover (boat frame), one file per MAVLink service
as ArduPilot's GCS_MAVLink is laid out. docs/emulator.md lists the contract message by message,
with the ArduPilot source of each rule.

- link.py        one UDP endpoint (pymavlink), datagram by datagram; the counters
- core.py        the boat's state as the services see it (autopilot, plant, GPS, home, origin)
- streams.py     telemetry streams and their intervals, one-off messages, STATUSTEXT
- commands.py    COMMAND_LONG / COMMAND_INT and their COMMAND_ACKs
- setpoints.py   SET_POSITION_TARGET_* in GUIDED
- parameters.py  the parameter protocol
- missions.py    the mission protocol (waypoints, fence, rally) and FTP's "no"
- vehicle.py     MavlinkVehicle: receives and dispatches to the services above

To add a service: a module here with its handler, a class in the chain
core ← streams ← commands ← setpoints ← vehicle (or a protocol object like parameters.py's,
constructed in core), and its message types dispatched in vehicle.py's ``handle``.
"""
