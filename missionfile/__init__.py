"""The mission file schema and its one parser, shared by fleetctl, vehicle_sim and comms.

It imports nothing of ours, so every package may depend on it without breaking the layering
rule (vehicle_sim never imports fleetctl; comms imports neither).
"""

from .parse import load_mission, parse_mission
from .reader import ConfigError, Section
from .schema import *  # noqa: F401,F403
from .schema import __all__ as _schema_all

__all__ = ["ConfigError", "Section", "load_mission", "parse_mission", *_schema_all]
