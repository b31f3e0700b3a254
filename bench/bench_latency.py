"""The latency budget on loopback at n = 4, p50 and p99, from one `fleetctl mission` at 1x.

    .venv/bin/python bench/bench_latency.py [--json OUT.json] [--mission configs/paper/exp2_path_following.yaml]

- position → setpoint: the agent's own GLOBAL_POSITION_INT received → its setpoint sent (each
  agent's `setpoint_latency` histogram; the tick is driven by the position, fleetctl/onboard/host.py).
  The two loopback UDP hops around it (emulator → agent, agent → emulator) are not in it: a
  pymavlink UDP round trip is ≈ 0.2 ms p50 here (docs/conventions.md, measured).
- state → delivered: a neighbour's state published over Zenoh → in the receiving agent's link
  (the links' latency histograms, summary.json `network`).
- state → used: published → first used by the neighbour's guidance tick (`use_latency`): the
  delivery plus the wait for the receiver's next tick (ticks of different boats are not in
  phase, so this is up to one guidance period more than the delivery).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from _fleetrun import REPO, fly, histogram, loadavg


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json")
    ap.add_argument("--mission", default=str(REPO / "configs/paper/exp2_path_following.yaml"))
    ap.add_argument("--speedup", default="1")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="bench_latency_")) / "run"
    load0 = loadavg()
    summary, sampler, wall = fly(Path(args.mission), out, "--speedup", args.speedup)
    n = len(summary["setpoints"]["per_boat"])
    pos = histogram(out, "setpoint_latency", n)
    use = histogram(out, "use_latency", n)
    net = summary["network"]
    doc = {
        "n": n, "speedup": float(args.speedup), "wall_s": round(wall, 1), "setpoints": pos.total,
        "position_to_setpoint_ms": {"p50": pos.percentile(50), "p99": pos.percentile(99)},
        "state_to_delivered_ms": {"p50": net.get("latency_p50_ms"), "p99": net.get("latency_p99_ms")},
        "state_to_used_ms": {"p50": use.percentile(50), "p99": use.percentile(99)},
        "loadavg_before": load0, "loadavg_after": loadavg(), "out": str(out),
    }
    print(json.dumps(doc, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
