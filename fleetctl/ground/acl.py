"""The router's rules for one fleet (Zenoh 1.x ``access_control``, ``low_pass_filter``,
``downsampling``, ``transport/unicast/max_sessions``), written by `fleetctl pki` into
``router.json5`` (docs/security.md, "Zenoh TLS and access control").

Subjects are the certificates' common names (mutual TLS: ``cert_common_names``). Default deny;
per role what it may do, message type by message type, as the router sees it:

- ``ingress`` (what a role sends the router): a boat puts only its own ``state/<i>``,
  ``ack/<i>`` and ``telemetry/<i>``, holds only its own ``alive/<i>`` token, subscribes to
  ``state/*``, its own ``cmd/<i>`` and the supervisor's keys (``supervisor/**``) and watches the
  fleet's tokens; the supervisor alone puts ``cmd/*`` and ``supervisor/heartbeat/*`` and holds
  ``supervisor/alive``, and subscribes to telemetry and acks;
- ``egress`` (what the router forwards to a role): to a boat the states, its own commands and
  heartbeat and the fleet's tokens; to the supervisor telemetry, acks and states.

Nothing else crosses (queries, deletes, another fleet's keys). The limits: one session per boat,
the supervisor and one spare (an operator's `fleetctl abort --direct`, a restarted process whose
old session has not timed out); per key a size a genuine message never reaches and a rate of
:data:`RATE_MARGIN` × its nominal one (wall Hz: a fleet at 1×; ``speedup`` for a bench).
"""

from __future__ import annotations

from typing import Any

from comms.link import alive_key, state_key
from fleetctl.fleet_protocol import ack_key, cmd_key, heartbeat_key, supervisor_key, telemetry_key

__all__ = ["RATE_MARGIN", "router_extras"]

RATE_MARGIN = 3.0
SPARE_SESSIONS = 2  # the supervisor and one more
STATE_BYTES = 256  # 84 B sealed (comms/payload.py)
CONTROL_BYTES = 2048  # a command, an ack, a heartbeat: JSON of < 300 B
TELEMETRY_BYTES = 64 * 1024  # with the link statistics of every neighbour (fleetctl/ground/plausible.py bounds it at 256 kB)
COMMAND_HZ = 20.0  # commands re-sent every 0.3 s, an abort's burst; acks likewise


def _rule(rid: str, flow: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {"id": rid, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys}


def _acl(fleet: str, n: int) -> dict[str, Any]:
    rules, subjects, policies = [], [], []
    # every role hears who subscribes to what (a put goes only where someone listens)
    rules.append(_rule("declarations out", "egress", ["declare_subscriber", "declare_liveliness_subscriber"], [f"usvfleet/{fleet}/**"]))
    for i in range(1, n + 1):
        r = f"boat {i}"
        rules += [
            _rule(f"{r} puts", "ingress", ["put"], [state_key(fleet, i), ack_key(fleet, i), telemetry_key(fleet, i)]),
            _rule(f"{r} token", "ingress", ["liveliness_token"], [alive_key(fleet, i)]),
            _rule(f"{r} subscribes", "ingress", ["declare_subscriber"],
                  [state_key(fleet, "*"), cmd_key(fleet, i), f"usvfleet/{fleet}/supervisor/**"]),
            _rule(f"{r} watches", "ingress", ["declare_liveliness_subscriber"], [alive_key(fleet, "*"), f"usvfleet/{fleet}/supervisor/**"]),
            _rule(f"{r} hears", "egress", ["put"], [state_key(fleet, "*"), cmd_key(fleet, i), heartbeat_key(fleet, i)]),
            _rule(f"{r} sees tokens", "egress", ["liveliness_token"], [alive_key(fleet, "*"), supervisor_key(fleet)]),
        ]
        subjects.append({"id": r, "cert_common_names": [f"boat-{i}"]})
        policies.append({"id": f"{r} policy", "subjects": [r],
                         "rules": ["declarations out"] + [f"{r} {w}" for w in ("puts", "token", "subscribes", "watches", "hears", "sees tokens")]})
    rules += [
        _rule("supervisor puts", "ingress", ["put"], [cmd_key(fleet, "*"), heartbeat_key(fleet, "*")]),
        _rule("supervisor token", "ingress", ["liveliness_token"], [supervisor_key(fleet)]),
        _rule("supervisor subscribes", "ingress", ["declare_subscriber"],
              [telemetry_key(fleet, "*"), f"usvfleet/{fleet}/telemetry/group/*", ack_key(fleet, "*"), state_key(fleet, "*")]),
        _rule("supervisor watches", "ingress", ["declare_liveliness_subscriber"], [alive_key(fleet, "*")]),
        _rule("supervisor hears", "egress", ["put"], [telemetry_key(fleet, "*"), ack_key(fleet, "*"), state_key(fleet, "*")]),
        _rule("supervisor sees tokens", "egress", ["liveliness_token"], [alive_key(fleet, "*")]),
    ]
    subjects.append({"id": "supervisor", "cert_common_names": ["supervisor"]})
    policies.append({"id": "supervisor policy", "subjects": ["supervisor"],
                     "rules": ["declarations out"] + [f"supervisor {w}" for w in ("puts", "token", "subscribes", "watches", "hears", "sees tokens")]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def router_extras(fleet: str, n: int, state_rate_hz: float = 10.0, guidance_rate_hz: float = 10.0, supervisor_timeout_s: float = 3.0,
                  speedup: float = 1.0) -> dict[str, Any]:
    """``access_control``, ``max_sessions``, ``low_pass_filter`` and ``downsampling`` of the router."""
    from fleetctl.ground.heartbeat import PER_TIMEOUT

    k = RATE_MARGIN * speedup
    limits = []
    for i in range(1, n + 1):
        limits += [
            {"key_expr": state_key(fleet, i), "freq": k * state_rate_hz},
            {"key_expr": telemetry_key(fleet, i), "freq": k * guidance_rate_hz},
            {"key_expr": ack_key(fleet, i), "freq": speedup * COMMAND_HZ},
            {"key_expr": cmd_key(fleet, i), "freq": speedup * COMMAND_HZ},
            {"key_expr": heartbeat_key(fleet, i), "freq": k * PER_TIMEOUT / supervisor_timeout_s},
        ]
    sizes = [(STATE_BYTES, [state_key(fleet, "*")]),
             (CONTROL_BYTES, [cmd_key(fleet, "*"), ack_key(fleet, "*"), f"usvfleet/{fleet}/supervisor/**"]),
             (TELEMETRY_BYTES, [f"usvfleet/{fleet}/telemetry/**"])]
    return {
        "access_control": _acl(fleet, n),
        "transport": {"unicast": {"max_sessions": n + SPARE_SESSIONS}},
        "low_pass_filter": [{"id": f"size {b}", "flows": ["ingress"], "messages": ["put", "delete", "query", "reply"], "key_exprs": keys,
                             "size_limit": b} for b, keys in sizes],
        "downsampling": [{"id": "rates", "flows": ["ingress"], "messages": ["put"], "rules": limits}],
    }
