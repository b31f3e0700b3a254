"""The onboard entry point: ``fleetctl agent`` (one boat, or several joined by ``:::``).

What runs on a boat's computer needs only this room and the shared modules it imports
(guidance, comms, missionfile, fleetctl.fleet_protocol / keys / validate): no
matplotlib, rich, foxglove or mcap (the ``[ground]`` extra). ``fleetctl.cli`` hands the ``agent``
subcommand here before it imports anything of the ground's.

An agent started by hand flies on a real radio: the mission's *simulated* network degradation
(``network:``) applies only when asked for (``--degrade``), which ``fleetctl mission`` passes to
the agents it launches (docs/deployment.md).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

from fleetctl.exits import run_guarded
from fleetctl.keys import KeyFileError, KeyringFile
from fleetctl.validate import (
    check_endpoint,
    check_name,
    check_transport,
    feasibility,
    load_checked,
    read_fleet_key,
)
from missionfile.errors import BadInput
from missionfile.logs import configure_logging
from missionfile.process_groups import SEPARATOR, split_groups

# the agent (pymavlink, numpy, zenoh) loads when an agent runs, not when a parser is built: every
# ground command builds the `agent` subparser too (fleetctl.cli), and paid its import at start-up
if TYPE_CHECKING:
    from fleetctl.onboard.agent import AgentConfig

__all__ = ["add_agent_parser", "agent_config", "cmd_agent", "cmd_agents", "main"]


def add_agent_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``agent`` subcommand of ``fleetctl`` (``sub``: the ground CLI's subparsers)."""
    a = sub.add_parser(
        "agent", help="one boat's guidance agent (its onboard computer)",
        epilog="Several boats' agents in one process (one Zenoh session): the arguments of each boat's agent joined by ':::', "
               "e.g. fleetctl agent --mission M --boat 1 --mavlink udpout:127.0.0.1:14560 ::: --mission M --boat 2 "
               "--mavlink udpout:127.0.0.1:14570 (docs/deployment.md)",
    )
    a.add_argument("--mission", required=True, help="mission YAML file")
    a.add_argument("--allow-infeasible", action="store_true",
                   help="steer a path above the fleet's curvature limit (fleetctl mission passes it to the agents it launches: it checked)")
    a.add_argument("--boat", type=int, required=True, help="boat id (MAVLink system id), 1..fleet.count")
    a.add_argument("--mavlink", required=True, metavar="CONN", help="the autopilot: udpout:HOST:PORT (or udpin:HOST:PORT)")
    a.add_argument("--fleet", default="default", help="fleet name in the Zenoh key expressions")
    a.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT")
    a.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT")
    a.add_argument("--zenoh-mode", choices=("peer", "client"), default="peer")
    a.add_argument("--zenoh-config", metavar="JSON5", help="Zenoh configuration overrides (file): e.g. the boat's bundle of `fleetctl pki`, "
                   "boat-<i>/boat-<i>.json5 (mutual TLS to the router; docs/security.md)")
    a.add_argument("--insecure", action="store_true",
                   help="allow plain tcp/ or udp/ to an address beyond this machine (anyone on that network reads and writes the fleet's traffic)")
    a.add_argument("--epoch", type=float, help="wall time (Unix s) of the fleet clock's zero (default 0: the clock is Unix time)")
    a.add_argument("--speedup", type=float, default=1.0)
    a.add_argument("--signing-key-file", metavar="PATH", help="MAVLink 2 signing key (sign setpoints and commands)")
    a.add_argument("--fleet-key-file", metavar="PATH", help="fleet state key (default: the mission's security.fleet_key_file)")
    a.add_argument("--command-key-file", metavar="PATH",
                   help="this boat's keys of the supervisor protocol: a keyring (`fleetctl pki`: boat-<i>/command.keys, re-read when "
                        "it changes) or a key file (default: the fleet key; docs/security.md)")
    a.add_argument("--stats-file", metavar="PATH", help="write link statistics here at exit")
    a.add_argument("--degrade", action="store_true",
                   help="apply the mission's simulated network model (network:) on top of the real link; "
                        "`fleetctl mission` passes it to the agents it launches; never on a real radio")
    a.add_argument("--no-degrade", action="store_true", help=argparse.SUPPRESS)  # the default now; kept so old commands run
    a.add_argument("--exit-without-supervisor", action="store_true",
                   help="after the dead-man's HOLD (failsafe.supervisor_timeout_s without the supervisor), exit (as launched by `fleetctl mission`)")
    a.add_argument("--clock-offset-s", type=float, default=0.0, metavar="S",
                   help="testing only: behave as if this computer's clock were S s ahead (the supervisor's clock check refuses go)")
    a.add_argument("--lockstep", action="store_true",
                   help="fleet time is the supervisor's step, not the wall clock (as launched by `fleetctl mission --lockstep`; "
                        "needs --speedup 1; docs/architecture.md, \"The clock\")")
    a.set_defaults(func=cmd_agent)
    return a


def _agent_parser() -> argparse.ArgumentParser:
    """A parser of one boat's ``fleetctl agent`` arguments (the groups of ``A ::: B``)."""
    p = argparse.ArgumentParser(prog="fleetctl")
    sub = p.add_subparsers(dest="command", required=True)
    add_agent_parser(sub)
    return p


def cmd_agent(args: argparse.Namespace) -> int:
    from fleetctl.onboard.agent import run_agent

    return run_agent(agent_config(args), FsPath(args.stats_file) if args.stats_file else None)


def cmd_agents(groups: list[list[str]]) -> int:
    """`fleetctl agent A ::: B ...`: several boats' agents in one process, each group the
    arguments of one `fleetctl agent` (fleetctl.onboard.host)."""
    from fleetctl.onboard.host import run_agents

    parser = _agent_parser()
    parsed = [parser.parse_args(["agent", *g]) for g in groups]
    try:
        return run_agents([agent_config(a) for a in parsed], [FsPath(a.stats_file) if a.stats_file else None for a in parsed])
    except ValueError as exc:
        raise BadInput(str(exc)) from None


def agent_config(args: argparse.Namespace) -> AgentConfig:
    """The parsed arguments of one `fleetctl agent` → its AgentConfig (BadInput if bad)."""
    from comms.mavlink import parse_connection
    from fleetctl.onboard.agent import AgentConfig

    mission = load_checked(args.mission)
    # a boat's computer refuses a path its fleet cannot follow, as `fleetctl mission` does (§VIII)
    feasibility(mission, getattr(args, "allow_infeasible", False), area=False)  # the supervisor checks the area
    for why in [check_name(args.fleet, "--fleet")] + [check_endpoint(e, "--zenoh-listen") for e in args.zenoh_listen] + [
            check_endpoint(e, "--zenoh-connect") for e in args.zenoh_connect]:
        if why:
            raise BadInput(why)
    check_transport(listen=args.zenoh_listen, connect=args.zenoh_connect, mode=args.zenoh_mode, zenoh_config=args.zenoh_config,
                    insecure=args.insecure)
    if not 0 < args.speedup <= 100:
        raise BadInput(f"--speedup: must be in (0, 100], got {args.speedup:g}")
    if args.epoch is not None and not 0 <= args.epoch < 1e10:
        raise BadInput(f"--epoch: must be a Unix time in [0, 1e10) s, got {args.epoch:g}")
    if not (abs(args.clock_offset_s) <= 3600):  # also NaN
        raise BadInput(f"--clock-offset-s: must be within ±3600 s, got {args.clock_offset_s:g}")
    if args.lockstep and args.speedup != 1.0:
        raise BadInput(f"--lockstep: fleet time is the supervisor's step, --speedup must be 1, got {args.speedup:g}")
    if not 1 <= args.boat <= mission.count:
        raise BadInput(f"--boat: must be in 1..{mission.count} (fleet.count of {mission.source}), got {args.boat}")
    try:
        parse_connection(args.mavlink)
    except ValueError as exc:
        raise BadInput(f"--mavlink: {exc}") from None
    # every key file owner-only (0600), as ssh wants its private keys (fleetctl.keys)
    key = read_fleet_key(args.signing_key_file, "--signing-key-file")
    fleet_key = read_fleet_key(args.fleet_key_file or mission.security.fleet_key_file)
    command_key = None
    if args.command_key_file:  # a keyring (`fleetctl pki`: this boat's own keys, followed through a rotation) or a plain key
        try:
            command_key = KeyringFile(args.command_key_file)
        except KeyFileError as exc:
            raise BadInput(f"--command-key-file: {exc}") from None
    cfg = AgentConfig(
        mission=mission, boat=args.boat, mavlink=args.mavlink, fleet=args.fleet,
        listen=tuple(args.zenoh_listen), connect=tuple(args.zenoh_connect), zenoh_mode=args.zenoh_mode,
        zenoh_overrides=args.zenoh_config, epoch_wall_s=args.epoch if args.epoch is not None else 0.0,
        speedup=args.speedup, signing_key=key, fleet_key=fleet_key, command_key=command_key, degrade=args.degrade and not args.no_degrade,
        exit_without_supervisor=args.exit_without_supervisor, clock_offset_s=args.clock_offset_s, lockstep=args.lockstep,
    )
    return cfg


def main(argv: Sequence[str]) -> int:
    """``fleetctl agent ARGS [::: ARGS ...]`` (``argv``: what follows ``agent``)."""
    configure_logging()  # the agent's log lines on stderr as they happen (RUN_DIR/logs/ under fleetctl mission)
    parser = _agent_parser()
    if SEPARATOR in argv:  # several boats in one process
        try:
            groups = split_groups(list(argv))
        except ValueError as exc:
            parser.error(str(exc))
        return run_guarded(lambda: cmd_agents(groups))
    args = parser.parse_args(["agent", *argv])
    return run_guarded(lambda: cmd_agent(args))
