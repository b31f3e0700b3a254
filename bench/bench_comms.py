"""Benchmark of the Zenoh fleet link (docs/benchmarks.md, "## comms (Zenoh fleet link)").

    .venv/bin/python bench/bench_comms.py [--quick] [--json OUT]

1. throughput: one boat publishes as fast as its loop goes, another receives (messages/s);
2. one-way latency p50/p99 at 100 Hz on loopback, with the degradation layer bypassed
   (``degrade=False``) and applied (dropout 10 %, Gilbert–Elliott bursts, a range limit: every
   cause is evaluated, none adds delay);
3. CPU of n = 10, 20, 40 boats, each its own process with a peer session in a full mesh,
   publishing at 10 Hz: CPU seconds per wall second summed over the boats (1.0 = one core),
   measured once all have started, and the share of what was sent that was delivered.

Every boat is ``tests/comms/fleet_node.py`` (the processes the tests run), on fresh loopback
ports; every process is ended by its pid.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from comms.degradation import LinkStats, network_summary  # noqa: E402
from comms.zenoh_config import free_tcp_port, loopback_endpoint  # noqa: E402

NODE = REPO / "tests" / "comms" / "fleet_node.py"
DEGRADED = {"dropout": 0.1, "burst": {"p_good_to_bad": 0.02, "p_bad_to_good": 0.3}, "range_m": 1000.0}


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a live process (/proc/<pid>/stat fields 14, 15)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_fleet(specs: list[dict], timeout_s: float, window_s: tuple[float, float] | None = None) -> tuple[list[dict], float]:
    """Run fleet_node processes to their end. Returns (final reports, CPU cores used).

    CPU: over ``window_s`` = (start, stop) wall s after launch (steady state, start-up
    excluded), summed over the processes, per wall second (1.0 = one core); 0 without a window.
    """
    procs, outs = [], []
    cores = 0.0
    try:
        t0 = time.time()
        for spec in specs:
            out = tempfile.TemporaryFile(mode="w+")
            outs.append(out)
            procs.append(subprocess.Popen([sys.executable, str(NODE), json.dumps(spec)], stdout=out, cwd=REPO))
        if window_s is not None:
            time.sleep(max(0.0, t0 + window_s[0] - time.time()))
            c0, w0 = sum(_cpu_s(p.pid) for p in procs), time.time()
            time.sleep(max(0.0, t0 + window_s[1] - time.time()))
            cores = (sum(_cpu_s(p.pid) for p in procs) - c0) / (time.time() - w0)
        for p in procs:
            p.wait(timeout=max(1.0, t0 + timeout_s - time.time()))
    finally:
        for p in procs:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGKILL)
                p.wait()
    finals = []
    for out in outs:
        out.seek(0)
        finals += [json.loads(line) for line in out if line.startswith('{"final"')]
        out.close()
    return finals, cores


def mesh_specs(n: int, **common: object) -> list[dict]:
    fleet = "bench" + uuid.uuid4().hex[:6]
    eps = [loopback_endpoint(free_tcp_port()) for _ in range(n)]
    return [{"id": k + 1, "fleet": fleet, "n": n, "listen": [eps[k]], "connect": eps[:k], **common} for k in range(n)]


def summary(finals: list[dict]) -> dict:
    return network_summary(LinkStats.from_dict(l) for f in finals for l in f["final"]["links"])


def bench_throughput(count: int, degrade: bool) -> dict:
    rx, tx = mesh_specs(2, degrade=degrade, network=DEGRADED if degrade else {})
    rx.update(count=0, duration_s=60.0, expect_arrived=count)
    tx.update(count=count, rate_hz=1e6, warmup_s=1.5, duration_s=60.0, linger_s=0.5)
    finals, _ = run_fleet([rx, tx], 90.0)
    sender = next(f for f in finals if f["published"] == count)
    s = summary(finals)
    return {"published": count, "publish_s": sender["publish_s"], "msgs_per_s": count / sender["publish_s"], **s}


def bench_latency(seconds: float, degrade: bool) -> dict:
    specs = mesh_specs(2, degrade=degrade, network=DEGRADED if degrade else {}, rate_hz=100, duration_s=seconds)
    finals, _ = run_fleet(specs, seconds + 30)
    return summary(finals)


def bench_cpu(n: int, seconds: float) -> dict:
    """n boats at 10 Hz; CPU measured over ``seconds`` once all have started (0.2 s each)."""
    settle = 2.0 + 0.2 * n
    specs = mesh_specs(n, rate_hz=10, duration_s=settle + seconds + 1.0, network={"stale_after_s": 1.0})
    finals, cores = run_fleet(specs, settle + seconds + 60, window_s=(settle, settle + seconds))
    s = summary(finals)
    return {"n": n, "cpu_cores": cores, "cpu_per_boat": cores / n, "delivered_share": s["delivered"] / max(1, s["sent"]), **s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="short runs (a smoke test of the benchmark)")
    ap.add_argument("--json", type=Path, help="write the figures here too")
    args = ap.parse_args()
    count, lat_s, cpu_s = (2000, 2.0, 4.0) if args.quick else (20000, 10.0, 10.0)
    results: dict = {"machine": f"{os.cpu_count()} cores, {sys.version.split()[0]}"}
    for degrade in (False, True):
        tag = "degraded" if degrade else "plain"
        t = results[f"throughput_{tag}"] = bench_throughput(count, degrade)
        print(f"throughput {tag:8s}: {t['msgs_per_s']:9.0f} msg/s published, {t['delivered']}/{count} delivered", flush=True)
        lat = results[f"latency_{tag}"] = bench_latency(lat_s, degrade)
        print(f"latency    {tag:8s}: p50 {lat['latency_p50_ms']:.3f} ms, p99 {lat['latency_p99_ms']:.3f} ms at 100 Hz", flush=True)
    for n in (10, 20, 40):
        c = results[f"cpu_n{n}"] = bench_cpu(n, cpu_s)
        print(
            f"cpu n={n:2d}: {c['cpu_cores']:.2f} cores ({100 * c['cpu_per_boat']:.1f} % of a core per boat), "
            f"delivered {100 * c['delivered_share']:.1f} %, p50 {c['latency_p50_ms']:.2f} ms, p99 {c['latency_p99_ms']:.1f} ms",
            flush=True,
        )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
