"""`fleetctl plan M.yaml`: the exact commands of a fleet across computers, host by host.

docs/deployment.md lays a fleet out as a ground host (a Zenoh router and the supervisor) and
one computer per boat (its autopilot and its agent); this prints that layout for one mission,
ready to paste, so that nobody types a boat's id, port or Zenoh endpoint by hand. Every boat's
start comes from the mission (`vehicle-sim --mission M --sysid N`: missionfile.start), the
fleet clock is Unix time on every host (no `--epoch`), and the names, ports and endpoints are
the defaults of every command. ``--hosts`` puts several boats on one computer: their emulators
in one `python -m vehicle_sim.multi`.

The plan is the secured deployment (docs/security.md): on the ground host `fleetctl pki` makes
the fleet's certificates, keys and Zenoh configurations, the router and the supervisor run
with theirs (mutual TLS, the router's access control, every boat's command keys), and each
boat's computer gets its bundle ``pki/boat-<i>/``: its agent connects with its own certificate
(one agent process per boat: a session speaks for one certificate), seals with its own command
keys, checks states with the fleet key and signs MAVLink with its own key, which its autopilot
(the emulator here) requires. ``insecure=True`` prints the plain-tcp, key-less plan of a bench
on a network nobody else is on (every process then needs ``--insecure``).
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass

from comms.mavlink import boat_port
from missionfile import Mission
from missionfile.process_groups import group_command
from missionfile.start import start_pose

ROUTER_PORT = 7447
PKI_DIR = "pki"


@dataclass(frozen=True)
class Host:
    """One computer of the plan and the commands to type on it, in order."""

    name: str
    boats: tuple[int, ...]
    commands: tuple[tuple[str, ...], ...]
    notes: tuple[str, ...] = ()


def parse_hosts(specs: list[str], count: int) -> list[tuple[str, tuple[int, ...]]]:
    """``["a=1,2", "b=3,4"]`` → ``[("a", (1, 2)), ("b", (3, 4))]``; every boat once (ValueError)."""
    out, seen = [], set()
    for spec in specs:
        name, sep, ids = spec.partition("=")
        try:
            boats = tuple(int(v) for v in ids.split(","))
        except ValueError:
            boats = ()
        if not sep or not name or not boats:
            raise ValueError(f"--hosts: expected NAME=ID,ID..., got {spec!r}")
        for b in boats:
            if not 1 <= b <= count:
                raise ValueError(f"--hosts {spec}: boat {b} is not in 1..{count} (fleet.count)")
            if b in seen:
                raise ValueError(f"--hosts {spec}: boat {b} is on two hosts")
            seen.add(b)
        out.append((name, boats))
    missing = [b for b in range(1, count + 1) if b not in seen]
    out += [(f"boat-{b}", (b,)) for b in missing]
    return out


def plan(mission: Mission, mission_arg: str, ground: str = "127.0.0.1", hosts: list[str] | None = None, out: str | None = None,
         insecure: bool = False) -> list[Host]:
    """The ground host, then each boat computer (``hosts`` as for :func:`parse_hosts`)."""
    m = mission_arg
    run = out or f"runs/{mission.name}"
    if insecure:
        zenoh = f"tcp/{ground}:{ROUTER_PORT}"
        flag = ("--insecure",) if ground not in ("127.0.0.1", "localhost") else ()
        ground_host = Host(
            "ground", (),
            (("python", "-m", "comms.router", "--listen", zenoh, *flag),
             ("fleetctl", "mission", m, "--no-launch", "--zenoh-connect", zenoh, "--insecure", "--out", run)),
            ("the router first, then the supervisor: it waits 30 s for every agent, checks them, arms and sends go",
             "--insecure: plain tcp/, no keys: anyone on the network reads and commands the fleet (docs/security.md)"),
        )
    else:
        router = f"tls/{ground}:{ROUTER_PORT}"
        ground_host = Host(
            "ground", (),
            (("fleetctl", "pki", PKI_DIR, "--boats", str(mission.count), "--router", router, "--mission", m),
             ("python", "-m", "comms.router", "--zenoh-config", f"{PKI_DIR}/router/router.json5"),
             ("fleetctl", "mission", m, "--no-launch", "--zenoh-config", f"{PKI_DIR}/supervisor/supervisor.json5",
              "--command-keys", f"{PKI_DIR}/supervisor/keys", "--out", run)),
            ("once: the fleet's certificates and keys (pki/ca.key stays here); copy each pki/boat-<i>/ to boat i's computer",
             "the router, then the supervisor: it waits 30 s for every agent, checks them, arms and sends go"),
        )
    own = {v.id: v.mavlink for v in mission.vehicles if v.mavlink}
    result = [ground_host]
    for name, boats in parse_hosts(hosts or [], mission.count):
        emus: list[list[str]] = []
        agents: list[list[str]] = []
        notes = []
        for b in boats:
            bundle = f"{PKI_DIR}/boat-{b}"
            if not insecure:
                notes.append(f"boat {b}: its bundle {bundle}/ from the ground host (certificate, keys, Zenoh configuration)")
            if insecure:
                net = ["--zenoh-mode", "client", "--zenoh-connect", zenoh, *flag]
            else:
                net = ["--zenoh-config", f"{bundle}/boat-{b}.json5", "--command-key-file", f"{bundle}/command.keys",
                       "--fleet-key-file", f"{bundle}/fleet.key", "--signing-key-file", f"{bundle}/mavlink.key"]
            if b in own:
                notes.append(f"boat {b}: its own autopilot at {own[b]} (vehicles: in the mission), no emulator"
                             + ("" if insecure else f"; set its signing key to {bundle}/mavlink.key (docs/security.md)"))
                agents.append(["--mission", m, "--boat", str(b), "--mavlink", own[b], *net])
                continue
            port = boat_port(b)
            x, y, h = start_pose(mission, b)
            notes.append(f"boat {b}: starts at ({x:.2f}, {y:.2f}) m, heading {h:.0f}° (fleet.start, seed {mission.seed})")
            emus.append(["--sysid", str(b), "--mission", m, "--mavlink", f"udpin:127.0.0.1:{port}",
                         *([] if insecure else ["--signing-key-file", f"{bundle}/mavlink.key"])])
            agents.append(["--mission", m, "--boat", str(b), "--mavlink", f"udpout:127.0.0.1:{port}", *net])
        cmds: list[tuple[str, ...]] = []
        if len(emus) == 1:
            cmds.append(("vehicle-sim", *emus[0]))
        elif emus:
            cmds.append(tuple(group_command(emus, [], ["python", "-m", "vehicle_sim.multi"])))
        if insecure and agents:  # one boat's arguments, or several joined by :::
            cmds.append(tuple(group_command(agents, [], ["fleetctl", "agent"])))
        else:  # a process per boat: each its own certificate
            cmds += [("fleetctl", "agent", *a) for a in agents]
        result.append(Host(name, boats, tuple(cmds), tuple(notes)))
    return result


def render(hosts: list[Host]) -> str:
    """The plan as text: a comment line per host and note, one shell line per command (each
    process in its own terminal, or ended by ``&``)."""
    lines = []
    for h in hosts:
        what = "ground host" if not h.boats else f"host {h.name} (boat{'s' * (len(h.boats) > 1)} {', '.join(map(str, h.boats))})"
        lines.append(f"# {what}")
        lines += [f"#   {n}" for n in h.notes]
        lines += [shlex.join(c) for c in h.commands]
        lines.append("")
    return "\n".join(lines)
