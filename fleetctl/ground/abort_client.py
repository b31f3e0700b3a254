"""The operator's client: ``fleetctl abort`` and ``fleetctl rejoin`` from any terminal of the
ground host (fleetctl/ground/abort.py is the supervisor's side, and says how both ways reach the
boats: through the running supervisor's control socket, or straight to the fleet with its key).
"""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path
from typing import Any

from fleetctl.fleet_protocol import ABORT_ACTIONS, Ack
from fleetctl.ground.abort import DIRECT_SEQ_BASE, REQUEST_TIMEOUT_S, OperatorError, abstract_name, parse_boats


def _fleet_doc(run_dir: Path) -> dict[str, Any]:
    from fleetctl.ground.processes import read_fleet_file

    try:
        return read_fleet_file(run_dir)
    except (OSError, ValueError) as exc:
        raise OperatorError(f"{run_dir}: no fleet.json of a fleet ({exc})") from None


def ask_supervisor(run_dir: Path, req: dict[str, Any], timeout_s: float = REQUEST_TIMEOUT_S) -> dict[str, Any] | None:
    """The running supervisor's answer to ``req``, or None when no supervisor listens."""
    doc = _fleet_doc(run_dir)
    addr = doc.get("control")
    if not addr:
        return None
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(timeout_s)
    try:
        s.connect(abstract_name(str(addr)))
        s.sendall(json.dumps(req).encode() + b"\n")
        line = s.makefile("rb").readline()
    except (ConnectionRefusedError, FileNotFoundError):
        return None
    except OSError as exc:
        raise OperatorError(f"the supervisor did not answer: {exc}") from None
    finally:
        s.close()
    if not line.strip():
        return None  # it ended before answering: as good as none
    try:
        return json.loads(line)
    except ValueError:
        raise OperatorError("the supervisor's answer was not JSON") from None


def direct(run_dir: Path, verb: str, vids: list[int] | None, action: str | None, timeout_s: float = 5.0) -> dict[str, Any]:
    """``verb`` straight to the boats over Zenoh, sealed with the mission's fleet key (no supervisor)."""
    import zenoh

    from comms.link import EmulatedClock
    from comms.zenoh_config import fleet_config
    from fleetctl.fleet_protocol import Command, ProtocolAuth, ack_key, cmd_key, key_id
    from fleetctl.ground.security import direct_keys
    from fleetctl.keys import KeyFileError
    from missionfile import parse_mission
    from missionfile.reader import load_yaml

    doc = _fleet_doc(run_dir)
    if doc.get("clock") == "lockstep":
        # the fleet's clock is the supervisor's steps: a command from here has no clock to be
        # stamped with (it would be refused as stale), and without the supervisor nothing flies
        raise OperatorError(f"{run_dir}: flies in lockstep, on its supervisor's steps: abort through the supervisor "
                            "(without --direct); a lockstep fleet without its supervisor does not move")
    # the mission as the supervisor read it (its key paths are relative to its own folder)
    path = Path(str(doc.get("mission_file") or run_dir / "mission.yaml"))
    if not path.exists():
        path = run_dir / "mission.yaml"
    mission = parse_mission(load_yaml(path.read_text(encoding="utf-8"), str(path)), str(path))
    try:  # the supervisor's keyrings and Zenoh configuration (fleetctl pki), else the mission's fleet key
        key, zenoh_config = direct_keys(doc, mission)
    except KeyFileError as exc:
        raise OperatorError(str(exc)) from None
    if key is None:
        raise OperatorError("no supervisor answers, and the run's command key lived only in its processes "
                            "(no security.fleet_key_file): nothing can command these boats from here")
    fleet = str(doc["fleet"])
    clock = EmulatedClock(float(doc.get("epoch_wall_s", 0.0)), float(doc.get("speedup", 1.0)))
    auth = ProtocolAuth(key, fleet, mission.security.fleet_time_window_s)
    vids = vids or list(range(1, mission.count + 1))
    action = action or (mission.failsafe.action if verb == "abort" else None)
    got: dict[int, Ack] = {}
    lock = threading.Lock()
    seq = DIRECT_SEQ_BASE + time.time_ns() // 1000 % DIRECT_SEQ_BASE

    def on_ack(sample: Any) -> None:
        vid = key_id(str(sample.key_expr))
        if vid is None:
            return
        a, _ = auth.open_ack(vid, sample.payload.to_bytes(), clock.now_s())
        if a is not None and a.seq == seq:
            with lock:
                got[vid] = a

    session = zenoh.open(fleet_config(listen=[], connect=list(doc.get("zenoh_endpoints") or []), mode="peer",
                                      lease_s=mission.network.lease_s, overrides=zenoh_config))
    try:
        sub = session.declare_subscriber(ack_key(fleet, "*"), on_ack)
        pubs = {v: session.declare_publisher(cmd_key(fleet, v)) for v in vids}
        end, last = time.time() + timeout_s, 0.0
        while time.time() < end:
            with lock:
                pending = [v for v in vids if v not in got]
            if not pending:
                break
            if time.time() - last > 0.3:
                for v in pending:
                    pubs[v].put(auth.seal_command(v, Command(seq=seq, verb=verb, t_s=clock.now_s(), action=action)))
                last = time.time()
            time.sleep(0.02)
        for p in pubs.values():
            p.undeclare()
        sub.undeclare()
    finally:
        session.close()
    lines = [f"boat {v}: " + ("no answer" if got.get(v) is None else ("" if got[v].ok else "refused: ") + got[v].detail) for v in vids]
    return {"ok": all(v in got and got[v].ok for v in vids), "summary": "; ".join(lines) + " (sent straight to the fleet)"}


def abort_command(run_dir: Path, action: str | None, boats: str | None, straight: bool = False) -> int:
    """`fleetctl abort`: 0 when every boat acknowledged the abort, 1 when some did not, 2 for bad
    input. ``straight``: to the boats with the fleet key even if a supervisor answers (one that hangs)."""
    doc = _fleet_doc(run_dir)
    if action is not None and action not in ABORT_ACTIONS:
        raise OperatorError(f"--action: {action!r}, not one of {', '.join(ABORT_ACTIONS)}")
    reply = None if straight else ask_supervisor(run_dir, {"verb": "abort", "action": action, "boats": boats})
    if reply is None:
        count = len(doc.get("mavlink") or {}) or 1
        reply = direct(run_dir, "abort", parse_boats(boats, count), action)
    print(reply.get("summary") or reply.get("error"))
    if reply.get("error"):
        raise OperatorError(str(reply["error"]))
    return 0 if reply.get("ok") else 1


def rejoin_command(run_dir: Path, boat: int) -> int:
    """`fleetctl rejoin`: 0 when the boat flies the formation again, 1 when it refused."""
    reply = ask_supervisor(run_dir, {"verb": "rejoin", "boat": boat})
    if reply is None:
        raise OperatorError("no supervisor answers: a rejoin needs the supervisor flying the mission")
    print(reply.get("summary") or reply.get("error"))
    if reply.get("error"):
        raise OperatorError(str(reply["error"]))
    return 0 if reply.get("ok") else 1


__all__ = ["abort_command", "ask_supervisor", "direct", "rejoin_command"]
