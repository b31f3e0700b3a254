"""Big fleets at 1x real time: setpoints on time, control-deadline misses, CPU and memory per boat.

    .venv/bin/python bench/bench_scale.py [--json OUT.json] [--sizes 32,64] [--baseline 16]

Flies, one after the other in one run, `fleetctl mission configs/scale_<n>.yaml` at 1x with
several boats per process (agents behind the supervisor's Zenoh router), and the baseline: the
one-process-per-boat layout (peer mesh) at a size it still manages. Figures per run:

- on time: per boat, setpoints whose own position → setpoint time was within the control
  deadline, over the nominal count (guidance.rate_hz × the flown emulated time); the worst boat;
- deadline misses: setpoints later than the deadline, over all setpoints sent. The deadline is
  the next position's arrival: one guidance period, since the agents ask for
  GLOBAL_POSITION_INT at the guidance rate and tick on each (a setpoint later than that
  answers a position already replaced). The stricter share later than half a period is
  reported too (``late_half_period``; it was the deadline when positions came at twice the
  rate);
- CPU per boat: CPU seconds of every process the supervisor started (emulators and agents),
  per wall second and boat; the supervisor's own CPU apart; peak RSS summed, per boat (and PSS, USS: shared pages counted once, or not at all).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import yaml
from _fleetrun import REPO, fly, histogram, loadavg, share_above

from comms.degradation import LatencyHistogram

DEADLINE_PERIODS = 1.0


def figures(n: int, k: int, out: Path, summary: dict, sampler, wall_s: float) -> dict:
    rate = summary["setpoints"]["nominal_rate_hz"]
    flown = summary["duration_s"]
    deadline_ms = DEADLINE_PERIODS * 1000.0 / rate
    nominal = rate * flown
    on_time = []
    for i in range(1, n + 1):
        f = out / f"agent_{i}.stats.json"
        v = out / f"vehicle_{i}.stats.json"
        if not f.exists():
            on_time.append(0.0)
            continue
        hi = LatencyHistogram.from_dict(json.loads(f.read_text()).get("setpoint_latency", {}))
        ok = hi.total * (1.0 - share_above(hi, deadline_ms)) if hi.total else 0.0
        accepted = json.loads(v.read_text()).get("setpoints_accepted", ok) if v.exists() else ok
        on_time.append(min(ok, accepted) / nominal if nominal else 0.0)
    h = histogram(out, "setpoint_latency", n)
    use = histogram(out, "use_latency", n)
    return {
        "n": n, "boats_per_process": k, "wall_s": round(wall_s, 1), "flown_s": flown,
        "exit_failures": summary["failures"], "collisions": summary["collisions"],
        "centroid_cross_track_rms_m": summary["centroid_cross_track_rms_m"], "path_progress": summary["path_progress"],
        "setpoint_rate_hz": summary["setpoints"]["rate_hz"],
        "on_time_min": round(min(on_time), 4), "on_time_mean": round(sum(on_time) / n, 4),
        "deadline_ms": deadline_ms, "deadline_misses": round(share_above(h, deadline_ms), 5),
        "late_half_period": round(share_above(h, deadline_ms / 2), 5),
        "position_to_setpoint_ms": {"p50": h.percentile(50), "p99": h.percentile(99)},
        "state_to_use_ms": {"p50": use.percentile(50), "p99": use.percentile(99)},
        "network_delivered": f"{summary['network'].get('delivered', 0)}/{summary['network'].get('sent', 0)}",
        "cpu_cores_boats": round(sampler.children_cpu_s / wall_s, 3),
        "cpu_per_boat_pct": round(100 * sampler.children_cpu_s / wall_s / n, 2),
        "cpu_supervisor_cores": round(sampler.root_cpu_s / wall_s, 3),
        "rss_per_boat_mb": round(sampler.rss_peak_b / n / 2**20, 1),
        # shared pages counted once (PSS) or not at all (USS): RSS counts them in every process
        "pss_per_boat_mb": round(sampler.pss_peak_b / n / 2**20, 1), "uss_per_boat_mb": round(sampler.uss_peak_b / n / 2**20, 1),
        "rss_supervisor_mb": round(sampler.root_rss_peak_b / 2**20, 1),
        "processes": len(sampler.cpu_s), "loadavg_after": loadavg(),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json")
    ap.add_argument("--sizes", default="32,64")
    ap.add_argument("--per-process", default="8,16", help="boats per process for each size")
    ap.add_argument("--baseline", type=int, default=16, help="n flown one process per boat (0: none)")
    args = ap.parse_args()
    sizes = [int(v) for v in args.sizes.split(",")]
    ks = [int(v) for v in args.per_process.split(",")]
    runs = []
    tmp = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    plan = [(n, k) for n, k in zip(sizes, ks)]
    if args.baseline:
        plan.insert(0, (args.baseline, 1))
    for n, k in plan:
        mission = REPO / "configs" / f"scale_{n}.yaml"
        if not mission.exists():  # the baseline size: the 32-boat mission cut to n boats
            raw = yaml.safe_load((REPO / "configs/scale_32.yaml").read_text())
            raw["fleet"]["count"], raw["name"] = n, f"scale-{n}"
            mission = tmp / f"scale_{n}.yaml"
            mission.write_text(yaml.safe_dump(raw, sort_keys=False))
        load0 = loadavg()
        out = tmp / f"n{n}_k{k}"
        summary, sampler, wall = fly(mission, out, "--boats-per-process", str(k))
        f = figures(n, k, out, summary, sampler, wall)
        f["loadavg_before"] = load0
        runs.append(f)
        print(json.dumps(f), flush=True)
        time.sleep(3)
    doc = {"runs": runs, "cores": os.cpu_count(), "out": str(tmp)}
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
